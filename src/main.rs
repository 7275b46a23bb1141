//! The `agvd` command line: argument parsing, logging set-up and exit codes only; everything else is in
//! the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use agvd::config::{self, Config, ControlMode};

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
struct Cli {
    #[command(flatten)]
    run: RunArgs,
    #[command(subcommand)]
    command: Option<Cmd>,
}

/// Options of a daemon run.
#[derive(Args, Debug, Clone, Default)]
struct RunArgs {
    /// The TOML config file (default: the embedded simulated mission, config/sim.toml).
    #[arg(long, short = 'c', value_name = "FILE")]
    config: Option<PathBuf>,
    /// Stop after this many seconds (overrides run.duration_s; 0 runs until SIGINT/SIGTERM).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Write per-tick telemetry CSV here (overrides telemetry.csv).
    #[arg(long, value_name = "FILE")]
    telemetry: Option<PathBuf>,
    /// Override one config value, e.g. --set control.mode=flow (repeatable; TOML values).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Seed of every random process in simulation (overrides run.seed).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Simulation only: run at real time instead of as fast as possible.
    #[arg(long)]
    realtime: bool,
    /// Write the figures (SVG) into DIR after the run (overrides telemetry.figures).
    #[arg(long, value_name = "DIR")]
    figures: Option<PathBuf>,
    /// Record the run into one MCAP file (robot bytes both ways, camera frames, telemetry, the
    /// config; ground truth in simulation), for Foxglove and for `agvd replay FILE.mcap`.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Serve a live view for Foxglove (WebSocket, foxglove.websocket.v1) on ADDR while the run goes
    /// on: the recording's channels. Off by default; without ADDR, 127.0.0.1:8765 (loopback only).
    /// No authentication: anyone who can reach ADDR sees the camera, telemetry and log.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    live: Option<String>,
    #[command(flatten)]
    log: LogArgs,
}

/// Logging options.
#[derive(Args, Debug, Clone, Default)]
struct LogArgs {
    /// Log level or filter (error, warn, info, debug, trace, or a RUST_LOG-style filter). Default:
    /// RUST_LOG if set, else info. Logs go to stderr.
    #[arg(long, value_name = "LEVEL", global = true)]
    log_level: Option<String>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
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
enum RecordingCmd {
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

/// Exit code of a bad config or bad arguments.
const EXIT_CONFIG: u8 = 2;

fn init_logging(args: &LogArgs) {
    use tracing_subscriber::EnvFilter;
    let filter = match &args.log_level {
        Some(l) => EnvFilter::try_new(l),
        None => EnvFilter::try_from_default_env().or_else(|_| EnvFilter::try_new("info")),
    };
    let filter = filter.unwrap_or_else(|e| {
        eprintln!("agvd: bad --log-level / RUST_LOG ({e}); using info");
        EnvFilter::new("info")
    });
    use tracing_subscriber::prelude::*;
    // The same events go to stderr and, while a run records, into its recording (`/agvd/log`).
    tracing_subscriber::registry()
        .with(filter)
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(log_colour(
                    std::io::IsTerminal::is_terminal(&std::io::stderr()),
                    std::env::var_os("NO_COLOR").is_some(),
                ))
                .with_target(false),
        )
        .with(agvd::telemetry::recording::log::LogLayer)
        .init();
}

/// Colour in the logs only on a terminal, and never when `NO_COLOR` is set (to anything: a log file
/// or a pipe gets plain text).
fn log_colour(stderr_is_terminal: bool, no_color_set: bool) -> bool {
    stderr_is_terminal && !no_color_set
}

/// The `[robot]` values the config leaves to the sub-model, as comments: the forced model's, or (for
/// `auto`) the P2DX's until the robot names its own at connect.
fn print_robot_values(robot: &agvd::p2os::RobotConfig) {
    let (model, how) = match robot.fixed_model() {
        Some(m) => (m, "the forced model"),
        None => (
            agvd::p2os::model::p2dx(),
            "the sub-model the robot names at connect; until then, and for a P2DX",
        ),
    };
    let p = robot.provisional();
    println!(
        "# [robot] values not set above come from {how} ({}):",
        model.name
    );
    println!(
        "#   angle_conv_factor = {}, dist_conv_factor = {}, vel_conv_factor = {}, range_conv_factor = {},",
        p.angle_conv_factor, p.dist_conv_factor, p.vel_conv_factor, p.range_conv_factor
    );
    println!(
        "#   diff_conv_factor = {}, vel2_divisor = {}, max_velocity_mm_s = {}, max_rot_velocity_deg_s = {},",
        p.diff_conv_factor, p.vel2_divisor, p.max_velocity_mm_s, p.max_rot_velocity_deg_s
    );
    println!(
        "#   robot_radius_mm = {}, robot_width_mm = {}, robot_length_mm = {}, sonar_max_range_mm = {}",
        p.robot_radius_mm, p.robot_width_mm, p.robot_length_mm, p.sonar_max_range_mm
    );
}

fn print_config_errors(errors: &[config::ConfigError]) {
    for e in errors {
        eprintln!("agvd: config error: {e}");
    }
    let n = errors.len();
    eprintln!(
        "agvd: {n} config error{}; nothing was started",
        if n == 1 { "" } else { "s" }
    );
}

fn load(path: Option<&std::path::Path>, sets: &[String]) -> Result<Config, ExitCode> {
    config::load(path, sets).map_err(|errors| {
        print_config_errors(&errors);
        ExitCode::from(EXIT_CONFIG)
    })
}

/// The arguments of `agvd experiment`.
struct ExperimentArgs<'a> {
    config: Option<&'a std::path::Path>,
    seeds: u64,
    out: &'a std::path::Path,
    sets: &'a [String],
    sweep: &'a [String],
    each: Option<&'a str>,
    modes: &'a [String],
    jobs: usize,
    require_targets: bool,
    max_rms_mm: f64,
}

