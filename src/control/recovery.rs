//! What the robot does when every sensing source is gone (blind): stop, then a bounded recovery, then
//! give up. Without it a robot that turned past the sonar's beam limit (about 17° off the corridor axis)
//! could never see the walls again and stood still for good.
//!
//! The recovery turns in place, slowly, by odometry:
//! 1. **Wait** `wait_s` stopped: a dropout that ends by itself costs nothing more.
//! 2. **Back to the axis**: with a heading estimate (the last valid fused θ̂ carried forward by odometry),
//!    turn toward θ = 0 until within `heading_tolerance_deg`, then hold there: a robot on the axis that
//!    sees nothing has lost its sensors, not its way, and turning would only take it off the axis.
//! 3. **Sweep**: without a heading estimate (blind from the start), turn to `sweep_deg` one way, then the
//!    other, around the heading where the sweep began (walls beyond the beam on one side are within it
//!    on the other).
//!
//! Any source valid again ends the recovery at once and control drives on. After `give_up_s` of
//! continuous blindness the recovery gives up: the run ends, exit 1, with the reason.

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::Time;

/// `[safety.recovery]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryParams {
    /// Run the recovery (otherwise a blind robot stays stopped until a source returns). Default true.
    pub enabled: bool,
    /// Stopped this long before turning, s; in [0, 10]. Default 1.0: longer than the sonar takes to
    /// read its four lateral discs again (one disc per 40 ms per array, each every 320 ms, plus a SIP),
    /// so that a start or a short dropout never turns the robot.
    pub wait_s: f64,
    /// The turn rate asked for, deg/s (paper ω, in place); in (0, 45]. Default 10: slow enough for the
    /// sonar (a disc every 320 ms) and the camera to see the walls come back.
    pub turn_rate_deg_s: f64,
    /// The axis is reached within this heading, deg; in (0, 20]. Default 3.
    pub heading_tolerance_deg: f64,
    /// The sweep turns this far each way around its start, deg; in (0, 90]. Default 35: with the
    /// sonar's 17° beam limit, a robot up to 52° off the axis finds it.
    pub sweep_deg: f64,
    /// Blind this long, the run gives up, s; in [1, 600]. Default 30.
    pub give_up_s: f64,
}

impl Default for RecoveryParams {
    fn default() -> Self {
        RecoveryParams {
            enabled: true,
            wait_s: 1.0,
            turn_rate_deg_s: 10.0,
            heading_tolerance_deg: 3.0,
            sweep_deg: 35.0,
            give_up_s: 30.0,
        }
    }
}

impl RecoveryParams {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within(&k("wait_s"), self.wait_s, 0.0, 10.0);
        c.within(&k("turn_rate_deg_s"), self.turn_rate_deg_s, 1e-3, 45.0);
        c.within(
            &k("heading_tolerance_deg"),
            self.heading_tolerance_deg,
            1e-3,
            20.0,
        );
        c.within(&k("sweep_deg"), self.sweep_deg, 1e-3, 90.0);
        c.within(&k("give_up_s"), self.give_up_s, 1.0, 600.0);
    }
}

/// The recovery's phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RecoveryPhase {
    /// A source is valid: nothing to recover.
    Idle,
    /// Blind, stopped, waiting.
    Waiting,
    /// Turning toward the corridor axis.
    ToAxis,
    /// On the axis by the heading estimate, stopped, waiting for a source.
    Holding,
    /// Turning to a sweep target (rad, on the odometric heading).
    Sweep {
        /// Which target of the sweep (0: one way, 1: the other, 2: back to the start).
        leg: u8,
    },
    /// Gave up.
    GaveUp,
}

/// The recovery state machine. Feed it every tick with [`Recovery::step`].
#[derive(Debug, Clone)]
pub struct Recovery {
    params: RecoveryParams,
    phase: RecoveryPhase,
    blind_since: Option<Time>,
    /// The odometric heading (∫ω since the first blind tick) at the start of the sweep.
    sweep_origin: f64,
    /// ∫ω dt since the blindness began, rad (paper convention).
    turned: f64,
    last: Option<Time>,
}

/// What one tick of the recovery decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecoveryStep {
    /// The phase after this tick.
    pub phase: RecoveryPhase,
    /// The desired rotation, rad/s (paper convention), in place; `None`: stopped.
    pub omega_d: Option<f64>,
    /// Blind for this long, s (0 when not blind).
    pub blind_for_s: f64,
}

