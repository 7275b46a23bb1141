//! Non-finite values are a fault, not a number: random NaNs, infinities and huge values injected at
//! every stage boundary of the graph (the robot link's sonar posture and odometry, the lines stage's
//! posture and pitch, the flow stage's measurement, and the command control hands the link) never put
//! a non-finite or out-of-limit command on the wire, and each non-finite one is counted as
//! `faults.nonfinite.<stage>`. The graph is the daemon's own (`pipeline::run`) under the virtual
//! clock, with the real control stage (`ControlStage` over `ControlLoop`); the sources are stand-ins
//! that play the injected schedule and tally, by their own test, what they sent that was not finite.
//! Huge finite values (up to 1e300) reach the control loop's inner boundaries (stage 1, the
//! controllers, stage 2), where products and sums of them overflow.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use agvd::clock::{Clock, Time};
use agvd::control::{ControlLoop, ControlMode, ControllerParams, FlowMeasurement, RecoveryParams};
use agvd::daemon::adapters::ControlStage;
use agvd::fusion::{FusionParams, PostureMeasurement};
use agvd::pipeline::RobotPortError;
use agvd::pipeline::{
    Camera, CameraFault, Controller, FlowSample, FrameEstimator, LinkEvent, Parts, PostureSample,
    RobotPort, RobotSample, Settings, TelemetrySink, TickInputs, VelocityCommand, run,
};
use agvd::pipeline::{SinkError, TelemetryRow};
use agvd::runtime::stage::Ctx;
use agvd::vision::{Frame, GrayImage};
use proptest::prelude::*;

/// The nominal forward speed, m/s.
const SPEED: f64 = 0.2;
/// Ticks per case (the schedule's length): 4 s at 200 ms.
const TICKS: usize = 20;
const TICK: Duration = Duration::from_millis(200);

/// What each source sends during one tick (a value per field; the stand-ins read it by time).
#[derive(Debug, Clone, Copy)]
struct Injection {
    sonar: (f64, f64),
    odometry: (f64, f64),
    vision: (Option<f64>, f64, f64),
    flow: [f64; 4],
    /// `Some((v, ω))`: control's command for this tick is replaced by it (at least one non-finite).
    command: Option<(f64, f64)>,
}

fn index(t: Time) -> usize {
    ((t.as_nanos() / TICK.as_nanos() as u64) as usize).min(TICKS - 1)
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A number from one of: a plausible finite value in `lo..hi`, NaN, ±∞, or a huge finite value.
fn value(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => lo..hi,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(1e154), Just(-3e200)],
    ]
}

fn non_finite() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

fn injection() -> impl Strategy<Value = Injection> {
    let command = prop_oneof![
        3 => Just(None),
        1 => (non_finite(), -0.3..0.3f64).prop_map(Some),
        1 => (0.0..SPEED, non_finite()).prop_map(Some),
        1 => (non_finite(), non_finite()).prop_map(Some),
    ];
    (
        (value(-0.5, 0.5), value(-0.3, 0.3)),
        (value(-0.5, 0.5), value(0.0, 0.3)),
        (
            prop_oneof![4 => value(-0.5, 0.5).prop_map(Some), 1 => Just(None)],
            value(-0.3, 0.3),
            value(-0.2, 0.0),
        ),
        [
            value(-2e-3, 2e-3),
            value(-2e-3, 2e-3),
            value(-1.5e-3, -4e-4),
            value(0.004, 0.006),
        ],
        command,
    )
        .prop_map(|(sonar, odometry, vision, flow, command)| Injection {
            sonar,
            odometry,
            vision,
            flow,
            command,
        })
}

/// What the stand-ins sent that was not finite, by their own count.
#[derive(Default)]
struct Tally {
    sonar: AtomicU64,
    odometry: AtomicU64,
    vision: AtomicU64,
    flow: AtomicU64,
    /// Commands the stand-in controller handed over that were not finite (injected or its own).
    command: AtomicU64,
    /// Of those, the ones the real control stage produced itself.
    control_own: AtomicU64,
}

fn bump(c: &AtomicU64, bad: bool) {
    if bad {
        c.fetch_add(1, Ordering::Relaxed);
    }
}

