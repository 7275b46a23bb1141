//! Adapters from the library's components to the stage graph's ports: the control loop as the
//! [`Controller`], the line detector and flow tracker as [`FrameEstimator`]s.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::clock::Time;
use crate::control::{
    ControlCounters, ControlLoop, ControlMode, FlowMeasurement, Measured, Recovery, RecoveryParams,
    RecoveryPhase, TickMeasurements,
};
use crate::fusion::PostureMeasurement;
use crate::pipeline::TelemetryRow;
use crate::pipeline::finite::counter;
use crate::pipeline::{
    Camera, CameraFault, Controller, FlowSample, FrameEstimator, PostureSample, RobotSample,
    TickInputs, VelocityCommand,
};
use crate::runtime::stats::Stats;
use crate::vision::{Frame, LineDetector, Undistorter};

/// The fusion-and-control step of `control`, behind the [`Controller`] port. It hands the loop each
/// estimate once: a sample whose sequence number was fused before is not given again, so a tick with
/// nothing new only predicts.
pub struct ControlStage {
    ctl: ControlLoop,
    mode: ControlMode,
    speed: f64,
    rejected_odometry: u64,
    blind_stop: bool,
    blind_ticks: u64,
    /// The sequence numbers last handed to the loop: sonar, vision, flow.
    last_seq: [Option<u64>; 3],
    recovery: Recovery,
    recovery_logged: Option<RecoveryPhase>,
    /// The heading estimate (rad): fused while seen, odometric while blind.
    heading: Option<f64>,
    last_tick: Option<Time>,
    was_blind: bool,
    nonfinite: Option<NonFiniteCounters>,
}

/// The control loop's non-finite faults as the run's `faults.nonfinite.*` counters: each tick adds
/// what the loop counted since the last one (the graph's boundary checks add to the same names).
struct NonFiniteCounters {
    published: ControlCounters,
    sonar: Arc<AtomicU64>,
    vision: Arc<AtomicU64>,
    flow: Arc<AtomicU64>,
    state: Arc<AtomicU64>,
    posture: Arc<AtomicU64>,
    flow_controller: Arc<AtomicU64>,
    command: Arc<AtomicU64>,
}

impl NonFiniteCounters {
    fn new(stats: &Stats, now: ControlCounters) -> NonFiniteCounters {
        NonFiniteCounters {
            published: now,
            sonar: stats.counter(counter::SONAR),
            vision: stats.counter(counter::VISION),
            flow: stats.counter(counter::FLOW),
            state: stats.counter(counter::STATE),
            posture: stats.counter(counter::POSTURE_CONTROLLER),
            flow_controller: stats.counter(counter::FLOW_CONTROLLER),
            command: stats.counter(counter::COMMAND_FUSION),
        }
    }

    fn publish(&mut self, now: ControlCounters) {
        let old = self.published;
        let add = |c: &AtomicU64, new: u64, old: u64| {
            if new > old {
                c.fetch_add(new - old, Ordering::Relaxed);
            }
        };
        add(&self.sonar, now.nonfinite_sonar, old.nonfinite_sonar);
        add(&self.vision, now.nonfinite_vision, old.nonfinite_vision);
        add(&self.flow, now.nonfinite_flow, old.nonfinite_flow);
        add(&self.state, now.nonfinite_state, old.nonfinite_state);
        add(&self.posture, now.nonfinite_posture, old.nonfinite_posture);
        add(
            &self.flow_controller,
            now.nonfinite_flow_controller,
            old.nonfinite_flow_controller,
        );
        add(&self.command, now.nonfinite_command, old.nonfinite_command);
        self.published = now;
    }
}

impl ControlStage {
    /// Wraps a control loop running `mode` at nominal forward speed `speed` (m/s).
    pub fn new(ctl: ControlLoop, mode: ControlMode, speed: f64) -> ControlStage {
        ControlStage {
            ctl,
            mode,
            speed,
            rejected_odometry: 0,
            blind_stop: false,
            blind_ticks: 0,
            last_seq: [None; 3],
            recovery: Recovery::new(&RecoveryParams::default()),
            recovery_logged: None,
            heading: None,
            last_tick: None,
            was_blind: false,
            nonfinite: None,
        }
    }

