//! Both sensing paths invalid (issue 7, row 3): a black camera and a sonar dropout together. The
//! robot is commanded to stop at the first tick with no source left, and drives on by itself when
//! one returns.

mod faults_common;
use faults_common::{config, run};

#[test]
fn no_source_left_stops_the_robot_at_once_and_it_drives_on_when_the_sonar_returns() {
    let faults = r#"
[[faults.scheduled]]
kind = "camera-black"
start_s = 10.0
duration_s = 8.0
[[faults.scheduled]]
kind = "sonar-dropout"
start_s = 12.0
duration_s = 4.0
"#;
    let r = run(config("blind", 30.0, faults, &[]));
    r.assert_clean_end();
    let t = r.t();
    let sonar = r.col("sonar_lateral_m");
    let vision = r.col("vision_lateral_m");
    let flow = r.col("flow_left_m_s");
    let stop = r.flag("stop");
    let speed = r.col("speed_cmd_m_s");
    let blind: Vec<bool> = (0..t.len())
        .map(|i| sonar[i].is_none() && vision[i].is_none() && flow[i].is_none())
        .collect();
    // Within one tick: every row with no valid source commands a stop (v = 0, ω = 0), and no row
    // with a source does.
    let mut blind_rows = 0;
    for i in 0..t.len() {
        if blind[i] {
            blind_rows += 1;
            assert!(
                stop[i] && speed[i] == Some(0.0),
                "row {i} (t = {}): blind, not stopped",
                t[i]
            );
        } else if t[i] > 1.0 {
            assert!(
                !stop[i],
                "row {i} (t = {}): stopped with a source present",
                t[i]
            );
        }
    }
    // Blind from when the last sonar readings aged out (≤ 0.8 s after the onset) to the end of the
    // dropout (the camera is still black then).
    let want = r.rows(12.8, 16.0);
    assert!(
        want.iter().all(|&i| blind[i]),
        "not blind throughout the double fault"
    );
    assert!(blind_rows >= want.len());
    // The robot really stopped (measured speed near zero by the end of the window) ...
    let meas = r.col("speed_meas_m_s");
    let end = *want.last().unwrap();
    assert!(
        meas[end].unwrap().abs() < 0.01,
        "still moving at {:?}",
        meas[end]
    );
    // ... and drove on by itself on the sonar, with the camera still black.
    let back = (0..t.len()).find(|&i| t[i] >= 16.0 && !blind[i]).unwrap();
    assert!(t[back] <= 16.8, "sonar back at {}", t[back]);
    assert!(vision[back].is_none(), "vision should still be out");
    assert!(!stop[back] && speed[back].unwrap() > 0.0);
    let along = r.col("true_along_m");
    let later = r.rows(25.0, 30.0)[0];
    let moved = along[later].unwrap() - along[back].unwrap();
    assert!(
        moved > 1.0,
        "drove only {moved} m after the sonar came back"
    );
    r.assert_command_bounded();
}
