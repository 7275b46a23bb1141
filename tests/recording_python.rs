//! A recorded simulated run read back by an independent reader: the Python `mcap` package with
//! `protobuf` (tests/recording_read.py), decoding every message with the schemas the file carries.
//! Every channel is checked against the run's telemetry CSV and config (counts, first and last
//! values). Skipped, saying why, only when python3's `mcap` or `protobuf` module is missing and the
//! test is not running in CI (`CI` set: `.ci/run` installs them, so there a missing module fails).

use std::process::Command;

mod cli_common;
use cli_common::{scratch, succeed};

fn python_has_mcap() -> Result<(), String> {
    match Command::new("python3")
        .args(["-c", "import mcap, google.protobuf"])
        .output()
    {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(String::from_utf8_lossy(&o.stderr).trim().to_string()),
        Err(e) => Err(format!("python3: {e}")),
    }
}

#[test]
fn the_python_mcap_reader_reads_every_channel_back_as_the_csv_says() {
    if let Err(why) = python_has_mcap() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install python3's mcap and protobuf (scripts/setup-tests.sh): {why}"
        );
        eprintln!(
            "SKIPPED: python3 cannot import mcap and protobuf ({why}); pip install mcap protobuf"
        );
        return;
    }
    let dir = scratch("recording-python", "read-back");
    let file = dir.join("run.mcap");
    let csv = dir.join("run.csv");
    succeed(
        Command::new(env!("CARGO_BIN_EXE_agvd"))
            .args(["--config", "config/sim-small.toml", "--duration", "6"])
            .arg("--telemetry")
            .arg(&csv)
            .arg("--record")
            .arg(&file),
    );
    let out = Command::new("python3")
        .arg("tests/recording_read.py")
        .arg(&file)
        .arg(&csv)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.ends_with("OK\n"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The reader saw every channel of a simulated run.
    for topic in [
        "/agvd/robot/rx",
        "/agvd/robot/tx",
        "/agvd/camera/image",
        "/agvd/sim/truth",
        "/agvd/telemetry",
        "/agvd/estimate/sonar",
        "/agvd/estimate/vision",
        "/agvd/estimate/flow",
        "/agvd/estimate/fused",
        "/agvd/command",
        "/agvd/sonar/ranges",
        "/agvd/camera/annotations",
        "/tf",
        "/agvd/log",
        "/agvd/scene",
    ] {
        assert!(stdout.contains(&format!("channel {topic}:")), "{stdout}");
    }
    assert!(stdout.contains("telemetry: 31 rows agree"), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}
