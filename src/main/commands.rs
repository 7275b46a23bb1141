//! The subcommands' bodies, each turning its parsed arguments into calls of the library and an exit
//! code.

use std::path::PathBuf;
use std::process::ExitCode;

use agvd::config::{self, Config, ControlMode};

use super::*;

/// The `[robot]` values the config leaves to the sub-model, as comments: the forced model's, or (for
/// `auto`) the P2DX's until the robot names its own at connect.
pub(crate) fn print_robot_values(robot: &agvd::p2os::RobotConfig) {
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

/// The arguments of `agvd experiment`.
pub(crate) struct ExperimentArgs<'a> {
    pub(crate) config: Option<&'a std::path::Path>,
    pub(crate) seeds: u64,
    pub(crate) out: &'a std::path::Path,
    pub(crate) sets: &'a [String],
    pub(crate) sweep: &'a [String],
    pub(crate) each: Option<&'a str>,
    pub(crate) modes: &'a [String],
    pub(crate) jobs: usize,
    pub(crate) require_targets: bool,
    pub(crate) max_rms_mm: f64,
}

/// `agvd experiment`: the paper's experiment, or a sweep of it.
pub(crate) fn experiment(a: &ExperimentArgs) -> ExitCode {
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

pub(crate) fn recording(cmd: RecordingCmd) -> ExitCode {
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

pub(crate) fn replay(
    file: &std::path::Path,
    telemetry: &std::path::Path,
    log: &LogArgs,
) -> ExitCode {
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

pub(crate) fn run(args: &RunArgs) -> ExitCode {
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

pub(crate) fn plot(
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

pub(crate) fn robot_sim(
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

pub(crate) fn identify(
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

pub(crate) fn decode(
    file: &std::path::Path,
    hex: bool,
    config: Option<&std::path::Path>,
) -> ExitCode {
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
