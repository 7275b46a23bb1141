//! Sonar faults (issue 7, row 1): dropouts, a stuck transducer, specular misses and open doors. The
//! sonar estimate is flagged invalid or its variance rises; the command never jumps beyond the
//! saturation limit; the robot drives on with vision.

mod faults_common;
use faults_common::{config, run};

#[test]
fn a_sonar_dropout_flags_the_sonar_invalid_and_control_drives_on_vision() {
    let faults = r#"
[[faults.scheduled]]
kind = "sonar-dropout"
start_s = 10.0
duration_s = 5.0
"#;
    let r = run(config("sonar-dropout", 25.0, faults, &[]));
    r.assert_clean_end();
    let sonar = r.col("sonar_lateral_m");
    let vision = r.col("vision_lateral_m");
    let stop = r.flag("stop");
    // Invalid once the last readings are older than sonar.max_reading_age_ms (500 ms; a SIP and a
    // tick later at most) to the end of the window.
    let inside = r.rows(10.8, 15.0);
    assert!(
        inside.iter().all(|&i| sonar[i].is_none()),
        "sonar valid during the dropout"
    );
    // Valid again within a tick after it, and before it.
    let t = r.t();
    let gaps: Vec<f64> = (0..t.len())
        .filter(|&i| sonar[i].is_none())
        .map(|i| t[i])
        .collect();
    // Valid again once a disc has fired (every 320 ms), a SIP and a tick later.
    assert!(
        r.rows(15.8, 25.0).iter().all(|&i| sonar[i].is_some()),
        "{gaps:?}"
    );
    assert!(
        r.rows(1.0, 10.0).iter().all(|&i| sonar[i].is_some()),
        "{gaps:?}"
    );
    // Control continued on vision: no stop, vision present, the fused state kept.
    assert!(inside.iter().all(|&i| !stop[i] && vision[i].is_some()));
    let fused = r.col("fused_lateral_m");
    assert!(inside.iter().all(|&i| fused[i].is_some()));
    r.assert_command_bounded();
    // The robot kept driving along the corridor during the dropout.
    let along = r.col("true_along_m");
    let (a, b) = (inside[0], *inside.last().unwrap());
    let moved = along[b].unwrap() - along[a].unwrap();
    let nominal = r.cfg.control.forward_speed_m_s * (t[b] - t[a]);
    assert!(
        moved > 0.9 * nominal,
        "moved {moved} m, nominal {nominal} m"
    );
    // Every firing of the window was dropped (16 transducers, about 25 firings each per second).
    let dropped = r.counter("faults.sonar.dropped");
    assert!(dropped > 16 * 5 * 10, "{dropped}");
}

#[test]
fn a_stuck_transducer_is_rejected_or_raises_the_sonar_variance() {
    // S0 (front left, one of the lateral pair) sticks while the robot moves from 0.3 m toward the
    // centre: its reading disagrees more and more with the geometry.
    let faults = r#"
[[faults.scheduled]]
kind = "sonar-stuck"
start_s = 2.0
duration_s = 12.0
"#;
    let base = run(config("sonar-stuck-base", 16.0, "", &[]));
    let r = run(config("sonar-stuck", 16.0, faults, &[]));
    r.assert_clean_end();
    let truth = r.col("true_lateral_m");
    let sonar = r.col("sonar_lateral_m");
    let var = r.col("sonar_lateral_var_m2");
    let base_var = base.col("sonar_lateral_var_m2");
    // The robot really did move while S0 was stuck (so the stuck reading is wrong).
    let w = r.rows(4.0, 14.0);
    let moved = truth[w[0]].unwrap() - truth[*w.last().unwrap()].unwrap();
    assert!(moved.abs() > 0.05, "moved {moved} m laterally");
    // Where the sonar estimate is still given, it is either flagged invalid or its running variance
    // is above the fault-free run's at the same tick.
    let mut invalid = 0;
    let mut raised = 0;
    for &i in &w {
        match (sonar[i], var[i], base_var[i]) {
            (None, _, _) => invalid += 1,
            (Some(_), Some(v), Some(b)) if v > b => raised += 1,
            _ => {}
        }
    }
    assert!(
        invalid + raised >= w.len() * 9 / 10,
        "invalid {invalid}, variance raised {raised} of {} rows",
        w.len()
    );
    assert!(r.counter("faults.sonar.stuck") > 100);
    r.assert_command_bounded();
    assert!(r.summary.totals.max_abs_lateral_m < 0.5);
}

#[test]
fn specular_misses_and_open_doors_flag_the_sonar_or_keep_it_right() {
    // Starting 25° off the corridor axis, the side walls are beyond the 17° specular limit: the
    // lateral pairs hear nothing until the robot has turned back.
    let r = run(config(
        "sonar-specular",
        45.0,
        "",
        &[
            "world.start_heading_deg=25.0",
            "world.start_lateral_m=0.0",
            "world.start_along_m=5.0",
        ],
    ));
    r.assert_clean_end();
    let heading = r.col("true_heading_rad");
    let truth = r.col("true_lateral_m");
    let sonar = r.col("sonar_lateral_m");
    let along = r.col("true_along_m");
    let limit = 18f64.to_radians();
    let mut oblique = 0;
    for i in 0..sonar.len() {
        if heading[i].is_some_and(|h| h.abs() > limit) {
            oblique += 1;
            assert!(
                sonar[i].is_none(),
                "row {i}: sonar valid at a specular miss"
            );
        }
    }
    assert!(
        oblique >= 1,
        "the robot never was beyond the specular limit"
    );
    // Abeam an open door: the estimate is either invalid or within 10 cm of the truth.
    let doors = &r.cfg.world.corridor.doors;
    assert!(!doors.is_empty());
    let mut abeam = 0;
    for i in 0..sonar.len() {
        let Some(y) = along[i] else { continue };
        if doors.iter().any(|d| (y - d.y_m).abs() < d.width_m / 2.0) {
            abeam += 1;
            if let (Some(s), Some(t)) = (sonar[i], truth[i]) {
                assert!(
                    (s - t).abs() < 0.1,
                    "row {i}: sonar {s} vs truth {t} at a door"
                );
            }
        }
    }
    assert!(
        abeam > 5,
        "the run never passed a door: {doors:?} {:?}",
        along.last()
    );
    r.assert_command_bounded();
    assert!(r.summary.totals.max_abs_lateral_m < 0.6);
}
