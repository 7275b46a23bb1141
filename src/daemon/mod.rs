//! The daemon: turns a validated [`Config`] into a running stage graph (the robot or the simulator,
//! the camera, the estimators, fusion and control, telemetry), handles signals, and produces the
//! end-of-run summary.

pub mod adapters;
pub mod experiment;
pub mod identify;
pub mod robot;
pub mod signals;
pub mod soak;
pub mod summary;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::Clock;
use crate::config::{CameraSourceKind, Config, LinkKind};
use crate::control::{ControlError, ControlLoop};
use crate::p2os::link::Link;
use crate::p2os::transport::{SerialTransport, TcpTransport, Transport, TransportError};
use crate::pipeline::{
    self, Camera, ExtraStage, GraphError, Parts, Settings, TelemetrySink, TruthSample,
};
use crate::runtime::chan::{Policy, Receiver, channel};
use crate::runtime::stage::{Ctx, StopSignal};
use crate::runtime::stats::Stats;
use crate::sim::faults::{FaultPlan, FaultyCamera, FaultyTransport, SonarFaults};
use crate::sim::pipe::pipe;
use crate::sim::world::{World, WorldError};
use crate::sim::{RenderSource, Renderer};
use crate::telemetry::live::{LiveError, LiveServer};
use crate::telemetry::recording::replay::{self, ReplayCamera, ReplayTransport};
use crate::telemetry::recording::report::RecordError;
use crate::telemetry::recording::tap::{self, RecordingCamera, RecordingSink, RecordingTransport};
use crate::telemetry::recording::{Recorder, Recording};
use crate::telemetry::{CsvWriter, TelemetryError};
use crate::vision::{
    CameraModel, FlowTracker, FrameSource, ImageDir, LineDetector, Undistorter, V4l2Camera,
    VideoFile, VisionError,
};

use adapters::{ControlStage, FlowStage, LinesStage, SourceCamera, UndistortCamera};
use robot::{LinkPort, SharedPose, SimRobot};
use signals::SignalError;

pub use summary::{Outcome, Summary, SummarySink, Totals};

