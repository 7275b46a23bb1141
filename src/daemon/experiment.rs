//! The paper's experiment as a scenario suite: one corridor, the four controller sets (fused, flow
//! only, posture only, sonar-only posture), several seeds; per run the lateral error while moving, over
//! the run and per half of the corridor (textured, then plain), the time stopped, the distance covered,
//! any collision and whether the run ended blind or gave up.
//!
//! A sweep ([`Point`]) runs the same suite on variants of one config, each `KEY=VALUE` override
//! applied to the base on its own (`agvd experiment --sweep world.plant.static_gain=0.45,1,1.5`), and
//! checks each row against [`Targets`].
//!
//! The runs of one experiment share a [`RunGroup`]: a SIGINT or SIGTERM stops the runs under way at
//! once (their partial telemetry is removed), no new run starts, and [`run_points`] reports the
//! interruption instead of results.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::check::Violation;
use crate::config::{Config, ControlMode};
use crate::runtime::stage::StopReason;
use crate::telemetry::PlotError;
use crate::telemetry::plot::TelemetryTable;

use super::signals::RunGroup;
use super::{DaemonError, Inputs, run_stopped_by};

/// Why an experiment (or one of its runs) produced no result.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A run's config (the base with its mode and seed) does not validate.
    #[error("experiment config: {0:?}")]
    Config(Vec<Violation>),
    /// A run could not start.
    #[error(transparent)]
    Run(#[from] DaemonError),
    /// A signal cut a run short.
    #[error("{} seed {seed} interrupted by signal {signal}", mode.as_str())]
    Interrupted {
        /// The run's controller set.
        mode: ControlMode,
        /// Its seed.
        seed: u64,
        /// The signal.
        signal: i32,
    },
    /// The interrupted run's partial telemetry could not be removed.
    #[error("removing the interrupted run's telemetry {}: {source}", path.display())]
    RemoveTelemetry {
        /// The telemetry file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A run's telemetry could not be read back.
    #[error(transparent)]
    Telemetry(#[from] PlotError),
    /// A run's telemetry lacks a column the results need.
    #[error("telemetry lacks {0}")]
    MissingColumn(&'static str),
    /// An output directory could not be created.
    #[error("{}: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A run of a sweep point failed; the point's overrides.
    #[error("{label}: {source}")]
    Point {
        /// The point's overrides, `KEY=VALUE, ...`.
        label: String,
        /// The run's error.
        #[source]
        source: Box<ExperimentError>,
    },
    /// A worker thread panicked.
    #[error("a run panicked")]
    Panicked,
    /// A signal stopped the experiment.
    #[error(
        "interrupted by signal {signal}: {done} of {total} runs completed (the interrupted runs' \
         telemetry removed); no results"
    )]
    Stopped {
        /// The signal.
        signal: i32,
        /// Runs completed.
        done: usize,
        /// Runs there were to run.
        total: usize,
    },
    /// A run's result is missing (its worker ended early).
    #[error("a run did not complete")]
    Incomplete,
}

/// A malformed `--sweep` or `--each` argument (as given).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AxisError {
    /// No `=` in it.
    #[error("`{0}`: expected KEY=V1,V2,...")]
    NoEquals(String),
    /// An empty key or value.
    #[error("`{0}`: expected KEY=V1,V2,... with no empty key or value")]
    Empty(String),
}

/// The controller sets the paper compares.
pub const MODES: [ControlMode; 4] = [
    ControlMode::Fused,
    ControlMode::Flow,
    ControlMode::Posture,
    ControlMode::SonarPosture,
];

/// Distance driven before the error counts (the start is 0.3 m off: convergence), m.
pub const CONVERGENCE_M: f64 = 10.0;

/// A tick counts toward the error statistics only while the robot moves at least this fast (a tenth of
/// the paper's 0.2 m/s), m/s: a robot standing still is reported by its time stopped instead.
pub const MOVING_M_S: f64 = 0.02;

/// What one run gave.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// The controller set.
    pub mode: ControlMode,
    /// The seed.
    pub seed: u64,
    /// The robot hit a wall.
    pub collided: bool,
    /// Distance covered along the corridor, m.
    pub covered_m: f64,
    /// RMS |x̃| after the first [`CONVERGENCE_M`], while moving ([`MOVING_M_S`]), m.
    pub rms_m: f64,
    /// Max |x̃| after the first [`CONVERGENCE_M`], while moving, m.
    pub max_m: f64,
    /// RMS |x̃| over the first half of the corridor after convergence, m (`None`: not reached).
    pub rms_first_half_m: Option<f64>,
    /// RMS |x̃| over the second half, m (`None`: not reached).
    pub rms_second_half_m: Option<f64>,
    /// Max |x̃| over the second half, m.
    pub max_second_half_m: Option<f64>,
    /// Time control requested a stop, s.
    pub stopped_s: f64,
    /// The flow controller's mean weight in the stage 2 fusion, over the ticks the errors count on
    /// (`None`: the flow controller was never fused).
    pub flow_weight: Option<f64>,
    /// The run ended with no sensing source valid.
    pub ended_blind: bool,
    /// Control gave up (blind for longer than `safety.recovery.give_up_s`).
    pub gave_up: bool,
}

