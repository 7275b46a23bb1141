//! `agvd identify` on the simulated robot, whose plant (`[world.plant]`) is the truth: the fitted k, a
//! and b must be the plant's own within 5 %, for the paper's robot, a unity-gain one and a slow one. The
//! identification sees only what a client sees (P2OS bytes through the daemon's link, with the plant's
//! latency, wheel-speed step and odometry noise), so this checks the whole method, not the fit alone.

use std::path::Path;
use std::process::Command;

use agvd::config;
use agvd::daemon::identify::{IdentifyParams, identify};

fn sim(sets: &[String]) -> config::Config {
    config::load(Some(Path::new("config/sim.toml")), sets).expect("a valid config")
}

fn within(name: &str, got: f64, want: f64, tol: f64) {
    let err = (got - want).abs() / want;
    assert!(
        err <= tol,
        "{name}: identified {got:.4}, plant {want:.4} ({:.2} % off)",
        100.0 * err
    );
}

#[test]
fn identify_recovers_the_plants_own_k_a_b_within_5_percent() {
    // (static gain, natural frequency rad/s, damping): the paper's identified robot (k = 0.45,
    // a = 104.6, b = 9.21), the default P2DX-like velocity loop (gain 1), a slow, well-damped robot.
    for (gain, wn, zeta) in [
        (0.45, 104.6f64.sqrt(), 9.21 / (2.0 * 104.6f64.sqrt())),
        (1.0, 104.6f64.sqrt(), 9.21 / (2.0 * 104.6f64.sqrt())),
        (1.0, 5.0, 0.7),
    ] {
        let cfg = sim(&[
            format!("world.plant.static_gain={gain}"),
            format!("world.plant.natural_frequency_rad_s={wn}"),
            format!("world.plant.damping_ratio={zeta}"),
        ]);
        let id = identify(&cfg, &IdentifyParams::default()).expect("identified");
        println!("plant k {gain}, wn {wn:.3}, zeta {zeta:.3}:\n{id}");
        within("k", id.k.value, gain, 0.05);
        within("a", id.a.value, wn * wn, 0.05);
        within("b", id.b.value, 2.0 * zeta * wn, 0.05);
        // The intervals are honest about the noise: each covers its estimate's own spread (they are
        // not zero), and the fit explains the data to the odometry's resolution.
        assert!(id.k.ci95 > 0.0 && id.a.ci95 > 0.0 && id.b.ci95 > 0.0);
        assert!(id.residual_rms < 0.01, "{id}");
        // The fragment parses as the config section it claims to be.
        let frag = id.fragment();
        let parsed: toml::Value = toml::from_str(&frag).unwrap();
        let d = &parsed["controllers"]["dynamics"];
        assert!((d["k"].as_float().unwrap() - id.k.value).abs() < 1e-4);
    }
}

#[test]
fn on_a_robot_it_needs_yes_and_a_fault_stops_it_without_a_result() {
    // A TCP robot: without --yes nothing is sent, exit 2 and why.
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "identify",
            "--set",
            "link.kind=\"tcp\"",
            "--set",
            "link.tcp_address=\"127.0.0.1:1\"",
            "--set",
            "camera.source=\"none\"",
            "--set",
            "control.mode=\"sonar-posture\"",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--yes") && err.contains("turns the robot"),
        "{err}"
    );
    // The simulated robot's link cut in the middle of the sequence: the identification stops, the robot
    // is stopped, no fragment is written, exit 1.
    let dir = std::env::temp_dir().join(format!("agvd-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg_path = dir.join("cut.toml");
    let base = std::fs::read_to_string("config/sim.toml").unwrap();
    std::fs::write(
        &cfg_path,
        format!(
            "{base}\n[[faults.scheduled]]\nkind = \"link-cut\"\nstart_s = 8.0\nduration_s = 3.0\n"
        ),
    )
    .unwrap();
    let frag = dir.join("dynamics.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("identify")
        .arg("--config")
        .arg(&cfg_path)
        .arg("--out")
        .arg(&frag)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("identification stopped"), "{err}");
    assert!(!frag.exists());
}
