//! The live view (`--live`) seen by a client written from the Foxglove WebSocket protocol's
//! specification (tests/live_client.py: Python `websockets` and `protobuf`, no agvd code): a
//! real-time simulated run publishes camera, telemetry and the robot's pose at their rates while
//! another viewer connects and leaves 30 times (some mid-handshake, some subscribed and never
//! reading) and a third subscribes to everything and reads nothing for 7 s, and the run is unharmed: every tick's telemetry, exit 0, no tick overrun. Skipped,
//! saying why, only when python3's `websockets` or `protobuf` is missing outside CI.

use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Duration;

mod cli_common;
use cli_common::{scratch, summary_counter};

fn python_ready() -> Result<(), String> {
    match Command::new("python3")
        .args(["-c", "import websockets.sync.client, google.protobuf"])
        .output()
    {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(String::from_utf8_lossy(&o.stderr).trim().to_string()),
        Err(e) => Err(format!("python3: {e}")),
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The number after `"key": ` in the client's JSON output, under `topic`.
fn field(json: &serde_json::Value, topic: &str, key: &str) -> f64 {
    json[topic][key]
        .as_f64()
        .unwrap_or_else(|| panic!("{topic}.{key} in {json}"))
}

#[test]
fn a_spec_client_receives_camera_telemetry_and_pose_at_their_rates_and_churn_is_harmless() {
    if let Err(why) = python_ready() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install python3's websockets and protobuf (scripts/setup-tests.sh): {why}"
        );
        eprintln!("SKIPPED: python3 cannot import websockets and protobuf ({why})");
        return;
    }
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let dir = scratch("live-view", "viewers");
    let csv = dir.join("live.csv");
    let agvd = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim-small.toml",
            "--realtime",
            "--duration",
            "10",
        ])
        .args(["--live", &addr])
        .arg("--telemetry")
        .arg(&csv)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Up within a few seconds.
    let mut up = false;
    for _ in 0..100 {
        if TcpStream::connect(&addr).is_ok() {
            up = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(up, "the live view never listened on {addr}");
    let url = format!("ws://{addr}");
    let churn = Command::new("python3")
        .args(["tests/live_client.py", &url, "churn", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stall = Command::new("python3")
        .args(["tests/live_client.py", &url, "stall", "7"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let watch = Command::new("python3")
        .args(["tests/live_client.py", &url, "5"])
        .args(["/agvd/camera/image", "/agvd/telemetry", "/tf"])
        .output()
        .unwrap();
    let churn = churn.wait_with_output().unwrap();
    let _ = stall.wait_with_output().unwrap();
    let out = agvd.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let watched = String::from_utf8_lossy(&watch.stdout);
    assert!(
        watch.status.success(),
        "{watched}\n{}",
        String::from_utf8_lossy(&watch.stderr)
    );
    assert!(
        churn.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&churn.stdout),
        String::from_utf8_lossy(&churn.stderr)
    );
    let json: serde_json::Value = serde_json::from_str(watched.trim()).unwrap();
    // A tick every 200 ms, a frame every 200 ms (5 fps: under the live view's 10 Hz frame limit),
    // two poses per tick (the truth and the estimate).
    for (topic, hz) in [
        ("/agvd/telemetry", 5.0),
        ("/agvd/camera/image", 5.0),
        ("/tf", 10.0),
    ] {
        let rate = field(&json, topic, "rate_hz");
        assert!((rate - hz).abs() < hz * 0.25, "{topic}: {rate} Hz: {json}");
        assert!(field(&json, topic, "count") >= hz * 3.5, "{topic}: {json}");
        assert_eq!(json[topic]["stamps_increase"], true, "{json}");
    }
    assert_eq!(json["ticks_consecutive"], true, "{json}");
    assert_eq!(
        json["frames_png"].as_f64(),
        Some(field(&json, "/agvd/camera/image", "count"))
    );
    assert_eq!(
        json["tf_children"],
        serde_json::json!(["robot", "robot_estimate"])
    );
    // The run was unharmed.
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 52);
    let counter = |name: &str| summary_counter(&stdout, name);
    assert_eq!(counter("ticks.overrun"), 0, "{stdout}");
    // The 30 churned, the watcher, and the readiness probes' bare TCP connections.
    assert!(counter("live.clients") >= 31, "{stdout}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_live_address_that_does_not_parse_is_an_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(["--config", "config/sim-small.toml", "--duration", "1"])
        .args(["--live", "not-an-address"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--live not-an-address: not an address"));
}
