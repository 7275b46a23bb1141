//! `agvd identify`: the paper's step-response identification of the robot's rotational dynamics
//! ("obtained experimentally by step command response analysis"), on the robot or on the simulated one.
//!
//! The robot turns in place through a fixed sequence of rate steps (RVEL ±`step_deg_s`, then 0), while
//! the odometry records what it turned at. The fit is of the model the controller uses, eq. (2),
//! ω̈ + b ω̇ + a ω = k a ω_R, driven by the commands as the firmware applies them (ramped at its
//! rotational acceleration, `rot_accel_deg_s2`) and delayed by the link (`τ`, fitted): Levenberg–
//! Marquardt on (k, ω_n, ζ, τ) over every odometry sample, with 95 % confidence intervals from the
//! residual variance and the fit's Jacobian, and a = ω_n², b = 2 ζ ω_n.
//!
//! Safety: the forward speed is 0 throughout, the rate is at most 45 °/s and the sequence at most
//! 120 s, every command passes the daemon's safety envelope, and any fault (the link lost, odometry
//! missing, the motors disabled) stops the robot and ends the run without a result. On a real robot (or
//! a TCP simulator) it needs `--yes`: it moves the robot.

mod fit;
mod steps;

use std::fmt;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use crate::config::{CameraSourceKind, Config, LinkKind};
use crate::control::RobotDynamics;

use super::Inputs;
use fit::fit;
use steps::{Record, StepController};

/// The identification's step sequence and input model.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifyParams {
    /// The first cycle's step, deg/s (paper ω, in place); in [2, 45]. Default 20: one control tick of
    /// the safety envelope's 100 °/s² rotational slew, so the steps reach the robot unchanged. The
    /// later cycles' steps are sized from the gain the first one showed, so that the robot turns at
    /// about this rate whatever its gain (at most 45 °/s): the odometry's resolution (a wheel-speed
    /// unit is 0.32 °/s of ω on a P2DX) stays under 2 % of the response.
    pub step_deg_s: f64,
    /// Each step held, s; in [1, 10]. Default 3 (the paper's robot settles in under 1 s).
    pub hold_s: f64,
    /// Rest between steps, s; in [1, 10]. Default 2.
    pub rest_s: f64,
    /// Up-and-down cycles (+step, rest, −step, rest); in [1, 10]. Default 3.
    pub cycles: u32,
    /// The firmware's rotational acceleration the steps are ramped at, deg/s² (P2OS default 100; the
    /// robot's CONFIG packet, logged at connect, says its own).
    pub rot_accel_deg_s2: f64,
    /// The safety envelope's rotational slew, deg/s² (`safety.rot_accel_deg_s2`): the commands change
    /// by at most 90 % of it per tick, so that what is recorded is what the link sends.
    pub slew_deg_s2: f64,
}

impl Default for IdentifyParams {
    fn default() -> Self {
        IdentifyParams {
            step_deg_s: 20.0,
            hold_s: 3.0,
            rest_s: 2.0,
            cycles: 3,
            rot_accel_deg_s2: 100.0,
            slew_deg_s2: 100.0,
        }
    }
}

impl IdentifyParams {
    /// Every bad value, as `(name, rule)`.
    pub fn problems(&self) -> Vec<(&'static str, &'static str)> {
        let mut v = Vec::new();
        if !(self.step_deg_s.is_finite() && (2.0..=45.0).contains(&self.step_deg_s)) {
            v.push(("--step-deg-s", "must be within [2, 45]"));
        }
        if !(self.hold_s.is_finite() && (1.0..=10.0).contains(&self.hold_s)) {
            v.push(("--hold-s", "must be within [1, 10]"));
        }
        if !(self.rest_s.is_finite() && (1.0..=10.0).contains(&self.rest_s)) {
            v.push(("--rest-s", "must be within [1, 10]"));
        }
        if !(1..=10).contains(&self.cycles) {
            v.push(("--cycles", "must be within [1, 10]"));
        }
        if !(self.rot_accel_deg_s2.is_finite() && self.rot_accel_deg_s2 > 0.0) {
            v.push(("--rot-accel", "must be > 0"));
        }
        if !(self.slew_deg_s2.is_finite() && self.slew_deg_s2 > 0.0) {
            v.push(("safety.rot_accel_deg_s2", "must be > 0"));
        }
        if self.duration_s() > 120.0 {
            v.push(("--cycles", "the sequence must last at most 120 s"));
        }
        v
    }

    /// The whole sequence, s (a rest first).
    pub fn duration_s(&self) -> f64 {
        self.rest_s + f64::from(self.cycles) * 2.0 * (self.hold_s + self.rest_s)
    }

    /// The commanded rate at `t` s into the sequence, rad/s (paper convention), with the first cycle's
    /// steps of `step_deg_s` and the later ones of `later_deg_s`.
    pub fn command_at(&self, t: f64, later_deg_s: f64) -> f64 {
        let period = 2.0 * (self.hold_s + self.rest_s);
        let step = if t - self.rest_s < period {
            self.step_deg_s
        } else {
            later_deg_s
        }
        .to_radians();
        if t < self.rest_s || t >= self.duration_s() {
            return 0.0;
        }
        let phase = (t - self.rest_s) % period;
        if phase < self.hold_s {
            step
        } else if phase < self.hold_s + self.rest_s {
            0.0
        } else if phase < 2.0 * self.hold_s + self.rest_s {
            -step
        } else {
            0.0
        }
    }
}

/// One fitted parameter: value and 95 % confidence half-width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FittedParameter {
    /// The value.
    pub value: f64,
    /// Half-width of its 95 % confidence interval.
    pub ci95: f64,
}

impl fmt::Display for FittedParameter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.4} ± {:.4}", self.value, self.ci95)
    }
}

