//! The per-tick control step the runtime calls: stage 1 state fusion, both controllers, stage 2 command
//! fusion, saturation and the forward-speed decision, with everything a telemetry row needs.
//!
//! # Use
//! ```text
//! let mut ctl = ControlLoop::new(&controller_params, &fusion_params)?;
//! on every SIP:   ctl.push_odometry(sip_time, omega_paper)     // ω clockwise-positive (the link converts)
//! on every tick:  let out = ctl.step(&TickMeasurements { now, sonar, vision, flow, mode, forward_speed });
//!                 send (out.forward_speed, out.omega_command); log out
//! ```
//!
//! Within a tick: the stage 1 filter predicts over the time since the previous tick with the previous
//! tick's forward-speed command and the mean of the odometric ω at both ticks, then fuses the sonar and
//! vision postures present (vision is withheld in `sonar-posture` mode). The forward speed is the nominal
//! one scaled by [`SpeedParams::factor`](super::SpeedParams::factor) of the fused x̂'s standard deviation
//! whenever the posture controller is in the mode. The posture controller runs on the fused state unless
//! it is stale; the flow controller runs on a present flow measurement; both need the odometric rates.
//! Their commands are fused (stage 2), saturated to `max_omega`, and a stop request (ω = 0, v = 0) is
//! issued, with its reason, when nothing valid is left.
//!
//! Non-finite values are faults, caught at each boundary inside the tick and counted
//! ([`ControlCounters`]): a measurement that is not finite once brought to the tick is invalid for that
//! tick; a stage 1 output that is not finite makes the state stale and restarts the filter; a
//! controller whose output is not finite is invalid; a stage 2 output that is not finite is a stop
//! ([`StopCause::NonFinite`]).
//!
//! [`ControlLoop`] is `Clone` (a snapshot is a copy); [`TickMeasurements`] and [`TickOutput`] are `Copy`.
//! Nothing allocates after [`ControlLoop::new`].

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use super::command::{CommandFusion, ControllerCommand, ControllerReport, FusedCommand};
use super::dynamics::AngularRates;
use super::flow::{FlowCommand, FlowMeasurement};
use super::params::ControllerParams;
use super::rate::{RateError, RateEstimator};
use super::trace::OdometryTrace;
use crate::check::{Checker, Violation};
use crate::clock::Time;
use crate::fusion::{
    FusionError, FusionParams, PostureMeasurement, StateFusion, StateFusionOutput,
};

/// Which controllers drive the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlMode {
    /// Both controllers, their commands fused (the paper's system).
    #[default]
    Fused,
    /// The optical-flow controller alone.
    Flow,
    /// The posture controller alone, on the fused sonar + vision state.
    Posture,
    /// The posture controller alone, on the sonar state only (vision withheld from stage 1).
    SonarPosture,
}

impl ControlMode {
    /// The posture controller takes part.
    pub fn uses_posture(self) -> bool {
        !matches!(self, ControlMode::Flow)
    }

    /// The flow controller takes part.
    pub fn uses_flow(self) -> bool {
        matches!(self, ControlMode::Fused | ControlMode::Flow)
    }

    /// The mode's name as in the configuration (`fused`, `flow`, `posture`, `sonar-posture`).
    pub fn as_str(self) -> &'static str {
        match self {
            ControlMode::Fused => "fused",
            ControlMode::Flow => "flow",
            ControlMode::Posture => "posture",
            ControlMode::SonarPosture => "sonar-posture",
        }
    }
}

/// Why a tick asks the robot to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopCause {
    /// The nominal forward speed was not a finite number ≥ 0.
    BadSpeed,
    /// No odometry within `rate.max_age`: ω and ω̇ are unknown, so no inverse dynamics can be computed.
    NoOdometry,
    /// The mode's only controller is the posture controller and the fused state is stale (no sonar or
    /// vision measurement for `max_stale_ticks`, or none yet).
    StaleState,
    /// Flow mode and no valid flow measurement.
    NoFlow,
    /// Fused mode and neither controller valid.
    NoController,
    /// The command fusion failed numerically.
    Numerical,
    /// The fused command was not finite (a NaN or an infinity in stage 2).
    NonFinite,
}