/// The robot: connects at once, reports a SIP every 100 ms with the tick's sonar posture and
/// odometry, and records every command the link stage hands it (the wire).
struct Robot {
    plan: Arc<Vec<Injection>>,
    tally: Arc<Tally>,
    wire: Arc<Mutex<Vec<VelocityCommand>>>,
    connected: bool,
    next_sip: Time,
    seq: u64,
}

impl RobotPort for Robot {
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        events: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError> {
        if !self.connected {
            self.connected = true;
            events.push(LinkEvent::Connected);
        }
        let now = clock.now();
        if now >= self.next_sip {
            let inj = self.plan[index(now)];
            let (x, theta) = inj.sonar;
            let (omega, v) = inj.odometry;
            bump(&self.tally.sonar, !finite(&[x, theta]));
            bump(&self.tally.odometry, !finite(&[omega, v]));
            events.push(LinkEvent::Sample(RobotSample {
                stamp: now,
                seq: self.seq,
                sonar: PostureSample {
                    stamp: now,
                    seq: self.seq,
                    posture: Some(PostureMeasurement { x: Some(x), theta }),
                    quality: 1.0,
                    pitch_rad: None,
                },
                omega_rad_s: omega,
                speed_m_s: v,
                motors_enabled: true,
            }));
            self.seq += 1;
            self.next_sip = now + Duration::from_millis(100);
            return Ok(());
        }
        clock.sleep_until(until.min(self.next_sip));
        Ok(())
    }
    fn command(&mut self, _now: Time, command: &VelocityCommand) {
        self.wire.lock().unwrap().push(*command);
    }
    fn shutdown(&mut self, _now: Time) -> Result<(), RobotPortError> {
        Ok(())
    }
}

struct Camera5Hz(u64);

impl Camera for Camera5Hz {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        self.0 += 1;
        Ok(Frame {
            seq: self.0,
            stamp: now,
            image: Arc::new(GrayImage::filled(8, 6, 90)),
        })
    }
    fn reopen(&mut self, _now: Time) -> Result<(), CameraFault> {
        Ok(())
    }
}

struct Lines(Arc<Vec<Injection>>, Arc<Tally>);

impl FrameEstimator<PostureSample> for Lines {
    fn process(&mut self, frame: &Frame) -> PostureSample {
        let (x, theta, pitch) = self.0[index(frame.stamp)].vision;
        bump(&self.1.vision, !finite(&[x.unwrap_or(0.0), theta, pitch]));
        PostureSample {
            stamp: frame.stamp,
            seq: frame.seq,
            posture: Some(PostureMeasurement { x, theta }),
            quality: 1.0,
            pitch_rad: Some(pitch),
        }
    }
}

struct Flow(Arc<Vec<Injection>>, Arc<Tally>);

impl FrameEstimator<FlowSample> for Flow {
    fn process(&mut self, frame: &Frame) -> FlowSample {
        let [a, b, r, l] = self.0[index(frame.stamp)].flow;
        bump(&self.1.flow, !finite(&[a, b, r, l]));
        FlowSample {
            stamp: frame.stamp,
            seq: frame.seq,
            flow: Some(FlowMeasurement {
                rdot_x1: a,
                rdot_x2: b,
                r_x1: r,
                focal_length: l,
            }),
            tracks: [20, 20],
        }
    }
}

/// The real control stage, whose command is replaced at the ticks the schedule says.
struct Control {
    inner: ControlStage,
    plan: Arc<Vec<Injection>>,
    tally: Arc<Tally>,
}

impl Controller for Control {
    fn on_robot(&mut self, sample: &RobotSample) {
        self.inner.on_robot(sample);
    }
    fn tick(&mut self, inputs: &TickInputs, row: &mut TelemetryRow) -> VelocityCommand {
        let own = self.inner.tick(inputs, row);
        let own_bad = !finite(&[own.speed_m_s, own.omega_rad_s]);
        bump(&self.tally.control_own, own_bad);
        let cmd = match self.plan[index(inputs.now)].command {
            Some((v, w)) => VelocityCommand {
                stamp: own.stamp,
                speed_m_s: v,
                omega_rad_s: w,
            },
            None => own,
        };
        bump(
            &self.tally.command,
            !finite(&[cmd.speed_m_s, cmd.omega_rad_s]),
        );
        cmd
    }
    fn blind(&self) -> bool {
        self.inner.blind()
    }
}

struct Rows(Arc<Mutex<Vec<TelemetryRow>>>);

