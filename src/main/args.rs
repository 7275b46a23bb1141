//! The command line's arguments: the options of a run, the subcommands and their options (clap), and
//! how the run options fold into `--set` overrides.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// agvd: drives a Pioneer 2-DX along a corridor centreline by fusing sonar, perspective lines and
/// optical flow ("Stable AGV corridor navigation based on data and control signal fusion").
///
/// With no subcommand, runs the daemon. Without --config it runs the embedded default, the simulated
/// corridor mission (config/sim.toml).
#[derive(Parser, Debug)]
#[command(
    name = "agvd",
    version,
    about,
    long_about,
    args_conflicts_with_subcommands = true
)]
pub(crate) struct Cli {
    #[command(flatten)]
    pub(crate) run: RunArgs,
    #[command(subcommand)]
    pub(crate) command: Option<Cmd>,
}

/// Options of a daemon run.
#[derive(Args, Debug, Clone, Default)]
pub(crate) struct RunArgs {
    /// The TOML config file (default: the embedded simulated mission, config/sim.toml).
    #[arg(long, short = 'c', value_name = "FILE")]
    pub(crate) config: Option<PathBuf>,
    /// Stop after this many seconds (overrides run.duration_s; 0 runs until SIGINT/SIGTERM).
    #[arg(long, value_name = "SECONDS")]
    pub(crate) duration: Option<f64>,
    /// Write per-tick telemetry CSV here (overrides telemetry.csv).
    #[arg(long, value_name = "FILE")]
    pub(crate) telemetry: Option<PathBuf>,
    /// Override one config value, e.g. --set control.mode=flow (repeatable; TOML values).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub(crate) sets: Vec<String>,
    /// Seed of every random process in simulation (overrides run.seed).
    #[arg(long, value_name = "N")]
    pub(crate) seed: Option<u64>,
    /// Simulation only: run at real time instead of as fast as possible.
    #[arg(long)]
    pub(crate) realtime: bool,
    /// Write the figures (SVG) into DIR after the run (overrides telemetry.figures).
    #[arg(long, value_name = "DIR")]
    pub(crate) figures: Option<PathBuf>,
    /// Record the run into one MCAP file (robot bytes both ways, camera frames, telemetry, the
    /// config; ground truth in simulation), for Foxglove and for `agvd replay FILE.mcap`.
    #[arg(long, value_name = "FILE.mcap")]
    pub(crate) record: Option<PathBuf>,
    /// Serve a live view for Foxglove (WebSocket, foxglove.websocket.v1) on ADDR while the run goes
    /// on: the recording's channels. Off by default; without ADDR, 127.0.0.1:8765 (loopback only).
    /// No authentication: anyone who can reach ADDR sees the camera, telemetry and log.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub(crate) live: Option<String>,
    #[command(flatten)]
    pub(crate) log: LogArgs,
}

/// Logging options.
#[derive(Args, Debug, Clone, Default)]
pub(crate) struct LogArgs {
    /// Log level or filter (error, warn, info, debug, trace, or a RUST_LOG-style filter). Default:
    /// RUST_LOG if set, else info. Logs go to stderr.
    #[arg(long, value_name = "LEVEL", global = true)]
    pub(crate) log_level: Option<String>,
}