/// Why a run could not start (a run that starts and then fails is a [`Summary`] with its stop reason).
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The signal handlers could not be installed.
    #[error(transparent)]
    Signals(#[from] SignalError),
    /// The recording (`--record`) could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The live view (`--live`) could not start.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The telemetry file could not be created.
    #[error(transparent)]
    Telemetry(#[from] TelemetryError),
    /// The simulated world refused its config.
    #[error(transparent)]
    World(#[from] WorldError),
    /// A vision component refused its section (`key`: `vision.camera`, `vision.lines`, ...).
    #[error("{key}: {source}")]
    Vision {
        /// The config section.
        key: &'static str,
        /// The component's error.
        #[source]
        source: VisionError,
    },
    /// The robot's serial port or TCP address is unusable (`key`: `link.serial_port`, ...).
    #[error("{key}: {source}")]
    Link {
        /// The config key.
        key: &'static str,
        /// The transport's error.
        #[source]
        source: TransportError,
    },
    /// Fusion and control refused their parameters.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The simulated camera needs the simulated robot (its pose).
    #[error("camera.source = \"sim\" needs link.kind = \"sim\"")]
    SimCameraWithoutSimRobot,
    /// The camera could not be opened, and `camera.allow_missing` is not set.
    #[error(
        "camera.source = {kind:?}: {source} (set camera.allow_missing = true to run on sonar alone)"
    )]
    Camera {
        /// The configured source.
        kind: CameraSourceKind,
        /// Why it did not open.
        #[source]
        source: VisionError,
    },
    /// The stage graph could not start.
    #[error(transparent)]
    Graph(#[from] GraphError),
}

/// The graph's timing from the config.
pub fn settings(cfg: &Config) -> Settings {
    let ms = Duration::from_millis;
    Settings {
        tick: ms(cfg.run.tick_ms),
        max_age: ms(cfg.run.max_estimate_age_ms),
        command_max_age: ms(cfg.run.max_estimate_age_ms),
        duration: (cfg.run.duration_s > 0.0).then(|| Duration::from_secs_f64(cfg.run.duration_s)),
        frame_period: Duration::from_secs_f64(1.0 / cfg.camera.fps),
        camera_backoff: Duration::from_secs_f64(cfg.vision.faults.reopen_initial_s),
        camera_backoff_max: Duration::from_secs_f64(cfg.vision.faults.reopen_max_s),
        ..Settings::default()
    }
}

/// The longest a connect or a write to the robot may block.
const IO_TIMEOUT: Duration = Duration::from_millis(500);

/// The simulated robot's step (the emulator and the world advance together).
const SIM_STEP: Duration = Duration::from_millis(10);

/// Where the run's inputs come from, beside the config.
pub enum Inputs {
    /// The robot or the simulator, as the config says.
    Live,
    /// Live, and recorded into this MCAP file (see [`crate::telemetry::recording`]).
    Record(PathBuf),
    /// A recording, replayed under the virtual clock.
    Replay(Box<Recording>),
}

/// Runs the daemon described by `cfg` until it stops; returns the summary.
pub fn run(cfg: &Config, inputs: Inputs) -> Result<Summary, DaemonError> {
    run_with_stats(cfg, inputs).map(|(s, _)| s)
}

/// [`run`], also returning the run's counters (every channel and named counter) for inspection.
pub fn run_with_stats(cfg: &Config, inputs: Inputs) -> Result<(Summary, Stats), DaemonError> {
    run_parts(cfg, inputs, None, None, |_| {})
}

/// [`run`] with the live view (`--live`): a Foxglove WebSocket server on `live` publishing the
/// recording's channels while the run goes on (see [`crate::telemetry::live`]).
pub fn run_live(cfg: &Config, inputs: Inputs, live: Option<&str>) -> Result<Summary, DaemonError> {
    run_parts(cfg, inputs, None, live, |_| {}).map(|(s, _)| s)
}

/// [`run`] stopped by `stop` instead of its own SIGINT/SIGTERM handlers (which it does not install):
/// one of the runs of `agvd experiment`, whose [`signals::RunGroup`] stops them all.
pub fn run_stopped_by(
    cfg: &Config,
    inputs: Inputs,
    stop: StopSignal,
) -> Result<Summary, DaemonError> {
    run_parts(cfg, inputs, Some(stop), None, |_| {}).map(|(s, _)| s)
}

/// [`run`] with the graph's parts changed by `adapt` before it starts (another controller: `agvd
/// identify`).
pub fn run_with(
    cfg: &Config,
    inputs: Inputs,
    adapt: impl FnOnce(&mut Parts),
) -> Result<Summary, DaemonError> {
    run_parts(cfg, inputs, None, None, adapt).map(|(s, _)| s)
}

/// Runs the graph; with `stop` given the run uses it and installs no signal handlers of its own.
fn run_parts(
    cfg: &Config,
    inputs: Inputs,
    stop: Option<StopSignal>,
    live: Option<&str>,
    adapt: impl FnOnce(&mut Parts),
) -> Result<(Summary, Stats), DaemonError> {
    let virtual_clock = cfg.uses_virtual_clock() || matches!(inputs, Inputs::Replay(_));
    let clock = if virtual_clock {
        Clock::virtual_clock()
    } else {
        Clock::real()
    };
    let mut ctx = Ctx::new(clock.clone());
    let _signals = match stop {
        Some(stop) => {
            ctx.stop = stop;
            None
        }
        None => Some(signals::install(ctx.stop.clone())?),
    };
    let recording = match &inputs {
        Inputs::Record(path) => Some(Recorder::create(path, &cfg.to_toml(), &clock, &ctx.stats)?),
        _ => None,
    };
    let (recorder, recorder_thread) = recording.unzip();
    let live = live
        .map(|addr| LiveServer::start(addr, &ctx.stats))
        .transpose()?;
    let recorder = match (recorder, &live) {
        (Some(rec), Some(l)) => Some(rec.with_live(l.publisher())),
        (None, Some(l)) => Some(Recorder::live_only(&clock, l.publisher())),
        (rec, None) => rec,
    };
    if let Some(rec) = &recorder {
        crate::telemetry::recording::log::attach(rec.clone());
    }
    let tick_s = cfg.run.tick_ms as f64 / 1000.0;
    let csv: Box<dyn TelemetrySink> = Box::new(CsvWriter::create(&cfg.telemetry.csv)?);
    let csv = match &recorder {
        Some(rec) => {
            // The simulator's corridor, or, on the robot, the configured width over 50 m.
            let corridor = match cfg.link.kind {
                LinkKind::Sim => (cfg.world.corridor.length_m, cfg.world.corridor.width_m),
                _ => (50.0, cfg.sonar.corridor_width_m),
            };
            Box::new(RecordingSink::new(csv, rec.clone(), Some(corridor)))
        }
        None => csv,
    };
    let (sink, totals) = SummarySink::new(csv, tick_s);
    let mut parts = assemble(cfg, &ctx, Box::new(sink), inputs, recorder)?;
    adapt(&mut parts);
    tracing::info!(
        link = ?cfg.link.kind,
        camera = ?cfg.camera.source,
        mode = cfg.control.mode.as_str(),
        clock = if clock.is_virtual() { "virtual" } else { "real" },
        "agvd starting"
    );
    let report = pipeline::run(ctx.clone(), &settings(cfg), parts)?;
    let totals = totals.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut outputs = Vec::new();
    if !cfg.telemetry.figures.as_os_str().is_empty() {
        let scene = (cfg.link.kind == LinkKind::Sim).then_some(&cfg.world.corridor);
        match crate::telemetry::plot::plot_with(
            &cfg.telemetry.csv,
            &cfg.telemetry.figures,
            scene,
            &cfg.telemetry.plot,
        ) {
            Ok(files) => outputs.extend(files.iter().map(|f| f.display().to_string())),
            Err(e) => tracing::error!(error = %e, "cannot write the figures"),
        }
    }
    crate::telemetry::recording::log::detach();
    if let Some(l) = live {
        let n = |c| ctx.stats.get(c);
        outputs.push(format!(
            "live view on ws://{} ({} viewer connections, {} messages sent, {} dropped, {} frames \
             decimated)",
            l.addr(),
            n(crate::telemetry::live::counter::CLIENTS),
            n(crate::telemetry::live::counter::SENT),
            n(crate::telemetry::live::counter::DROPPED)
                + n(crate::telemetry::live::counter::CLIENT_DROPPED),
            n(crate::telemetry::live::counter::FRAMES_DECIMATED),
        ));
        l.stop();
    }
    let recording = recorder_thread.map(|thread| {
        let csv = std::fs::read(&cfg.telemetry.csv)
            .map_err(|e| {
                tracing::error!(
                    file = %cfg.telemetry.csv.display(),
                    error = %e,
                    "cannot read the telemetry back to attach it to the recording"
                );
            })
            .ok();
        let report = thread.finish(csv);
        if !report.complete() {
            tracing::warn!("the recording is incomplete: {report}");
        }
        report
    });
    Ok((
        Summary {
            report,
            totals,
            stats: ctx.stats.report(),
            telemetry: cfg.telemetry.csv.display().to_string(),
            outputs,
            recording,
        },
        ctx.stats.clone(),
    ))
}

/// What [`simulated_robot`] returns: its stage, agvd's end of its serial line, its truth and its pose.
type SimulatedRobot = (
    ExtraStage,
    Box<dyn Transport>,
    Receiver<TruthSample>,
    SharedPose,
);

/// The run's fault plan (`[faults]`), when it injects anything.
fn fault_plan(cfg: &Config, ctx: &Ctx) -> Option<Arc<FaultPlan>> {
    if cfg.faults.is_empty() {
        return None;
    }
    let horizon = (cfg.run.duration_s > 0.0).then(|| Duration::from_secs_f64(cfg.run.duration_s));
    let plan = FaultPlan::new(&cfg.faults, cfg.run.seed, ctx.clock.now(), horizon);
    tracing::info!(windows = plan.windows().len(), "fault injection on");
    Some(Arc::new(plan))
}

/// The simulated robot: the world, the emulator stage, the client end of its serial pipe, the truth
/// channel and the pose the rendering camera reads.
fn simulated_robot(
    cfg: &Config,
    ctx: &Ctx,
    truth_log: Option<Recorder>,
    faults: Option<&Arc<FaultPlan>>,
) -> Result<SimulatedRobot, DaemonError> {
    let clock = &ctx.clock;
    let world = World::new(&cfg.world, cfg.run.seed)?;
    let start = world.truth().pose;
    let world = Arc::new(Mutex::new(world));
    let (client, robot_end) = pipe(clock, &ctx.stats, "serial", 64);
    let (truth_tx, truth_rx) =
        channel::<TruthSample>(clock, &ctx.stats, "truth", 4, Policy::LatestWins);
    let shared = SharedPose(Arc::new(Mutex::new(start)));
    let epoch = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let client: Box<dyn Transport> = match faults {
        Some(plan) if plan.has_link_faults() => Box::new(FaultyTransport::new(
            Box::new(client),
            plan.clone(),
            clock,
            &ctx.stats,
            epoch.clone(),
        )),
        _ => Box::new(client),
    };
    let sim = SimRobot {
        world,
        emulator: cfg.world.emulator_params(),
        pipe: robot_end,
        truth: truth_tx,
        truth_log,
        pose: shared.clone(),
        step: SIM_STEP,
        sonar_faults: faults
            .filter(|p| p.has_sonar_faults())
            .map(|p| SonarFaults::new(p.clone(), &ctx.stats)),
        epoch: Some(epoch),
    };
    let stage = ExtraStage {
        name: "sim-robot".to_string(),
        priority: pipeline::graph::priority::WORLD,
        body: Box::new(move |ctx: Ctx| sim.run(&ctx)),
    };
    Ok((stage, client, truth_rx, shared))
}

/// Builds every part of the graph from the config and the inputs, with `telemetry` as its sink; with
/// `record` (for [`Inputs::Record`]) the link, the camera and the simulator's truth are recorded.
pub fn assemble(
    cfg: &Config,
    ctx: &Ctx,
    telemetry: Box<dyn TelemetrySink>,
    inputs: Inputs,
    record: Option<Recorder>,
) -> Result<Parts, DaemonError> {
    let clock = &ctx.clock;
    let vision_err = |key: &'static str| move |source| DaemonError::Vision { key, source };
    let link_err = |key: &'static str| move |source| DaemonError::Link { key, source };
    let camera_model = CameraModel::new(&cfg.vision.camera).map_err(vision_err("vision.camera"))?;
    let mut extra = Vec::new();
    let mut truth = None;
    let mut pose = None;

    let faults = match inputs {
        Inputs::Replay(_) => None,
        _ => fault_plan(cfg, ctx),
    };
    let mut replay_frames = None;
    let transport: Box<dyn Transport> = match inputs {
        Inputs::Replay(rec) => {
            let rec = *rec;
            if let Some(samples) = rec.truth.filter(|t| !t.is_empty()) {
                let (tx, rx) =
                    channel::<TruthSample>(clock, &ctx.stats, "truth", 4, Policy::LatestWins);
                extra.push(ExtraStage {
                    name: "replay-truth".to_string(),
                    priority: pipeline::graph::priority::WORLD,
                    body: Box::new(move |ctx: Ctx| replay::truth_stage(&ctx, samples, tx)),
                });
                truth = Some(rx);
            }
            replay_frames = Some(rec.frames);
            Box::new(ReplayTransport::new(rec.robot, clock.clone(), &rec.path))
        }
        Inputs::Live | Inputs::Record(_) => match cfg.link.kind {
            LinkKind::Serial => Box::new(
                SerialTransport::open(
                    &cfg.link.serial_port.display().to_string(),
                    cfg.link.baud,
                    IO_TIMEOUT,
                )
                .map_err(link_err("link.serial_port"))?,
            ),
            // A simulator that is not up yet is retried with backoff until `link.connect_timeout_s`
            // (then the run fails, saying what was heard); an address that does not parse fails now.
            LinkKind::Tcp => {
                let address = &cfg.link.tcp_address;
                match TcpTransport::connect(address, IO_TIMEOUT, IO_TIMEOUT) {
                    Ok(t) => Box::new(t),
                    Err(e @ TransportError::Address { .. }) => {
                        return Err(link_err("link.tcp_address")(e));
                    }
                    Err(e) => {
                        tracing::warn!(
                            "{e}; retrying for up to {} s (link.connect_timeout_s)",
                            cfg.link.connect_timeout_s
                        );
                        Box::new(
                            TcpTransport::unconnected(address, IO_TIMEOUT, IO_TIMEOUT)
                                .map_err(link_err("link.tcp_address"))?,
                        )
                    }
                }
            }
            LinkKind::Sim => {
                let (stage, client, truth_rx, shared) =
                    simulated_robot(cfg, ctx, record.clone(), faults.as_ref())?;
                extra.push(stage);
                truth = Some(truth_rx);
                pose = Some(shared);
                client
            }
        },
    };
    let transport: Box<dyn Transport> = match &record {
        Some(rec) => Box::new(RecordingTransport::new(transport, rec.clone())),
        None => transport,
    };
    let link = Link::connect(transport, &cfg.robot, &cfg.link.timing, clock.now())
        .give_up_after(Duration::from_secs_f64(cfg.link.connect_timeout_s));
    let robot = LinkPort::new(link, &cfg.sonar)
        .with_safety(
            &cfg.safety,
            Duration::from_millis(cfg.run.max_estimate_age_ms),
        )
        .with_stats(&ctx.stats)
        .with_recorder(record.clone());

    let camera: Option<Box<dyn Camera>> = match replay_frames {
        Some(Some(frames)) if !frames.is_empty() && cfg.camera.source != CameraSourceKind::None => {
            Some(Box::new(ReplayCamera::new(
                frames,
                cfg.vision.max_image_pixels,
            )))
        }
        Some(_) => None,
        None => open_camera(cfg, &camera_model, pose)?,
    };
    let camera: Option<Box<dyn Camera>> =
        match (camera, &faults) {
            (Some(cam), Some(plan)) if plan.has_camera_faults() => Some(Box::new(
                FaultyCamera::new(cam, plan.clone(), &cfg.vision.faults, &ctx.stats),
            )),
            (cam, _) => cam,
        };
    let camera: Option<Box<dyn Camera>> = match (camera, &record) {
        (Some(cam), Some(rec)) => Some(Box::new(RecordingCamera::new(cam, rec.clone()))),
        (cam, _) => cam,
    };
    // A distorting lens: the stages see undistorted frames (a recording keeps the lens's own).
    let camera: Option<Box<dyn Camera>> = match (camera, Undistorter::new(&camera_model)) {
        (Some(cam), Some(map)) => Some(Box::new(UndistortCamera::new(cam, map))),
        (cam, _) => cam,
    };

    let lines = LineDetector::new(
        &cfg.vision.lines,
        &cfg.vision.vanishing,
        &camera_model,
        cfg.sonar.corridor_width_m,
    )
    .map_err(vision_err("vision.lines"))?;
    let flow =
        FlowTracker::new(&cfg.vision.flow, &camera_model).map_err(vision_err("vision.flow"))?;
    let ctl = ControlLoop::new(&cfg.controllers, &cfg.fusion)?;
    Ok(Parts {
        camera,
        flow: Box::new(FlowStage::new(flow, &cfg.vision.camera)),
        lines: Box::new(match &record {
            Some(rec) => LinesStage::new(lines).with_observer(tap::annotations_observer(
                rec.clone(),
                (
                    cfg.vision.camera.principal_x_px,
                    cfg.vision.camera.principal_y_px,
                ),
            )),
            None => LinesStage::new(lines),
        }),
        robot: Box::new(robot),
        controller: Box::new(
            ControlStage::new(ctl, cfg.control.mode, cfg.control.forward_speed_m_s)
                .with_blind_stop(cfg.safety.blind_stop)
                .with_recovery(&cfg.safety.recovery)
                .with_stats(&ctx.stats),
        ),
        telemetry,
        truth,
        extra,
    })
}

/// Opens the configured camera. A camera missing at start is an error, unless `camera.allow_missing`
/// is set: then agvd runs on sonar alone and says so.
fn open_camera(
    cfg: &Config,
    model: &CameraModel,
    pose: Option<SharedPose>,
) -> Result<Option<Box<dyn Camera>>, DaemonError> {
    let (w, h) = model.image_size();
    let c = &cfg.camera;
    let faults = &cfg.vision.faults;
    let opened: Result<Box<dyn FrameSource>, VisionError> = match c.source {
        CameraSourceKind::None => return Ok(None),
        CameraSourceKind::Sim => {
            let pose = pose.ok_or(DaemonError::SimCameraWithoutSimRobot)?;
            let renderer =
                Renderer::new(&cfg.world.corridor, &cfg.world.camera(&cfg.vision.camera))
                    .and_then(|r| r.with_vibration(&cfg.world.vibration))
                    .map_err(|source| DaemonError::Vision {
                        key: "world.corridor",
                        source,
                    })?
                    .with_threads(cfg.world.render_threads as usize);
            Ok(Box::new(RenderSource::new(
                renderer,
                Box::new(move |_| pose.get()),
            )))
        }
        CameraSourceKind::V4l2 => {
            V4l2Camera::open(&c.device, w, h, c.fps, faults).map(|s| Box::new(s) as _)
        }
        CameraSourceKind::Video => VideoFile::open(&c.path, w, h).map(|s| Box::new(s) as _),
        CameraSourceKind::Images => ImageDir::open(&c.path, w, h)
            .map(|s| Box::new(s.with_max_image_pixels(cfg.vision.max_image_pixels)) as _),
    };
    match opened {
        Ok(src) => {
            tracing::info!(camera = %src.describe(), "camera open");
            Ok(Some(Box::new(SourceCamera(src))))
        }
        Err(e) if c.allow_missing => {
            tracing::warn!(error = %e, "no camera (camera.allow_missing = true): running on sonar alone");
            Ok(None)
        }
        Err(source) => Err(DaemonError::Camera {
            kind: c.source,
            source,
        }),
    }
}