    /// Publishes the control loop's non-finite faults (stage 1, the controllers, stage 2, and
    /// measurements that stopped being finite when brought to the tick) as `faults.nonfinite.*` in
    /// `stats` (names in [`crate::pipeline::finite::counter`]).
    pub fn with_stats(mut self, stats: &Stats) -> ControlStage {
        self.nonfinite = Some(NonFiniteCounters::new(stats, self.ctl.counters()));
        self
    }

    /// What a blind robot does (only with the blind stop on): see [`Recovery`].
    pub fn with_recovery(mut self, params: &RecoveryParams) -> ControlStage {
        self.recovery = Recovery::new(params);
        self
    }

    /// With `on`, a tick at which every sensing source the mode uses is absent (sonar and vision
    /// postures for the posture controller, flow for the flow controller) commands a stop at once,
    /// rather than letting the posture controller coast on the fused state's prediction; the fusion
    /// goes on predicting (at zero speed), and the first tick with a source back drives on.
    pub fn with_blind_stop(mut self, on: bool) -> ControlStage {
        self.blind_stop = on;
        self
    }

    /// Ticks stopped because every sensing source was absent.
    pub fn blind_ticks(&self) -> u64 {
        self.blind_ticks
    }

    /// `value` stamped at `stamp` if its sequence number `seq` is new for source `which`.
    fn once<T>(
        &mut self,
        which: usize,
        seq: u64,
        stamp: Time,
        value: Option<T>,
    ) -> Option<Measured<T>> {
        let v = value?;
        if self.last_seq[which] == Some(seq) {
            return None;
        }
        self.last_seq[which] = Some(seq);
        Some(Measured {
            at: stamp,
            value: v,
        })
    }
}

impl Controller for ControlStage {
    fn on_robot(&mut self, sample: &RobotSample) {
        if let Err(e) = self
            .ctl
            .push_odometry(sample.stamp, sample.omega_rad_s, sample.speed_m_s)
        {
            self.rejected_odometry += 1;
            tracing::debug!(error = %e, total = self.rejected_odometry, "odometry sample rejected");
        }
    }

