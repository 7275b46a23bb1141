//! The stage graph: one thread per stage, the bounded channels between them, and the safe stop.
//!
//! ```text
//!  camera ──frames.flow (2, latest-wins)──▶ flow  ──flow (4, latest-wins)───┐
//!     └────frames.lines (2, latest-wins)──▶ lines ──lines (4, latest-wins)──┤
//!  link ──robot (16, latest-wins)───────────────────────────────────────────┼─▶ control ──telemetry (64, backpressure)──▶ telemetry
//!   ▲                                                                        │
//!   └──────────────────────────commands (1, supersede)──────────────────────┘
//! ```
//!
//! Frames and estimates are latest-wins: a slow consumer never slows its producer, and every discarded
//! message is counted. Commands are never dropped, only superseded by a newer one. Telemetry applies
//! backpressure (every row is written). The control stage runs on the tick, takes the newest estimate of
//! each source, treats one older than the configured age as absent and never waits for a late stage.
//! In simulation the world's ground truth (`truth`, latest-wins) goes to the telemetry stage, which
//! adds the truth of each row's tick to it: control never sees it.
//!
//! Non-finite values: a message that leaves its stage with a NaN or an infinity in an estimate has that
//! estimate made invalid, counted as `faults.nonfinite.<stage>` (`super::finite`); a non-finite command
//! from control becomes a stop before it reaches the link.
//!
//! Safe stop: whatever ends the run (duration, signal, a failed or panicking stage, end of input), the
//! control stage's last command is a stop, and the link stage commands zero velocity, disables the motors
//! and closes the link before it exits; then every thread is joined and telemetry is flushed.

use std::convert::Infallible;
use std::sync::atomic::Ordering;
use std::time::Duration;

use crate::clock::{Time, Wake};
use crate::runtime::chan::{Policy, Receiver, RecvError, Sender, channel};
use crate::runtime::stage::{Ctx, Latest, StopReason, Supervisor, Ticker};
use crate::vision::Frame;

use super::finite::{self, Finite};
use super::msg::{FlowSample, PostureSample, RobotSample, TruthSample, VelocityCommand};
use super::ports::{
    Camera, CameraFault, Controller, FrameEstimator, LinkEvent, RobotPort, RobotPortError,
    SinkError, TelemetrySink, TickInputs,
};
use super::row::TelemetryRow;