fn rms(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

fn max_abs(v: &[f64]) -> Option<f64> {
    v.iter().map(|x| x.abs()).reduce(f64::max)
}

/// Runs `base` in `mode` with `seed`, writing its telemetry under `work`, as a member of `group`. A
/// run that a signal cut short is an error, and its telemetry file (partial) is removed.
pub fn run_one(
    base: &Config,
    mode: ControlMode,
    seed: u64,
    work: &Path,
    group: &RunGroup,
) -> Result<RunResult, ExperimentError> {
    let mut cfg = base.clone();
    cfg.control.mode = mode;
    cfg.run.seed = seed;
    cfg.world.corridor.seed = seed;
    cfg.run.realtime = false;
    cfg.telemetry.figures = PathBuf::new();
    cfg.telemetry.csv = work.join(format!("{}-seed{seed}.csv", mode.as_str()));
    cfg.validate().map_err(ExperimentError::Config)?;
    let member = group.enter();
    let summary = run_stopped_by(&cfg, Inputs::Live, member.stop())?;
    drop(member);
    if let Some(StopReason::Signal(sig)) = summary.report.reason {
        std::fs::remove_file(&cfg.telemetry.csv).map_err(|source| {
            ExperimentError::RemoveTelemetry {
                path: cfg.telemetry.csv.clone(),
                source,
            }
        })?;
        return Err(ExperimentError::Interrupted {
            mode,
            seed,
            signal: sig,
        });
    }
    let table = TelemetryTable::read(&cfg.telemetry.csv)?;
    let col = |n: &'static str| -> Result<Vec<Option<f64>>, ExperimentError> {
        table.column(n)?.ok_or(ExperimentError::MissingColumn(n))
    };
    let (lat, along, stop, speed, weight) = (
        col("true_lateral_m")?,
        col("true_along_m")?,
        col("stop")?,
        col("speed_meas_m_s")?,
        col("weight_flow")?,
    );
    let start = along.iter().flatten().next().copied().unwrap_or(0.0);
    let half = cfg.world.corridor.length_m / 2.0;
    let (mut all, mut first, mut second) = (Vec::new(), Vec::new(), Vec::new());
    let mut covered: f64 = 0.0;
    let mut weights = Vec::new();
    for (((x, y), v), w) in lat.iter().zip(&along).zip(&speed).zip(&weight) {
        let (Some(x), Some(y)) = (x, y) else { continue };
        covered = covered.max(y - start);
        // Errors count while the robot drives: standing still is reported as time stopped.
        if y - start < CONVERGENCE_M || v.is_none_or(|v| v.abs() < MOVING_M_S) {
            continue;
        }
        all.push(*x);
        if let Some(w) = w.filter(|w| w.is_finite()) {
            weights.push(w);
        }
        if *y < half {
            first.push(*x)
        } else {
            second.push(*x)
        }
    }
    let tick_s = cfg.run.tick_ms as f64 / 1000.0;
    Ok(RunResult {
        mode,
        seed,
        collided: crate::sim::world::is_collision(summary.report.reason.as_ref()),
        covered_m: covered,
        rms_m: rms(&all).unwrap_or(f64::NAN),
        max_m: max_abs(&all).unwrap_or(f64::NAN),
        rms_first_half_m: rms(&first),
        rms_second_half_m: rms(&second),
        max_second_half_m: max_abs(&second),
        stopped_s: stop.iter().flatten().filter(|s| **s > 0.5).count() as f64 * tick_s,
        flow_weight: (!weights.is_empty())
            .then(|| weights.iter().sum::<f64>() / weights.len() as f64),
        ended_blind: summary.report.ended_blind,
        gave_up: matches!(summary.report.reason, Some(StopReason::GaveUp(_))),
    })
}

/// Runs every mode over `seeds`, as members of `group`.
pub fn run_all(
    base: &Config,
    seeds: &[u64],
    work: &Path,
    group: &RunGroup,
) -> Result<Vec<RunResult>, ExperimentError> {
    let points = [Point {
        label: String::new(),
        config: base.clone(),
    }];
    Ok(run_points(&points, &MODES, seeds, work, 1, group)?
        .into_iter()
        .map(|(_, r)| r)
        .collect())
}