impl StopCause {
    /// A short kebab-case name for telemetry.
    pub fn as_str(self) -> &'static str {
        match self {
            StopCause::BadSpeed => "bad-speed",
            StopCause::NoOdometry => "no-odometry",
            StopCause::StaleState => "stale-state",
            StopCause::NoFlow => "no-flow",
            StopCause::NoController => "no-controller",
            StopCause::Numerical => "numerical",
            StopCause::NonFinite => "non-finite",
        }
    }
}

/// Why a [`ControlLoop`] could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    /// Parameters out of range: every violation, keys under `controllers.` and `fusion.`.
    #[error("invalid control parameters: {}", list(.0))]
    InvalidParams(Vec<Violation>),
    /// A parameter passed the checks but a component refused it.
    #[error("control component refused its parameters: {0}")]
    Component(FusionError),
}

fn list(v: &[Violation]) -> String {
    v.iter()
        .map(|v| format!("{} = {}: {}", v.key, v.value, v.rule))
        .collect::<Vec<_>>()
        .join("; ")
}

/// A measurement and the time it was taken (not the time it arrived).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured<T> {
    /// When it was taken: a frame's capture, a sonar estimate's readings.
    pub at: Time,
    /// The measurement.
    pub value: T,
}

/// The inputs of one tick: each source's measurement new since the last tick (`None`: nothing new,
/// absent, too old or judged invalid by its stage), the mode and the nominal speed. A measurement is
/// given to one tick only: the filters and variance estimators see each one once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickMeasurements {
    /// The tick's time.
    pub now: Time,
    /// The sonar posture (x̃₁, θ₁).
    pub sonar: Option<Measured<PostureMeasurement>>,
    /// The perspective-lines posture (x̃₂, θ₂).
    pub vision: Option<Measured<PostureMeasurement>>,
    /// The optical flow at the two windows.
    pub flow: Option<Measured<FlowMeasurement>>,
    /// Which controllers drive.
    pub mode: ControlMode,
    /// Nominal forward speed v, m/s (≥ 0).
    pub forward_speed: f64,
}

/// Everything one tick decided, for the robot link and a telemetry row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// The tick's time.
    pub now: Time,
    /// The mode in force.
    pub mode: ControlMode,
    /// Seconds since the previous tick (0 on the first).
    pub dt: f64,
    /// Odometric ω and ω̇ at `now` (paper convention), `None` when stale or absent.
    pub rates: Option<AngularRates>,
    /// Stage 1: fused state (x̂, θ̂), covariance, each source's use, variance and weight, staleness.
    pub state: StateFusionOutput,
    /// The flow controller (`ω_R1`): validity, command, variance, weight in the fused command.
    pub flow: ControllerReport,
    /// The flow controller's internals when it ran: `ω_f`, imbalance, `ω_d`.
    pub flow_detail: Option<FlowCommand>,
    /// The posture controller (`ω_R2`): validity, command, variance, weight.
    pub posture: ControllerReport,
    /// The posture controller's desired rotation `ω_d` (eq. 30) when it ran, rad/s.
    pub posture_desired: Option<f64>,
    /// The ω command to send, rad/s, paper convention (clockwise positive); 0 on a stop request.
    pub omega_command: f64,
    /// The fused command before saturation; `None` on a stop request.
    pub omega_unsaturated: Option<f64>,
    /// Variance of the fused lateral correction (see `command`'s module doc), (m·m/s)²; `None` on a
    /// stop request.
    pub omega_variance: Option<f64>,
    /// The fused command was clipped to `±max_omega`.
    pub saturated: bool,
    /// The forward speed to send, m/s; 0 on a stop request.
    pub forward_speed: f64,
    /// The factor applied to the nominal speed (1 when the posture controller is not in the mode).
    pub speed_factor: f64,
    /// `Some(reason)` when the robot must stop.
    pub stop: Option<StopCause>,
    /// A numerical failure in stage 1 or 2 this tick (the filters recovered; see their docs).
    pub error: Option<FusionError>,
}

impl TickOutput {
    /// The tick asks the robot to stop.
    pub fn stop_requested(&self) -> bool {
        self.stop.is_some()
    }
}

