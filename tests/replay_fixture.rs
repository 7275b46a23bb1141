//! The stored recording of a simulated run (fixtures/replay/sim-small, made by
//! scripts/record-fixture.sh) replays through today's pipeline to its stored telemetry, byte for byte.
//! A change that alters the pipeline's output fails here until the fixture is re-recorded.

use std::process::Command;

#[test]
fn the_stored_recording_replays_to_its_stored_telemetry() {
    let dir = "fixtures/replay/sim-small";
    let out_csv =
        std::env::temp_dir().join(format!("agvd-replay-fixture-{}.csv", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(["replay", dir, "--telemetry"])
        .arg(&out_csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want = std::fs::read_to_string(format!("{dir}/telemetry.csv")).unwrap();
    let got = std::fs::read_to_string(&out_csv).unwrap();
    assert_eq!(want.lines().count(), 52, "10 s at 200 ms, and the header");
    // Compare line by line first, for a readable failure.
    for (i, (w, g)) in want.lines().zip(got.lines()).enumerate() {
        assert_eq!(
            w,
            g,
            "telemetry line {} differs (re-record with scripts/record-fixture.sh if intended)",
            i + 1
        );
    }
    assert_eq!(want, got);
}