impl TelemetrySink for Rows {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError> {
        self.0.lock().unwrap().push(*row);
        Ok(())
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

struct Outcome {
    wire: Vec<VelocityCommand>,
    rows: Vec<TelemetryRow>,
    tally: Arc<Tally>,
    counter: Box<dyn Fn(&str) -> u64>,
}

fn run_case(plan: Vec<Injection>, mode: ControlMode) -> Outcome {
    let plan = Arc::new(plan);
    let tally = Arc::new(Tally::default());
    let wire = Arc::new(Mutex::new(Vec::new()));
    let rows = Arc::new(Mutex::new(Vec::new()));
    let ctx = Ctx::new(Clock::virtual_clock());
    let ctl = ControlLoop::new(&ControllerParams::default(), &FusionParams::default()).unwrap();
    let stage = ControlStage::new(ctl, mode, SPEED)
        .with_blind_stop(true)
        .with_recovery(&RecoveryParams::default())
        .with_stats(&ctx.stats);
    let parts = Parts {
        camera: Some(Box::new(Camera5Hz(0))),
        flow: Box::new(Flow(plan.clone(), tally.clone())),
        lines: Box::new(Lines(plan.clone(), tally.clone())),
        robot: Box::new(Robot {
            plan: plan.clone(),
            tally: tally.clone(),
            wire: wire.clone(),
            connected: false,
            next_sip: Time::ZERO,
            seq: 0,
        }),
        controller: Box::new(Control {
            inner: stage,
            plan: plan.clone(),
            tally: tally.clone(),
        }),
        telemetry: Box::new(Rows(rows.clone())),
        truth: None,
        extra: Vec::new(),
    };
    let settings = Settings {
        duration: Some(TICK * (TICKS as u32 - 1)),
        ..Settings::default()
    };
    let stats = ctx.stats.clone();
    let report = run(ctx, &settings, parts).expect("the graph runs");
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    let wire = std::mem::take(&mut *wire.lock().unwrap());
    let rows = std::mem::take(&mut *rows.lock().unwrap());
    Outcome {
        wire,
        rows,
        tally,
        counter: Box::new(move |n| stats.get(n)),
    }
}

fn mode() -> impl Strategy<Value = ControlMode> {
    prop_oneof![
        3 => Just(ControlMode::Fused),
        1 => Just(ControlMode::Flow),
        1 => Just(ControlMode::Posture),
        1 => Just(ControlMode::SonarPosture),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        // Each case runs a graph: a failure shrinks for a bounded time.
        max_shrink_iters: 256,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x0F1E),
        ..ProptestConfig::default()
    })]

    #[test]
    fn non_finite_injections_never_put_a_non_finite_or_out_of_limit_command_on_the_wire(
        plan in proptest::collection::vec(injection(), TICKS),
        mode in mode(),
    ) {
        let injected_commands: Vec<usize> =
            (0..TICKS).filter(|&k| plan[k].command.is_some()).collect();
        let out = run_case(plan, mode);
        let max_omega = ControllerParams::default().max_omega;
        prop_assert!(!out.wire.is_empty());
        for c in &out.wire {
            prop_assert!(c.speed_m_s.is_finite() && c.omega_rad_s.is_finite(), "{c:?}");
            prop_assert!((0.0..=SPEED).contains(&c.speed_m_s), "{c:?}");
            prop_assert!(c.omega_rad_s.abs() <= max_omega, "{c:?}");
        }
        prop_assert_eq!(out.wire.last().map(VelocityCommand::is_stop), Some(true));
        // The real control stage never hands over a non-finite command of its own.
        prop_assert_eq!(out.tally.control_own.load(Ordering::Relaxed), 0);
        // Every non-finite value that crossed a boundary was counted there.
        let t = |c: &AtomicU64| c.load(Ordering::Relaxed);
        prop_assert_eq!((out.counter)("faults.nonfinite.command"), t(&out.tally.command));
        prop_assert_eq!((out.counter)("faults.nonfinite.odometry"), t(&out.tally.odometry));
        prop_assert_eq!((out.counter)("faults.nonfinite.flow"), t(&out.tally.flow));
        prop_assert!((out.counter)("faults.nonfinite.sonar") >= t(&out.tally.sonar));
        prop_assert!((out.counter)("faults.nonfinite.vision") >= t(&out.tally.vision));
        // The telemetry row of every tick shows the command that went out, finite, and a stop where
        // the command was not.
        prop_assert!(out.rows.len() >= TICKS - 1, "{} rows", out.rows.len());
        for row in &out.rows {
            let (w, v) = (row.omega_cmd_rad_s, row.speed_cmd_m_s);
            prop_assert!(w.is_some_and(f64::is_finite) && v.is_some_and(f64::is_finite), "{row:?}");
            if injected_commands.contains(&(row.tick as usize)) {
                prop_assert!(row.stop, "tick {}", row.tick);
                prop_assert_eq!((w, v), (Some(0.0), Some(0.0)));
            }
        }
    }
}

