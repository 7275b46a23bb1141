//! A panic in any stage, the link stage included, leaves the robot stopped with its motors disabled.
//!
//! The graph runs under the virtual clock with the real P2OS link (`LinkPort`) over the in-process byte
//! pipe to the P2OS robot emulator; the other stages are small stand-ins, one of which panics 3 s into
//! the run, with the robot driving. Truth is the bytes the robot received, decoded by the hand-written
//! decoder of `p2os_wire` (not agvd's), and the emulator's own state at the end.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use agvd::clock::{Clock, Time, Wake};
use agvd::daemon::robot::LinkPort;
use agvd::fusion::PostureMeasurement;
use agvd::p2os::emulator::{Emulator, EmulatorParams, EmulatorStatus};
use agvd::p2os::link::{Link, LinkParams};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::Transport;
use agvd::pipeline::RobotPortError;
use agvd::pipeline::graph::priority;
use agvd::pipeline::{
    Camera, CameraFault, Controller, ExtraStage, FlowSample, FrameEstimator, LinkEvent, Parts,
    PostureSample, RobotPort, RobotSample, Settings, TickInputs, VelocityCommand, run,
};
use agvd::pipeline::{SinkError, TelemetryRow};
use agvd::runtime::stage::{Ctx, StopReason};
use agvd::sim::pipe::pipe;
use agvd::sonar::SonarParams;
use agvd::vision::{Frame, GrayImage};

mod p2os_wire;
use p2os_wire as wire;

mod corridor_common;

/// When the chosen stage panics (virtual time since the start): the robot is connected and driving.
const PANIC_AT: Duration = Duration::from_secs(3);

/// The longest a stop may take to reach the robot after a panic: a control tick (200 ms), for control
/// to notice the stop request, plus a link poll (10 ms) and the pipe; the link's own panic stops it at
/// once.
const STOP_WITHIN: Duration = Duration::from_millis(250);

#[derive(Clone, Copy, PartialEq, Debug)]
enum Where {
    Camera,
    Flow,
    Lines,
    Control,
    Telemetry,
    /// The link stage, in the port's `poll` (reading the robot).
    LinkPoll,
    /// The link stage, in the port's `command` (sending to the robot).
    LinkCommand,
    /// The link stage, in `poll`, and the port panics again in the guard's final `shutdown`: the
    /// P2OS link's own `Drop` must still stop the robot.
    LinkTwice,
    /// A stage the caller adds (a replay source).
    Extra,
}

fn due(at: Where, here: Where, now: Time) -> bool {
    at == here && now >= Time::ZERO + PANIC_AT
}

struct StandInCamera {
    seq: u64,
    panic: Where,
}

impl Camera for StandInCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        if due(self.panic, Where::Camera, now) {
            panic!("injected: the camera stage panics");
        }
        self.seq += 1;
        Ok(Frame {
            seq: self.seq,
            stamp: now,
            image: Arc::new(GrayImage::filled(16, 12, 100)),
        })
    }
    fn reopen(&mut self, _now: Time) -> Result<(), CameraFault> {
        Ok(())
    }
}

struct StandInFlow(Where);

impl FrameEstimator<FlowSample> for StandInFlow {
    fn process(&mut self, frame: &Frame) -> FlowSample {
        if due(self.0, Where::Flow, frame.stamp) {
            panic!("injected: the flow stage panics");
        }
        FlowSample {
            stamp: frame.stamp,
            seq: frame.seq,
            flow: None,
            tracks: [0, 0],
        }
    }
}

struct StandInLines(Where);

impl FrameEstimator<PostureSample> for StandInLines {
    fn process(&mut self, frame: &Frame) -> PostureSample {
        if due(self.0, Where::Lines, frame.stamp) {
            panic!("injected: the lines stage panics");
        }
        PostureSample {
            stamp: frame.stamp,
            seq: frame.seq,
            posture: Some(PostureMeasurement {
                x: Some(0.0),
                theta: 0.0,
            }),
            quality: 1.0,
            pitch_rad: None,
        }
    }
}

/// Drives at 0.2 m/s, turning slowly, every tick.
struct StandInControl(Where);