/// Why a stage of the graph failed (the run then stops safely, see the module doc).
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The robot port failed while the link stage read the robot.
    #[error("robot link: {0}")]
    Robot(#[source] RobotPortError),
    /// The robot port failed closing the link after the final stop.
    #[error("closing the link: {0}")]
    Close(#[source] RobotPortError),
    /// The stage this one hands its output to has gone (it failed or panicked first).
    #[error("the {0} stage is gone")]
    Gone(&'static str),
    /// The telemetry sink failed.
    #[error(transparent)]
    Telemetry(#[from] SinkError),
}

/// Why the graph could not run.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// A stage's thread could not be started.
    #[error("cannot start the {stage} stage's thread: {source}")]
    Spawn {
        /// The stage's name.
        stage: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// Stage priorities under the virtual clock: at one instant, lower runs first, so the simulated world
/// moves, then the robot reports, then the camera captures, then the estimators run, then control
/// decides, then telemetry records.
pub mod priority {
    /// The simulator's world and robot emulator.
    pub const WORLD: u32 = 0;
    /// The robot link.
    pub const LINK: u32 = 10;
    /// The camera.
    pub const CAMERA: u32 = 20;
    /// The optical flow. Flow and lines share the tens digit, so under the virtual clock their
    /// computations run in parallel ([`crate::clock::Clock::compute`]).
    pub const FLOW: u32 = 30;
    /// The perspective lines.
    pub const LINES: u32 = 31;
    /// Fusion and control.
    pub const CONTROL: u32 = 40;
    /// The telemetry writer.
    pub const TELEMETRY: u32 = 50;
}

/// Channel capacities (documented in ARCHITECTURE.md).
pub mod capacity {
    /// Frames to each estimator.
    pub const FRAMES: usize = 2;
    /// Estimates to control.
    pub const ESTIMATES: usize = 4;
    /// Robot samples to control (a 200 ms tick sees two SIPs; 16 absorbs a stalled control stage).
    pub const ROBOT: usize = 16;
    /// Commands to the link: one slot, a newer command supersedes.
    pub const COMMANDS: usize = 1;
    /// Telemetry rows to the writer.
    pub const TELEMETRY: usize = 64;
}

/// The run's timing, from the config.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The control tick.
    pub tick: Duration,
    /// An estimate older than this is absent.
    pub max_age: Duration,
    /// A command older than this is not sent: the link sends a stop instead.
    pub command_max_age: Duration,
    /// Stop after this long (None: until stopped).
    pub duration: Option<Duration>,
    /// The camera's frame period.
    pub frame_period: Duration,
    /// How long the link stage waits for robot data before it looks at commands again.
    pub link_poll: Duration,
    /// The first wait after a camera fault; doubles up to `camera_backoff_max`.
    pub camera_backoff: Duration,
    /// The longest wait between camera reopen attempts.
    pub camera_backoff_max: Duration,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            tick: Duration::from_millis(200),
            max_age: Duration::from_millis(600),
            command_max_age: Duration::from_millis(600),
            duration: None,
            frame_period: Duration::from_millis(200),
            link_poll: Duration::from_millis(10),
            camera_backoff: Duration::from_millis(500),
            camera_backoff_max: Duration::from_secs(5),
        }
    }
}

/// A stage the caller adds to the graph (the simulator's world, a replay source). It cannot fail; a
/// panic in it stops the run as any stage's does.
pub struct ExtraStage {
    /// Thread name.
    pub name: String,
    /// Virtual-clock priority (see [`priority`]).
    pub priority: u32,
    /// The stage body.
    pub body: Box<dyn FnOnce(Ctx) + Send>,
}

/// Everything the graph runs.
pub struct Parts {
    /// The camera; `None` runs sonar-only.
    pub camera: Option<Box<dyn Camera>>,
    /// The optical-flow estimator.
    pub flow: Box<dyn FrameEstimator<FlowSample>>,
    /// The perspective-lines estimator.
    pub lines: Box<dyn FrameEstimator<PostureSample>>,
    /// The robot.
    pub robot: Box<dyn RobotPort>,
    /// Fusion and control.
    pub controller: Box<dyn Controller>,
    /// The telemetry sink.
    pub telemetry: Box<dyn TelemetrySink>,
    /// Ground truth for telemetry (simulation only).
    pub truth: Option<Receiver<TruthSample>>,
    /// More stages (the simulator).
    pub extra: Vec<ExtraStage>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// Why it stopped.
    pub reason: Option<StopReason>,
    /// Control ticks run.
    pub ticks: u64,
    /// Rows written to telemetry.
    pub telemetry_rows: u64,
    /// Commands the link sent to the robot.
    pub commands_sent: u64,
    /// The last command the link sent before shutting down (a stop, always).
    pub last_command: Option<VelocityCommand>,
    /// The robot link's health over the run.
    pub link: LinkHealth,
    /// The last control tick had no sensing source: the run ended with the robot blind.
    pub ended_blind: bool,
    /// Stages that failed, with their errors.
    pub errors: Vec<(String, String)>,
    /// The virtual or real time at which the run ended.
    pub ended_at: Time,
}

/// How the robot link fared over a run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkHealth {
    /// When the first connection was made (`None`: never).
    pub connected_at: Option<Time>,
    /// Losses of the connection during the run.
    pub losses: u64,
    /// The time the link was down after the first connection, in all (until the end of the run when
    /// it was down then).
    pub down: Duration,
    /// The link was down when the run ended: the final stop did not reach the robot.
    pub down_at_end: bool,
}

impl LinkHealth {
    /// A degraded run: the link was lost at least once after it connected.
    pub fn degraded(&self) -> bool {
        self.losses > 0
    }
}

