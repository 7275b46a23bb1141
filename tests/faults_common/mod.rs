//! Shared by the `faults_*` tests: run the whole simulated daemon in process with a `[faults]`
//! section, and read back its telemetry and counters.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use agvd::config::{Config, SIM_TOML};
use agvd::daemon::{Inputs, Summary};
use agvd::runtime::stats::Stats;
use agvd::telemetry::plot::TelemetryTable;

/// A finished run.
pub struct Run {
    pub cfg: Config,
    pub summary: Summary,
    pub stats: Stats,
    pub table: TelemetryTable,
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("agvd-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The embedded mission with `extra` TOML appended (e.g. a `[faults]` section) and `sets` overrides,
/// `duration_s` long, telemetry into a temp file named after `name`, no figures.
pub fn config(name: &str, duration_s: f64, extra: &str, sets: &[&str]) -> Config {
    let text = format!("{SIM_TOML}\n{extra}\n");
    let mut sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    sets.push(format!("run.duration_s={duration_s}"));
    let mut cfg = agvd::config::from_text(Path::new("faults-test.toml"), &text, &sets)
        .unwrap_or_else(|e| panic!("config: {e:?}"));
    cfg.telemetry.csv = tmp(&format!("{name}.csv"));
    cfg.telemetry.figures = PathBuf::new();
    cfg
}

/// Runs `cfg` to its end.
pub fn run(cfg: Config) -> Run {
    let (summary, stats) = agvd::daemon::run_with_stats(&cfg, Inputs::Live).expect("the run");
    let table = TelemetryTable::read(&cfg.telemetry.csv).expect("the telemetry");
    Run {
        cfg,
        summary,
        stats,
        table,
    }
}

impl Run {
    /// A column (every row; `None` where the cell is empty).
    pub fn col(&self, name: &str) -> Vec<Option<f64>> {
        self.table
            .column(name)
            .unwrap()
            .unwrap_or_else(|| panic!("no column {name}"))
    }

    /// A boolean column.
    pub fn flag(&self, name: &str) -> Vec<bool> {
        self.col(name)
            .into_iter()
            .map(|v| v.is_some_and(|v| v != 0.0))
            .collect()
    }

    /// Row times, s.
    pub fn t(&self) -> Vec<f64> {
        self.table.time().to_vec()
    }

    /// Indices of the rows with `lo <= t < hi`.
    pub fn rows(&self, lo: f64, hi: f64) -> Vec<usize> {
        let t = self.t();
        (0..t.len()).filter(|&i| t[i] >= lo && t[i] < hi).collect()
    }

    /// A named counter.
    pub fn counter(&self, name: &str) -> u64 {
        self.stats.get(name)
    }

    /// The run ended by its duration, without a collision or a failed stage.
    pub fn assert_clean_end(&self) {
        let r = &self.summary.report;
        assert_eq!(
            r.reason,
            Some(agvd::runtime::stage::StopReason::Duration),
            "{}",
            self.summary.stats
        );
        assert!(r.errors.is_empty(), "{:?}", r.errors);
        assert!(r.last_command.is_some_and(|c| c.is_stop()));
    }

    /// The commanded ω never exceeds the saturation limit, nor jumps by more than it from one tick
    /// to the next. Returns the largest |Δω| seen.
    pub fn assert_command_bounded(&self) -> f64 {
        let lim = self.cfg.controllers.max_omega + 1e-9;
        let w: Vec<f64> = self
            .col("omega_cmd_rad_s")
            .into_iter()
            .map(|v| v.expect("omega_cmd in every row"))
            .collect();
        let mut max_jump: f64 = 0.0;
        for (i, v) in w.iter().enumerate() {
            assert!(v.abs() <= lim, "row {i}: omega {v} beyond the limit {lim}");
            if i > 0 {
                let j = (v - w[i - 1]).abs();
                assert!(
                    j <= lim,
                    "row {i}: omega jumps by {j}, beyond the limit {lim}"
                );
                max_jump = max_jump.max(j);
            }
        }
        max_jump
    }
}
