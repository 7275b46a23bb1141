//! The `agvd` command line: argument parsing, logging set-up and exit codes only; everything else is in
//! the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use agvd::config::{self, Config};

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
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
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

fn main() -> ExitCode {
    let cli = Cli::parse();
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
            ExitCode::SUCCESS
        }
        Some(Cmd::Run(args)) => run(&args),
        None => run(&cli.run),
    }
}

fn run(args: &RunArgs) -> ExitCode {
    init_logging(&args.log);
    let sets = run_sets(args);
    let cfg = match load(args.config.as_deref(), &sets) {
        Ok(c) => c,
        Err(code) => return code,
    };
    match agvd::daemon::run(&cfg) {
        Ok(summary) => {
            print!("{summary}");
            if summary.failed() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("agvd: {e}");
            ExitCode::FAILURE
        }
    }
}