/// One variant of the config in a sweep.
#[derive(Debug, Clone)]
pub struct Point {
    /// The overrides that make it, as given (`KEY=VALUE, KEY=VALUE`); empty for the base.
    pub label: String,
    /// The config with them applied.
    pub config: Config,
}

/// Parses a `--sweep`/`--each` argument, `KEY=V1,V2,...`, into its key and values (a value cannot hold a
/// comma).
pub fn parse_axis(arg: &str) -> Result<(String, Vec<String>), AxisError> {
    let (key, values) = arg
        .split_once('=')
        .ok_or_else(|| AxisError::NoEquals(arg.to_string()))?;
    let key = key.trim();
    let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
    if key.is_empty() || values.iter().any(String::is_empty) {
        return Err(AxisError::Empty(arg.to_string()));
    }
    Ok((key.to_string(), values))
}

/// The `--set` overrides of every point of a sweep, each with its label: the base first, then each
/// value of each `sweep` axis on its own; every one of them crossed with every value of `each` (when
/// given).
pub fn sweep_overrides(
    sweep: &[(String, Vec<String>)],
    each: Option<&(String, Vec<String>)>,
) -> Vec<Vec<String>> {
    let mut rows: Vec<Vec<String>> = vec![Vec::new()];
    for (key, values) in sweep {
        rows.extend(values.iter().map(|v| vec![format!("{key}={v}")]));
    }
    match each {
        None => rows,
        Some((key, values)) => rows
            .into_iter()
            .flat_map(|r| {
                values.iter().map(move |v| {
                    let mut r = r.clone();
                    r.push(format!("{key}={v}"));
                    r
                })
            })
            .collect(),
    }
}