/// What the control stage hands back: ticks run, and whether the last one was blind.
#[derive(Debug, Default)]
struct ControlReport {
    ticks: std::sync::atomic::AtomicU64,
    ended_blind: std::sync::atomic::AtomicBool,
}

/// What the link stage hands back: commands sent, the last one, and the link's health.
#[derive(Debug, Clone, Copy, Default)]
struct LinkReport {
    sent: u64,
    last: Option<VelocityCommand>,
    health: LinkHealth,
}

/// Runs the graph until it stops; joins every thread.
pub fn run(ctx: Ctx, settings: &Settings, parts: Parts) -> Result<RunReport, GraphError> {
    let clock = ctx.clock.clone();
    let stats = ctx.stats.clone();
    let mut sup = Supervisor::new(ctx.clone());
    let spawn_err = |stage: &str| {
        let stage = stage.to_string();
        move |source| GraphError::Spawn { stage, source }
    };

    let (cmd_tx, cmd_rx) = channel::<VelocityCommand>(
        &clock,
        &stats,
        "commands",
        capacity::COMMANDS,
        Policy::Supersede,
    );
    let (robot_tx, robot_rx) =
        channel::<RobotSample>(&clock, &stats, "robot", capacity::ROBOT, Policy::LatestWins);
    let (flow_tx, flow_rx) = channel::<FlowSample>(
        &clock,
        &stats,
        "flow",
        capacity::ESTIMATES,
        Policy::LatestWins,
    );
    let (lines_tx, lines_rx) = channel::<PostureSample>(
        &clock,
        &stats,
        "lines",
        capacity::ESTIMATES,
        Policy::LatestWins,
    );
    let (tele_tx, tele_rx) = channel::<TickRow>(
        &clock,
        &stats,
        "telemetry",
        capacity::TELEMETRY,
        Policy::Backpressure,
    );

    for extra in parts.extra {
        let body = extra.body;
        sup.spawn(&extra.name, extra.priority, move |ctx| {
            body(ctx);
            Ok::<(), Infallible>(())
        })
        .map_err(spawn_err(&extra.name))?;
    }

    let link_report = std::sync::Arc::new(std::sync::Mutex::new(LinkReport::default()));
    {
        let s = settings.clone();
        let report = link_report.clone();
        let mut port = parts.robot;
        sup.spawn("link", priority::LINK, move |ctx| {
            link_stage(&ctx, &s, port.as_mut(), cmd_rx, robot_tx, &report)
        })
        .map_err(spawn_err("link"))?;
    }

    match parts.camera {
        Some(cam) => {
            let (ff_tx, ff_rx) = channel::<Frame>(
                &clock,
                &stats,
                "frames.flow",
                capacity::FRAMES,
                Policy::LatestWins,
            );
            let (fl_tx, fl_rx) = channel::<Frame>(
                &clock,
                &stats,
                "frames.lines",
                capacity::FRAMES,
                Policy::LatestWins,
            );
            let s = settings.clone();
            let mut cam = cam;
            sup.spawn("camera", priority::CAMERA, move |ctx| {
                camera_stage(&ctx, &s, cam.as_mut(), &[ff_tx, fl_tx]);
                Ok::<(), Infallible>(())
            })
            .map_err(spawn_err("camera"))?;
            let mut flow = parts.flow;
            sup.spawn("flow", priority::FLOW, move |ctx| {
                estimator_stage(&ctx, flow.as_mut(), ff_rx, flow_tx, finite::counter::FLOW);
                Ok::<(), Infallible>(())
            })
            .map_err(spawn_err("flow"))?;
            let mut lines = parts.lines;
            sup.spawn("lines", priority::LINES, move |ctx| {
                estimator_stage(
                    &ctx,
                    lines.as_mut(),
                    fl_rx,
                    lines_tx,
                    finite::counter::VISION,
                );
                Ok::<(), Infallible>(())
            })
            .map_err(spawn_err("lines"))?;
        }
        None => {
            drop(flow_tx);
            drop(lines_tx);
        }
    }

    let control_report = std::sync::Arc::new(ControlReport::default());
    {
        let s = settings.clone();
        let mut controller = parts.controller;
        let report = control_report.clone();
        sup.spawn("control", priority::CONTROL, move |ctx| {
            let inputs = ControlInputs {
                flow: flow_rx,
                lines: lines_rx,
                robot: robot_rx,
            };
            control_stage(
                &ctx,
                &s,
                controller.as_mut(),
                inputs,
                cmd_tx,
                tele_tx,
                &report,
            )
        })
        .map_err(spawn_err("control"))?;
    }

    let rows = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    {
        let mut sink = parts.telemetry;
        let rows = rows.clone();
        let truth = parts.truth;
        let max_age = settings.max_age;
        sup.spawn("telemetry", priority::TELEMETRY, move |ctx| {
            telemetry_stage(&ctx, sink.as_mut(), tele_rx, truth, max_age, &rows)
        })
        .map_err(spawn_err("telemetry"))?;
    }

    let errors = sup.join();
    let link = *link_report.lock().unwrap_or_else(|e| e.into_inner());
    Ok(RunReport {
        reason: ctx.stop.reason(),
        ticks: control_report.ticks.load(Ordering::Relaxed),
        telemetry_rows: rows.load(Ordering::Relaxed),
        commands_sent: link.sent,
        last_command: link.last,
        link: link.health,
        ended_blind: control_report.ended_blind.load(Ordering::Relaxed),
        errors,
        ended_at: clock.now(),
    })
}

