//! The paper's experiment as a scenario suite: one corridor, the four controller sets (fused, flow
//! only, posture only, sonar-only posture), several seeds; per run the lateral error over the run and
//! per half of the corridor (textured, then plain), the distance covered and any collision.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::config::{Config, ControlMode};
use crate::runtime::stage::StopReason;
use crate::telemetry::plot::TelemetryTable;

use super::{Inputs, run};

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
}

fn rms(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

fn max_abs(v: &[f64]) -> Option<f64> {
    v.iter().map(|x| x.abs()).reduce(f64::max)
}

/// Runs `base` in `mode` with `seed`, writing its telemetry under `work`.
pub fn run_one(
    base: &Config,
    mode: ControlMode,
    seed: u64,
    work: &Path,
) -> Result<RunResult, String> {
    let mut cfg = base.clone();
    cfg.control.mode = mode;
    cfg.run.seed = seed;
    cfg.world.corridor.seed = seed;
    cfg.run.realtime = false;
    cfg.telemetry.figures = PathBuf::new();
    cfg.telemetry.csv = work.join(format!("{}-seed{seed}.csv", mode.as_str()));
    cfg.validate()
        .map_err(|v| format!("experiment config: {v:?}"))?;
    let summary = run(&cfg, Inputs::Live)?;
    let table = TelemetryTable::read(&cfg.telemetry.csv).map_err(|e| e.to_string())?;
    let col = |n: &str| -> Result<Vec<Option<f64>>, String> {
        table
            .column(n)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("telemetry lacks {n}"))
    };
    let (lat, along, stop, speed) = (
        col("true_lateral_m")?,
        col("true_along_m")?,
        col("stop")?,
        col("speed_meas_m_s")?,
    );
    let start = along.iter().flatten().next().copied().unwrap_or(0.0);
    let half = cfg.world.corridor.length_m / 2.0;
    let (mut all, mut first, mut second) = (Vec::new(), Vec::new(), Vec::new());
    let mut covered: f64 = 0.0;
    for ((x, y), v) in lat.iter().zip(&along).zip(&speed) {
        let (Some(x), Some(y)) = (x, y) else { continue };
        covered = covered.max(y - start);
        // Errors count while the robot drives: standing still is reported as time stopped.
        if y - start < CONVERGENCE_M || v.is_none_or(|v| v.abs() < MOVING_M_S) {
            continue;
        }
        all.push(*x);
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
        collided: summary.report.reason == Some(StopReason::Collision),
        covered_m: covered,
        rms_m: rms(&all).unwrap_or(f64::NAN),
        max_m: max_abs(&all).unwrap_or(f64::NAN),
        rms_first_half_m: rms(&first),
        rms_second_half_m: rms(&second),
        max_second_half_m: max_abs(&second),
        stopped_s: stop.iter().flatten().filter(|s| **s > 0.5).count() as f64 * tick_s,
    })
}

/// Runs every mode over `seeds`.
pub fn run_all(base: &Config, seeds: &[u64], work: &Path) -> Result<Vec<RunResult>, String> {
    std::fs::create_dir_all(work).map_err(|e| format!("{}: {e}", work.display()))?;
    let mut out = Vec::new();
    for mode in MODES {
        for &seed in seeds {
            out.push(run_one(base, mode, seed, work)?);
        }
    }
    Ok(out)
}

/// The results as a Markdown table: per mode, the mean over seeds (and the worst maximum).
pub fn table(results: &[RunResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| controllers | runs | collisions | covered (m) | RMS \\|x̃\\| after 10 m (mm) | max \\|x̃\\| after 10 m (mm) | RMS textured half (mm) | RMS plain half (mm) | max plain half (mm) | stopped (s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    let mm = |v: Option<f64>| {
        v.filter(|x| x.is_finite())
            .map_or("–".to_string(), |x| format!("{:.1}", 1000.0 * x))
    };
    for mode in MODES {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.mode == mode).collect();
        if rs.is_empty() {
            continue;
        }
        let n = rs.len() as f64;
        let mean = |f: &dyn Fn(&RunResult) -> Option<f64>| {
            let v: Vec<f64> = rs
                .iter()
                .filter_map(|r| f(r))
                .filter(|x| x.is_finite())
                .collect();
            (v.len() == rs.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let worst =
            |f: &dyn Fn(&RunResult) -> Option<f64>| rs.iter().filter_map(|r| f(r)).reduce(f64::max);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {:.1} |",
            mode.as_str(),
            rs.len(),
            rs.iter().filter(|r| r.collided).count(),
            rs.iter().map(|r| r.covered_m).sum::<f64>() / n,
            mm(mean(&|r| Some(r.rms_m))),
            mm(worst(&|r| Some(r.max_m))),
            mm(mean(&|r| r.rms_first_half_m)),
            mm(mean(&|r| r.rms_second_half_m)),
            mm(worst(&|r| r.max_second_half_m)),
            rs.iter().map(|r| r.stopped_s).sum::<f64>() / n,
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "| controllers | seed | collided | covered (m) | RMS after 10 m (mm) | max after 10 m (mm) | RMS textured (mm) | RMS plain (mm) | max plain (mm) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {} | {} | {} | {} | {} |",
            r.mode.as_str(),
            r.seed,
            if r.collided { "yes" } else { "no" },
            r.covered_m,
            mm(Some(r.rms_m)),
            mm(Some(r.max_m)),
            mm(r.rms_first_half_m),
            mm(r.rms_second_half_m),
            mm(r.max_second_half_m),
        );
    }
    s
}