/// The identified model.
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// Static gain k.
    pub k: FittedParameter,
    /// a = ω_n², 1/s².
    pub a: FittedParameter,
    /// b = 2 ζ ω_n, 1/s.
    pub b: FittedParameter,
    /// Natural frequency ω_n, rad/s.
    pub natural_frequency: FittedParameter,
    /// Damping ratio ζ.
    pub damping: FittedParameter,
    /// The fitted delay from command to odometry, s.
    pub delay: FittedParameter,
    /// RMS of the fit's residuals, rad/s.
    pub residual_rms: f64,
    /// Odometry samples fitted.
    pub samples: usize,
    /// The robot, as it named itself (or the endpoint).
    pub robot: String,
}

impl Identification {
    /// The model as eq. (2)'s parameters.
    pub fn dynamics(&self) -> RobotDynamics {
        RobotDynamics {
            k: self.k.value,
            a: self.a.value,
            b: self.b.value,
        }
    }

    /// A `[controllers.dynamics]` fragment for a config file, with the fit as comments.
    pub fn fragment(&self) -> String {
        format!(
            "# agvd identify on {}: {} odometry samples, residual RMS {:.4} rad/s\n\
             # static gain k {}, natural frequency {} rad/s, damping {}, delay {} s (95 %)\n\
             [controllers.dynamics]\nk = {:.4}\na = {:.2}\nb = {:.3}\n",
            self.robot,
            self.samples,
            self.residual_rms,
            self.k,
            self.natural_frequency,
            self.damping,
            self.delay,
            self.k.value,
            self.a.value,
            self.b.value
        )
    }
}

impl fmt::Display for Identification {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "agvd identify: {}", self.robot)?;
        writeln!(f, "  static gain k      {} (95 %)", self.k)?;
        writeln!(f, "  a = ω_n²           {} 1/s²", self.a)?;
        writeln!(f, "  b = 2 ζ ω_n        {} 1/s", self.b)?;
        writeln!(f, "  natural frequency  {} rad/s", self.natural_frequency)?;
        writeln!(f, "  damping ratio      {}", self.damping)?;
        writeln!(f, "  delay              {} s", self.delay)?;
        writeln!(
            f,
            "  residual RMS       {:.4} rad/s over {} samples",
            self.residual_rms, self.samples
        )
    }
}

/// Why the identification gave no result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// The config or the sequence is not usable.
    #[error("{0}")]
    Setup(String),
    /// The run failed or was stopped by a fault.
    #[error("{0}")]
    Run(String),
    /// Too little data, or the fit did not converge.
    #[error("the fit failed: {0}")]
    Fit(String),
}

/// Runs the identification described by `cfg` (its link and robot; its camera and controllers are not
/// used) with `params`, and fits the model.
pub fn identify(cfg: &Config, params: &IdentifyParams) -> Result<Identification, IdentifyError> {
    if let Some((name, rule)) = params.problems().first() {
        return Err(IdentifyError::Setup(format!("{name}: {rule}")));
    }
    let mut cfg = cfg.clone();
    cfg.camera.source = CameraSourceKind::None;
    cfg.camera.allow_missing = true;
    cfg.control.mode = crate::control::ControlMode::SonarPosture;
    cfg.telemetry.figures = PathBuf::new();
    cfg.safety.blind_stop = false;
    // The link's connection time, the sequence and a margin; the controller ends the run itself.
    cfg.run.duration_s = cfg.link.connect_timeout_s + params.duration_s() + 5.0;
    let record = Arc::new(Mutex::new(Record::default()));
    let controller = StepController {
        params: params.clone(),
        record: record.clone(),
        last_sample: None,
        motors_seen: false,
        done: false,
        later_deg_s: None,
        last: 0.0,
        last_tick: None,
    };
    let summary = super::run_with(&cfg, Inputs::Live, |parts| {
        parts.controller = Box::new(controller);
    })
    .map_err(|e| IdentifyError::Run(e.to_string()))?;
    let record = record.lock().unwrap_or_else(|e| e.into_inner()).clone();
    if let Some(f) = record.fault {
        return Err(IdentifyError::Run(format!(
            "identification stopped, the robot was stopped: {f}"
        )));
    }
    if !summary.report.errors.is_empty() {
        let (stage, e) = &summary.report.errors[0];
        return Err(IdentifyError::Run(format!("stage {stage} failed: {e}")));
    }
    let robot = match cfg.link.kind {
        LinkKind::Sim => format!("the simulated {}", cfg.world.model().name),
        LinkKind::Tcp => cfg.link.tcp_address.clone(),
        LinkKind::Serial => cfg.link.serial_port.display().to_string(),
    };
    let mut id = fit(&record.commands, &record.odometry, params.rot_accel_deg_s2)?;
    id.robot = robot;
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sequence_steps_both_ways_and_ends_at_rest() {
        let p = IdentifyParams::default();
        assert_eq!(p.duration_s(), 2.0 + 3.0 * 10.0);
        let step = 20f64.to_radians();
        assert_eq!(p.command_at(1.0, 40.0), 0.0);
        assert_eq!(p.command_at(2.5, 40.0), step);
        assert_eq!(p.command_at(5.5, 40.0), 0.0);
        assert_eq!(p.command_at(7.5, 40.0), -step);
        // The later cycles at their own size.
        assert_eq!(p.command_at(12.5, 40.0), 40f64.to_radians());
        assert_eq!(p.command_at(31.9, 40.0), 0.0);
        assert_eq!(p.command_at(40.0, 40.0), 0.0);
        assert!(p.problems().is_empty());
        let bad = IdentifyParams {
            step_deg_s: 90.0,
            cycles: 20,
            ..IdentifyParams::default()
        };
        assert_eq!(bad.problems().len(), 3);
    }
}