fn camera_stage(ctx: &Ctx, s: &Settings, cam: &mut dyn Camera, outs: &[Sender<Frame>]) {
    let clock = &ctx.clock;
    let faults = ctx.stats.counter("camera.faults");
    let mut ticker = Ticker::new(ctx, clock.now(), s.frame_period);
    let mut backoff = s.camera_backoff;
    while !ctx.stop.is_requested() {
        let Some(now) = ticker.wait(clock) else { break };
        if ctx.stop.is_requested() {
            break;
        }
        let fault = match cam.grab(now) {
            Ok(frame) => {
                backoff = s.camera_backoff;
                let mut open = 0;
                for out in outs {
                    if out.send(frame.clone()).is_ok() {
                        open += 1;
                    }
                }
                if open == 0 {
                    return;
                }
                None
            }
            Err(CameraFault::EndOfInput) => {
                tracing::info!("camera: end of the recorded frames");
                return;
            }
            Err(CameraFault::Failed(e)) => Some(e),
        };
        if let Some(why) = fault {
            faults.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(fault = %why, retry_in = ?backoff, "camera fault: vision invalid, reopening");
            loop {
                if clock.sleep(backoff) == Wake::Halted || ctx.stop.is_requested() {
                    return;
                }
                backoff = (backoff * 2).min(s.camera_backoff_max);
                match cam.reopen(clock.now()) {
                    Ok(()) => {
                        tracing::info!("camera reopened");
                        break;
                    }
                    Err(CameraFault::EndOfInput) => return,
                    Err(CameraFault::Failed(e)) => {
                        faults.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(error = %e, retry_in = ?backoff, "camera reopen failed");
                    }
                }
            }
            ticker = Ticker::new(ctx, clock.now(), s.frame_period);
        }
    }
}

/// Runs `est` on every frame; an estimate that is not finite leaves the stage invalid, counted as
/// `nonfinite` (a `faults.nonfinite.*` name).
fn estimator_stage<T: Send + Finite + 'static>(
    ctx: &Ctx,
    est: &mut dyn FrameEstimator<T>,
    frames: Receiver<Frame>,
    out: Sender<T>,
    nonfinite: &str,
) {
    let faults = ctx.stats.counter(nonfinite);
    loop {
        if ctx.stop.is_requested() {
            return;
        }
        match frames.recv() {
            Ok(frame) => {
                let _span = tracing::debug_span!("frame", seq = frame.seq).entered();
                // A pure computation: under the virtual clock the other estimator runs meanwhile.
                let mut estimate = ctx.clock.compute(|| est.process(&frame));
                if estimate.invalidate_nonfinite() {
                    faults.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(
                        counter = nonfinite,
                        seq = frame.seq,
                        "a non-finite estimate: invalid for this frame"
                    );
                }
                if out.send(estimate).is_err() {
                    return;
                }
            }
            Err(RecvError::Timeout) => {}
            Err(RecvError::Disconnected | RecvError::Halted) => return,
        }
    }
}