    fn tick(&mut self, inputs: &TickInputs, row: &mut TelemetryRow) -> VelocityCommand {
        let now = inputs.now;
        let sonar = inputs.robot.and_then(|r| r.sonar.posture);
        let vision = inputs.vision.and_then(|v| v.posture);
        let flow = inputs.flow.and_then(|f| f.flow);
        let age = |t: Time| now.saturating_since(t).as_secs_f64() * 1000.0;
        row.sonar_age_ms = inputs
            .robot
            .filter(|_| sonar.is_some())
            .map(|r| age(r.sonar.stamp));
        row.vision_age_ms = inputs
            .vision
            .filter(|_| vision.is_some())
            .map(|v| age(v.stamp));
        row.flow_age_ms = inputs.flow.filter(|_| flow.is_some()).map(|f| age(f.stamp));
        let new_sonar = match inputs.robot {
            Some(r) => self.once(0, r.sonar.seq, r.sonar.stamp, sonar),
            None => None,
        };
        let new_vision = match inputs.vision {
            Some(v) => self.once(1, v.seq, v.stamp, vision),
            None => None,
        };
        let new_flow = match inputs.flow {
            Some(f) => self.once(2, f.seq, f.stamp, flow),
            None => None,
        };
        row.sonar_new = new_sonar.is_some();
        row.vision_new = new_vision.is_some() && self.mode != ControlMode::SonarPosture;
        row.flow_new = new_flow.is_some();
        let posture_seen = self.mode.uses_posture()
            && (sonar.is_some() || (vision.is_some() && self.mode != ControlMode::SonarPosture));
        let flow_seen = self.mode.uses_flow() && flow.is_some();
        let blind = self.blind_stop && !posture_seen && !flow_seen;
        let out = self.ctl.step(&TickMeasurements {
            now,
            sonar: new_sonar,
            vision: new_vision,
            flow: new_flow,
            mode: self.mode,
            forward_speed: if blind { 0.0 } else { self.speed },
        });
        if let Some(n) = &mut self.nonfinite {
            n.publish(self.ctl.counters());
        }
        let put = |m: Option<PostureMeasurement>| (m.and_then(|p| p.x), m.map(|p| p.theta));
        (row.sonar_lateral_m, row.sonar_heading_rad) = put(sonar);
        (row.vision_lateral_m, row.vision_heading_rad) = put(vision);
        // The running variances as they stand, whenever the source is valid (a tick that brought no
        // new sample leaves them where the last one put them).
        if sonar.is_some() {
            row.sonar_lateral_var_m2 = Some(out.state.sonar.variance[0]);
            row.sonar_heading_var_rad2 = Some(out.state.sonar.variance[1]);
        }
        row.vision_pitch_rad = inputs.vision.and_then(|v| v.pitch_rad);
        if vision.is_some() && self.mode != ControlMode::SonarPosture {
            row.vision_lateral_var_m2 = vision
                .and_then(|v| v.x)
                .map(|_| out.state.vision.variance[0]);
            row.vision_heading_var_rad2 = Some(out.state.vision.variance[1]);
        }
        if let Some(f) = flow {
            row.flow_left_m_s = Some(f.rdot_x1);
            row.flow_right_m_s = Some(f.rdot_x2);
        }
        if !out.state.stale {
            row.fused_lateral_m = Some(out.state.state[0]);
            row.fused_heading_rad = Some(out.state.state[1]);
            row.fused_lateral_var_m2 = Some(out.state.covariance[(0, 0)]);
            row.fused_heading_var_rad2 = Some(out.state.covariance[(1, 1)]);
        }
        row.omega_flow_rad_s = out.flow.command;
        row.omega_flow_var = Some(out.flow.variance);
        row.omega_posture_rad_s = out.posture.command;
        row.omega_posture_var = Some(out.posture.variance);
        row.weight_flow = out.flow.valid.then_some(out.flow.weight);
        row.weight_posture = out.posture.valid.then_some(out.posture.weight);
        // The heading relative to the corridor, for a recovery: the fused θ̂ while a source is seen,
        // carried forward by the odometric ω while blind.
        let dt = self
            .last_tick
            .map_or(0.0, |t| now.saturating_since(t).as_secs_f64());
        self.last_tick = Some(now);
        let omega_meas = out.rates.map(|r| r.omega);
        if !blind && !out.state.stale {
            self.heading = Some(out.state.state[1]);
        } else if let (Some(h), Some(w)) = (self.heading, omega_meas) {
            self.heading = Some(h + w * dt);
        }
        // Blindness counts once the robot talks (odometry): before that it is merely not connected.
        let recovery =
            self.recovery
                .step(now, blind && omega_meas.is_some(), omega_meas, self.heading);
        let (speed, omega) = if blind {
            self.blind_ticks += 1;
            match (recovery.omega_d, out.rates) {
                (Some(wd), Some(r)) => (0.0, self.ctl.rotation_command(wd, &r)),
                _ => (0.0, 0.0),
            }
        } else {
            (out.forward_speed, out.omega_command)
        };
        if blind && self.recovery_logged != Some(recovery.phase) {
            tracing::info!(phase = ?recovery.phase, blind_for_s = recovery.blind_for_s, "no sensing source: recovery");
            self.recovery_logged = Some(recovery.phase);
        } else if !blind {
            self.recovery_logged = None;
        }
        row.blind = blind;
        row.recovering = blind && omega != 0.0;
        row.omega_cmd_rad_s = Some(omega);
        row.speed_cmd_m_s = Some(speed);
        row.saturated = out.saturated && !blind;
        row.stop = out.stop_requested() || blind;
        if let Some(why) = out.stop {
            tracing::debug!(reason = why.as_str(), "control requests a stop");
        }
        self.was_blind = blind;
        VelocityCommand {
            stamp: inputs.now,
            speed_m_s: speed,
            omega_rad_s: omega,
        }
    }

    fn gave_up(&self) -> Option<String> {
        self.recovery.gave_up()
    }

    fn blind(&self) -> bool {
        self.was_blind
    }
}

pub use crate::telemetry::recording::tap::LinesObserver;

/// The perspective-line detector behind the [`FrameEstimator`] port.
pub struct LinesStage {
    detector: LineDetector,
    observer: Option<LinesObserver>,
}