impl Controller for StandInControl {
    fn on_robot(&mut self, _sample: &RobotSample) {}
    fn tick(&mut self, inputs: &TickInputs, _row: &mut TelemetryRow) -> VelocityCommand {
        if due(self.0, Where::Control, inputs.now) {
            panic!("injected: the control stage panics");
        }
        VelocityCommand {
            stamp: inputs.now,
            speed_m_s: 0.2,
            omega_rad_s: 0.05,
        }
    }
}

struct StandInSink(Where);

impl agvd::pipeline::TelemetrySink for StandInSink {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError> {
        if due(
            self.0,
            Where::Telemetry,
            Time::ZERO + Duration::from_secs_f64(row.time_s),
        ) {
            panic!("injected: the telemetry stage panics");
        }
        Ok(())
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

/// The real link port, with a panic injected into its `poll` or `command`.
struct PanickingPort {
    inner: LinkPort,
    panic: Where,
}

impl RobotPort for PanickingPort {
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        events: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError> {
        if due(self.panic, Where::LinkPoll, clock.now())
            || due(self.panic, Where::LinkTwice, clock.now())
        {
            panic!("injected: the link stage panics reading the robot");
        }
        self.inner.poll(clock, until, events)
    }
    fn command(&mut self, now: Time, command: &VelocityCommand) {
        if due(self.panic, Where::LinkCommand, now) {
            // Once: the port is still usable for the final stop.
            self.panic = Where::Extra;
            panic!("injected: the link stage panics sending a command");
        }
        self.inner.command(now, command)
    }
    fn shutdown(&mut self, now: Time) -> Result<(), RobotPortError> {
        if due(self.panic, Where::LinkTwice, now) {
            panic!("injected: the link port panics again on the final stop");
        }
        self.inner.shutdown(now)
    }
}

/// What the robot side saw: every chunk of bytes it read, with its time, and its final state.
#[derive(Default)]
struct RobotLog {
    rx: Vec<(Time, Vec<u8>)>,
    end: Option<EmulatorStatus>,
}

struct Outcome {
    reason: Option<StopReason>,
    log: RobotLog,
}

fn run_with_panic_in(at: Where) -> Outcome {
    let clock = Clock::virtual_clock();
    let ctx = Ctx::new(clock.clone());
    let (client, mut robot_end) = pipe(&clock, &ctx.stats, "serial", 64);
    let link = Link::connect(
        Box::new(client),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let port = PanickingPort {
        inner: LinkPort::new(link, &SonarParams::default()),
        panic: at,
    };
    let log = Arc::new(Mutex::new(RobotLog::default()));
    let robot_log = log.clone();
    // The robot: the P2OS emulator on the far end of the pipe, stepped every 10 ms; it records what it
    // reads, and ends once the link has hung up and every byte has been handled.
    let robot = ExtraStage {
        name: "robot".to_string(),
        priority: priority::WORLD,
        body: Box::new(move |ctx: Ctx| {
            let clock = ctx.clock.clone();
            let mut emu = Emulator::new(
                corridor_common::corridor(0.0, 0.0),
                EmulatorParams::default(),
                clock.now(),
            );
            let mut buf = vec![0u8; 4096];
            let mut out = Vec::new();
            let mut next = clock.now();
            loop {
                let now = clock.now();
                let n = match robot_end.read(&mut buf, Duration::ZERO) {
                    Ok(n) => n,
                    Err(_) => break,
                };
                if n > 0 {
                    robot_log.lock().unwrap().rx.push((now, buf[..n].to_vec()));
                }
                out.clear();
                emu.handle(now, &buf[..n], &mut out);
                if !out.is_empty() {
                    let _ = robot_end.write_all(&out);
                }
                next += Duration::from_millis(10);
                if clock.sleep_until(next) == Wake::Halted {
                    break;
                }
            }
            robot_log.lock().unwrap().end = Some(emu.status());
        }),
    };
    let mut extra = vec![robot];
    if at == Where::Extra {
        extra.push(ExtraStage {
            name: "replay-source".to_string(),
            priority: priority::WORLD,
            body: Box::new(|ctx: Ctx| {
                ctx.clock.sleep_until(Time::ZERO + PANIC_AT);
                panic!("injected: an added stage panics");
            }),
        });
    }
    let parts = Parts {
        camera: Some(Box::new(StandInCamera { seq: 0, panic: at })),
        flow: Box::new(StandInFlow(at)),
        lines: Box::new(StandInLines(at)),
        robot: Box::new(port),
        controller: Box::new(StandInControl(at)),
        telemetry: Box::new(StandInSink(at)),
        truth: None,
        extra,
    };
    let settings = Settings {
        duration: Some(Duration::from_secs(10)),
        ..Settings::default()
    };
    let report = run(ctx, &settings, parts).expect("the graph starts");
    let log = std::mem::take(&mut *log.lock().unwrap());
    Outcome {
        reason: report.reason,
        log,
    }
}

fn assert_stopped_after_panic(at: Where, stage: &str) {
    let out = run_with_panic_in(at);
    match &out.reason {
        Some(StopReason::StageFailed { stage: s, error }) => {
            assert_eq!(s, stage, "{at:?}");
            assert!(
                error.contains("panicked") && error.contains("injected"),
                "{error}"
            );
        }
        other => panic!("{at:?}: the run ended with {other:?}, not the injected panic"),
    }
    let panic_at = Time::ZERO + PANIC_AT;
    let bytes_before: Vec<u8> = out
        .log
        .rx
        .iter()
        .filter(|(t, _)| *t < panic_at)
        .flat_map(|(_, b)| b.clone())
        .collect();
    let before = wire::decode(&bytes_before);
    assert!(
        before.iter().any(|c| c.num == wire::OPEN) && wire::drove(&before),
        "{at:?}: the robot was not driving before the panic: {before:?}"
    );
    // The bytes from the panic on, and when the stop arrived.
    let mut after = Vec::new();
    let mut stop_at = None;
    for (t, b) in out.log.rx.iter().filter(|(t, _)| *t >= panic_at) {
        after.extend(wire::decode(b));
        if stop_at.is_none() && wire::final_stop(&after, 0).is_some() {
            stop_at = Some(*t);
        }
    }
    let (stop, disable) = wire::final_stop(&after, 0).unwrap_or_else(|| {
        panic!("{at:?}: no stop and ENABLE 0 after the panic; the robot received {after:?}")
    });
    assert!(stop < disable);
    let stop_at = stop_at.unwrap();
    assert!(
        stop_at.saturating_since(panic_at) <= STOP_WITHIN,
        "{at:?}: the stop reached the robot {:?} after the panic",
        stop_at.saturating_since(panic_at)
    );
    // The robot's own state agrees: not driving, motors off.
    let end = out.log.end.expect("the robot stage ended");
    assert!(
        !end.motors_enabled && end.target_v_mm_s == 0.0 && end.target_w_deg_s == 0.0,
        "{at:?}: {end:?}"
    );
}

#[test]
fn a_panic_in_the_camera_stage_stops_the_robot() {
    assert_stopped_after_panic(Where::Camera, "camera");
}

#[test]
fn a_panic_in_the_flow_stage_stops_the_robot() {
    assert_stopped_after_panic(Where::Flow, "flow");
}

#[test]
fn a_panic_in_the_lines_stage_stops_the_robot() {
    assert_stopped_after_panic(Where::Lines, "lines");
}

#[test]
fn a_panic_in_the_control_stage_stops_the_robot() {
    assert_stopped_after_panic(Where::Control, "control");
}

#[test]
fn a_panic_in_the_telemetry_stage_stops_the_robot() {
    assert_stopped_after_panic(Where::Telemetry, "telemetry");
}

#[test]
fn a_panic_in_the_link_stage_reading_the_robot_stops_the_robot() {
    assert_stopped_after_panic(Where::LinkPoll, "link");
}

#[test]
fn a_panic_in_the_link_stage_sending_a_command_stops_the_robot() {
    assert_stopped_after_panic(Where::LinkCommand, "link");
}

#[test]
fn a_panic_in_an_added_stage_stops_the_robot() {
    assert_stopped_after_panic(Where::Extra, "replay-source");
}

#[test]
fn a_panic_in_the_link_stage_whose_final_stop_panics_too_still_stops_the_robot() {
    // The guard's shutdown panics (caught, not an abort); the link, dropped as the stage unwinds,
    // stops the robot itself.
    assert_stopped_after_panic(Where::LinkTwice, "link");
}
