//! Figures from a telemetry CSV, in the style of the paper's section VI: the trajectory in the corridor with
//! its walls, doors and wall surfaces (Figs. 9, 13), the variances of both controllers' commands (Fig. 10),
//! the sonar, vision and fused states (Fig. 11) and the three control actions (Fig. 12), as SVG files.
//!
//! This module owns reading a telemetry CSV back ([`TelemetryTable`]: columns by header name, empty cell =
//! absent value, malformed input is a [`PlotError`] naming the line and column) and drawing the figures.
//! A series is broken wherever a value is absent, so no line is drawn through missing data. The output is a
//! pure function of the CSV, the scene and the [`PlotParams`]: the same inputs give the same bytes.

mod draw;
mod figures;
mod table;
mod trajectory;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::sim::scene::CorridorScene;

pub use table::TelemetryTable;

use figures::{control, states, variances};
use trajectory::trajectory;

/// Why a telemetry file could not be read or plotted.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Reading the CSV or writing a figure failed.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The CSV is malformed.
    #[error("{path}:{line}: {message}")]
    Csv {
        /// The CSV file (or the name given to [`TelemetryTable::parse`]).
        path: PathBuf,
        /// 1-based line number (the header is line 1).
        line: usize,
        /// What is wrong, naming the column where there is one.
        message: String,
    },
    /// The figure could not be drawn.
    #[error("drawing {figure}: {message}")]
    Draw {
        /// The figure's file name.
        figure: String,
        /// The drawing library's message.
        message: String,
    },
    /// The plot parameters are out of range.
    #[error("invalid plot parameters: {0}")]
    Params(String),
}

/// Figure size and axis choices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlotParams {
    /// Figure width, pixels (SVG user units), in [320, 8000]. Default 1000.
    pub width_px: u32,
    /// Height of one panel, pixels, in [200, 8000]; states.svg stacks two panels. Default 480.
    pub panel_height_px: u32,
    /// Draw the controllers' variances (variances.svg) on a logarithmic y axis (values ≤ 0 are then gaps;
    /// the axis falls back to linear when no value is > 0). Default true: the variances span decades.
    pub log_variance: bool,
    /// Width of the band that shows each wall's surface (textured, plain, door) on trajectory.svg, as a
    /// fraction of the corridor width, in [0.01, 0.5]. Default 0.06.
    pub wall_band_fraction: f64,
}

impl Default for PlotParams {
    fn default() -> Self {
        PlotParams {
            width_px: 1000,
            panel_height_px: 480,
            log_variance: true,
            wall_band_fraction: 0.06,
        }
    }
}

impl PlotParams {
    /// Pushes a violation for every bad range, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.within_u64(
            &format!("{prefix}.width_px"),
            u64::from(self.width_px),
            320,
            8000,
        );
        c.within_u64(
            &format!("{prefix}.panel_height_px"),
            u64::from(self.panel_height_px),
            200,
            8000,
        );
        c.within(
            &format!("{prefix}.wall_band_fraction"),
            self.wall_band_fraction,
            0.01,
            0.5,
        );
    }
}

/// The figures' file names, in the order [`plot`] returns them.
pub const FIGURES: [&str; 4] = [
    "trajectory.svg",
    "variances.svg",
    "states.svg",
    "control.svg",
];

/// Reads the telemetry CSV `csv` and writes trajectory.svg, variances.svg, states.svg and control.svg into
/// `out_dir` (created if missing), with the default [`PlotParams`]. `scene` (when given) supplies the
/// corridor width, the doors and the wall surfaces drawn on the trajectory. Returns the written paths.
pub fn plot(
    csv: &Path,
    out_dir: &Path,
    scene: Option<&CorridorScene>,
) -> Result<Vec<PathBuf>, PlotError> {
    plot_with(csv, out_dir, scene, &PlotParams::default())
}

/// [`plot`] with explicit parameters.
pub fn plot_with(
    csv: &Path,
    out_dir: &Path,
    scene: Option<&CorridorScene>,
    params: &PlotParams,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut c = Checker::default();
    params.check("plot", &mut c);
    if let Some(v) = c.violations.first() {
        return Err(PlotError::Params(format!(
            "{} = {}: {}",
            v.key, v.value, v.rule
        )));
    }
    if let Some(s) = scene {
        s.validate().map_err(|e| PlotError::Params(e.to_string()))?;
    }
    let table = TelemetryTable::read(csv)?;
    let svgs = render_all(&table, scene, params)?;
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::with_capacity(svgs.len());
    for (name, svg) in FIGURES.iter().zip(svgs) {
        let path = out_dir.join(name);
        std::fs::write(&path, svg).map_err(|source| PlotError::Io {
            path: path.clone(),
            source,
        })?;
        written.push(path);
    }
    Ok(written)
}

/// Renders the four figures (in [`FIGURES`] order) as SVG documents.
pub fn render_all(
    table: &TelemetryTable,
    scene: Option<&CorridorScene>,
    params: &PlotParams,
) -> Result<Vec<String>, PlotError> {
    Ok(vec![
        trajectory(table, scene, params)?,
        variances(table, params)?,
        states(table, params)?,
        control(table, params)?,
    ])
}