#[derive(Subcommand, Debug)]
pub(crate) enum Cmd {
    /// Run the daemon (the same as giving no subcommand).
    Run(RunArgs),
    /// Validate a config and print it resolved (every default filled in). Exit 0 if valid, 2 if not.
    Check {
        /// The TOML config file (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Draw the paper-style figures (trajectory, variances, states, control actions) of a telemetry CSV
    /// as SVG files.
    Plot {
        /// The telemetry CSV.
        telemetry: PathBuf,
        /// The output directory.
        #[arg(long, value_name = "DIR", default_value = "agvd-figures")]
        out: PathBuf,
        /// The run's config, for the corridor's walls and doors (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Run the paper's experiment: every controller set (fused, flow, posture, sonar-posture) over
    /// several seeds in the configured corridor; print a Markdown table of the lateral errors.
    Experiment {
        /// The scenario (default: the embedded config/sim.toml; the paper's is config/paper-experiment.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Seeds 1..=N (N ≥ 1).
        #[arg(long, value_name = "N", default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
        seeds: u64,
        /// Where the runs' telemetry goes.
        #[arg(long, value_name = "DIR", default_value = "experiment")]
        out: PathBuf,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Sweep one config key: a row per value, each applied to the base config on its own
        /// (repeatable: one key after the other). Values may not contain commas.
        #[arg(long, value_name = "KEY=V1,V2,...")]
        sweep: Vec<String>,
        /// Run every sweep row once per value of this key too (e.g. controllers.inner=robust,paper).
        #[arg(long, value_name = "KEY=V1,V2,...")]
        each: Option<String>,
        /// The controller sets to run, comma-separated (default: all four; with --sweep, fused).
        #[arg(long, value_name = "MODES", value_delimiter = ',')]
        modes: Vec<String>,
        /// Runs at a time (each run is deterministic whatever the number).
        #[arg(long, value_name = "N", default_value_t = 1)]
        jobs: usize,
        /// With --sweep: exit 1 unless every row meets its targets (no collision, no run ending
        /// blind, every run's RMS |x̃| after 10 m at most --max-rms-mm).
        #[arg(long)]
        require_targets: bool,
        /// The RMS target of --require-targets, mm.
        #[arg(long, value_name = "MM", default_value_t = 20.0)]
        max_rms_mm: f64,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Identify the robot's rotational dynamics (k, a, b of eq. 2) by rate steps in place, as the paper
    /// did: prints them with 95 % confidence intervals and writes a [controllers.dynamics] fragment. It
    /// turns the robot: on a real robot or a TCP simulator it needs --yes.
    Identify {
        /// The config whose [link] and [robot] sections apply (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Write the [controllers.dynamics] fragment here (default: only print it).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Confirm that the robot may turn in place (up to --step-deg-s, for about 30 s).
        #[arg(long)]
        yes: bool,
        /// Step size, deg/s, in [2, 45].
        #[arg(long, value_name = "DEG_S", default_value_t = 20.0)]
        step_deg_s: f64,
        /// Up-and-down step cycles, in [1, 10] (10 s each).
        #[arg(long, value_name = "N", default_value_t = 3)]
        cycles: u32,
        /// The robot's rotational acceleration (its firmware's RotAccel; the CONFIG packet logged at
        /// connect gives it), deg/s².
        #[arg(long, value_name = "DEG_S2", default_value_t = 100.0)]
        rot_accel: f64,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Run the perspective-line stage on one image (and the flow stage between two): print one JSON
    /// object and write an annotated PNG. How to check a camera on the robot.
    Inspect {
        /// The image.
        image: PathBuf,
        /// A second image, one frame later: the flow between the two.
        image2: Option<PathBuf>,
        /// The config whose [vision] section applies (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Focal length in pixels, overriding the config's α·λ (a photo from another camera).
        #[arg(long, value_name = "PX")]
        focal: Option<f64>,
        /// Principal point in pixels, overriding the config's.
        #[arg(long, value_name = "CX,CY", value_parser = parse_center)]
        center: Option<[f64; 2]>,
        /// Write the annotated image here (lines, vanishing point, flow windows and vectors).
        #[arg(long, value_name = "PNG")]
        out: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// The line stage's vanishing point against photographs with ground truth (DIR/ground-truth.toml,
    /// the York Urban development set's format): per photo, and recall, median and p90 error, and the
    /// valid estimates more than 20 px off. Exit 0 whatever the numbers (they are the output).
    EvalVp {
        /// The directory of photographs and its ground-truth.toml.
        dir: PathBuf,
        /// The config whose [vision] section applies (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Focal length in pixels (default: the truth file's [camera]).
        #[arg(long, value_name = "PX")]
        focal: Option<f64>,
        /// Principal point in pixels (default: the truth file's [camera]).
        #[arg(long, value_name = "CX,CY", value_parser = parse_center)]
        center: Option<[f64; 2]>,
        /// Write each photo annotated (segments, inliers, estimate, truth) into this directory.
        #[arg(long, value_name = "DIR")]
        annotate: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Serve the simulated Pioneer 2-DX (the P2OS robot emulator in the configured corridor) to any P2OS
    /// client: over TCP, as MobileSim and AMRISim do, or on a pseudo-terminal for serial clients.
    RobotSim {
        /// Address to listen on. Loopback by default; another address only when asked.
        #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8101")]
        listen: std::net::SocketAddr,
        /// Serve on a new pseudo-terminal instead of TCP (its path is printed).
        #[arg(long)]
        pty: bool,
        /// The config whose [world] and [robot] sections apply (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Decode a raw byte capture (a file, or - for stdin) into one line per P2OS packet, with checksum
    /// status and a summary of drops.
    Decode {
        /// The capture.
        file: PathBuf,
        /// The input is a hex dump, not raw bytes.
        #[arg(long)]
        hex: bool,
        /// The config whose [robot] conversion factors apply (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Soak test: the simulated mission lap after lap for HOURS of robot time under the virtual clock,
    /// with random faults injected (seeded); reports memory, queue depths, drops and their causes.
    Soak {
        /// Robot time to simulate, hours.
        #[arg(long, value_name = "HOURS", default_value_t = 2.0)]
        hours: f64,
        /// Seed of the injected faults and the noise.
        #[arg(long, value_name = "N", default_value_t = 1)]
        seed: u64,
        /// The scenario (default: the embedded config/sim.toml).
        #[arg(long, short = 'c', value_name = "FILE")]
        config: Option<PathBuf>,
        /// Override one config value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Feed a recording (`--record FILE.mcap`) back through the same pipeline under the virtual
    /// clock. A simulated recording reproduces its telemetry byte for byte (compare with the
    /// recording's own: `agvd recording telemetry FILE.mcap OUT.csv`).
    Replay {
        /// The recording (MCAP).
        file: PathBuf,
        /// Write the replay's telemetry here (default: replay-telemetry.csv).
        #[arg(long, value_name = "FILE", default_value = "replay-telemetry.csv")]
        telemetry: PathBuf,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Work on a recording file.
    #[command(subcommand)]
    Recording(RecordingCmd),
}

/// `agvd recording …`.
#[derive(Subcommand, Debug)]
pub(crate) enum RecordingCmd {
    /// Copy every intact record of a cut recording (a run killed while recording) into a new,
    /// complete MCAP file: everything up to the last complete chunk.
    Recover {
        /// The cut recording.
        input: PathBuf,
        /// The recovered file to write.
        output: PathBuf,
    },
    /// Write the telemetry CSV a recording carries (attached at the end of the run) to OUT.
    Telemetry {
        /// The recording.
        input: PathBuf,
        /// The CSV file to write.
        output: PathBuf,
    },
}

/// Folds the run options into `--set` overrides, so they are validated with the file.
pub(crate) fn run_sets(args: &RunArgs) -> Vec<String> {
    let mut sets = args.sets.clone();
    if let Some(d) = args.duration {
        sets.push(format!("run.duration_s={d:?}"));
    }
    if let Some(s) = args.seed {
        sets.push(format!("run.seed={s}"));
    }
    if args.realtime {
        sets.push("run.realtime=true".to_string());
    }
    if let Some(f) = &args.figures {
        sets.push(format!(
            "telemetry.figures={}",
            toml_string(&f.display().to_string())
        ));
    }
    if let Some(t) = &args.telemetry {
        sets.push(format!(
            "telemetry.csv={}",
            toml_string(&t.display().to_string())
        ));
    }
    sets
}

pub(crate) fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// A `--center` that is not `CX,CY` with two finite numbers.
#[derive(Debug, thiserror::Error)]
pub(crate) enum CenterError {
    /// No comma.
    #[error("expected CX,CY, e.g. 320,240")]
    NoComma,
    /// A coordinate that is not a finite number (as given).
    #[error("`{0}` is not a number")]
    NotANumber(String),
}

/// Parses `CX,CY`.
pub(crate) fn parse_center(s: &str) -> Result<[f64; 2], CenterError> {
    let (x, y) = s.split_once(',').ok_or(CenterError::NoComma)?;
    let p = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| CenterError::NotANumber(v.to_string()))
    };
    Ok([p(x)?, p(y)?])
}