impl LinesStage {
    /// Wraps `detector`.
    pub fn new(detector: LineDetector) -> LinesStage {
        LinesStage {
            detector,
            observer: None,
        }
    }

    /// Shows every frame's estimate to `observer` too.
    pub fn with_observer(mut self, observer: LinesObserver) -> LinesStage {
        self.observer = Some(observer);
        self
    }
}

impl FrameEstimator<PostureSample> for LinesStage {
    fn process(&mut self, frame: &Frame) -> PostureSample {
        let e = self.detector.process(frame);
        if let Some(observe) = &mut self.observer {
            observe(frame, &e);
        }
        let m = e.measurement;
        PostureSample {
            stamp: e.stamp,
            seq: e.seq,
            posture: m.map(|m| PostureMeasurement {
                x: m.lateral_offset_m(),
                theta: m.heading_rad,
            }),
            quality: m.map_or(0.0, |m| m.quality),
            pitch_rad: m.map(|m| m.pitch_rad),
        }
    }
}

/// The optical-flow tracker behind the [`FrameEstimator`] port: converts its per-window pixel flows to
/// the controller's sensor-metre measurement.
pub struct FlowStage {
    tracker: crate::vision::flow::FlowTracker,
    alpha_x: f64,
    lambda: f64,
}

impl FlowStage {
    /// Wraps `tracker`, with the camera's α_x (px/m) and λ (m).
    pub fn new(
        tracker: crate::vision::flow::FlowTracker,
        camera: &crate::vision::CameraParams,
    ) -> FlowStage {
        FlowStage {
            tracker,
            alpha_x: camera.alpha_x_px_per_m,
            lambda: camera.lambda_m,
        }
    }
}

impl FrameEstimator<FlowSample> for FlowStage {
    fn process(&mut self, frame: &Frame) -> FlowSample {
        let e = self.tracker.process(frame);
        let flow = e.rdot_m_s.map(|[r1, r2]| FlowMeasurement {
            rdot_x1: r1,
            rdot_x2: r2,
            r_x1: e.windows[0].r_x_px / self.alpha_x,
            focal_length: self.lambda,
        });
        FlowSample {
            stamp: e.stamp,
            seq: e.seq,
            flow,
            tracks: [e.windows[0].tracks, e.windows[1].tracks],
        }
    }
}

/// A vision frame source (camera, video, images, renderer) behind the [`Camera`] port. A V4L2 camera's
/// own fault monitor reports frozen and black frames (in simulation the fault layer's does); every
/// fault marks vision invalid until the camera stage's reopening with backoff succeeds.
pub struct SourceCamera(pub Box<dyn crate::vision::FrameSource>);

impl Camera for SourceCamera {
    fn grab(&mut self, now: crate::clock::Time) -> Result<Frame, CameraFault> {
        self.0.grab(now).map_err(|e| match e {
            crate::vision::VisionError::EndOfStream => CameraFault::EndOfInput,
            e => CameraFault::Failed(format!("{}: {e}", self.0.describe())),
        })
    }
    fn reopen(&mut self, _now: crate::clock::Time) -> Result<(), CameraFault> {
        self.0
            .reopen()
            .map_err(|e| CameraFault::Failed(format!("{}: {e}", self.0.describe())))
    }
}

/// A camera whose lens distorts (`vision.camera` k1, k2, p1, p2 not all zero): every frame is
/// undistorted into the pinhole frame the line and flow stages assume, before they see it.
pub struct UndistortCamera {
    inner: Box<dyn Camera>,
    map: Undistorter,
}

impl UndistortCamera {
    /// Wraps `inner`, undistorting with `map`.
    pub fn new(inner: Box<dyn Camera>, map: Undistorter) -> UndistortCamera {
        UndistortCamera { inner, map }
    }
}

impl Camera for UndistortCamera {
    fn grab(&mut self, now: crate::clock::Time) -> Result<Frame, CameraFault> {
        let frame = self.inner.grab(now)?;
        self.map
            .undistort_frame(&frame)
            .map_err(|e| CameraFault::Failed(format!("undistorting a frame: {e}")))
    }
    fn reopen(&mut self, now: crate::clock::Time) -> Result<(), CameraFault> {
        self.inner.reopen(now)
    }
}
