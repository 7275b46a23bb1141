//! The controller that drives the step sequence in place of the corridor controllers, and what it
//! records: the commands sent and the odometry's rate, and the first fault that stopped it.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::Time;
use crate::pipeline::TelemetryRow;
use crate::pipeline::{Controller, RobotSample, TickInputs, VelocityCommand};

use super::IdentifyParams;

/// What the identification recorded: the commands (tick time, rad/s) and the odometry (SIP time, ω).
#[derive(Debug, Clone, Default)]
pub(super) struct Record {
    pub(super) commands: Vec<(Time, f64)>,
    pub(super) odometry: Vec<(Time, f64)>,
    pub(super) fault: Option<String>,
    pub(super) start: Option<Time>,
}

/// The controller that runs the step sequence instead of the corridor controllers.
pub(super) struct StepController {
    pub(super) params: IdentifyParams,
    pub(super) record: Arc<Mutex<Record>>,
    pub(super) last_sample: Option<Time>,
    pub(super) motors_seen: bool,
    pub(super) done: bool,
    /// The later cycles' step, deg/s, once the first step has shown the gain.
    pub(super) later_deg_s: Option<f64>,
    /// The last command sent, rad/s.
    pub(super) last: f64,
    pub(super) last_tick: Option<Time>,
}

impl StepController {
    /// The later steps: `step_deg_s` over the gain the first step settled at (its last 1.5 s), never
    /// larger than 45 °/s nor smaller than `step_deg_s`.
    fn size_later(&self, r: &Record, t0: Time) -> f64 {
        let p = &self.params;
        let (from, to) = (p.rest_s + p.hold_s - 1.5, p.rest_s + p.hold_s);
        let settled: Vec<f64> = r
            .odometry
            .iter()
            .filter(|(t, _)| {
                let s = t.saturating_since(t0).as_secs_f64();
                s >= from && s < to
            })
            .map(|(_, w)| *w)
            .collect();
        if settled.is_empty() {
            return p.step_deg_s;
        }
        let gain = settled.iter().sum::<f64>() / settled.len() as f64 / p.step_deg_s.to_radians();
        // Whole deg/s: RVEL's unit, so that the step is sent as it is.
        if gain > 0.0 {
            (p.step_deg_s / gain).clamp(p.step_deg_s, 45.0).round()
        } else {
            p.step_deg_s
        }
    }
}

impl Controller for StepController {
    fn on_robot(&mut self, sample: &RobotSample) {
        self.last_sample = Some(sample.stamp);
        let mut r = self.record.lock().unwrap_or_else(|e| e.into_inner());
        if r.start.is_some() && sample.omega_rad_s.is_finite() {
            r.odometry.push((sample.stamp, sample.omega_rad_s));
        }
        if sample.motors_enabled {
            self.motors_seen = true;
        } else if self.motors_seen && r.fault.is_none() {
            r.fault = Some("the robot's motors were disabled".to_string());
        }
    }

    fn tick(&mut self, inputs: &TickInputs, row: &mut TelemetryRow) -> VelocityCommand {
        let now = inputs.now;
        let mut r = self.record.lock().unwrap_or_else(|e| e.into_inner());
        let fresh = self
            .last_sample
            .is_some_and(|t| now.saturating_since(t) <= Duration::from_millis(500));
        if r.start.is_none() && fresh && self.motors_seen {
            r.start = Some(now);
        }
        if r.start.is_some() && !fresh && r.fault.is_none() && !self.done {
            r.fault = Some("no odometry for 500 ms (the link lost?)".to_string());
        }
        let omega = match (r.start, &r.fault) {
            (Some(t0), None) if !self.done => {
                let t = now.saturating_since(t0).as_secs_f64();
                if t >= self.params.duration_s() {
                    self.done = true;
                    0.0
                } else {
                    if self.later_deg_s.is_none() && t >= self.params.rest_s + self.params.hold_s {
                        let later = self.size_later(&r, t0);
                        tracing::info!(
                            first_deg_s = self.params.step_deg_s,
                            later_deg_s = later,
                            "identify: later steps sized from the first step's gain"
                        );
                        self.later_deg_s = Some(later);
                    }
                    let later = self.later_deg_s.unwrap_or(self.params.step_deg_s);
                    self.params.command_at(t, later)
                }
            }
            _ => 0.0,
        };
        // Ramped at 90 % of the safety slew per tick: the link's limiter lets it through unchanged.
        let dt = self
            .last_tick
            .map_or(0.2, |t| now.saturating_since(t).as_secs_f64());
        self.last_tick = Some(now);
        let max = 0.9 * self.params.slew_deg_s2.to_radians() * dt.min(0.2);
        let omega = self.last + (omega - self.last).clamp(-max, max);
        self.last = omega;
        if r.start.is_some() && r.fault.is_none() && !self.done {
            r.commands.push((now, omega));
        }
        row.omega_cmd_rad_s = Some(omega);
        row.speed_cmd_m_s = Some(0.0);
        VelocityCommand {
            stamp: now,
            speed_m_s: 0.0,
            omega_rad_s: omega,
        }
    }

    fn gave_up(&self) -> Option<String> {
        let r = self.record.lock().unwrap_or_else(|e| e.into_inner());
        r.fault
            .as_ref()
            .map(|f| format!("identification stopped: {f}"))
    }

    fn finished(&self) -> bool {
        self.done
    }
}
