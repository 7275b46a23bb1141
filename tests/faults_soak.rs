//! The soak (issue 7, load and soak): laps of the simulated mission with random faults. The normal
//! suite runs a short one; the 2-hour one is `cargo test --release --test faults_soak -- --ignored
//! --nocapture`.

use std::path::PathBuf;

use agvd::daemon::soak::soak;
use agvd::sim::faults::FaultKind;

fn base(name: &str) -> agvd::config::Config {
    let mut cfg = agvd::config::load(None, &[]).expect("the embedded config");
    let dir = std::env::temp_dir().join(format!("agvd-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    cfg.telemetry.csv = dir.join(format!("{name}.csv"));
    cfg.telemetry.figures = PathBuf::new();
    cfg
}

fn check(r: &agvd::daemon::soak::SoakReport, hours: f64) {
    println!("{r}");
    assert!(r.passed(), "{r}");
    assert!(r.robot_time_s >= hours * 3600.0, "{}", r.robot_time_s);
    assert!(r.queues_bounded());
    assert_eq!(r.panics, 0);
    assert_eq!(r.collisions, 0);
    assert_eq!(r.ticks, r.telemetry_rows);
    // Commands and telemetry are never dropped.
    for name in ["commands", "telemetry"] {
        assert_eq!(r.channel(name).unwrap().dropped, 0, "{name}");
    }
    // Every SIP is accounted for: decoded, dropped by the decoder, or lost while the link was out.
    let lost = r.sips_lost_to_outages();
    assert!(lost >= 0, "{lost}");
    assert!(
        r.counter("link.lost") > 0 || lost <= i64::from(r.laps),
        "{lost} SIPs missing without an outage"
    );
}

#[test]
fn a_short_soak_with_random_faults_passes_and_accounts_for_every_drop() {
    let mut cfg = base("short");
    // Dense faults so that a few minutes see every kind.
    cfg.faults.random.per_hour = 120.0;
    cfg.faults.random.mean_duration_s = 3.0;
    let r = soak(&cfg, 0.1, 11).expect("the soak runs");
    check(&r, 0.1);
    assert!(r.laps >= 2);
    for (k, n, _) in &r.faults {
        assert!(*n > 0, "no {} fault in the short soak", k.as_str());
    }
    assert!(r.link_decoder_drops() > 0);
    assert!(r.counter("camera.faults") > 0);
    assert!(r.counter("link.lost") > 0 && r.counter("link.restored") > 0);
    // agvd stops the robot first on every (re)connect; the robot may miss that stop only when the
    // line toward it corrupts the packets (then it is at rest after OPEN anyway).
    assert!(r.counter("robot.opens_moved_first") <= r.counter("robot.dropped.packets"));
    assert!(r.faults.iter().any(|(k, _, _)| *k == FaultKind::LinkCut));
}

#[test]
#[ignore = "two hours of robot time: run in release (see the module doc)"]
fn a_two_hour_soak() {
    let r = soak(&base("two-hours"), 2.0, 1).expect("the soak runs");
    check(&r, 2.0);
    // Memory stable: after the first lap the resident set does not keep growing.
    let grow = r.memory_end.rss_kb as f64 / r.memory_first_lap.rss_kb.max(1) as f64;
    assert!(grow < 1.2, "RSS grew {grow}× after the first lap");
}