/// How long the link waits for control's last command after a stop is requested.
const STOP_GRACE: Duration = Duration::from_secs(1);

/// The link stage's hold on the robot port: however the stage ends, the robot is stopped, its motors
/// disabled and the link closed. On the way out of its loop the stage does it itself and calls
/// [`PortGuard::done`]; a panic unwinding through the stage (in the port or in the stage's own code)
/// does it in `drop`, with [`RobotPort::shutdown`]: one write, bounded by the transport's write
/// timeout. A second panic in the port there is caught and reported, never an abort.
struct PortGuard<'a> {
    port: &'a mut dyn RobotPort,
    ctx: &'a Ctx,
    done: bool,
}

impl PortGuard<'_> {
    /// The stage has stopped the robot and shut the port itself.
    fn done(&mut self) {
        self.done = true;
        self.ctx.stop.confirm_robot_stopped();
    }
}

impl Drop for PortGuard<'_> {
    fn drop(&mut self) {
        if self.done {
            return;
        }
        let now = self.ctx.clock.now();
        let port = &mut *self.port;
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| port.shutdown(now))) {
            Ok(Ok(())) => tracing::error!(
                "the link stage is unwinding: robot stopped, motors disabled and link closed"
            ),
            Ok(Err(e)) => {
                tracing::error!(error = %e, "the link stage is unwinding: the final stop failed")
            }
            Err(_) => tracing::error!(
                "the link stage is unwinding: the robot port panicked again on the final stop"
            ),
        }
        self.ctx.stop.confirm_robot_stopped();
    }
}

