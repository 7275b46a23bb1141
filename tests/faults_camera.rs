//! Camera faults (issue 7, row 2): textureless (plain) walls and a fogged lens, a black or frozen
//! camera, a camera that disappears and comes back. Vision is flagged invalid, control continues on
//! the sonar, and a failed camera is reopened.

mod faults_common;
use faults_common::{Run, config, run};

fn window(kind: &str, start: f64, duration: f64) -> String {
    format!("[[faults.scheduled]]\nkind = \"{kind}\"\nstart_s = {start}\nduration_s = {duration}\n")
}

/// Vision (lines and flow) absent on every row in `[lo, hi)`, present on most rows before `lo0`;
/// control never stops in between and the robot keeps driving on the sonar.
fn assert_vision_out_control_on(r: &Run, lo: f64, hi: f64) {
    let vision = r.col("vision_lateral_m");
    let flow = r.col("flow_left_m_s");
    let sonar = r.col("sonar_lateral_m");
    let stop = r.flag("stop");
    let inside = r.rows(lo, hi);
    assert!(!inside.is_empty());
    for &i in &inside {
        assert!(
            vision[i].is_none() && flow[i].is_none(),
            "row {i}: vision valid during the fault"
        );
        assert!(
            sonar[i].is_some() && !stop[i],
            "row {i}: control did not continue on sonar"
        );
    }
    let before = r.rows(2.0, 8.0);
    let valid = before.iter().filter(|&&i| vision[i].is_some()).count();
    assert!(
        valid * 10 >= before.len() * 9,
        "vision valid on {valid} of {} rows before",
        before.len()
    );
    let along = r.col("true_along_m");
    let t = r.t();
    let (a, b) = (inside[0], *inside.last().unwrap());
    let moved = along[b].unwrap() - along[a].unwrap();
    let nominal = r.cfg.control.forward_speed_m_s * (t[b] - t[a]);
    assert!(
        moved > 0.8 * nominal,
        "moved {moved} m, nominal {nominal} m"
    );
    r.assert_command_bounded();
    r.assert_clean_end();
}

/// The first row at or after `from` with vision valid again.
fn vision_back(r: &Run, from: f64) -> f64 {
    let vision = r.col("vision_lateral_m");
    let t = r.t();
    (0..t.len())
        .find(|&i| t[i] >= from && vision[i].is_some())
        .map(|i| t[i])
        .expect("vision came back")
}

#[test]
fn a_black_camera_is_a_fault_vision_is_invalid_and_the_camera_is_reopened() {
    let r = run(config(
        "camera-black",
        26.0,
        &window("camera-black", 10.0, 6.0),
        &[],
    ));
    // A black frame is refused at once by the fault monitor; the last good estimate ages out after
    // run.max_estimate_age_ms (600 ms).
    assert_vision_out_control_on(&r, 10.8, 16.0);
    assert!(r.counter("camera.faults") >= 3, "{}", r.summary.stats);
    assert!(r.counter("faults.camera.reopens") >= 3);
    // Back within the longest reopen backoff (vision.faults.reopen_max_s) and a tick.
    let back = vision_back(&r, 16.0);
    assert!(
        back <= 16.0 + r.cfg.vision.faults.reopen_max_s + 0.6,
        "back at {back}"
    );
}

#[test]
fn a_frozen_camera_is_detected_and_vision_is_invalid_until_it_moves_again() {
    let r = run(config(
        "camera-frozen",
        26.0,
        &window("camera-frozen", 10.0, 6.0),
        &[],
    ));
    // Detected after vision.faults.frozen_after identical frames (5 at 5 fps: 0.8 s after the first
    // repeat), then the last estimate ages out.
    let detect = 10.0 + f64::from(r.cfg.vision.faults.frozen_after - 1) / r.cfg.camera.fps;
    assert_vision_out_control_on(&r, detect + 0.8, 16.0);
    assert!(r.counter("camera.faults") >= 1);
    assert!(r.counter("faults.camera.reopens") >= 1);
    let back = vision_back(&r, 16.0);
    assert!(
        back <= 16.0 + r.cfg.vision.faults.reopen_max_s + 0.6,
        "back at {back}"
    );
}

#[test]
fn a_featureless_picture_invalidates_vision_without_a_camera_fault() {
    let r = run(config(
        "camera-plain",
        26.0,
        &window("camera-plain", 10.0, 6.0),
        &[],
    ));
    assert_vision_out_control_on(&r, 10.8, 16.0);
    // Not a device fault: no reopen, and vision returns with the first good frames.
    assert_eq!(r.counter("camera.faults"), 0);
    assert_eq!(r.counter("faults.camera.reopens"), 0);
    assert!(vision_back(&r, 16.0) <= 17.0);
}

#[test]
fn a_camera_that_disappears_is_reopened_with_backoff_when_it_comes_back() {
    let r = run(config(
        "camera-gone",
        30.0,
        &window("camera-gone", 10.0, 8.0),
        &[],
    ));
    assert_vision_out_control_on(&r, 10.8, 18.0);
    // The 10.0 s grab fails; the backoff from vision.faults.reopen_initial_s (0.5 s) doubling up to
    // reopen_max_s (8 s) tries at 10.5, 11.5, 13.5 and 17.5 s, all inside the outage, then waits 8 s:
    // the fault and four failed reopenings, and the reopening at 25.5 s succeeds.
    let f = &r.cfg.vision.faults;
    assert_eq!((f.reopen_initial_s, f.reopen_max_s), (0.5, 8.0));
    let faults = r.counter("camera.faults");
    assert_eq!(faults, 5, "{faults} faults");
    assert_eq!(r.counter("faults.camera.reopens"), 1);
    let back = vision_back(&r, 18.0);
    assert!(
        back <= 18.0 + r.cfg.vision.faults.reopen_max_s + 0.6,
        "back at {back}"
    );
}
