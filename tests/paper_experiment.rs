//! The paper's experiment (config/paper-experiment.toml) in closed loop through the whole daemon:
//! fused control stays centred and never collides, no single controller does better, the flow
//! controller alone cannot carry on in the plain half while fused control does, and at an open door the
//! sonar's variance rises and the fused state follows vision.

use std::path::{Path, PathBuf};

use agvd::config::{self, ControlMode};
use agvd::daemon::experiment::{Point, RunResult, run_points};
use agvd::daemon::signals::RunGroup;
use agvd::telemetry::plot::TelemetryTable;

fn work() -> PathBuf {
    std::env::temp_dir().join(format!("agvd-paper-experiment-{}", std::process::id()))
}

fn scenario() -> config::Config {
    config::load(Some(Path::new("config/paper-experiment.toml")), &[])
        .expect("the scenario is valid")
}

/// Runs every mode over `seeds` on `threads` threads (the experiment's own scheduler).
fn run_modes(
    base: &config::Config,
    dir: &Path,
    modes: &[ControlMode],
    seeds: &[u64],
    threads: usize,
) -> Vec<RunResult> {
    let points = [Point {
        label: String::new(),
        config: base.clone(),
    }];
    run_points(&points, modes, seeds, dir, threads, &RunGroup::new())
        .unwrap()
        .into_iter()
        .map(|(_, r)| r)
        .collect()
}

#[test]
fn the_paper_experiment() {
    let base = scenario();
    let dir = work();
    std::fs::create_dir_all(&dir).unwrap();
    let modes = [
        ControlMode::Fused,
        ControlMode::Posture,
        ControlMode::SonarPosture,
        ControlMode::Flow,
    ];
    let results = run_modes(&base, &dir, &modes, &[1], 2);
    let get = |m: ControlMode| results.iter().find(|r| r.mode == m).unwrap();
    let fused = get(ControlMode::Fused);
    for r in &results {
        eprintln!("{r:?}");
    }

    // Fused control: no collision, the whole corridor, RMS |x̃| ≤ 5 cm after the first 10 m.
    assert!(!fused.collided);
    assert!(fused.covered_m > 27.0, "{fused:?}");
    assert!(fused.rms_m <= 0.05, "{fused:?}");
    // No single controller does better. Against the posture controller (sonar + vision, both nearly
    // perfect in this corridor) the two are equal within the seed-to-seed scatter (about 1 mm RMS over
    // five seeds: `agvd experiment`, README), so the margin there is 1 mm; the flow-only and sonar-only
    // runs are beaten outright.
    for m in [
        ControlMode::Posture,
        ControlMode::SonarPosture,
        ControlMode::Flow,
    ] {
        let r = get(m);
        let margin = if m == ControlMode::Posture {
            0.001
        } else {
            0.0
        };
        assert!(
            fused.rms_m <= r.rms_m + margin,
            "fused {} vs {m:?} {}",
            fused.rms_m,
            r.rms_m
        );
    }
    // The flow controller alone degrades in the plain half: it loses its flow and stops there,
    // short of the end, while fused control crosses the plain half centred.
    let flow = get(ControlMode::Flow);
    assert!(flow.covered_m < 15.0, "{flow:?}");
    assert!(flow.stopped_s > 30.0, "{flow:?}");
    // Turning in place shows no flow: its recovery gives up, and the run says it ended blind.
    assert!(flow.gave_up || flow.ended_blind, "{flow:?}");
    assert!(!fused.gave_up && !fused.ended_blind, "{fused:?}");
    assert!(
        fused.rms_second_half_m.is_some_and(|x| x < 0.05),
        "{fused:?}"
    );
    assert!(fused.stopped_s < 1.0, "{fused:?}");

    // The second door (left wall, y = 11 m): the sonar's running variance rises as the robot passes
    // it, and the fused state is not dragged along by the sonar's error there. Beside the door the
    // sonar estimate falls back to the one wall it sees: x̃ from one pair instead of the mean of both,
    // (x_L − x_R)/2, which doubles the variance of the range noise; the running variance (λ = 0.1)
    // climbs toward it over the door's 5 s, from a level that also holds the robot's own lateral
    // motion. The claim is the rise (the paper's Fig. 10), and what it is for: against the
    // simulator's truth, the fused state is closer than the sonar is. (Closer than the vision too
    // while the camera is steady; with the experiment's 0.1° RMS camera roll the vision's x̃ has
    // about 6 mm of noise, the sonar's 4–6 mm.)
    let t = TelemetryTable::read(&dir.join("fused-seed1.csv")).unwrap();
    let col = |n: &str| t.column(n).unwrap().unwrap();
    let (y, fu, so, tr, sv) = (
        col("true_along_m"),
        col("fused_lateral_m"),
        col("sonar_lateral_m"),
        col("true_lateral_m"),
        col("sonar_lateral_var_m2"),
    );
    let idx = |lo: f64, hi: f64| -> Vec<usize> {
        (0..y.len())
            .filter(|&i| y[i].is_some_and(|y| y >= lo && y < hi))
            .collect()
    };
    let before = idx(9.5, 10.3);
    let at_door = idx(10.3, 11.8);
    let var_before = before.iter().filter_map(|&i| sv[i]).fold(0.0, f64::max);
    let var_door = at_door.iter().filter_map(|&i| sv[i]).fold(0.0, f64::max);
    assert!(
        var_door > var_before,
        "sonar variance {var_before} before the door, {var_door} at it"
    );
    let rms_error = |a: &[Option<f64>]| {
        let v: Vec<f64> = at_door
            .iter()
            .filter_map(|&i| Some((a[i]? - tr[i]?).powi(2)))
            .collect();
        (v.iter().sum::<f64>() / v.len() as f64).sqrt()
    };
    let (fused_err, sonar_err) = (rms_error(&fu), rms_error(&so));
    assert!(
        fused_err < sonar_err,
        "at the door the fused x̃ is {fused_err} m RMS from the truth, the sonar's {sonar_err} m"
    );
}