impl Recovery {
    /// A recovery with `params`, idle.
    pub fn new(params: &RecoveryParams) -> Recovery {
        Recovery {
            params: params.clone(),
            phase: RecoveryPhase::Idle,
            blind_since: None,
            sweep_origin: 0.0,
            turned: 0.0,
            last: None,
        }
    }

    /// The phase now.
    pub fn phase(&self) -> RecoveryPhase {
        self.phase
    }

    /// Why it gave up, when it has.
    pub fn gave_up(&self) -> Option<String> {
        (self.phase == RecoveryPhase::GaveUp).then(|| {
            format!(
                "no sensing source for {:.0} s (safety.recovery.give_up_s): the recovery turned the \
                 robot toward the corridor and swept ±{:.0}° without seeing the walls again",
                self.params.give_up_s, self.params.sweep_deg
            )
        })
    }

    /// One tick at `now`: `blind` when no source the mode uses is valid; `omega` the odometric ω
    /// (rad/s, paper convention) over the last tick; `heading` the heading estimate relative to the
    /// corridor axis (rad; the last valid fused θ̂ carried forward by odometry), when there is one.
    pub fn step(
        &mut self,
        now: Time,
        blind: bool,
        omega: Option<f64>,
        heading: Option<f64>,
    ) -> RecoveryStep {
        let dt = self
            .last
            .map_or(0.0, |t| now.saturating_since(t).as_secs_f64());
        self.last = Some(now);
        if !blind {
            self.phase = RecoveryPhase::Idle;
            self.blind_since = None;
            self.turned = 0.0;
            return RecoveryStep {
                phase: self.phase,
                omega_d: None,
                blind_for_s: 0.0,
            };
        }
        if self.blind_since.is_some() {
            self.turned += omega.filter(|w| w.is_finite()).unwrap_or(0.0) * dt;
        }
        let since = *self.blind_since.get_or_insert(now);
        let blind_for = now.saturating_since(since).as_secs_f64();
        let p = &self.params;
        if self.phase == RecoveryPhase::GaveUp || blind_for >= p.give_up_s {
            self.phase = RecoveryPhase::GaveUp;
            return RecoveryStep {
                phase: self.phase,
                omega_d: None,
                blind_for_s: blind_for,
            };
        }
        let rate = p.turn_rate_deg_s.to_radians();
        let tol = p.heading_tolerance_deg.to_radians();
        let sweep = p.sweep_deg.to_radians();
        if !p.enabled || blind_for < p.wait_s {
            self.phase = RecoveryPhase::Waiting;
            return RecoveryStep {
                phase: self.phase,
                omega_d: None,
                blind_for_s: blind_for,
            };
        }
        if self.phase == RecoveryPhase::Waiting {
            self.phase = match heading {
                Some(_) => RecoveryPhase::ToAxis,
                None => {
                    self.sweep_origin = self.turned;
                    RecoveryPhase::Sweep { leg: 0 }
                }
            };
        }
        let toward = |error: f64| -> Option<f64> {
            // Proportional near the target (no overshoot past it within a tick), `rate` beyond.
            (error.abs() > tol).then(|| (error / 0.6).clamp(-rate, rate))
        };
        // At most one pass over the sweep's three legs per tick: the legs are `sweep` apart, so one of
        // them is always ahead, unless ∫ω is so large (a huge odometric ω) that adding `sweep` to it
        // changes nothing; then the sweep holds rather than looping for ever.
        let mut omega_d = None;
        for _ in 0..3 {
            match self.phase {
                RecoveryPhase::ToAxis | RecoveryPhase::Holding => {
                    omega_d = heading.and_then(|h| toward(-h));
                    self.phase = if omega_d.is_some() {
                        RecoveryPhase::ToAxis
                    } else {
                        RecoveryPhase::Holding
                    };
                    break;
                }
                RecoveryPhase::Sweep { leg } => {
                    // Counter-clockwise first (θ decreasing), then clockwise, then back.
                    let target = self.sweep_origin
                        + match leg {
                            0 => -sweep,
                            1 => sweep,
                            _ => 0.0,
                        };
                    omega_d = toward(target - self.turned);
                    if omega_d.is_some() {
                        break;
                    }
                    self.phase = RecoveryPhase::Sweep { leg: (leg + 1) % 3 };
                }
                _ => break,
            }
        }
        RecoveryStep {
            phase: self.phase,
            omega_d,
            blind_for_s: blind_for,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t: u64) -> Time {
        Time::from_millis(t)
    }

    /// Runs the recovery on an ideal robot (ω = ω_d) whose heading starts at `theta0`, blind while
    /// |θ| > 17°, with the fused heading known (`reference`) or not; returns the time the walls came back.
    fn recover(theta0: f64, reference: bool) -> Option<f64> {
        let mut r = Recovery::new(&RecoveryParams::default());
        let mut theta = theta0;
        let mut omega = 0.0;
        for k in 0..300u64 {
            let now = ms(200 * k);
            let blind = theta.abs() > 17f64.to_radians();
            if !blind {
                return Some(now.as_secs_f64());
            }
            let s = r.step(now, blind, Some(omega), reference.then_some(theta));
            omega = s.omega_d.unwrap_or(0.0);
            theta += omega * 0.2;
        }
        None
    }

    #[test]
    fn back_to_the_axis_with_a_reference_and_by_sweeping_without() {
        // 31° with the heading known: 1.0 s waiting, then 10 °/s toward the axis: 14° to go, 1.4 s.
        let t = recover(31f64.to_radians(), true).unwrap();
        assert!((2.4..=2.8).contains(&t), "{t} s");
        // −31° too.
        assert!(recover(-31f64.to_radians(), true).is_some());
        // Without a reference the sweep turns counter-clockwise first: from +31° it finds the walls
        // on the way; from −31° it must turn 35° the wrong way and come back.
        let a = recover(31f64.to_radians(), false).unwrap();
        let b = recover(-31f64.to_radians(), false).unwrap();
        assert!(a < b, "{a} {b}");
        assert!(b < 20.0, "{b}");
    }

    #[test]
    fn a_huge_odometric_rotation_does_not_hang_the_sweep() {
        // Blind with no heading, one tick at ω = 1e301 rad/s (finite) and then none: ∫ω is 2e300,
        // where ±35° is lost to rounding, so every leg of the sweep reads as reached. Each step must
        // still return (it used to go round the legs for ever), and the sweep holds.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut r = Recovery::new(&RecoveryParams::default());
            let mut last = None;
            for k in 0..20u64 {
                let omega = if k == 1 { 1e301 } else { 0.0 };
                last = Some(r.step(ms(200 * k), true, Some(omega), None));
            }
            let _ = tx.send(last);
        });
        let last = rx
            .recv_timeout(std::time::Duration::from_secs(10))
            .expect("the recovery returned from every step");
        let last = last.unwrap();
        assert!(
            matches!(last.phase, RecoveryPhase::Sweep { .. }),
            "{last:?}"
        );
        assert_eq!(last.omega_d, None);
    }

    #[test]
    fn on_the_axis_it_holds_rather_than_sweeps() {
        let mut r = Recovery::new(&RecoveryParams::default());
        for k in 0..50u64 {
            let s = r.step(ms(200 * k), true, Some(0.0), Some(0.01));
            assert!(s.omega_d.is_none(), "turned at tick {k}");
        }
        assert_eq!(r.phase(), RecoveryPhase::Holding);
    }

    #[test]
    fn sight_ends_it_and_time_gives_up() {
        let mut r = Recovery::new(&RecoveryParams::default());
        assert_eq!(
            r.step(ms(0), true, None, None).phase,
            RecoveryPhase::Waiting
        );
        assert!(r.step(ms(1200), true, Some(0.0), None).omega_d.is_some());
        let s = r.step(ms(1400), false, Some(0.0), None);
        assert_eq!(
            (s.phase, s.omega_d, s.blind_for_s),
            (RecoveryPhase::Idle, None, 0.0)
        );
        // Blind for good (a robot that cannot turn): gives up at give_up_s, and says why.
        for k in 0..200u64 {
            r.step(ms(2000 + 200 * k), true, Some(0.0), None);
        }
        assert_eq!(r.phase(), RecoveryPhase::GaveUp);
        assert!(r.gave_up().unwrap().contains("30 s"));
        // Disabled: waits, never turns.
        let mut off = Recovery::new(&RecoveryParams {
            enabled: false,
            ..RecoveryParams::default()
        });
        for k in 0..20u64 {
            assert!(
                off.step(ms(200 * k), true, Some(0.0), Some(0.5))
                    .omega_d
                    .is_none()
            );
        }
    }
}
