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

use std::fmt;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::Time;
use crate::config::{CameraSourceKind, Config, LinkKind};
use crate::control::RobotDynamics;
use crate::pipeline::TelemetryRow;
use crate::pipeline::{Controller, RobotSample, TickInputs, VelocityCommand};
use crate::sim::plant::{Plant, PlantState};

use super::Inputs;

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

/// What the identification recorded: the commands (tick time, rad/s) and the odometry (SIP time, ω).
#[derive(Debug, Clone, Default)]
struct Record {
    commands: Vec<(Time, f64)>,
    odometry: Vec<(Time, f64)>,
    fault: Option<String>,
    start: Option<Time>,
}

/// The controller that runs the step sequence instead of the corridor controllers.
struct StepController {
    params: IdentifyParams,
    record: Arc<Mutex<Record>>,
    last_sample: Option<Time>,
    motors_seen: bool,
    done: bool,
    /// The later cycles' step, deg/s, once the first step has shown the gain.
    later_deg_s: Option<f64>,
    /// The last command sent, rad/s.
    last: f64,
    last_tick: Option<Time>,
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

/// The model's ω at the sample times for parameters `p = (k, ω_n, ζ, τ)`: the commands (piecewise
/// constant from their tick times) ramped at `accel` rad/s², delayed by τ, through eq. (2).
fn simulate(p: [f64; 4], commands: &[(f64, f64)], times: &[f64], accel: f64) -> Vec<f64> {
    let [k, wn, zeta, tau] = p;
    let model = RobotDynamics {
        k,
        a: wn * wn,
        b: 2.0 * zeta * wn,
    };
    let mut out = Vec::with_capacity(times.len());
    let Ok(mut plant) = Plant::new(model, 1e-3, PlantState::default()) else {
        return vec![f64::NAN; times.len()];
    };
    let h: f64 = 0.002;
    let mut t = 0.0;
    let mut ramped = 0.0;
    // The command in force at the drive from commands[ci].0 + τ on; None before the first.
    let mut ci: Option<usize> = None;
    for &ts in times {
        while t < ts {
            // Steps end at the next switching instant, so the response is smooth in τ.
            let next_switch = commands
                .get(ci.map_or(0, |i| i + 1))
                .map_or(f64::INFINITY, |c| c.0 + tau);
            let dt = h.min(ts - t).min((next_switch - t).max(0.0));
            if dt <= 0.0 {
                ci = Some(ci.map_or(0, |i| i + 1));
                continue;
            }
            let target = ci.map_or(0.0, |i| commands[i].1);
            let step = accel * dt;
            ramped += (target - ramped).clamp(-step, step);
            if plant.step(0.0, ramped, dt).is_err() {
                return vec![f64::NAN; times.len()];
            }
            t += dt;
        }
        out.push(plant.state().omega);
    }
    out
}

/// Fits (k, ω_n, ζ, τ) by Levenberg–Marquardt.
fn fit(
    commands: &[(Time, f64)],
    odometry: &[(Time, f64)],
    rot_accel_deg_s2: f64,
) -> Result<Identification, IdentifyError> {
    let Some(&(t0, _)) = commands.first() else {
        return Err(IdentifyError::Fit("no command was sent".to_string()));
    };
    let rel = |t: Time| t.saturating_since(t0).as_secs_f64();
    let cmds: Vec<(f64, f64)> = commands.iter().map(|&(t, w)| (rel(t), w)).collect();
    let samples: Vec<(f64, f64)> = odometry
        .iter()
        .filter(|&&(t, _)| t >= t0)
        .map(|&(t, w)| (rel(t), w))
        .collect();
    if samples.len() < 40 {
        return Err(IdentifyError::Fit(format!(
            "only {} odometry samples",
            samples.len()
        )));
    }
    let times: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let meas: Vec<f64> = samples.iter().map(|s| s.1).collect();
    let accel = rot_accel_deg_s2.to_radians();
    let residuals = |p: [f64; 4]| -> Vec<f64> {
        simulate(p, &cmds, &times, accel)
            .iter()
            .zip(&meas)
            .map(|(m, y)| y - m)
            .collect()
    };
    let cost = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    // Initial guess: the steady-state ratio over the second half of every hold, the paper's dynamics.
    let (mut num, mut den) = (0.0, 0.0);
    for (i, &(t, y)) in samples.iter().enumerate() {
        let _ = i;
        let u = cmds
            .iter()
            .rev()
            .find(|c| c.0 <= t - 0.5)
            .map_or(0.0, |c| c.1);
        num += u * y;
        den += u * u;
    }
    let k0 = if den > 0.0 {
        (num / den).clamp(0.05, 10.0)
    } else {
        1.0
    };
    let lower = [1e-3, 0.5, 0.05, 0.0];
    let upper = [20.0, 100.0, 3.0, 1.0];
    let clamp = |p: [f64; 4]| -> [f64; 4] {
        let mut q = p;
        for i in 0..4 {
            q[i] = q[i].clamp(lower[i], upper[i]);
        }
        q
    };
    let n = meas.len();
    let jacobian = |p: [f64; 4], r: &[f64]| -> Vec<[f64; 4]> {
        let mut j = vec![[0.0; 4]; n];
        for k in 0..4 {
            let dp = (p[k].abs() * 1e-4).max(1e-5);
            let mut q = p;
            q[k] += dp;
            let rq = residuals(q);
            for i in 0..n {
                // r = y − model, so ∂r/∂p = −∂model/∂p.
                j[i][k] = (rq[i] - r[i]) / dp;
            }
        }
        j
    };
    let lm = |start: [f64; 4]| -> ([f64; 4], Vec<f64>, f64) {
        let mut p = start;
        let mut r = residuals(p);
        let mut c = cost(&r);
        let mut lambda = 1e-2;
        for _ in 0..60 {
            let j = jacobian(p, &r);
            let mut jtj = nalgebra::Matrix4::<f64>::zeros();
            let mut jtr = nalgebra::Vector4::<f64>::zeros();
            for i in 0..n {
                let row = nalgebra::Vector4::from(j[i]);
                jtj += row * row.transpose();
                jtr += row * r[i];
            }
            let mut improved = false;
            let mut converged = false;
            for _ in 0..10 {
                let mut a = jtj;
                for d in 0..4 {
                    a[(d, d)] *= 1.0 + lambda;
                }
                let Some(step) = a.lu().solve(&(-jtr)) else {
                    lambda *= 10.0;
                    continue;
                };
                let q = clamp([
                    p[0] + step[0],
                    p[1] + step[1],
                    p[2] + step[2],
                    p[3] + step[3],
                ]);
                let rq = residuals(q);
                let cq = cost(&rq);
                if cq.is_finite() && cq < c {
                    converged = (c - cq) / c.max(1e-300) < 1e-10;
                    p = q;
                    r = rq;
                    c = cq;
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved || converged {
                break;
            }
        }
        (p, r, c)
    };
    // The delay is the one parameter whose cost has local minima (a SIP every 100 ms): start from
    // several and keep the best.
    let (p, r, c) = [0.0, 0.05, 0.1, 0.15, 0.25]
        .iter()
        .map(|&tau| lm([k0, 10.0, 0.5, tau]))
        .filter(|(_, _, c)| c.is_finite())
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .ok_or_else(|| IdentifyError::Fit("the model diverged".to_string()))?;
    if !c.is_finite() {
        return Err(IdentifyError::Fit("the model diverged".to_string()));
    }
    // Confidence intervals: cov = σ² (JᵀJ)⁻¹, σ² = RSS / (n − 4).
    let j = jacobian(p, &r);
    let mut jtj = nalgebra::Matrix4::<f64>::zeros();
    for row in &j {
        let row = nalgebra::Vector4::from(*row);
        jtj += row * row.transpose();
    }
    let sigma2 = c / (n as f64 - 4.0);
    let cov = jtj
        .try_inverse()
        .ok_or_else(|| IdentifyError::Fit("the parameters are not identifiable".to_string()))?
        * sigma2;
    let sd = |i: usize| cov[(i, i)].max(0.0).sqrt();
    let z = 1.96;
    let [k, wn, zeta, tau] = p;
    // a = ω_n²: da = 2 ω_n dω_n; b = 2 ζ ω_n: db = 2 (ω_n dζ + ζ dω_n), with their covariance.
    let var_b =
        4.0 * (wn * wn * cov[(2, 2)] + zeta * zeta * cov[(1, 1)] + 2.0 * wn * zeta * cov[(1, 2)]);
    Ok(Identification {
        k: FittedParameter {
            value: k,
            ci95: z * sd(0),
        },
        a: FittedParameter {
            value: wn * wn,
            ci95: z * 2.0 * wn * sd(1),
        },
        b: FittedParameter {
            value: 2.0 * zeta * wn,
            ci95: z * var_b.max(0.0).sqrt(),
        },
        natural_frequency: FittedParameter {
            value: wn,
            ci95: z * sd(1),
        },
        damping: FittedParameter {
            value: zeta,
            ci95: z * sd(2),
        },
        delay: FittedParameter {
            value: tau,
            ci95: z * sd(3),
        },
        residual_rms: (c / n as f64).sqrt(),
        samples: n,
        robot: String::new(),
    })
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

    #[test]
    fn the_fit_recovers_a_model_it_is_given_exactly() {
        // Synthetic data from the model itself (no noise): the fit must return it.
        let params = IdentifyParams::default();
        let cmds: Vec<(Time, f64)> = (0..160u64)
            .map(|k| {
                let t = k as f64 * 0.2;
                (Time::from_millis(200 * k), params.command_at(t, 30.0))
            })
            .collect();
        let c: Vec<(f64, f64)> = cmds.iter().map(|&(t, w)| (t.as_secs_f64(), w)).collect();
        let times: Vec<f64> = (1..320).map(|i| i as f64 * 0.1).collect();
        let truth = [0.8, 7.0, 0.6, 0.07];
        let w = simulate(truth, &c, &times, 100f64.to_radians());
        let odo: Vec<(Time, f64)> = times
            .iter()
            .zip(&w)
            .map(|(&t, &w)| (Time::from_secs_f64(t), w))
            .collect();
        let id = fit(&cmds, &odo, 100.0).unwrap();
        assert!((id.k.value - 0.8).abs() < 1e-3, "{id}");
        assert!((id.natural_frequency.value - 7.0).abs() < 1e-2, "{id}");
        assert!((id.damping.value - 0.6).abs() < 1e-3, "{id}");
        assert!((id.delay.value - 0.07).abs() < 1e-3, "{id}");
        assert!(id.residual_rms < 1e-6, "{id}");
    }
}