/// Twenty seeds of fused, posture-alone and flow-alone control through the whole daemon: the fused
/// mean RMS |x̃| after the first 10 m is no larger than either single controller's. About 7 minutes in
/// release on two threads: `cargo test --release --test paper_experiment -- --ignored`.
#[test]
#[ignore = "60 full runs: run in release (see the doc comment)"]
fn fused_is_no_worse_than_either_single_controller_over_twenty_seeds() {
    let base = scenario();
    let dir = work().join("twenty");
    std::fs::create_dir_all(&dir).unwrap();
    let modes = [ControlMode::Fused, ControlMode::Posture, ControlMode::Flow];
    let seeds: Vec<u64> = (1..=20).collect();
    let results = run_modes(&base, &dir, &modes, &seeds, 2);
    let mean = |m: ControlMode| {
        let v: Vec<f64> = results
            .iter()
            .filter(|r| r.mode == m)
            .map(|r| r.rms_m)
            .collect();
        assert_eq!(v.len(), 20);
        v.iter().sum::<f64>() / 20.0
    };
    let (fused, posture, flow) = (
        mean(ControlMode::Fused),
        mean(ControlMode::Posture),
        mean(ControlMode::Flow),
    );
    let wins = (1..=20u64)
        .filter(|&s| {
            let get = |m| {
                results
                    .iter()
                    .find(|r| r.mode == m && r.seed == s)
                    .unwrap()
                    .rms_m
            };
            get(ControlMode::Fused) < get(ControlMode::Posture)
        })
        .count();
    eprintln!(
        "20 seeds, mean RMS |x̃| after 10 m: fused {:.2} mm, posture {:.2} mm, flow {:.2} mm; fused \
         below posture on {wins} seeds",
        fused * 1e3,
        posture * 1e3,
        flow * 1e3
    );
    // Measured: the README's table (`agvd experiment --seeds 20`).
    assert!(
        results
            .iter()
            .filter(|r| r.mode == ControlMode::Fused)
            .all(|r| !r.collided)
    );
    assert!(fused <= posture, "fused {fused} vs posture {posture}");
    assert!(fused <= flow, "fused {fused} vs flow {flow}");
    let _ = std::fs::remove_dir_all(&dir);
}
