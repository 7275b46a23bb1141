//! The runtime with stand-in stages: tick rate, channel policies, a stalled stage, a panicking stage,
//! and byte-identical runs under the virtual clock whatever the operating system's scheduling.

use std::collections::hash_map::RandomState;
use std::hash::BuildHasher;
use std::io::Write;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use agvd::clock::{Clock, Time};
use agvd::control::FlowMeasurement;
use agvd::fusion::PostureMeasurement;
use agvd::pipeline::RobotPortError;
use agvd::pipeline::row::COLUMNS;
use agvd::pipeline::{
    Camera, CameraFault, Controller, FlowSample, FrameEstimator, LinkEvent, Parts, PostureSample,
    RobotPort, RobotSample, RunReport, Settings, TickInputs, VelocityCommand, run,
};
use agvd::pipeline::{SinkError, TelemetryRow};
use agvd::runtime::stage::{Ctx, StopReason};
use agvd::telemetry::CsvWriter;
use agvd::vision::{Frame, GrayImage};

/// Sleeps the OS thread for a random few microseconds (fresh OS entropy each run), to perturb the
/// real scheduling; under the virtual clock this must not change anything.
#[derive(Clone, Copy)]
struct Jitter(bool);

impl Jitter {
    fn poke(self) {
        if self.0 {
            let us = RandomState::new().hash_one(0u8) % 300;
            std::thread::sleep(Duration::from_micros(us));
        }
    }
}

/// What the stand-in stages do besides their normal job.
#[derive(Clone, Default)]
struct Faults {
    /// The flow estimator takes this long per frame (virtual time).
    flow_cost: Option<Duration>,
    /// The lines estimator stalls for this long once, at this frame.
    lines_stall: Option<(u64, Duration)>,
    /// The flow estimator panics at this frame.
    flow_panic_at: Option<u64>,
    /// The port takes this long to send a command.
    command_cost: Option<Duration>,
    /// The sink takes this long per row.
    sink_cost: Option<Duration>,
    /// The camera is unplugged from .0 to .1 (ms), in each of these outages.
    camera_gone: Vec<(u64, u64)>,
    /// The controller stalls this long at this tick, then returns its (by then old) command.
    control_stall: Option<(u64, Duration)>,
}

struct FakeCamera {
    seq: u64,
    jitter: Jitter,
    /// Unplugged over these intervals: grabs and reopens fail.
    gone: Vec<(Time, Time)>,
    /// When each reopen was tried.
    reopens: Arc<Mutex<Vec<Time>>>,
}

impl FakeCamera {
    fn new(jitter: Jitter) -> FakeCamera {
        FakeCamera {
            seq: 0,
            jitter,
            gone: Vec::new(),
            reopens: Arc::default(),
        }
    }
    fn unplugged(&self, now: Time) -> bool {
        self.gone.iter().any(|&(a, b)| now >= a && now < b)
    }
}

impl Camera for FakeCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        self.jitter.poke();
        if self.unplugged(now) {
            return Err(CameraFault::Failed("unplugged".to_string()));
        }
        let mut img = GrayImage::filled(32, 24, 0);
        for (i, p) in img.data_mut().iter_mut().enumerate() {
            *p = (40 + (i as u64 * 7 + self.seq * 13) % 160) as u8;
        }
        let f = Frame {
            seq: self.seq,
            stamp: now,
            image: Arc::new(img),
        };
        self.seq += 1;
        Ok(f)
    }
    fn reopen(&mut self, now: Time) -> Result<(), CameraFault> {
        self.reopens.lock().unwrap().push(now);
        if self.unplugged(now) {
            Err(CameraFault::Failed("still unplugged".to_string()))
        } else {
            Ok(())
        }
    }
}

struct FakeFlow {
    clock: Clock,
    faults: Faults,
    jitter: Jitter,
    processed: Arc<Mutex<Vec<u64>>>,
}

impl FrameEstimator<FlowSample> for FakeFlow {
    fn process(&mut self, frame: &Frame) -> FlowSample {
        self.jitter.poke();
        if self.faults.flow_panic_at == Some(frame.seq) {
            panic!("stand-in flow estimator fails at frame {}", frame.seq);
        }
        if let Some(cost) = self.faults.flow_cost {
            self.clock.sleep(cost);
        }
        self.processed.lock().unwrap().push(frame.seq);
        let m = FlowMeasurement {
            rdot_x1: 1e-4,
            rdot_x2: -1e-4,
            r_x1: 1e-3,
            focal_length: 4e-3,
        };
        FlowSample {
            stamp: frame.stamp,
            seq: frame.seq,
            flow: Some(m),
            tracks: [20, 20],
        }
    }
}

