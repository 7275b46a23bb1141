//! `agvd` runs end to end: the simulated mission is byte-for-byte deterministic per seed, and SIGINT
//! stops the robot, disables it, closes the link and leaves complete telemetry.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

mod cli_common;
use cli_common::{scratch, succeed};

fn tmp(name: &str) -> PathBuf {
    scratch("cli-run", "all").join(name)
}

fn run_sim(seed: u64, csv: &PathBuf) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim.toml",
            "--duration",
            "12",
            "--seed",
            &seed.to_string(),
        ])
        .arg("--telemetry")
        .arg(csv)
        .arg("--figures")
        .arg(csv.with_extension("figures"))
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn the_simulated_mission_is_deterministic_per_seed() {
    let (a, b, c) = (tmp("a.csv"), tmp("b.csv"), tmp("c.csv"));
    let (code, summary) = run_sim(5, &a);
    assert_eq!(code, 0, "{summary}");
    assert!(
        summary.contains("stopped by:        duration elapsed"),
        "{summary}"
    );
    assert_eq!(run_sim(5, &b).0, 0);
    assert_eq!(run_sim(6, &c).0, 0);
    let (ta, tb, tc) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert_eq!(ta, tb, "same config and seed, different telemetry");
    assert_ne!(ta, tc, "the seed changes the noise");
    // 12 s at 200 ms: ticks 0..=60 and the header.
    assert_eq!(String::from_utf8(ta).unwrap().lines().count(), 62);
    // The mission writes its figures.
    for f in [
        "trajectory.svg",
        "variances.svg",
        "states.svg",
        "control.svg",
    ] {
        let svg = std::fs::read_to_string(a.with_extension("figures").join(f)).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{f}"
        );
        assert!(summary.contains(f), "the summary does not list {f}");
    }
}

#[test]
fn sigint_stops_the_robot_and_flushes_complete_telemetry() {
    let csv = tmp("sigint.csv");
    let child = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim.toml",
            "--realtime",
            "--duration",
            "60",
            "--log-level",
            "info",
        ])
        .args(["--set", "telemetry.figures=\"\""])
        .arg("--telemetry")
        .arg(&csv)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let pid = child.id().to_string();
    let kill = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped by:        signal 2"), "{stdout}");
    assert!(
        stderr.contains("robot stopped, disabled and link closed"),
        "{stderr}"
    );
    // The emulator saw the motors disabled and the connection closed by agvd.
    assert!(
        stderr.contains("emulator: closed by the client"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert!(rows.len() > 5 && rows.len() < 60, "{} rows", rows.len());
    // Every row is complete (the file was flushed, not cut mid-line).
    let cols = rows[0].split(',').count();
    assert!(rows.iter().all(|r| r.split(',').count() == cols));
    assert!(text.ends_with('\n'));
}

#[test]
fn a_recorded_simulated_run_replays_to_identical_telemetry() {
    let file = tmp("recording.mcap");
    let _ = std::fs::remove_file(&file);
    let csv = tmp("recorded.csv");
    let out = succeed(
        Command::new(env!("CARGO_BIN_EXE_agvd"))
            .args([
                "--config",
                "config/sim.toml",
                "--duration",
                "6",
                "--seed",
                "9",
            ])
            .args(["--set", "telemetry.figures=\"\""])
            .arg("--telemetry")
            .arg(&csv)
            .arg("--record")
            .arg(&file),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("  recording:         "), "{stdout}");
    let replayed = tmp("replayed.csv");
    succeed(
        Command::new(env!("CARGO_BIN_EXE_agvd"))
            .arg("replay")
            .arg(&file)
            .arg("--telemetry")
            .arg(&replayed),
    );
    let a = std::fs::read(&csv).unwrap();
    assert_eq!(
        a,
        std::fs::read(&replayed).unwrap(),
        "the replay's telemetry differs from the recording's"
    );
    // A damaged recording is a clear error naming where it breaks, not a panic.
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    let damaged = tmp("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("replay")
        .arg(&damaged)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("at byte"), "{stderr}");
    // Not an MCAP file at all.
    std::fs::write(&damaged, b"robot.rx").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("replay")
        .arg(&damaged)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
    for f in [file, csv, replayed, damaged] {
        let _ = std::fs::remove_file(f);
    }
}

#[test]
fn a_collision_ends_the_run_as_a_failure_and_sigterm_stops_safely() {
    // Started 0.75 m off centre heading 40° into the right wall: no controller can avoid it.
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim.toml",
            "--duration",
            "30",
            "--set",
            "telemetry.figures=\"\"",
        ])
        .args([
            "--set",
            "world.start_lateral_m=0.75",
            "--set",
            "world.start_heading_deg=40.0",
        ])
        .arg("--telemetry")
        .arg(tmp("collision.csv"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("stopped by:        collision with a wall"),
        "{stdout}"
    );
    assert!(stdout.contains("collision:         YES"), "{stdout}");

    let child = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim.toml",
            "--realtime",
            "--duration",
            "60",
            "--set",
            "telemetry.figures=\"\"",
        ])
        .arg("--telemetry")
        .arg(tmp("sigterm.csv"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("stopped by:        signal 15"), "{stdout}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("robot stopped, disabled and link closed")
    );
}

