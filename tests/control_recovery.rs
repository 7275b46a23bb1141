//! Blind, then recovered or given up: the whole daemon in simulation, sonar only (no camera), on the
//! default plant (a P2DX-like velocity loop with static gain 1, not the controller's k = 0.45: the
//! AMRISim case). The truth is the simulator's pose and the run's exit code.

use std::process::Command;

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("agvd-recovery-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

struct Out {
    code: i32,
    stdout: String,
    stderr: String,
    rows: Vec<std::collections::HashMap<String, String>>,
}

impl Out {
    fn col(&self, name: &str) -> Vec<Option<f64>> {
        self.rows
            .iter()
            .map(|r| r.get(name).and_then(|v| v.parse().ok()))
            .collect()
    }

    /// Lengths of the blind episodes, s.
    fn blind_episodes(&self) -> Vec<f64> {
        let mut eps = Vec::new();
        let mut n = 0;
        for b in self.col("blind") {
            if b == Some(1.0) {
                n += 1;
            } else if n > 0 {
                eps.push(n as f64 * 0.2);
                n = 0;
            }
        }
        if n > 0 {
            eps.push(n as f64 * 0.2);
        }
        eps
    }
}

fn run(name: &str, sets: &[&str], extra_toml: &str) -> Out {
    let csv = tmp(&format!("{name}.csv"));
    let config = tmp(&format!("{name}.toml"));
    let base = std::fs::read_to_string("config/paper-experiment.toml").unwrap();
    std::fs::write(&config, format!("{base}\n{extra_toml}\n")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("--config")
        .arg(&config)
        .args([
            "--set",
            "control.mode=\"sonar-posture\"",
            "--set",
            "camera.source=\"none\"",
            "--set",
            "telemetry.figures=\"\"",
            "--set",
            "world.start_lateral_m=0.0",
        ])
        .args(sets.iter().flat_map(|s| ["--set", s]))
        .arg("--telemetry")
        .arg(&csv)
        .output()
        .unwrap();
    let text = std::fs::read_to_string(&csv).unwrap_or_default();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect();
    Out {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        rows,
    }
}

#[test]
fn a_robot_turned_past_the_beam_limit_finds_the_walls_and_drives_on() {
    // 31° off the axis, beyond the sonar's 17°: blind from the start, with no fused heading to go
    // back to. It asks for 10 °/s through the robust inner loop, ω_d/(c k) = ω_d/1.125 on a robot of
    // gain 1: it turns at 8.9 °/s. The sweep turns counter-clockwise first. From +31° the walls are
    // back after the connection (≤ 1 s), the 1 s wait, 14° to the beam limit (1.6 s) and a sonar refresh
    // with the turn's slow-down near its targets (≤ 1 s): 4.6 s. From −31° it turns 35° the wrong way
    // (3.9 s) and 49° back to −17° (5.5 s): 1 + 1 + 3.9 + 5.5 + 1 = 12.4 s.
    for (deg, within) in [(31.0, 4.6), (-31.0, 12.4)] {
        let heading = format!("world.start_heading_deg={deg}");
        let o = run(&format!("beam-{deg}"), &[&heading, "run.duration_s=60"], "");
        assert_eq!(o.code, 0, "{}\n{}", o.stdout, o.stderr);
        let eps = o.blind_episodes();
        assert_eq!(eps.len(), 1, "blind episodes {eps:?}");
        assert!(eps[0] <= within, "blind for {} s from {deg}°", eps[0]);
        assert!(o.col("recovering").contains(&Some(1.0)), "it never turned");
        // Then it drives the corridor centred: the last 10 s within 5 cm, no collision.
        let x = o.col("true_lateral_m");
        let along = o.col("true_along_m");
        let last: Vec<f64> = x[x.len() - 50..].iter().flatten().copied().collect();
        assert!(last.iter().all(|x| x.abs() < 0.05), "{last:?}");
        let covered = along.last().unwrap().unwrap() - along[0].unwrap();
        assert!(covered > 9.0, "covered {covered} m");
        assert!(o.stdout.contains("collision:         none"));
    }
}

#[test]
fn the_papers_loop_on_a_unity_gain_robot_no_longer_deadlocks() {
    // The field failure: the paper's inner loop on a robot that tracks RVEL at gain 1 diverges, turns
    // past the beam limit and, without recovery, stood blind for the rest of the run. Now every blind
    // episode ends: the recovery turns the robot back until the sonar sees the walls, before the
    // give-up (`safety.recovery.give_up_s`, 30 s) would end the run. How long an episode lasts depends
    // on how far the diverging loop has turned the robot (up to a full ±35° sweep at the loop's own
    // turn rate), so the bound is the give-up itself: an episode that reached it is the deadlock.
    let o = run(
        "paper-unity",
        &["controllers.inner=\"paper\"", "run.duration_s=80"],
        "",
    );
    let eps = o.blind_episodes();
    assert!(!eps.is_empty(), "the paper loop did not diverge?");
    let longest = eps.iter().cloned().fold(0.0, f64::max);
    assert!(
        longest < 30.0,
        "blind for {longest} s in one episode ({eps:?})"
    );
    assert!(!o.stdout.contains("control gave up"), "{}", o.stdout);
}

#[test]
fn blind_for_good_gives_up_with_exit_1_and_the_reason() {
    // Every sonar firing dropped from 5 s on: nothing can be seen again. Recovery, then the give-up
    // 30 s (safety.recovery.give_up_s) after the last valid reading aged out.
    let faults = r#"
[[faults.scheduled]]
kind = "sonar-dropout"
start_s = 5.0
duration_s = 200.0
"#;
    let o = run("give-up", &["run.duration_s=120"], faults);
    assert_eq!(o.code, 1, "{}", o.stdout);
    assert!(
        o.stdout
            .contains("stopped by:        control gave up: no sensing source for 30 s"),
        "{}",
        o.stdout
    );
    // It gave up 30 s into the blindness (the readings age out 0.5 s after the dropout starts), not
    // at the run's 120 s.
    let t = o.col("time_s");
    let end = t.last().unwrap().unwrap();
    assert!((35.0..37.0).contains(&end), "ended at {end} s");
    // On the axis by its heading estimate (the fused θ̂ before the dropout, carried by odometry), it
    // held there: it never turned, and it never drove forward blind.
    let rec = o.col("recovering");
    assert!(!rec.contains(&Some(1.0)));
    let speed = o.col("speed_cmd_m_s");
    let blind = o.col("blind");
    assert!(
        blind
            .iter()
            .zip(&speed)
            .all(|(b, v)| *b != Some(1.0) || *v == Some(0.0))
    );
}

#[test]
fn a_run_that_ends_blind_exits_1() {
    // The dropout starts at 5 s and the run ends at 10 s, before any give-up: it ended blind.
    let faults = r#"
[[faults.scheduled]]
kind = "sonar-dropout"
start_s = 5.0
duration_s = 200.0
"#;
    let o = run("ends-blind", &["run.duration_s=10"], faults);
    assert_eq!(o.code, 1, "{}", o.stdout);
    assert!(o.stdout.contains("ENDED BLIND"), "{}", o.stdout);
    // Without the fault the same run exits 0.
    let ok = run("ends-seeing", &["run.duration_s=10"], "");
    assert_eq!(ok.code, 0, "{}", ok.stdout);
}
