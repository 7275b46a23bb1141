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

mod control;
mod link;
mod sensing;

use control::{control_stage, telemetry_stage};
use link::link_stage;
use sensing::{camera_stage, estimator_stage};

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
