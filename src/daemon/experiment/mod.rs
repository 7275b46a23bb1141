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

mod sweep;
mod table;

use std::path::{Path, PathBuf};

use crate::check::Violation;
use crate::config::{Config, ControlMode};
use crate::runtime::stage::StopReason;
use crate::telemetry::PlotError;
use crate::telemetry::plot::TelemetryTable;

use super::signals::RunGroup;
use super::{DaemonError, Inputs, run_stopped_by};

pub use sweep::{Point, parse_axis, run_points, sweep_overrides};
pub use table::{Targets, sweep_table, table};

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