fn link_stage(
    ctx: &Ctx,
    s: &Settings,
    port: &mut dyn RobotPort,
    commands: Receiver<VelocityCommand>,
    robot: Sender<RobotSample>,
    report: &std::sync::Mutex<LinkReport>,
) -> Result<(), StageError> {
    let mut guard = PortGuard {
        port,
        ctx,
        done: false,
    };
    let port: &mut dyn RobotPort = &mut *guard.port;
    let clock = &ctx.clock;
    let lost = ctx.stats.counter("link.lost");
    let restored = ctx.stats.counter("link.restored");
    let stale = ctx.stats.counter("link.stale_commands");
    let nonfinite_sonar = ctx.stats.counter(finite::counter::SONAR);
    let nonfinite_odometry = ctx.stats.counter(finite::counter::ODOMETRY);
    let mut events = Vec::with_capacity(16);
    let mut last: Option<VelocityCommand> = None;
    let mut health = LinkHealth::default();
    let mut down_since: Option<Time> = None;
    let mut outcome = Ok(());
    let note = |cmd: VelocityCommand, health: &LinkHealth| {
        let mut r = report.lock().unwrap_or_else(|e| e.into_inner());
        r.sent += 1;
        r.last = Some(cmd);
        r.health = *health;
    };
    let too_old = |cmd: &VelocityCommand, now: Time| {
        !cmd.is_stop() && now.saturating_since(cmd.stamp) > s.command_max_age
    };
    let mut stop_seen: Option<Time> = None;
    loop {
        let now = clock.now();
        match commands.latest() {
            Ok(Some((cmd, _))) => {
                // A command handed over late (a stalled control stage) is not sent: the watchdog below
                // sends a stop in its place.
                last = Some(cmd);
                if !too_old(&cmd, now) {
                    port.command(now, &cmd);
                    note(cmd, &health);
                }
            }
            Ok(None) => {}
            Err(_) => break,
        }
        // The watchdog: a command older than its age limit never keeps the robot moving.
        if let Some(cmd) = last
            && too_old(&cmd, now)
        {
            stale.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(age = ?now.saturating_since(cmd.stamp), "no fresh command: stopping the robot");
            let stop = VelocityCommand::stop(now);
            port.command(now, &stop);
            note(stop, &health);
            last = Some(stop);
        }
        // Control's last command is a stop and then it hangs up (the `Err` above); a control stage that
        // does not hang up within the grace period is not waited for.
        if ctx.stop.is_requested() {
            if ctx.stop.is_urgent() {
                tracing::warn!("stopping the robot now (second signal)");
                break;
            }
            let seen = *stop_seen.get_or_insert(now);
            if now.saturating_since(seen) > STOP_GRACE {
                tracing::warn!("control did not finish within the stop grace period");
                break;
            }
        }
        events.clear();
        if let Err(e) = port.poll(clock, now + s.link_poll, &mut events) {
            outcome = Err(StageError::Robot(e));
            break;
        }
        for ev in events.drain(..) {
            match ev {
                LinkEvent::Sample(mut sample) => {
                    let bad = finite::check_robot(&mut sample);
                    if bad.sonar {
                        nonfinite_sonar.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(seq = sample.seq, "a non-finite sonar posture: invalid");
                    }
                    if bad.odometry {
                        nonfinite_odometry.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(
                            seq = sample.seq,
                            omega = sample.omega_rad_s,
                            speed = sample.speed_m_s,
                            "a non-finite odometry: refused by control"
                        );
                    }
                    // Control may have gone (shutdown): the samples are simply not needed any more.
                    let _ = robot.send(sample);
                }
                LinkEvent::Connected => {
                    health.connected_at = Some(clock.now());
                }
                LinkEvent::Lost(why) => {
                    lost.fetch_add(1, Ordering::Relaxed);
                    health.losses += 1;
                    down_since.get_or_insert(clock.now());
                    tracing::warn!(reason = %why, "robot link lost; reconnecting");
                    last = None;
                }
                LinkEvent::Restored => {
                    restored.fetch_add(1, Ordering::Relaxed);
                    if let Some(t) = down_since.take() {
                        health.down += clock.now().saturating_since(t);
                    }
                    tracing::info!("robot link restored");
                }
            }
        }
        if clock.is_virtual() && clock.now() == now {
            // A port that did not wait (nothing to read) must not spin the virtual clock in place.
            if clock.sleep_until(now + s.link_poll) == Wake::Halted {
                break;
            }
        }
    }
    let now = clock.now();
    if let Some(t) = down_since {
        health.down += now.saturating_since(t);
        health.down_at_end = true;
    }
    let stop = VelocityCommand::stop(now);
    port.command(now, &stop);
    note(stop, &health);
    report.lock().unwrap_or_else(|e| e.into_inner()).health = health;
    let shut = port.shutdown(now);
    guard.done();
    tracing::info!(
        commands = report.lock().unwrap_or_else(|e| e.into_inner()).sent,
        "robot stopped, disabled and link closed"
    );
    outcome?;
    shut.map_err(StageError::Close)
}

struct ControlInputs {
    flow: Receiver<FlowSample>,
    lines: Receiver<PostureSample>,
    robot: Receiver<RobotSample>,
}

/// One control tick's telemetry row, with the tick's time (the telemetry stage adds the ground truth
/// of that time to it).
struct TickRow {
    at: Time,
    row: TelemetryRow,
}

