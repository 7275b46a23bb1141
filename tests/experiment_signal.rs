//! `agvd experiment` stops promptly on SIGTERM: the runs under way are stopped, no new one starts, the
//! interrupted runs' telemetry is removed (every file left is a complete run), no table is printed,
//! and the exit status is 128 + 15, as the daemon's for a signal it cannot finish on.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Simulated seconds per run: long enough that a run is under way when the signal comes.
const RUN_S: f64 = 60.0;

/// The last `time_s` of a telemetry file.
fn last_time(csv: &Path) -> f64 {
    let text = std::fs::read_to_string(csv).unwrap();
    let last = text.lines().last().unwrap();
    last.split(',').next().unwrap().parse().unwrap()
}

fn csvs(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    v.sort();
    v
}

#[test]
fn sigterm_stops_an_experiment_within_seconds_exit_143_leaving_only_complete_runs() {
    let out = std::env::temp_dir().join(format!("agvd-exp-sigterm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim-small.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("experiment")
        .arg("--config")
        .arg(&config)
        .args(["--set", &format!("run.duration_s={RUN_S:?}")])
        .args(["--seeds", "3", "--jobs", "2", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until a run has started writing its telemetry (its header and a first row).
    let started = Instant::now();
    loop {
        let under_way = out.is_dir()
            && csvs(&out)
                .iter()
                .any(|p| std::fs::read_to_string(p).is_ok_and(|t| t.lines().count() >= 2));
        if under_way {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the experiment ended before a run started"
        );
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no run started within 120 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let signalled = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            signalled.elapsed() < Duration::from_secs(5),
            "still running 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let output = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(status.code(), Some(143), "stderr: {stderr}");
    assert!(
        stdout.is_empty(),
        "no results table on an interruption: {stdout}"
    );
    // Every telemetry file left is a complete run (to the end of its duration), and the message
    // counts exactly those: the interrupted ones were removed.
    let left = csvs(&out);
    for p in &left {
        let t = last_time(p);
        assert!(t >= RUN_S, "{} is partial: it ends at {t} s", p.display());
    }
    let expected = format!(
        "interrupted by signal 15: {} of 12 runs completed",
        left.len()
    );
    assert!(stderr.contains(&expected), "{expected:?} not in: {stderr}");
    assert!(left.len() < 12, "every run completed before the signal");
    let _ = std::fs::remove_dir_all(&out);
}