struct FakeLines {
    clock: Clock,
    faults: Faults,
    jitter: Jitter,
    truth: Arc<Mutex<(f64, f64)>>,
}

impl FrameEstimator<PostureSample> for FakeLines {
    fn process(&mut self, frame: &Frame) -> PostureSample {
        self.jitter.poke();
        if let Some((at, d)) = self.faults.lines_stall
            && frame.seq == at
        {
            self.clock.sleep(d);
        }
        let (x, theta) = *self.truth.lock().unwrap();
        PostureSample {
            stamp: frame.stamp,
            seq: frame.seq,
            posture: Some(PostureMeasurement { x: Some(x), theta }),
            quality: 1.0,
            pitch_rad: None,
        }
    }
}

/// A robot that integrates the unicycle kinematics of the commands it gets, reports a sample every
/// 100 ms, and records every command and the shutdown.
struct FakeRobot {
    faults: Faults,
    jitter: Jitter,
    state: Arc<Mutex<(f64, f64)>>,
    cmd: VelocityCommand,
    last: Time,
    next_sip: Time,
    seq: u64,
    log: Arc<Mutex<Vec<String>>>,
}

impl FakeRobot {
    fn advance(&mut self, to: Time) {
        let dt = to.saturating_since(self.last).as_secs_f64();
        let mut s = self.state.lock().unwrap();
        s.1 += self.cmd.omega_rad_s * dt;
        s.0 += self.cmd.speed_m_s * s.1.sin() * dt;
        self.last = to;
    }
}

impl RobotPort for FakeRobot {
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        events: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError> {
        self.jitter.poke();
        let t = self.next_sip.min(until);
        clock.sleep_until(t);
        self.advance(clock.now());
        if clock.now() >= self.next_sip {
            let (x, theta) = *self.state.lock().unwrap();
            let stamp = clock.now();
            let sonar = PostureSample {
                stamp,
                seq: self.seq,
                posture: Some(PostureMeasurement { x: Some(x), theta }),
                quality: 1.0,
                pitch_rad: None,
            };
            events.push(LinkEvent::Sample(RobotSample {
                stamp,
                seq: self.seq,
                sonar,
                omega_rad_s: self.cmd.omega_rad_s,
                speed_m_s: self.cmd.speed_m_s,
                motors_enabled: true,
            }));
            self.seq += 1;
            self.next_sip += Duration::from_millis(100);
        }
        Ok(())
    }
    fn command(&mut self, now: Time, command: &VelocityCommand) {
        self.advance(now);
        self.cmd = *command;
        self.log.lock().unwrap().push(format!(
            "{} cmd stamp={} v={} w={}",
            now, command.stamp, command.speed_m_s, command.omega_rad_s
        ));
    }
    fn shutdown(&mut self, now: Time) -> Result<(), RobotPortError> {
        self.log.lock().unwrap().push(format!("{now} shutdown"));
        Ok(())
    }
}

/// Steers toward the centre with the freshest posture; stops when it has none.
struct FakeController {
    clock: Clock,
    faults: Faults,
}

impl Controller for FakeController {
    fn on_robot(&mut self, _sample: &RobotSample) {}
    fn tick(&mut self, inputs: &TickInputs, row: &mut TelemetryRow) -> VelocityCommand {
        if let Some((at, d)) = self.faults.control_stall
            && inputs.tick == at
        {
            self.clock.sleep(d);
        }
        let vision = inputs.vision.and_then(|v| v.posture);
        let sonar = inputs.robot.and_then(|r| r.sonar.posture);
        row.vision_lateral_m = vision.and_then(|p| p.x);
        row.sonar_lateral_m = sonar.and_then(|p| p.x);
        let Some(p) = vision.or(sonar) else {
            row.stop = true;
            row.speed_cmd_m_s = Some(0.0);
            row.omega_cmd_rad_s = Some(0.0);
            return VelocityCommand::stop(inputs.now);
        };
        let omega = -p.x.unwrap_or(0.0) - 2.0 * p.theta;
        row.omega_cmd_rad_s = Some(omega);
        row.speed_cmd_m_s = Some(0.2);
        VelocityCommand {
            stamp: inputs.now,
            speed_m_s: 0.2,
            omega_rad_s: omega,
        }
    }
}