/// Counters of a [`ControlLoop`] since it was built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControlCounters {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that requested a stop.
    pub stops: u64,
    /// Ticks whose command was saturated.
    pub saturated: u64,
    /// Ticks whose time was earlier than the previous tick's (treated as `dt = 0`).
    pub time_reversals: u64,
    /// Odometry samples refused (non-finite or out of order).
    pub odometry_rejected: u64,
    /// Posture measurements brought forward from their capture time to the tick by odometry.
    pub predicted_forward: u64,
    /// Posture measurements older than the odometry trace, fused as they were.
    pub not_predicted: u64,
    /// Sonar postures not finite once brought to the tick (not fused).
    pub nonfinite_sonar: u64,
    /// Vision postures not finite once brought to the tick (not fused).
    pub nonfinite_vision: u64,
    /// Flow measurements with a non-finite field (not used).
    pub nonfinite_flow: u64,
    /// Ticks whose stage 1 met a non-finite value: an output that was not finite (the state made
    /// stale, the filter restarted) or one the filter refused inside.
    pub nonfinite_state: u64,
    /// Ticks whose posture controller gave a non-finite desired rotation or command (it was invalid).
    pub nonfinite_posture: u64,
    /// Ticks whose flow controller gave a non-finite ω_f, imbalance or command from a valid
    /// measurement (it was invalid).
    pub nonfinite_flow_controller: u64,
    /// Ticks whose stage 2 met a non-finite value: a fused command that was not finite (a stop) or one
    /// the fusion refused inside.
    pub nonfinite_command: u64,
}

/// The whole control path of the daemon, one [`ControlLoop::step`] per tick.
#[derive(Debug, Clone)]
pub struct ControlLoop {
    params: ControllerParams,
    state: StateFusion,
    rates: RateEstimator,
    trace: OdometryTrace,
    commands: CommandFusion,
    last_tick: Option<Time>,
    last_omega: Option<f64>,
    last_speed: f64,
    counters: ControlCounters,
}

impl ControlLoop {
    /// Checks both parameter sets (keys `controllers.*`, `fusion.*`) and builds the loop.
    pub fn new(params: &ControllerParams, fusion: &FusionParams) -> Result<Self, ControlError> {
        let mut c = Checker::default();
        params.check("controllers", &mut c);
        fusion.check("fusion", &mut c);
        if !c.violations.is_empty() {
            return Err(ControlError::InvalidParams(c.violations));
        }
        Ok(ControlLoop {
            params: params.clone(),
            state: StateFusion::new(fusion).map_err(ControlError::Component)?,
            rates: RateEstimator::new(&params.rate).map_err(ControlError::Component)?,
            trace: OdometryTrace::new(),
            commands: CommandFusion::new(&params.command).map_err(ControlError::Component)?,
            last_tick: None,
            last_omega: None,
            last_speed: 0.0,
            counters: ControlCounters::default(),
        })
    }

    /// The controller parameters in use.
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// The stage 1 filter parameters in use.
    pub fn fusion_params(&self) -> &FusionParams {
        self.state.params()
    }

    /// Counters since construction.
    pub fn counters(&self) -> ControlCounters {
        self.counters
    }

    /// One odometry sample: the angular velocity ω measured at `t`, rad/s, in the paper's convention
    /// (clockwise positive: the link converts from P2OS with `p2os::paper_omega_from_rvel_deg_s`), and
    /// the forward speed `v`, m/s. A non-finite or out-of-order sample is refused (and counted).
    pub fn push_odometry(&mut self, t: Time, omega_paper: f64, v: f64) -> Result<(), RateError> {
        let r = self.rates.push(t, omega_paper);
        if r.is_err() {
            self.counters.odometry_rejected += 1;
        } else {
            self.trace
                .push(t, omega_paper, if v.is_finite() { v } else { 0.0 });
        }
        r
    }

    /// A posture measurement taken at `m.at`, brought to `now` by what the odometry says the robot
    /// did meanwhile: θ + ∫ω dt, x̃ + ∫ v sin θ dt. One the trace does not cover (older than it, or no
    /// odometry yet) is taken as it is.
    fn at_tick(&mut self, now: Time, m: Measured<PostureMeasurement>) -> PostureMeasurement {
        let p = m.value;
        if m.at >= now {
            return p;
        }
        match self.trace.motion(m.at, now, p.theta) {
            Some((dtheta, dx)) => {
                self.counters.predicted_forward += 1;
                PostureMeasurement {
                    x: p.x.map(|x| x + dx),
                    theta: p.theta + dtheta,
                }
            }
            None => {
                self.counters.not_predicted += 1;
                p
            }
        }
    }

