//! The sonar ring's faults: a stuck transducer and dropped readings, applied to each firing.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::clock::Time;
use crate::runtime::stats::Stats;
use crate::sim::random::SimRng;
use rand::RngExt;

use super::config::FaultKind;
use super::plan::FaultPlan;

/// The sonar faults, applied to each firing of the simulated ring.
pub struct SonarFaults {
    plan: Arc<FaultPlan>,
    rng: SimRng,
    stuck: Option<f64>,
    was_stuck: bool,
    dropped: Arc<AtomicU64>,
    stuck_readings: Arc<AtomicU64>,
}

impl SonarFaults {
    /// The sonar side of `plan`; counts `faults.sonar.dropped` and `faults.sonar.stuck`.
    pub fn new(plan: Arc<FaultPlan>, stats: &Stats) -> SonarFaults {
        SonarFaults {
            rng: plan.rng(0x0053_4F4E_4152),
            plan,
            stuck: None,
            was_stuck: false,
            dropped: stats.counter("faults.sonar.dropped"),
            stuck_readings: stats.counter("faults.sonar.stuck"),
        }
    }

    /// What transducer `i` reports at `now` when the world gave `range` (mm, `None`: no echo).
    pub fn apply(&mut self, now: Time, i: usize, range: Option<f64>) -> Option<f64> {
        let p = &self.plan.config.sonar;
        let mut out = range;
        if i == p.stuck_transducer as usize {
            let stuck = self.plan.active(FaultKind::SonarStuck, now);
            if stuck {
                if !self.was_stuck {
                    self.stuck = range;
                }
                self.stuck_readings.fetch_add(1, Ordering::Relaxed);
                out = self.stuck;
            }
            self.was_stuck = stuck;
        }
        if self.plan.active(FaultKind::SonarDropout, now)
            && self.rng.random::<f64>() < p.dropout_probability
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            out = None;
        }
        out
    }
}