/// Runs every point in every mode over `seeds`, on up to `jobs` threads; returns each run with the index
/// of its point, in point, mode, seed order. Runs whose config is identical to an earlier one (a sweep
/// value equal to the base's) are not run again: their result is shared. The telemetry of point `i`
/// goes to `work/point-i/`. Every run is a member of `group`: once it is signalled, the runs under way
/// stop, none starts, and the result is an error saying how many runs had completed.
pub fn run_points(
    points: &[Point],
    modes: &[ControlMode],
    seeds: &[u64],
    work: &Path,
    jobs: usize,
    group: &RunGroup,
) -> Result<Vec<(usize, RunResult)>, ExperimentError> {
    // Every (point, mode, seed); the first of each identical config is run, the rest point at it.
    let mut tasks: Vec<(usize, ControlMode, u64)> = Vec::new();
    let mut same_as: Vec<usize> = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        let key = p.config.to_toml();
        for &mode in modes {
            for &seed in seeds {
                let id = format!("{key}\n{}\n{seed}", mode.as_str());
                let t = *seen.entry(id).or_insert(tasks.len());
                same_as.push(t);
                tasks.push((i, mode, seed));
            }
        }
    }
    let unique: Vec<usize> = (0..tasks.len()).filter(|&t| same_as[t] == t).collect();
    for i in 0..points.len() {
        let dir = point_dir(work, points.len(), i);
        std::fs::create_dir_all(&dir)
            .map_err(|source| ExperimentError::CreateDir { path: dir, source })?;
    }
    let results: Mutex<Vec<Option<Result<RunResult, ExperimentError>>>> =
        Mutex::new((0..tasks.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let worker = || {
        loop {
            if group.signalled().is_some() {
                break;
            }
            let n = next.fetch_add(1, Ordering::Relaxed);
            let Some(&t) = unique.get(n) else { break };
            let (i, mode, seed) = tasks[t];
            let r = run_one(
                &points[i].config,
                mode,
                seed,
                &point_dir(work, points.len(), i),
                group,
            )
            .map_err(|e| match points[i].label.as_str() {
                "" => e,
                l => ExperimentError::Point {
                    label: l.to_string(),
                    source: Box::new(e),
                },
            });
            let failed = r.is_err();
            if let Ok(mut slots) = results.lock() {
                slots[t] = Some(r);
            }
            if failed {
                // Let the other workers finish their run, and start no new one.
                next.store(unique.len(), Ordering::Relaxed);
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 1..jobs.clamp(1, unique.len().max(1)) {
            s.spawn(worker);
        }
        worker();
    });
    let mut slots = results
        .into_inner()
        .map_err(|_| ExperimentError::Panicked)?;
    if let Some(sig) = group.signalled() {
        let done = slots.iter().filter(|r| matches!(r, Some(Ok(_)))).count();
        return Err(ExperimentError::Stopped {
            signal: sig,
            done,
            total: unique.len(),
        });
    }
    let mut out = Vec::with_capacity(tasks.len());
    for (t, &(i, _, _)) in tasks.iter().enumerate() {
        let slot = &mut slots[same_as[t]];
        match slot.take() {
            Some(Ok(r)) => {
                out.push((i, r.clone()));
                *slot = Some(Ok(r));
            }
            Some(Err(e)) => return Err(e),
            None => return Err(ExperimentError::Incomplete),
        }
    }
    Ok(out)
}

fn point_dir(work: &Path, points: usize, i: usize) -> PathBuf {
    if points == 1 {
        work.to_path_buf()
    } else {
        work.join(format!("point-{i}"))
    }
}

/// What every row of a sweep must meet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Largest RMS |x̃| after 10 m, while moving, of any run of the row, m.
    pub max_rms_m: f64,
}

impl Targets {
    /// Why the runs `rs` miss the targets (empty: they meet them): any collision, any run that ended
    /// blind or gave up, any run's RMS above the bound (or not measured: the robot never drove 10 m).
    pub fn misses(&self, rs: &[&RunResult]) -> Vec<String> {
        let mut why = Vec::new();
        let count = |f: &dyn Fn(&RunResult) -> bool| rs.iter().filter(|r| f(r)).count();
        let collided = count(&|r| r.collided);
        if collided > 0 {
            why.push(format!("{collided} collided"));
        }
        let blind = count(&|r| r.ended_blind || r.gave_up);
        if blind > 0 {
            why.push(format!("{blind} ended blind"));
        }
        let over = count(&|r| r.rms_m.is_nan() || r.rms_m > self.max_rms_m);
        if over > 0 {
            let bound = format!("{:.2}", 1000.0 * self.max_rms_m);
            let bound = bound.trim_end_matches('0').trim_end_matches('.');
            why.push(format!("{over} with RMS over {bound} mm"));
        }
        why
    }
}

fn mm(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or("–".to_string(), |x| format!("{:.1}", 1000.0 * x))
}

fn mean_of(rs: &[&RunResult], f: &dyn Fn(&RunResult) -> Option<f64>) -> Option<f64> {
    let v: Vec<f64> = rs
        .iter()
        .filter_map(|r| f(r))
        .filter(|x| x.is_finite())
        .collect();
    (!rs.is_empty() && v.len() == rs.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn worst_of(rs: &[&RunResult], f: &dyn Fn(&RunResult) -> Option<f64>) -> Option<f64> {
    if rs.iter().any(|r| f(r).is_none_or(f64::is_nan)) {
        return None;
    }
    rs.iter().filter_map(|r| f(r)).reduce(f64::max)
}

/// The sweep as a Markdown table: a row per point and mode, the runs' mean RMS and the worst, and
/// whether the row meets `targets`. The second value is false when any row misses them.
pub fn sweep_table(
    points: &[Point],
    results: &[(usize, RunResult)],
    modes: &[ControlMode],
    targets: &Targets,
) -> (String, bool) {
    let mut s = String::new();
    let mut all_met = true;
    let _ = writeln!(
        s,
        "| overrides | controllers | runs | collisions | ended blind | covered (m) | RMS \\|x̃\\| moving, after 10 m (mm) | worst run's RMS (mm) | max \\|x̃\\| (mm) | stopped (s) | flow weight | targets |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (i, p) in points.iter().enumerate() {
        for &mode in modes {
            let rs: Vec<&RunResult> = results
                .iter()
                .filter(|(j, r)| *j == i && r.mode == mode)
                .map(|(_, r)| r)
                .collect();
            if rs.is_empty() {
                continue;
            }
            let n = rs.len() as f64;
            let misses = targets.misses(&rs);
            all_met &= misses.is_empty();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {:.1} | {} | {} | {} | {:.1} | {} | {} |",
                if p.label.is_empty() {
                    "(base)"
                } else {
                    &p.label
                },
                mode.as_str(),
                rs.len(),
                rs.iter().filter(|r| r.collided).count(),
                rs.iter().filter(|r| r.ended_blind || r.gave_up).count(),
                rs.iter().map(|r| r.covered_m).sum::<f64>() / n,
                mm(mean_of(&rs, &|r| Some(r.rms_m))),
                mm(worst_of(&rs, &|r| Some(r.rms_m))),
                mm(worst_of(&rs, &|r| Some(r.max_m))),
                rs.iter().map(|r| r.stopped_s).sum::<f64>() / n,
                mean_of(&rs, &|r| r.flow_weight).map_or("–".to_string(), |w| format!("{w:.3}")),
                if misses.is_empty() {
                    "met".to_string()
                } else {
                    format!("MISSED: {}", misses.join(", "))
                },
            );
        }
    }
    (s, all_met)
}

/// The results as a Markdown table: per mode, the mean over seeds (and the worst maximum), then each
/// run. Errors count only while the robot moves; the time it stood still is its own column.
pub fn table(results: &[RunResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| controllers | runs | collisions | ended blind | covered (m) | RMS \\|x̃\\| moving, after 10 m (mm) | max \\|x̃\\| moving, after 10 m (mm) | RMS textured half (mm) | RMS plain half (mm) | max plain half (mm) | stopped (s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for mode in MODES {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.mode == mode).collect();
        if rs.is_empty() {
            continue;
        }
        let n = rs.len() as f64;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {:.1} |",
            mode.as_str(),
            rs.len(),
            rs.iter().filter(|r| r.collided).count(),
            rs.iter().filter(|r| r.ended_blind || r.gave_up).count(),
            rs.iter().map(|r| r.covered_m).sum::<f64>() / n,
            mm(mean_of(&rs, &|r| Some(r.rms_m))),
            mm(worst_of(&rs, &|r| Some(r.max_m))),
            mm(mean_of(&rs, &|r| r.rms_first_half_m)),
            mm(mean_of(&rs, &|r| r.rms_second_half_m)),
            mm(worst_of(&rs, &|r| r.max_second_half_m)),
            rs.iter().map(|r| r.stopped_s).sum::<f64>() / n,
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "| controllers | seed | collided | ended blind | covered (m) | RMS moving, after 10 m (mm) | max moving, after 10 m (mm) | RMS textured (mm) | RMS plain (mm) | max plain (mm) | stopped (s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {:.1} |",
            r.mode.as_str(),
            r.seed,
            if r.collided { "yes" } else { "no" },
            if r.ended_blind || r.gave_up {
                "yes"
            } else {
                "no"
            },
            r.covered_m,
            mm(Some(r.rms_m)),
            mm(Some(r.max_m)),
            mm(r.rms_first_half_m),
            mm(r.rms_second_half_m),
            mm(r.max_second_half_m),
            r.stopped_s,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse_and_cross() {
        let (k, v) = parse_axis("world.plant.static_gain=0.45, 1.0,1.5").unwrap();
        assert_eq!(k, "world.plant.static_gain");
        assert_eq!(v, ["0.45", "1.0", "1.5"]);
        assert!(parse_axis("no-equals").is_err());
        assert!(parse_axis("k=1,,2").is_err());
        assert!(parse_axis("=1").is_err());
        let sweep = [
            ("a".to_string(), vec!["1".to_string(), "2".to_string()]),
            ("b".to_string(), vec!["x".to_string()]),
        ];
        let each = ("m".to_string(), vec!["p".to_string(), "q".to_string()]);
        assert_eq!(
            sweep_overrides(&sweep, None),
            vec![
                vec![],
                vec!["a=1".to_string()],
                vec!["a=2".to_string()],
                vec!["b=x".to_string()]
            ]
        );
        let crossed = sweep_overrides(&sweep, Some(&each));
        assert_eq!(crossed.len(), 8);
        assert_eq!(crossed[0], ["m=p"]);
        assert_eq!(crossed[3], ["a=1", "m=q"]);
    }

    fn result(rms_m: f64, collided: bool, ended_blind: bool) -> RunResult {
        RunResult {
            mode: ControlMode::Fused,
            seed: 1,
            collided,
            covered_m: 28.0,
            rms_m,
            max_m: rms_m * 3.0,
            rms_first_half_m: Some(rms_m),
            rms_second_half_m: Some(rms_m),
            max_second_half_m: Some(rms_m * 3.0),
            stopped_s: 0.0,
            flow_weight: None,
            ended_blind,
            gave_up: false,
        }
    }

    #[test]
    fn targets_name_every_miss() {
        let t = Targets { max_rms_m: 0.02 };
        let good = result(0.019, false, false);
        assert!(t.misses(&[&good]).is_empty());
        let far = result(0.021, false, false);
        let crash = result(0.005, true, false);
        let blind = result(0.005, false, true);
        let never = result(f64::NAN, false, false);
        assert_eq!(
            t.misses(&[&good, &far, &crash, &blind, &never]),
            ["1 collided", "1 ended blind", "2 with RMS over 20 mm"]
        );
    }
}