    /// One control tick (see the module doc).
    pub fn step(&mut self, inputs: &TickMeasurements) -> TickOutput {
        let now = inputs.now;
        let mode = inputs.mode;
        let dt = match self.last_tick {
            Some(last) if now < last => {
                self.counters.time_reversals += 1;
                0.0
            }
            Some(last) => (now - last).as_secs_f64(),
            None => 0.0,
        };
        if self.last_tick.is_none_or(|last| now >= last) {
            self.last_tick = Some(now);
        }
        self.counters.ticks += 1;

        let rates = self.rates.estimate_at(now);
        let omega_pred = match (self.last_omega, rates) {
            (Some(a), Some(r)) => 0.5 * (a + r.omega),
            (None, Some(r)) => r.omega,
            (Some(a), None) => a,
            (None, None) => 0.0,
        };
        let sonar = inputs.sonar.map(|m| self.at_tick(now, m));
        let sonar = finite_or_count(sonar, &mut self.counters.nonfinite_sonar);
        let vision = if mode == ControlMode::SonarPosture {
            None
        } else {
            inputs.vision.map(|m| self.at_tick(now, m))
        };
        let vision = finite_or_count(vision, &mut self.counters.nonfinite_vision);
        let mut state = self
            .state
            .step(dt, self.last_speed, omega_pred, sonar, vision);
        if !state_is_finite(&state) {
            self.counters.nonfinite_state += 1;
            self.state.reset();
            invalidate_state(&mut state, self.state.params());
        } else if matches!(state.error, Some(FusionError::NonFinite(_))) {
            self.counters.nonfinite_state += 1;
        }
        let mut error = state.error;
        let flow_in = inputs.flow.filter(|f| {
            let ok = f.value.is_finite();
            if !ok {
                self.counters.nonfinite_flow += 1;
            }
            ok
        });

        let speed_ok = inputs.forward_speed.is_finite() && inputs.forward_speed >= 0.0;
        let speed_factor = if mode.uses_posture() {
            self.params
                .speed
                .factor(state.covariance[(0, 0)].max(0.0).sqrt())
        } else {
            1.0
        };
        let speed = if speed_ok {
            inputs.forward_speed * speed_factor
        } else {
            0.0
        };

        let inner = self.params.inner_loop();
        let mut posture_desired = None;
        let mut flow_detail = None;
        let (mut flow_cmd, mut posture_cmd) = (None, None);
        if let Some(r) = rates {
            let (x, th) = (state.state[0], state.state[1]);
            if mode.uses_posture() && !state.stale && x.is_finite() && th.is_finite() {
                let p = &self.params.posture;
                let d = p.desired(x, th, speed, r.omega);
                let c = inner.command(p.loop_gains(), &d, &r);
                if c.is_finite() && d.omega.is_finite() {
                    posture_desired = Some(d.omega);
                    posture_cmd = Some(ControllerCommand {
                        command: c,
                        desired: d.omega,
                        authority: p.lateral_authority(),
                    });
                } else {
                    self.counters.nonfinite_posture += 1;
                }
            }
            if mode.uses_flow()
                && let Some(f) = flow_in
            {
                let at_capture = self.trace.omega_at(f.at).unwrap_or(r.omega);
                let fc = self.params.flow.command(&inner, &f.value, &r, at_capture);
                let fc = fc.filter(|fc| self.params.flow.effective_desired(fc).is_finite());
                match fc {
                    Some(fc) => {
                        flow_detail = Some(fc);
                        flow_cmd = Some(ControllerCommand {
                            command: fc.command,
                            desired: self.params.flow.effective_desired(&fc),
                            authority: self.params.flow.lateral_authority(f.value.rho()),
                        });
                    }
                    // Finite, valid inputs and no command: a non-finite value arose inside.
                    None if f.value.is_valid() && r.is_finite() && at_capture.is_finite() => {
                        self.counters.nonfinite_flow_controller += 1;
                    }
                    None => {}
                }
            }
        }
        let fused = self.commands.fuse(
            inner.shared_part(&rates.unwrap_or_default()),
            flow_cmd,
            posture_cmd,
            self.params.max_omega,
        );
        if fused.error.is_some() {
            error = fused.error;
        }
        let fused_nonfinite = !fused.stop && !fused_is_finite(&fused);
        if fused_nonfinite || matches!(fused.error, Some(FusionError::NonFinite(_))) {
            self.counters.nonfinite_command += 1;
        }
        let stop = if !speed_ok {
            Some(StopCause::BadSpeed)
        } else if rates.is_none() {
            Some(StopCause::NoOdometry)
        } else if fused_nonfinite {
            Some(StopCause::NonFinite)
        } else if fused.stop {
            Some(if fused.error.is_some() {
                StopCause::Numerical
            } else {
                match mode {
                    ControlMode::Fused => StopCause::NoController,
                    ControlMode::Flow => StopCause::NoFlow,
                    ControlMode::Posture | ControlMode::SonarPosture => StopCause::StaleState,
                }
            })
        } else {
            None
        };
        let (omega_command, forward_speed) = if stop.is_some() {
            (0.0, 0.0)
        } else {
            (fused.command, speed)
        };
        if stop.is_some() {
            self.counters.stops += 1;
        }
        let saturated = stop.is_none() && fused.saturated;
        if saturated {
            self.counters.saturated += 1;
        }
        self.last_speed = forward_speed;
        self.last_omega = rates.map(|r| r.omega);
        TickOutput {
            now,
            mode,
            dt,
            rates,
            state,
            flow: fused.flow,
            flow_detail,
            posture: fused.posture,
            posture_desired,
            omega_command,
            omega_unsaturated: if stop.is_some() {
                None
            } else {
                fused.unsaturated
            },
            omega_variance: if stop.is_some() { None } else { fused.variance },
            saturated,
            forward_speed,
            speed_factor,
            stop,
            error,
        }
    }

