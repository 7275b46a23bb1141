//! The `agvd` command line: argument parsing, logging set-up and exit codes only; everything else is in
//! the library. The arguments are in `main/args.rs`, the subcommands' bodies in `main/commands.rs`;
//! here, `main`'s dispatch, the logging and the exit codes.

use std::process::ExitCode;

use clap::Parser;

use agvd::config::{self, Config};

#[path = "main/args.rs"]
mod args;
#[path = "main/commands.rs"]
mod commands;

use args::*;
use commands::*;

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