#[test]
fn a_missing_camera_is_a_clear_error_or_sonar_only_when_allowed() {
    let base = [
        "--config",
        "config/sim.toml",
        "--duration",
        "3",
        "--set",
        "telemetry.figures=\"\"",
        "--set",
        "camera.source=\"v4l2\"",
        "--set",
        "camera.device=\"/dev/agvd-no-camera\"",
    ];
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(base)
        .arg("--telemetry")
        .arg(tmp("nocam.csv"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        err.contains("/dev/agvd-no-camera") && err.contains("camera.allow_missing"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(base)
        .args(["--set", "camera.allow_missing=true"])
        .arg("--telemetry")
        .arg(tmp("nocam2.csv"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("vision valid:      0.0 s"), "{stdout}");
    assert!(!stdout.contains("sonar valid:       0.0 s"), "{stdout}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("running on sonar alone"));
}

#[test]
fn agvd_drives_its_own_robot_sim_over_tcp() {
    let port = 20000 + (std::process::id() % 20000) as u16;
    let addr = format!("127.0.0.1:{port}");
    let mut sim = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(["robot-sim", "--listen", &addr])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim.toml",
            "--duration",
            "4",
            "--set",
            "telemetry.figures=\"\"",
        ])
        .args([
            "--set",
            "link.kind=\"tcp\"",
            "--set",
            &format!("link.tcp_address=\"{addr}\""),
        ])
        .args([
            "--set",
            "camera.source=\"none\"",
            "--set",
            "control.mode=\"sonar-posture\"",
        ])
        .arg("--telemetry")
        .arg(tmp("tcp.csv"))
        .output()
        .unwrap();
    let _ = Command::new("kill")
        .args(["-INT", &sim.id().to_string()])
        .status();
    let _ = sim.wait();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("stopped by:        duration elapsed"),
        "{stdout}"
    );
    // It connected, read sonar and drove: the odometry distance is about 0.2 m/s over the run.
    let text = std::fs::read_to_string(tmp("tcp.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|c| *c == n).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert!(
        rows.iter()
            .filter(|r| !r[col("sonar_lateral_m")].is_empty())
            .count()
            > 5,
        "no sonar estimate"
    );
    let speeds: Vec<f64> = rows
        .iter()
        .filter_map(|r| r[col("speed_meas_m_s")].parse().ok())
        .collect();
    assert!(
        speeds.iter().any(|v| (v - 0.2).abs() < 0.02),
        "the robot never drove at 0.2 m/s: {speeds:?}"
    );
}