#[derive(Clone, Default)]
struct SharedBuf(Arc<Mutex<Vec<u8>>>);

impl Write for SharedBuf {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

struct SlowSink {
    inner: CsvWriter,
    clock: Clock,
    cost: Option<Duration>,
}

impl agvd::pipeline::TelemetrySink for SlowSink {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError> {
        if let Some(c) = self.cost {
            self.clock.sleep(c);
        }
        Ok(self.inner.write(row)?)
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(self.inner.flush()?)
    }
}

struct Outcome {
    report: RunReport,
    csv: String,
    log: Vec<String>,
    ctx: Ctx,
    flow_processed: Vec<u64>,
    camera_reopens: Vec<Time>,
}

fn run_with(settings: Settings, faults: Faults, jitter: bool) -> Outcome {
    let clock = Clock::virtual_clock();
    let ctx = Ctx::new(clock.clone());
    let jitter = Jitter(jitter);
    let state = Arc::new(Mutex::new((0.3, 0.0)));
    let log = Arc::new(Mutex::new(Vec::new()));
    let buf = SharedBuf::default();
    let processed = Arc::new(Mutex::new(Vec::new()));
    let reopens = Arc::new(Mutex::new(Vec::new()));
    let parts = Parts {
        camera: Some(Box::new(FakeCamera {
            gone: faults
                .camera_gone
                .iter()
                .map(|&(a, b)| (Time::from_millis(a), Time::from_millis(b)))
                .collect(),
            reopens: reopens.clone(),
            ..FakeCamera::new(jitter)
        })),
        flow: Box::new(FakeFlow {
            clock: clock.clone(),
            faults: faults.clone(),
            jitter,
            processed: processed.clone(),
        }),
        lines: Box::new(FakeLines {
            clock: clock.clone(),
            faults: faults.clone(),
            jitter,
            truth: state.clone(),
        }),
        robot: Box::new(SlowPort {
            inner: FakeRobot {
                faults: faults.clone(),
                jitter,
                state: state.clone(),
                cmd: VelocityCommand::stop(Time::ZERO),
                last: Time::ZERO,
                next_sip: Time::ZERO,
                seq: 0,
                log: log.clone(),
            },
            clock: clock.clone(),
        }),
        controller: Box::new(FakeController {
            clock: clock.clone(),
            faults: faults.clone(),
        }),
        telemetry: Box::new(SlowSink {
            inner: CsvWriter::new(Box::new(buf.clone()), Path::new("<memory>")).unwrap(),
            clock: clock.clone(),
            cost: faults.sink_cost,
        }),
        truth: None,
        extra: Vec::new(),
    };
    let report = run(ctx.clone(), &settings, parts).expect("the graph starts");
    let csv = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
    let log = log.lock().unwrap().clone();
    let flow_processed = processed.lock().unwrap().clone();
    let camera_reopens = reopens.lock().unwrap().clone();
    Outcome {
        report,
        csv,
        log,
        ctx,
        flow_processed,
        camera_reopens,
    }
}

/// Adds the configured cost to each command.
struct SlowPort {
    inner: FakeRobot,
    clock: Clock,
}

impl RobotPort for SlowPort {
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        events: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError> {
        self.inner.poll(clock, until, events)
    }
    fn command(&mut self, now: Time, command: &VelocityCommand) {
        if let Some(c) = self.inner.faults.command_cost {
            self.clock.sleep(c);
        }
        self.inner.command(now, command)
    }
    fn shutdown(&mut self, now: Time) -> Result<(), RobotPortError> {
        self.inner.shutdown(now)
    }
}

fn secs(s: u64) -> Settings {
    Settings {
        duration: Some(Duration::from_secs(s)),
        ..Settings::default()
    }
}

fn column(csv: &str, name: &str) -> Vec<String> {
    let i = COLUMNS.iter().position(|c| *c == name).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').nth(i).unwrap().to_string())
        .collect()
}

#[test]
fn ticks_at_the_configured_rate_under_the_virtual_clock() {
    let out = run_with(secs(20), Faults::default(), false);
    assert_eq!(out.report.reason, Some(StopReason::Duration));
    // Ticks at 0, 0.2, ..., 20.0 s: 101 of them, each exactly on the 200 ms grid.
    assert_eq!(out.report.ticks, 101);
    assert_eq!(out.report.telemetry_rows, 101);
    let times = column(&out.csv, "time_s");
    assert_eq!(times.len(), 101);
    for (k, t) in times.iter().enumerate() {
        let t: f64 = t.parse().unwrap();
        assert!((t - 0.2 * k as f64).abs() < 1e-9, "tick {k} at {t}");
    }
    assert_eq!(out.ctx.stats.get("ticks.overrun"), 0);
    // The stand-in loop centres the robot: the sonar column shrinks from 0.3 m.
    let last: f64 = column(&out.csv, "sonar_lateral_m")
        .last()
        .unwrap()
        .parse()
        .unwrap();
    assert!(last.abs() < 0.05, "{last}");
}

#[test]
fn a_slow_estimator_loses_frames_latest_wins_and_every_loss_is_counted() {
    // Frames every 20 ms; the flow estimator needs 70 ms per frame.
    let settings = Settings {
        frame_period: Duration::from_millis(20),
        ..secs(10)
    };
    let faults = Faults {
        flow_cost: Some(Duration::from_millis(70)),
        ..Faults::default()
    };
    let out = run_with(settings, faults, false);
    let flow = out.ctx.stats.channel("frames.flow").unwrap();
    let lines = out.ctx.stats.channel("frames.lines").unwrap();
    let processed = out.flow_processed.len() as u64;
    assert!(flow.dropped > 0, "{flow:?}");
    // Every frame offered was processed, dropped or still queued at the stop.
    let queued = flow.sent - flow.dropped - processed;
    assert!(
        queued <= flow.capacity as u64,
        "{flow:?} processed {processed}"
    );
    // The estimator always works on the newest frames: its sequence numbers increase, with gaps.
    assert!(out.flow_processed.windows(2).all(|w| w[1] > w[0]));
    assert!(out.flow_processed.windows(2).any(|w| w[1] > w[0] + 1));
    // The fast lines estimator keeps up and loses nothing.
    assert_eq!(lines.dropped, 0, "{lines:?}");
    assert_eq!(out.report.reason, Some(StopReason::Duration));
}

#[test]
fn commands_are_superseded_never_dropped_and_telemetry_is_never_lost() {
    // The link needs 450 ms per command (ticks every 200 ms); the telemetry sink 300 ms per row.
    let faults = Faults {
        command_cost: Some(Duration::from_millis(450)),
        sink_cost: Some(Duration::from_millis(300)),
        ..Faults::default()
    };
    let out = run_with(secs(10), faults, false);
    let cmds = out.ctx.stats.channel("commands").unwrap();
    assert!(cmds.superseded > 0, "{cmds:?}");
    assert_eq!(cmds.dropped, 0);
    // The link sent only the newest command each time: stamps strictly increase...
    let stamps: Vec<&str> = out
        .log
        .iter()
        .filter_map(|l| l.split("stamp=").nth(1))
        .map(|s| s.split(' ').next().unwrap())
        .collect();
    assert!(stamps.len() >= 10);
    let parsed: Vec<f64> = stamps
        .iter()
        .map(|s| s.trim_end_matches('s').parse().unwrap())
        .collect();
    assert!(parsed.windows(2).all(|w| w[1] > w[0]), "{parsed:?}");
    // ...and every command the control stage produced was either sent or superseded.
    let produced = cmds.sent;
    assert_eq!(
        produced,
        out.report.ticks + 1,
        "one per tick plus the final stop"
    );
    // Backpressure: every tick has its row, even behind a sink slower than the tick.
    let tele = out.ctx.stats.channel("telemetry").unwrap();
    assert_eq!(tele.dropped, 0);
    assert_eq!(out.report.telemetry_rows, out.report.ticks);
    assert_eq!(out.csv.lines().count() as u64, out.report.ticks + 1);
    // The last thing the robot heard: a stop, then the shutdown.
    let n = out.log.len();
    assert!(out.log[n - 1].ends_with("shutdown"));
    assert!(out.log[n - 2].contains("v=0 w=0"), "{}", out.log[n - 2]);
}

#[test]
fn a_stalled_stage_does_not_stall_control_and_its_estimate_ages_out() {
    // The lines stage stalls 2 s at frame 25 (t = 5 s); the max estimate age is 600 ms.
    let faults = Faults {
        lines_stall: Some((25, Duration::from_secs(2))),
        ..Faults::default()
    };
    let out = run_with(secs(12), faults, false);
    assert_eq!(
        out.report.ticks, 61,
        "control kept its tick through the stall"
    );
    assert_eq!(out.ctx.stats.get("ticks.overrun"), 0);
    let fresh = column(&out.csv, "vision_fresh");
    let times: Vec<f64> = column(&out.csv, "time_s")
        .iter()
        .map(|t| t.parse().unwrap())
        .collect();
    for (t, f) in times.iter().zip(&fresh) {
        // Frame 25 is stamped 5.0 s: fresh until 5.6 s, absent until the stage catches up at 7.0 s.
        if *t > 5.65 && *t < 6.95 {
            assert_eq!(f, "0", "vision still fresh at {t}");
        }
        if *t > 1.0 && (*t < 5.0 || *t > 7.3) {
            assert_eq!(f, "1", "vision absent at {t}");
        }
    }
    assert_eq!(out.ctx.stats.get("stale.lines"), 1);
    // While vision was absent the controller ran on sonar: the sonar column stays filled.
    assert!(
        column(&out.csv, "sonar_lateral_m")
            .iter()
            .skip(1)
            .all(|c| !c.is_empty())
    );
}

#[test]
fn a_panicking_stage_ends_in_a_clean_safe_stop() {
    let faults = Faults {
        flow_panic_at: Some(20),
        ..Faults::default()
    };
    let out = run_with(secs(60), faults, false);
    match &out.report.reason {
        Some(StopReason::StageFailed { stage, error }) => {
            assert_eq!(stage, "flow");
            assert!(
                error.contains("panicked") && error.contains("frame 20"),
                "{error}"
            );
        }
        other => panic!("unexpected stop reason {other:?}"),
    }
    assert_eq!(out.report.errors.len(), 1);
    // Frame 20 is at 4.0 s: the run ends within a tick or two, not at 60 s.
    assert!(
        out.report.ended_at.as_secs_f64() < 4.5,
        "{}",
        out.report.ended_at
    );
    assert!(out.report.last_command.is_some_and(|c| c.is_stop()));
    let n = out.log.len();
    assert!(out.log[n - 1].ends_with("shutdown"));
    assert!(out.log[n - 2].contains("v=0 w=0"));
    // Telemetry is complete up to the last tick.
    assert_eq!(out.csv.lines().count() as u64, out.report.ticks + 1);
}

#[test]
fn two_runs_give_identical_bytes_whatever_the_os_scheduling() {
    let faults = Faults {
        flow_cost: Some(Duration::from_millis(30)),
        ..Faults::default()
    };
    let settings = Settings {
        frame_period: Duration::from_millis(40),
        ..secs(8)
    };
    let a = run_with(settings.clone(), faults.clone(), true);
    let b = run_with(settings, faults, true);
    assert!(a.csv.lines().count() > 40);
    assert_eq!(a.csv, b.csv);
    assert_eq!(a.log, b.log);
    assert_eq!(a.ctx.stats.report(), b.ctx.stats.report());
}

#[test]
fn the_same_graph_runs_on_the_real_clock() {
    let clock = Clock::real();
    let ctx = Ctx::new(clock.clone());
    let state = Arc::new(Mutex::new((0.3, 0.0)));
    let log = Arc::new(Mutex::new(Vec::new()));
    let buf = SharedBuf::default();
    let parts = Parts {
        camera: Some(Box::new(FakeCamera::new(Jitter(false)))),
        flow: Box::new(FakeFlow {
            clock: clock.clone(),
            faults: Faults::default(),
            jitter: Jitter(false),
            processed: Arc::default(),
        }),
        lines: Box::new(FakeLines {
            clock: clock.clone(),
            faults: Faults::default(),
            jitter: Jitter(false),
            truth: state.clone(),
        }),
        robot: Box::new(FakeRobot {
            faults: Faults::default(),
            jitter: Jitter(false),
            state,
            cmd: VelocityCommand::stop(Time::ZERO),
            last: clock.now(),
            next_sip: clock.now(),
            seq: 0,
            log: log.clone(),
        }),
        controller: Box::new(FakeController {
            clock: clock.clone(),
            faults: Faults::default(),
        }),
        telemetry: Box::new(CsvWriter::new(Box::new(buf.clone()), Path::new("<memory>")).unwrap()),
        truth: None,
        extra: Vec::new(),
    };
    let settings = Settings {
        duration: Some(Duration::from_millis(700)),
        ..Settings::default()
    };
    let report = run(ctx, &settings, parts).unwrap();
    assert_eq!(report.reason, Some(StopReason::Duration));
    assert!((2..=5).contains(&report.ticks), "{}", report.ticks);
    assert!(log.lock().unwrap().last().unwrap().ends_with("shutdown"));
}

#[test]
fn an_unplugged_camera_makes_vision_absent_and_is_reopened_with_backoff() {
    // Unplugged from 3.0 s to 6.2 s; the reopen backoff starts at 500 ms and doubles.
    let faults = Faults {
        camera_gone: vec![(3000, 6200)],
        ..Faults::default()
    };
    let out = run_with(secs(12), faults, false);
    assert_eq!(out.report.reason, Some(StopReason::Duration));
    assert_eq!(out.report.ticks, 61, "control ran on without the camera");
    // Fault at 3.0 s; reopen tries at 3.5, 4.5 and 6.5 s (0.5, 1, 2 s waits); the third succeeds.
    let tries: Vec<f64> = out.camera_reopens.iter().map(|t| t.as_secs_f64()).collect();
    assert_eq!(tries, [3.5, 4.5, 6.5]);
    assert_eq!(
        out.ctx.stats.get("camera.faults"),
        3,
        "the fault and the two failed reopens"
    );
    let times: Vec<f64> = column(&out.csv, "time_s")
        .iter()
        .map(|t| t.parse().unwrap())
        .collect();
    let fresh = column(&out.csv, "vision_fresh");
    for (t, f) in times.iter().zip(&fresh) {
        if *t > 3.65 && *t < 6.5 {
            assert_eq!(f, "0", "vision fresh at {t} with the camera unplugged");
        }
        if (1.0..2.9).contains(t) || *t > 7.0 {
            assert_eq!(f, "1", "vision absent at {t} with the camera working");
        }
    }
    // Meanwhile the sonar kept the controller going.
    assert!(
        column(&out.csv, "sonar_lateral_m")
            .iter()
            .skip(1)
            .all(|c| !c.is_empty())
    );
}

#[test]
fn the_camera_backoff_doubles_to_its_cap_counts_every_failure_and_restarts_after_a_good_frame() {
    // Unplugged from 3.0 s to 30.0 s, then again from 33.0 s to 34.2 s; the backoff starts at
    // 500 ms and doubles up to 5 s (`Settings::default`).
    let faults = Faults {
        camera_gone: vec![(3000, 30_000), (33_000, 34_200)],
        ..Faults::default()
    };
    let out = run_with(secs(40), faults, false);
    assert_eq!(out.report.reason, Some(StopReason::Duration));
    // Hand-computed: the fault at the 3.0 s frame; waits of 0.5, 1, 2, 4, then 5 s (the cap) until the
    // attempt at 30.5 s succeeds. The camera's frames restart at 30.5 s, every 200 ms: the 33.1 s
    // frame fails, and the good frames since the reopening have reset the wait to 0.5 s: attempts at
    // 33.6 s (still unplugged) and, after 1 s, 34.6 s.
    let tries: Vec<u64> = out
        .camera_reopens
        .iter()
        .map(|t| t.as_nanos() / 1_000_000)
        .collect();
    assert_eq!(
        tries,
        [
            3500, 4500, 6500, 10_500, 15_500, 20_500, 25_500, 30_500, 33_600, 34_600
        ]
    );
    // Two faults and eight failed attempts (seven in the first outage, one in the second).
    assert_eq!(out.ctx.stats.get("camera.faults"), 10);
}

#[test]
fn a_command_handed_over_late_never_reaches_the_robot() {
    // Control stalls 2 s inside tick 10 (t = 2 s), then hands over the command it computed at 2 s.
    let faults = Faults {
        control_stall: Some((10, Duration::from_secs(2))),
        ..Faults::default()
    };
    let out = run_with(secs(8), faults, false);
    assert!(out.ctx.stats.get("link.stale_commands") >= 1);
    let secs_of = |s: &str| -> f64 { s.trim_end_matches('s').parse().unwrap() };
    let mut sent_moving = 0;
    for line in &out.log {
        let Some((at, rest)) = line.split_once(" cmd stamp=") else {
            continue;
        };
        let stamp = rest.split(' ').next().unwrap();
        let moving = !rest.contains("v=0 w=0");
        if moving {
            sent_moving += 1;
            let age = secs_of(at) - secs_of(stamp);
            assert!(
                age <= 0.6 + 1e-9,
                "a {age} s old command reached the robot: {line}"
            );
        }
    }
    assert!(
        sent_moving > 20,
        "the robot drove before and after the stall"
    );
}
