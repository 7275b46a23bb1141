//! `agvd experiment --sweep` on the paper's experiment, through the binary: the default controllers
//! (robust inner loop, authority weighting) meet the targets on plants that are not their model. The
//! truth is the simulator's pose: RMS of the true |x̃| after 10 m while moving, collisions against the
//! walls, and whether the run ended blind.
//!
//! One seed per row here (the README's table has five and both inner loops); the rows are the README's
//! sweep without the values equal to the base config's, which the base row covers.

use std::process::Command;

/// The sweep: the controller's model is k = 0.45, ωn = 10.23 rad/s; the default plant has gain 1 and
/// 20 ms of command latency.
const SWEEP: &[&str] = &[
    "world.plant.static_gain=0.45,1.5",
    "world.plant.natural_frequency_rad_s=5.11,20.45",
    "world.plant.command_latency_ms=0,100,200",
    "world.camera_pitch_offset_deg=3",
    "world.sonar.noise_scale=3",
    "controllers.command.weighting=variance",
];

#[test]
fn the_default_controllers_meet_the_targets_across_the_sweep() {
    let out_dir = std::env::temp_dir().join(format!("agvd-sweep-{}", std::process::id()));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_agvd"));
    cmd.args([
        "experiment",
        "--config",
        "config/paper-experiment.toml",
        "--seeds",
        "1",
        "--jobs",
        "2",
        "--require-targets",
        "--max-rms-mm",
        "20",
        "--out",
    ])
    .arg(&out_dir);
    for s in SWEEP {
        cmd.args(["--sweep", s]);
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<Vec<&str>> = stdout
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| overrides"))
        .map(|l| l.trim_matches('|').split(" | ").map(str::trim).collect())
        .collect();
    // The base, then one row per value.
    assert_eq!(rows.len(), 11, "{stdout}");
    assert_eq!(rows[0][0], "(base)");
    for r in &rows {
        assert_eq!(r[1], "fused");
        assert_eq!(r[3], "0", "collisions in {}", r[0]);
        assert_eq!(r[4], "0", "ended blind in {}", r[0]);
        let rms: f64 = r[6].parse().unwrap();
        assert!(rms <= 20.0, "{}: RMS {rms} mm", r[0]);
        assert_eq!(r[11], "met", "{}", r[0]);
    }
    // The default config, default plant: within 1 cm.
    let base_rms: f64 = rows[0][6].parse().unwrap();
    assert!(base_rms <= 10.0, "base RMS {base_rms} mm");
    assert_eq!(out.status.code(), Some(0));

    // --require-targets fails the run when a row misses them: a target no run can meet.
    let strict = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "experiment",
            "--config",
            "config/paper-experiment.toml",
            "--seeds",
            "1",
            "--require-targets",
            "--max-rms-mm",
            "0.01",
            "--sweep",
            "world.plant.static_gain=1.0",
            "--out",
        ])
        .arg(out_dir.join("strict"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&strict.stdout);
    assert!(text.contains("MISSED: 1 with RMS over 0.01 mm"), "{text}");
    assert_eq!(strict.status.code(), Some(1));
}
