//! Unit tests of the fault plan, the config's validation and the sonar faults.

use std::sync::Arc;
use std::time::Duration;

use super::*;
use crate::check::Checker;
use crate::clock::Time;
use crate::runtime::stats::Stats;

fn plan(kind: FaultKind, start_s: f64, duration_s: f64) -> FaultsConfig {
    FaultsConfig {
        scheduled: vec![ScheduledFault {
            kind,
            start_s,
            duration_s,
        }],
        ..FaultsConfig::default()
    }
}

#[test]
fn scheduled_windows_are_half_open_and_random_ones_are_seeded() {
    let p = FaultPlan::new(
        &plan(FaultKind::SonarDropout, 2.0, 1.5),
        1,
        Time::from_millis(1000),
        None,
    );
    assert!(!p.active(FaultKind::SonarDropout, Time::from_millis(2999)));
    assert!(p.active(FaultKind::SonarDropout, Time::from_millis(3000)));
    assert!(p.active(FaultKind::SonarDropout, Time::from_millis(4499)));
    assert!(!p.active(FaultKind::SonarDropout, Time::from_millis(4500)));
    assert!(!p.active(FaultKind::CameraBlack, Time::from_millis(3500)));
    let cfg = FaultsConfig {
        random: RandomFaults {
            per_hour: 60.0,
            ..RandomFaults::default()
        },
        ..FaultsConfig::default()
    };
    let h = Some(Duration::from_secs(3600));
    let a = FaultPlan::new(&cfg, 7, Time::ZERO, h);
    let b = FaultPlan::new(&cfg, 7, Time::ZERO, h);
    let c = FaultPlan::new(&cfg, 8, Time::ZERO, h);
    assert_eq!(a.windows(), b.windows());
    assert_ne!(a.windows(), c.windows());
    // 11 kinds at 60 per hour each: 660 expected; Poisson sd ≈ 26.
    let n = a.windows().len() as f64;
    assert!((n - 660.0).abs() < 5.0 * 26.0, "{n}");
    assert!(
        a.windows()
            .iter()
            .all(|w| w.start < Duration::from_secs(3600))
    );
}

#[test]
fn bad_values_name_their_keys() {
    let mut cfg = plan(FaultKind::LinkCut, -1.0, 0.0);
    cfg.link.bit_error_rate = 0.5;
    cfg.sonar.stuck_transducer = 16;
    let mut c = Checker::default();
    cfg.check("faults", &mut c);
    let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "faults.scheduled.0.start_s",
            "faults.scheduled.0.duration_s",
            "faults.link.bit_error_rate",
            "faults.sonar.stuck_transducer"
        ]
    );
    let mut c = Checker::default();
    FaultsConfig::default().check("faults", &mut c);
    assert!(c.violations.is_empty());
}

#[test]
fn a_stuck_transducer_repeats_its_reading_and_a_dropout_silences_all() {
    let stats = Stats::new();
    let mut cfg = plan(FaultKind::SonarStuck, 1.0, 1.0);
    cfg.scheduled.push(ScheduledFault {
        kind: FaultKind::SonarDropout,
        start_s: 3.0,
        duration_s: 1.0,
    });
    let p = Arc::new(FaultPlan::new(&cfg, 1, Time::ZERO, None));
    let mut s = SonarFaults::new(p, &stats);
    let t = Time::from_millis;
    assert_eq!(s.apply(t(500), 0, Some(800.0)), Some(800.0));
    assert_eq!(s.apply(t(1000), 0, Some(810.0)), Some(810.0));
    assert_eq!(s.apply(t(1100), 0, Some(900.0)), Some(810.0));
    assert_eq!(s.apply(t(1100), 7, Some(900.0)), Some(900.0));
    assert_eq!(s.apply(t(2000), 0, Some(950.0)), Some(950.0));
    assert_eq!(s.apply(t(3500), 7, Some(900.0)), None);
    assert_eq!(stats.get("faults.sonar.stuck"), 2);
    assert_eq!(stats.get("faults.sonar.dropped"), 1);
}