/// `agvd experiment`: the paper's experiment, or a sweep of it.
fn experiment(a: &ExperimentArgs) -> ExitCode {
    use agvd::daemon::experiment as exp;
    let usage = |e: String| {
        eprintln!("agvd experiment: {e}");
        ExitCode::from(EXIT_CONFIG)
    };
    let axes: Result<Vec<_>, exp::AxisError> = a.sweep.iter().map(|s| exp::parse_axis(s)).collect();
    let axes = match axes {
        Ok(x) => x,
        Err(e) => return usage(format!("--sweep {e}")),
    };
    let each = match a.each.map(exp::parse_axis).transpose() {
        Ok(x) => x,
        Err(e) => return usage(format!("--each {e}")),
    };
    let sweeping = !axes.is_empty() || each.is_some();
    let modes: Vec<ControlMode> = if a.modes.is_empty() {
        if sweeping {
            vec![ControlMode::Fused]
        } else {
            exp::MODES.to_vec()
        }
    } else {
        let mut modes = Vec::with_capacity(a.modes.len());
        for m in a.modes {
            match exp::MODES.into_iter().find(|x| x.as_str() == m.trim()) {
                Some(mode) => modes.push(mode),
                None => {
                    let known: Vec<&str> = exp::MODES.iter().map(|x| x.as_str()).collect();
                    return usage(format!(
                        "--modes: unknown `{m}` (one of {})",
                        known.join(", ")
                    ));
                }
            }
        }
        modes
    };
    if !(a.max_rms_mm.is_finite() && a.max_rms_mm > 0.0) {
        return usage(format!("--max-rms-mm {}: must be > 0", a.max_rms_mm));
    }
    let mut points = Vec::new();
    for overrides in exp::sweep_overrides(&axes, each.as_ref()) {
        let mut sets = a.sets.to_vec();
        sets.extend(overrides.iter().cloned());
        let config = match load(a.config, &sets) {
            Ok(c) => c,
            Err(code) => {
                if !overrides.is_empty() {
                    eprintln!(
                        "agvd experiment: in the sweep point {}",
                        overrides.join(", ")
                    );
                }
                return code;
            }
        };
        points.push(exp::Point {
            label: overrides.join(", "),
            config,
        });
    }
    let seeds: Vec<u64> = (1..=a.seeds).collect();
    // SIGINT/SIGTERM stop every run under way; the experiment then exits 128 + signal, as the
    // daemon does on a signal it cannot finish on, with no table printed.
    let group = agvd::daemon::signals::RunGroup::new();
    let _signals = match agvd::daemon::signals::install_group(group.clone()) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("agvd experiment: {e}");
            return ExitCode::FAILURE;
        }
    };
    let results = match exp::run_points(&points, &modes, &seeds, a.out, a.jobs, &group) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("agvd experiment: {e}");
            return match group.signalled() {
                Some(sig) => ExitCode::from(u8::try_from(128 + sig).unwrap_or(u8::MAX)),
                None => ExitCode::FAILURE,
            };
        }
    };
    if !sweeping {
        let runs: Vec<_> = results.into_iter().map(|(_, r)| r).collect();
        print!("{}", exp::table(&runs));
        return ExitCode::SUCCESS;
    }
    let targets = exp::Targets {
        max_rms_m: a.max_rms_mm / 1000.0,
    };
    let (table, met) = exp::sweep_table(&points, &results, &modes, &targets);
    print!("{table}");
    if a.require_targets && !met {
        eprintln!("agvd experiment: a row missed its targets (see the last column)");
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}