    /// The command for a rotation in place at `omega_d` (rad/s, paper convention) through the inner
    /// loop (the recovery's turns), with the odometric `rates`.
    pub fn rotation_command(&self, omega_d: f64, rates: &AngularRates) -> f64 {
        let d = super::dynamics::DesiredRotation {
            omega: omega_d,
            omega_dot: 0.0,
            omega_ddot: 0.0,
        };
        let c = self
            .params
            .inner_loop()
            .command(self.params.posture.loop_gains(), &d, rates);
        c.clamp(-self.params.max_omega, self.params.max_omega)
    }
}

/// `m` when it is finite; a non-finite one is counted in `count` and becomes `None`.
fn finite_or_count(m: Option<PostureMeasurement>, count: &mut u64) -> Option<PostureMeasurement> {
    match m {
        Some(p) if !p.is_finite() => {
            *count += 1;
            None
        }
        m => m,
    }
}

/// Stage 2's command, before and after saturation, and its variance are finite.
fn fused_is_finite(f: &FusedCommand) -> bool {
    f.command.is_finite()
        && f.unsaturated.is_none_or(f64::is_finite)
        && f.variance.is_none_or(f64::is_finite)
}

/// Stage 1's state, covariance, variances and weights are all finite.
fn state_is_finite(out: &StateFusionOutput) -> bool {
    out.state.iter().all(|v| v.is_finite())
        && out.covariance.iter().all(|v| v.is_finite())
        && [out.sonar, out.vision].iter().all(|r| {
            r.variance
                .iter()
                .chain(r.weight.iter())
                .all(|v| v.is_finite())
        })
}

/// The boundary after stage 1, for an output that is not finite: it is made stale (the posture
/// controller does not run on it, the telemetry leaves it empty), its state and covariance those the
/// filter restarts from, no source used, and a non-finite running variance reads 0.
fn invalidate_state(out: &mut StateFusionOutput, params: &FusionParams) {
    out.stale = true;
    out.fresh = false;
    out.state = Vector2::zeros();
    out.covariance = Matrix2::new(
        params.initial_std_x * params.initial_std_x,
        0.0,
        0.0,
        params.initial_std_theta * params.initial_std_theta,
    );
    for r in [&mut out.sonar, &mut out.vision] {
        r.used = false;
        r.variance = r.variance.map(|v| if v.is_finite() { v } else { 0.0 });
        r.weight = Vector2::zeros();
    }
    if out.error.is_none() {
        out.error = Some(FusionError::NonFinite("stage 1 output"));
    }
}

#[cfg(test)]
mod tests;