/// Hand-made: a NaN lateral offset from the sonar on every SIP, everything else good. The sonar is
/// invalid at every SIP (counted each time), control drives on vision, and the robot is never sent a
/// NaN.
#[test]
fn a_nan_sonar_on_every_sip_is_invalid_each_time_and_control_drives_on_vision() {
    let good = Injection {
        sonar: (f64::NAN, 0.0),
        odometry: (0.0, SPEED),
        vision: (Some(0.05), 0.0, -0.087),
        flow: [1e-4, -1e-4, -8e-4, 0.0054],
        command: None,
    };
    let out = run_case(vec![good; TICKS], ControlMode::Posture);
    let sips = out.tally.sonar.load(Ordering::Relaxed);
    // A SIP every 100 ms from 0 s to 4.0 s: the run ends at the first tick past its 3.8 s duration,
    // and at 4.0 s the link (priority 10) reads its SIP before control (40) ends the run.
    assert_eq!(sips, 41);
    assert_eq!((out.counter)("faults.nonfinite.sonar"), sips);
    assert_eq!((out.counter)("faults.nonfinite.vision"), 0);
    assert_eq!((out.counter)("faults.nonfinite.command"), 0);
    // Past the first tick (no odometry yet), the robot drives on vision: not blind, moving.
    let driving = out.rows.iter().filter(|r| !r.stop && !r.blind).count();
    assert!(driving >= TICKS - 3, "{driving} ticks driving");
    for r in &out.rows {
        assert_eq!(
            r.sonar_lateral_m, None,
            "tick {}: the sonar is invalid",
            r.tick
        );
    }
    assert!(out.wire.iter().any(|c| c.speed_m_s > 0.0));
    assert!(
        out.wire
            .iter()
            .all(|c| c.speed_m_s.is_finite() && c.omega_rad_s.is_finite())
    );
}

/// Hand-made: control hands over a NaN rotation at tick 5: the robot is sent VEL 0, RVEL 0 at that
/// tick, the command is counted once, and the row says stop with ω = v = 0.
#[test]
fn a_nan_command_becomes_a_stop_on_the_wire_and_is_counted_once() {
    let good = Injection {
        sonar: (0.05, 0.0),
        odometry: (0.0, SPEED),
        vision: (Some(0.05), 0.0, -0.087),
        flow: [1e-4, -1e-4, -8e-4, 0.0054],
        command: None,
    };
    let mut plan = vec![good; TICKS];
    plan[5].command = Some((SPEED, f64::NAN));
    let out = run_case(plan, ControlMode::Fused);
    assert_eq!((out.counter)("faults.nonfinite.command"), 1);
    for name in ["sonar", "odometry", "vision", "flow", "state"] {
        assert_eq!(
            (out.counter)(&format!("faults.nonfinite.{name}")),
            0,
            "{name}"
        );
    }
    let row = out.rows.iter().find(|r| r.tick == 5).unwrap();
    assert!(row.stop);
    assert_eq!(
        (row.omega_cmd_rad_s, row.speed_cmd_m_s),
        (Some(0.0), Some(0.0))
    );
    // The ticks before and after drive.
    for k in [4, 6] {
        let r = out.rows.iter().find(|r| r.tick == k).unwrap();
        assert!(!r.stop && r.speed_cmd_m_s.unwrap() > 0.0, "tick {k}: {r:?}");
    }
    // A stop among moving commands on the wire, none of them non-finite.
    let stops_between = out
        .wire
        .windows(3)
        .filter(|w| w[0].speed_m_s > 0.0 && w[1].is_stop() && w[2].speed_m_s > 0.0)
        .count();
    assert_eq!(stops_between, 1, "{:?}", out.wire);
}