fn control_stage(
    ctx: &Ctx,
    s: &Settings,
    controller: &mut dyn Controller,
    inputs: ControlInputs,
    commands: Sender<VelocityCommand>,
    telemetry: Sender<TickRow>,
    report: &ControlReport,
) -> Result<(), StageError> {
    let clock = &ctx.clock;
    let start = clock.now();
    let mut ticker = Ticker::new(ctx, start, s.tick);
    let mut flow: Latest<FlowSample> = Latest::new(ctx, "flow", s.max_age);
    let mut lines: Latest<PostureSample> = Latest::new(ctx, "lines", s.max_age);
    let mut robot: Latest<RobotSample> = Latest::new(ctx, "robot", s.max_age);
    let end = s.duration.map(|d| start + d);
    let nonfinite_command = ctx.stats.counter(finite::counter::COMMAND);
    let mut last_tick = start;
    while let Some(now) = ticker.wait(clock) {
        last_tick = now;
        if ctx.stop.is_requested() {
            break;
        }
        if end.is_some_and(|e| now > e) {
            ctx.stop.request(StopReason::Duration);
            break;
        }
        let _span = tracing::debug_span!("tick", n = ticker.count()).entered();
        flow.update(&inputs.flow);
        lines.update(&inputs.lines);
        while let Ok(Some(sample)) = inputs.robot.try_recv() {
            controller.on_robot(&sample);
            robot.set(sample);
        }
        let tick = ticker.count() - 1;
        let ins = TickInputs {
            now,
            tick,
            flow: flow.fresh(now).copied(),
            vision: lines.fresh(now).copied(),
            robot: robot.fresh(now).copied(),
        };
        let mut row = TelemetryRow {
            time_s: now.saturating_since(start).as_secs_f64(),
            tick,
            flow_fresh: ins.flow.is_some(),
            vision_fresh: ins.vision.is_some(),
            sonar_fresh: ins.robot.is_some(),
            ..TelemetryRow::default()
        };
        if let Some(r) = &ins.robot {
            row.omega_meas_rad_s = Some(r.omega_rad_s);
            row.speed_meas_m_s = Some(r.speed_m_s);
        }
        let cmd = match finite::finite_command(controller.tick(&ins, &mut row)) {
            Ok(cmd) => cmd,
            Err(stop) => {
                nonfinite_command.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(tick, "a non-finite command: the robot is sent a stop");
                row.omega_cmd_rad_s = Some(0.0);
                row.speed_cmd_m_s = Some(0.0);
                row.stop = true;
                stop
            }
        };
        report.ticks.fetch_add(1, Ordering::Relaxed);
        if commands.send(cmd).is_err() {
            return Err(StageError::Gone("robot link"));
        }
        if telemetry.send(TickRow { at: now, row }).is_err() {
            return Err(StageError::Gone("telemetry"));
        }
        if let Some(why) = controller.gave_up() {
            tracing::error!("control gave up: {why}");
            ctx.stop.request(StopReason::GaveUp(why));
            break;
        }
        if controller.finished() {
            ctx.stop.request(StopReason::Finished);
            break;
        }
    }
    report
        .ended_blind
        .store(controller.blind(), Ordering::Relaxed);
    // The last word to the robot is always a stop.
    let _ = commands.send(VelocityCommand::stop(last_tick.max(clock.now())));
    Ok(())
}

/// Writes every row to the sink, with the ground truth (simulation only) as it was at the row's tick:
/// the simulator's truth reaches telemetry here, never through control.
fn telemetry_stage(
    ctx: &Ctx,
    sink: &mut dyn TelemetrySink,
    rows: Receiver<TickRow>,
    truth_rx: Option<Receiver<TruthSample>>,
    max_age: Duration,
    written: &std::sync::atomic::AtomicU64,
) -> Result<(), StageError> {
    let mut truth: Latest<TruthSample> = Latest::new(ctx, "truth", max_age);
    let mut result = Ok(());
    loop {
        match rows.recv() {
            Ok(TickRow { at, mut row }) => {
                if let Some(rx) = &truth_rx {
                    truth.update(rx);
                    if let Some(t) = truth.fresh(at) {
                        row.true_lateral_m = Some(t.lateral_m);
                        row.true_heading_rad = Some(t.heading_rad);
                        row.true_along_m = Some(t.along_m);
                    }
                }
                if result.is_ok() {
                    result = sink.write(&row);
                    if result.is_ok() {
                        written.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Err(RecvError::Timeout) => {}
            Err(RecvError::Disconnected | RecvError::Halted) => break,
        }
    }
    let flushed = sink.flush();
    result?;
    Ok(flushed?)
}