/// Folds the run options into `--set` overrides, so they are validated with the file.
fn run_sets(args: &RunArgs) -> Vec<String> {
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

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// A command that only prints (not the daemon, not `replay`): a closed pipe on its standard output
/// (`agvd check | head`) ends it quietly by SIGPIPE, as it does `grep`, instead of the Rust runtime's
/// panic in `println!`. The daemon keeps SIGPIPE ignored, so that a write to a closed socket is an
/// error it handles.
fn default_sigpipe() {
    // SAFETY: called once at the start of `main`, before any thread exists; restores the default
    // disposition of one signal.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Some(Cmd::Check { .. } | Cmd::Inspect { .. } | Cmd::EvalVp { .. })
    ) {
        default_sigpipe();
    }
    match cli.command {
        Some(Cmd::Check { config, sets }) => {
            let cfg = match config::load(config.as_deref(), &sets) {
                Ok(c) => c,
                Err(errors) => {
                    print_config_errors(&errors);
                    return ExitCode::from(EXIT_CONFIG);
                }
            };
            let name = config.as_ref().map_or_else(
                || config::EMBEDDED_NAME.to_string(),
                |p| p.display().to_string(),
            );
            println!("# {name}: valid. The resolved configuration:");
            print!("{}", cfg.to_toml());
            print_robot_values(&cfg.robot);
            ExitCode::SUCCESS
        }
        Some(Cmd::Run(args)) => run(&args),
        Some(Cmd::Soak {
            hours,
            seed,
            config,
            sets,
            log,
        }) => {
            init_logging(&LogArgs {
                log_level: log.log_level.or_else(|| Some("error".to_string())),
            });
            let cfg = match load(config.as_deref(), &sets) {
                Ok(c) => c,
                Err(code) => return code,
            };
            match agvd::daemon::soak::soak(&cfg, hours, seed) {
                Ok(report) => {
                    print!("{report}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("agvd: soak: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Some(Cmd::RobotSim {
            listen,
            pty,
            config,
            sets,
            log,
        }) => robot_sim(listen, pty, config.as_deref(), &sets, &log),
        Some(Cmd::Decode { file, hex, config }) => decode(&file, hex, config.as_deref()),
        Some(Cmd::Identify {
            config,
            sets,
            out,
            yes,
            step_deg_s,
            cycles,
            rot_accel,
            log,
        }) => {
            init_logging(&log);
            let cfg = match load(config.as_deref(), &sets) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let params = agvd::daemon::identify::IdentifyParams {
                step_deg_s,
                cycles,
                rot_accel_deg_s2: rot_accel,
                slew_deg_s2: cfg.safety.rot_accel_deg_s2.min(cfg.safety.rot_decel_deg_s2),
                ..Default::default()
            };
            identify(&cfg, &params, out.as_deref(), yes)
        }
        Some(Cmd::EvalVp {
            dir,
            config,
            focal,
            center,
            annotate,
            sets,
        }) => {
            let cfg = match load(config.as_deref(), &sets) {
                Ok(c) => c,
                Err(code) => return code,
            };
            match agvd::vision::eval::evaluate(
                &dir,
                &cfg.vision,
                focal,
                center,
                annotate.as_deref(),
            ) {
                Ok(results) => {
                    print!("{}", agvd::vision::eval::report(&results));
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("agvd eval-vp: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Some(Cmd::Inspect {
            image,
            image2,
            config,
            focal,
            center,
            out,
            sets,
        }) => {
            let cfg = match load(config.as_deref(), &sets) {
                Ok(c) => c,
                Err(code) => return code,
            };
            match agvd::vision::inspect(
                &image,
                image2.as_deref(),
                &cfg.vision,
                cfg.sonar.corridor_width_m,
                focal,
                center,
                out.as_deref(),
            ) {
                Ok(report) => match serde_json::to_string(&report) {
                    Ok(json) => {
                        println!("{json}");
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("agvd: cannot print the report: {e}");
                        ExitCode::FAILURE
                    }
                },
                Err(e) => {
                    // An error about a file names it already.
                    match e.path() {
                        Some(_) => eprintln!("agvd: inspect: {e}"),
                        None => eprintln!("agvd: inspect {}: {e}", image.display()),
                    }
                    ExitCode::from(EXIT_CONFIG)
                }
            }
        }
        Some(Cmd::Experiment {
            config,
            seeds,
            out,
            sets,
            sweep,
            each,
            modes,
            jobs,
            require_targets,
            max_rms_mm,
            log,
        }) => {
            init_logging(&LogArgs {
                log_level: log.log_level.or_else(|| Some("warn".to_string())),
            });
            experiment(&ExperimentArgs {
                config: config.as_deref(),
                seeds,
                out: &out,
                sets: &sets,
                sweep: &sweep,
                each: each.as_deref(),
                modes: &modes,
                jobs,
                require_targets,
                max_rms_mm,
            })
        }
        Some(Cmd::Plot {
            telemetry,
            out,
            config,
            sets,
        }) => plot(&telemetry, &out, config.as_deref(), &sets),
        Some(Cmd::Replay {
            file,
            telemetry,
            log,
        }) => replay(&file, &telemetry, &log),
        Some(Cmd::Recording(cmd)) => recording(cmd),
        None => run(&cli.run),
    }
}

fn recording(cmd: RecordingCmd) -> ExitCode {
    use agvd::telemetry::recording::{self, Recording};
    match cmd {
        RecordingCmd::Recover { input, output } => match recording::recover(&input, &output) {
            Ok(r) => {
                match &r.cut {
                    Some((at, why)) => println!(
                        "{}: cut at byte {at} of {} ({why}); kept {} bytes: {} messages in {} chunks",
                        input.display(),
                        r.input_bytes,
                        r.kept_bytes,
                        r.messages,
                        r.chunks
                    ),
                    None => println!(
                        "{}: complete; copied {} messages in {} chunks",
                        input.display(),
                        r.messages,
                        r.chunks
                    ),
                }
                println!("wrote {}", output.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("agvd: cannot recover: {e}");
                ExitCode::from(EXIT_CONFIG)
            }
        },
        RecordingCmd::Telemetry { input, output } => {
            let fail = |e: &dyn std::fmt::Display| {
                eprintln!("agvd: {e}");
                ExitCode::from(EXIT_CONFIG)
            };
            let csv = match Recording::open(&input) {
                Ok(r) => r.telemetry_csv,
                Err(e) => return fail(&e),
            };
            let Some(csv) = csv else {
                return fail(&format_args!(
                    "{}: no telemetry CSV attached (the recorded run did not end normally)",
                    input.display()
                ));
            };
            match std::fs::write(&output, csv) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => fail(&format_args!("{}: {e}", output.display())),
            }
        }
    }
}

fn replay(file: &std::path::Path, telemetry: &std::path::Path, log: &LogArgs) -> ExitCode {
    init_logging(log);
    let rec = match agvd::telemetry::recording::Recording::open(file) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("agvd: cannot replay {}: {e}", file.display());
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    // Config errors name the recording and its attachment.
    let name = PathBuf::from(format!(
        "{} (attachment {})",
        file.display(),
        agvd::telemetry::recording::attachment::CONFIG
    ));
    let mut sets = vec![format!(
        "telemetry.csv={}",
        toml_string(&telemetry.display().to_string())
    )];
    // A recording whose run did not end normally (one recovered after a cut) replays up to its last
    // recorded read, not on into a silent robot.
    if rec.telemetry_csv.is_none()
        && let Some((end, _)) = rec.robot.last()
    {
        let end_s = end.as_secs_f64();
        tracing::warn!(
            "the recording has no telemetry.csv (its run did not end normally): replaying up to its \
             last recorded read, {end_s:.3} s"
        );
        sets.push(format!("run.duration_s={end_s}"));
    }
    // The recorded devices need not exist here: their rules are not checked.
    let cfg = match config::from_text_ignoring(&name, &rec.config_toml, &sets, config::MACHINE_KEYS)
    {
        Ok(c) => c,
        Err(errors) => {
            print_config_errors(&errors);
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let needs_camera = cfg.camera.source != agvd::config::CameraSourceKind::None;
    let simulated = cfg.link.kind == agvd::config::LinkKind::Sim;
    if let Err(e) = rec.check_for(needs_camera, simulated) {
        eprintln!("agvd: cannot replay {}: {e}", file.display());
        return ExitCode::from(EXIT_CONFIG);
    }
    finish(agvd::daemon::run(
        &cfg,
        agvd::daemon::Inputs::Replay(Box::new(rec)),
    ))
}

fn finish(result: Result<agvd::daemon::Summary, agvd::daemon::DaemonError>) -> ExitCode {
    match result {
        Ok(summary) => {
            print!("{summary}");
            ExitCode::from(summary.outcome().exit_code())
        }
        Err(e) => {
            eprintln!("agvd: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &RunArgs) -> ExitCode {
    init_logging(&args.log);
    let sets = run_sets(args);
    let cfg = match load(args.config.as_deref(), &sets) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let inputs = match &args.record {
        Some(dir) => agvd::daemon::Inputs::Record(dir.clone()),
        None => agvd::daemon::Inputs::Live,
    };
    if let Some(addr) = &args.live
        && addr.parse::<std::net::SocketAddr>().is_err()
    {
        eprintln!("agvd: --live {addr}: not an address (HOST:PORT, e.g. 127.0.0.1:8765)");
        return ExitCode::from(EXIT_CONFIG);
    }
    finish(agvd::daemon::run_live(&cfg, inputs, args.live.as_deref()))
}

fn plot(
    telemetry: &std::path::Path,
    out: &std::path::Path,
    config: Option<&std::path::Path>,
    sets: &[String],
) -> ExitCode {
    let cfg = match load(config, sets) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let scene = (cfg.link.kind == config::LinkKind::Sim).then_some(&cfg.world.corridor);
    match agvd::telemetry::plot::plot_with(telemetry, out, scene, &cfg.telemetry.plot) {
        Ok(files) => {
            for f in files {
                println!("{}", f.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("agvd: {e}");
            ExitCode::from(EXIT_CONFIG)
        }
    }
}

/// A `--center` that is not `CX,CY` with two finite numbers.
#[derive(Debug, thiserror::Error)]
enum CenterError {
    /// No comma.
    #[error("expected CX,CY, e.g. 320,240")]
    NoComma,
    /// A coordinate that is not a finite number (as given).
    #[error("`{0}` is not a number")]
    NotANumber(String),
}

/// Parses `CX,CY`.
fn parse_center(s: &str) -> Result<[f64; 2], CenterError> {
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

fn robot_sim(
    listen: std::net::SocketAddr,
    pty: bool,
    config: Option<&std::path::Path>,
    sets: &[String],
    log: &LogArgs,
) -> ExitCode {
    use std::sync::atomic::AtomicBool;
    use std::sync::{Arc, Mutex};
    init_logging(log);
    let cfg = match load(config, sets) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let world = match agvd::sim::world::World::new(&cfg.world, cfg.run.seed) {
        Ok(w) => agvd::sim::emulated::EmulatedCorridor::new(Arc::new(Mutex::new(w))),
        Err(e) => {
            eprintln!("agvd: {e}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            eprintln!("agvd: cannot install the signal handlers: {e}");
            return ExitCode::FAILURE;
        }
    }
    let params = cfg.world.emulator_params();
    let served = if pty {
        agvd::p2os::emulator::serve_pty(params, world, stop, |path| {
            println!("robot-sim: serial port {path}")
        })
    } else {
        println!("robot-sim: listening on tcp://{listen}");
        agvd::p2os::emulator::serve_tcp(listen, params, world, stop)
    };
    match served {
        Ok(stats) => {
            println!("robot-sim: stopped; {stats:?}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("agvd: robot-sim: {e}");
            ExitCode::FAILURE
        }
    }
}

fn identify(
    cfg: &Config,
    params: &agvd::daemon::identify::IdentifyParams,
    out: Option<&std::path::Path>,
    yes: bool,
) -> ExitCode {
    if cfg.link.kind != config::LinkKind::Sim && !yes {
        eprintln!(
            "agvd identify: this turns the robot in place, at up to {} deg/s for {:.0} s, forward speed 0; \
             make room around it and run again with --yes",
            params.step_deg_s,
            params.duration_s()
        );
        return ExitCode::from(EXIT_CONFIG);
    }
    if let Some((name, rule)) = params.problems().first() {
        eprintln!("agvd identify: {name} {rule}");
        return ExitCode::from(EXIT_CONFIG);
    }
    match agvd::daemon::identify::identify(cfg, params) {
        Ok(id) => {
            print!("{id}");
            let fragment = id.fragment();
            println!();
            print!("{fragment}");
            if let Some(path) = out
                && let Err(e) = std::fs::write(path, &fragment)
            {
                eprintln!("agvd identify: cannot write {}: {e}", path.display());
                return ExitCode::FAILURE;
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("agvd identify: {e}");
            ExitCode::FAILURE
        }
    }
}

fn decode(file: &std::path::Path, hex: bool, config: Option<&std::path::Path>) -> ExitCode {
    use std::io::Read;
    let cfg = match load(config, &[]) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let mut input = Vec::new();
    let read = if file.as_os_str() == "-" {
        std::io::stdin().read_to_end(&mut input).map(|_| ())
    } else {
        std::fs::File::open(file)
            .and_then(|mut f| f.read_to_end(&mut input))
            .map(|_| ())
    };
    if let Err(e) = read {
        eprintln!("agvd: cannot read {}: {e}", file.display());
        return ExitCode::from(EXIT_CONFIG);
    }
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    match agvd::p2os::dump::decode_dump(&input, hex, &cfg.robot.provisional(), &mut out) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("agvd: decode {}: {e}", file.display());
            ExitCode::from(EXIT_CONFIG)
        }
    }
}
