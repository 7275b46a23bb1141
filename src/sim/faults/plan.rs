//! The run's fault plan: every fault window, scheduled and random, fixed from the config and the seed
//! before the run starts, and which faults are active when.

use std::time::Duration;

use crate::clock::Time;
use crate::sim::random::{SimRng, seeded};
use rand::RngExt;
use rand_distr::Exp1;

use super::config::{FaultKind, FaultsConfig};

/// One fault window of the plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// What goes wrong.
    pub kind: FaultKind,
    /// Start, since the plan's origin.
    pub start: Duration,
    /// End (exclusive), since the plan's origin.
    pub end: Duration,
}

/// The run's faults: every window, scheduled and random, fixed before the run starts.
#[derive(Debug, Clone)]
pub struct FaultPlan {
    origin: Time,
    windows: Vec<Window>,
    pub(super) config: FaultsConfig,
    seed: u64,
}

/// The horizon of random faults when the run has no duration.
const OPEN_HORIZON: Duration = Duration::from_secs(24 * 3600);

impl FaultPlan {
    /// The plan of `cfg` for a run starting at `origin` and lasting `horizon` (None: open-ended, random
    /// faults drawn for 24 h); random windows are drawn from `seed`.
    pub fn new(
        cfg: &FaultsConfig,
        seed: u64,
        origin: Time,
        horizon: Option<Duration>,
    ) -> FaultPlan {
        let mut windows: Vec<Window> = cfg
            .scheduled
            .iter()
            .filter(|f| f.start_s.is_finite() && f.duration_s.is_finite() && f.duration_s > 0.0)
            .map(|f| {
                let start = Duration::from_secs_f64(f.start_s.max(0.0));
                Window {
                    kind: f.kind,
                    start,
                    end: start + Duration::from_secs_f64(f.duration_s),
                }
            })
            .collect();
        let r = &cfg.random;
        if r.per_hour > 0.0 && r.per_hour.is_finite() {
            let kinds: &[FaultKind] = if r.kinds.is_empty() {
                &FaultKind::ALL
            } else {
                &r.kinds
            };
            let horizon_s = horizon.unwrap_or(OPEN_HORIZON).as_secs_f64();
            let mean_gap_s = 3600.0 / r.per_hour;
            let mut rng = seeded(seed ^ 0x4641_554C_5453);
            for &kind in kinds {
                let mut t = 0.0;
                loop {
                    t += mean_gap_s * rng.sample::<f64, _>(Exp1);
                    if t >= horizon_s {
                        break;
                    }
                    let d = (r.mean_duration_s * rng.sample::<f64, _>(Exp1)).max(0.2);
                    let start = Duration::from_secs_f64(t);
                    windows.push(Window {
                        kind,
                        start,
                        end: start + Duration::from_secs_f64(d),
                    });
                }
            }
        }
        windows.sort_by_key(|w| (w.start, w.end, w.kind as u8));
        FaultPlan {
            origin,
            windows,
            config: cfg.clone(),
            seed,
        }
    }

    /// Every window, by start time.
    pub fn windows(&self) -> &[Window] {
        &self.windows
    }

    /// Whether a fault of `kind` is active at `now`.
    pub fn active(&self, kind: FaultKind, now: Time) -> bool {
        let t = now.saturating_since(self.origin);
        self.windows
            .iter()
            .take_while(|w| w.start <= t)
            .any(|w| w.kind == kind && t < w.end)
    }

    /// Whether the plan has any fault of a kind matching `pred`.
    fn any(&self, pred: fn(FaultKind) -> bool) -> bool {
        self.windows.iter().any(|w| pred(w.kind))
    }

    /// Whether the plan touches the camera.
    pub fn has_camera_faults(&self) -> bool {
        self.any(FaultKind::is_camera)
    }

    /// Whether the plan touches the serial link.
    pub fn has_link_faults(&self) -> bool {
        self.any(FaultKind::is_link)
    }

    /// Whether the plan touches the sonar ring.
    pub fn has_sonar_faults(&self) -> bool {
        self.any(FaultKind::is_sonar)
    }

    /// The section the plan was made from.
    pub fn config(&self) -> &FaultsConfig {
        &self.config
    }

    pub(super) fn rng(&self, salt: u64) -> SimRng {
        seeded(self.seed ^ salt)
    }
}
