//! Figures from a telemetry CSV, in the style of the paper's section VI: the trajectory in the corridor with
//! its walls, doors and wall surfaces (Figs. 9, 13), the variances of both controllers' commands (Fig. 10),
//! the sonar, vision and fused states (Fig. 11) and the three control actions (Fig. 12), as SVG files.
//!
//! This module owns reading a telemetry CSV back ([`TelemetryTable`]: columns by header name, empty cell =
//! absent value, malformed input is a [`PlotError`] naming the line and column) and drawing the figures.
//! A series is broken wherever a value is absent, so no line is drawn through missing data. The output is a
//! pure function of the CSV, the scene and the [`PlotParams`]: the same inputs give the same bytes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::sim::scene::CorridorScene;
use crate::sim::scene::{Side, Surface, WallSection};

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

/// A telemetry CSV read back: the time column and every other column by name, cells parsed on demand.
#[derive(Debug, Clone)]
pub struct TelemetryTable {
    path: PathBuf,
    /// Column name → index, from the header.
    index: BTreeMap<String, usize>,
    /// The data lines' cells (raw text), with their 1-based line numbers.
    rows: Vec<(usize, Vec<String>)>,
    time: Vec<f64>,
}

impl TelemetryTable {
    /// Reads and checks the CSV at `path`.
    pub fn read(path: &Path) -> Result<TelemetryTable, PlotError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        TelemetryTable::parse(&text, path)
    }

    /// Parses CSV `text` (`name` is used in error messages). The header must name `time_s`, with no
    /// duplicate names; every data line must have as many cells as the header; `time_s` must be a finite
    /// number on every line and never decrease.
    pub fn parse(text: &str, name: &Path) -> Result<TelemetryTable, PlotError> {
        let err = |line: usize, message: String| PlotError::Csv {
            path: name.to_path_buf(),
            line,
            message,
        };
        // Every line is a record (`flexible`): a row of the wrong width is reported here, by line.
        let mut reader = ::csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(::csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = reader.records().map(|r| {
            r.map(|rec| {
                let line = rec.position().map_or(0, |p| p.line() as usize);
                (line, rec)
            })
            .map_err(|e| {
                let line = e.position().map_or(0, |p| p.line() as usize);
                err(line, format!("not CSV: {e}"))
            })
        });
        let header = match records.next().transpose()? {
            Some((_, h)) if !(h.len() == 1 && h[0].is_empty()) => h,
            _ => return Err(err(1, "empty file: no header row".into())),
        };
        let mut index = BTreeMap::new();
        for (i, col) in header.iter().enumerate() {
            if col.is_empty() {
                return Err(err(1, format!("header cell {} is empty", i + 1)));
            }
            if index.insert(col.to_string(), i).is_some() {
                return Err(err(
                    1,
                    format!("column `{col}` appears twice in the header"),
                ));
            }
        }
        let width = index.len();
        let Some(&time_col) = index.get("time_s") else {
            return Err(err(1, "the header has no `time_s` column".into()));
        };
        let mut rows = Vec::new();
        let mut time = Vec::new();
        for record in records {
            let (n, record) = record?;
            let cells: Vec<String> = record.iter().map(str::to_string).collect();
            if cells.len() != width {
                return Err(err(
                    n,
                    format!("{} cells, the header has {width}", cells.len()),
                ));
            }
            let cell = &cells[time_col];
            let t = match cell.parse::<f64>() {
                Ok(t) if !t.is_finite() => Err(NotANumber(cell.to_string())),
                _ => parse_number(cell),
            }
            .map_err(|m| err(n, format!("column `time_s`: {m}")))?;
            let Some(t) = t else {
                return Err(err(
                    n,
                    "column `time_s`: empty (every row needs a time)".into(),
                ));
            };
            if let Some(&prev) = time.last()
                && t < prev
            {
                return Err(err(
                    n,
                    format!("column `time_s`: {t} is earlier than the previous row's {prev}"),
                ));
            }
            time.push(t);
            rows.push((n, cells));
        }
        if rows.is_empty() {
            return Err(err(2, "no data rows after the header".into()));
        }
        Ok(TelemetryTable {
            path: name.to_path_buf(),
            index,
            rows,
            time,
        })
    }

    /// Number of data rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no data rows (never true for a parsed table).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The `time_s` column, s.
    pub fn time(&self) -> &[f64] {
        &self.time
    }

    /// Whether the header names `name`.
    pub fn has(&self, name: &str) -> bool {
        self.index.contains_key(name)
    }

    /// Column `name` parsed as numbers, `None` for an empty cell or a non-finite value (`NaN`, `inf`,
    /// `-inf`); `Ok(None)` when the header lacks it. Any other cell that is not a finite number is an
    /// error naming its line and column.
    pub fn column(&self, name: &str) -> Result<Option<Vec<Option<f64>>>, PlotError> {
        let Some(&col) = self.index.get(name) else {
            return Ok(None);
        };
        self.rows
            .iter()
            .map(|(n, cells)| {
                parse_number(&cells[col]).map_err(|m| PlotError::Csv {
                    path: self.path.clone(),
                    line: *n,
                    message: format!("column `{name}`: {m}"),
                })
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }

    /// Column `name`, all `None` when the header lacks it.
    fn column_or_empty(&self, name: &str) -> Result<Vec<Option<f64>>, PlotError> {
        Ok(self
            .column(name)?
            .unwrap_or_else(|| vec![None; self.rows.len()]))
    }
}

/// A telemetry cell that is neither empty, a finite number, nor one of the telemetry's spellings of
/// a non-finite value: the cell as written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{0}` is not a finite number")]
struct NotANumber(String);

/// An empty cell is `None`, and so is a non-finite value as the telemetry writes it (`NaN`, `inf`,
/// `-inf`: a fault, not drawn); anything else must be a finite number.
fn parse_number(cell: &str) -> Result<Option<f64>, NotANumber> {
    if cell.is_empty() || matches!(cell, "NaN" | "inf" | "-inf") {
        return Ok(None);
    }
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Some(v)),
        _ => Err(NotANumber(cell.to_string())),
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

// Okabe–Ito colours (distinguishable with colour-blindness).
const C_TRUE: RGBColor = RGBColor(0, 158, 115);
const C_SONAR: RGBColor = RGBColor(0, 114, 178);
const C_VISION: RGBColor = RGBColor(230, 159, 0);
const C_FUSED: RGBColor = RGBColor(0, 0, 0);
const C_FLOW: RGBColor = RGBColor(213, 94, 0);
const C_POSTURE: RGBColor = RGBColor(0, 114, 178);
const C_CMD_WIDE: RGBColor = RGBColor(150, 150, 150);
const C_WALL: RGBColor = RGBColor(60, 60, 60);
const C_TEXTURED: RGBColor = RGBColor(196, 150, 90);
const C_PLAIN: RGBColor = RGBColor(225, 225, 225);
const C_DOOR: RGBColor = RGBColor(204, 121, 167);

const FONT: &str = "sans-serif";

/// One curve: its legend name, colour, width and points; `None` y values break it.
struct Series {
    name: String,
    color: RGBColor,
    width: u32,
    points: Vec<(f64, Option<f64>)>,
}

impl Series {
    fn new(name: &str, color: RGBColor, width: u32, x: &[f64], y: Vec<Option<f64>>) -> Series {
        Series {
            name: name.to_string(),
            color,
            width,
            points: x.iter().copied().zip(y).collect(),
        }
    }

    /// The runs of consecutive present values that `keep` accepts.
    fn segments(&self, keep: &dyn Fn(f64) -> bool) -> Vec<Vec<(f64, f64)>> {
        let mut out = Vec::new();
        let mut cur = Vec::new();
        for &(x, y) in &self.points {
            match y.filter(|&y| keep(y)) {
                Some(y) => cur.push((x, y)),
                None if !cur.is_empty() => out.push(std::mem::take(&mut cur)),
                None => {}
            }
        }
        if !cur.is_empty() {
            out.push(cur);
        }
        out
    }

    fn present(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points.iter().filter_map(|&(x, y)| y.map(|y| (x, y)))
    }
}

fn draw_err<E: std::fmt::Debug>(figure: &str) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        figure: figure.to_string(),
        message: format!("{e:?}"),
    }
}

/// `[lo, hi]` covering `values` with a 5 % margin; a degenerate range is widened.
fn padded_range(values: impl Iterator<Item = f64>, default: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return default;
    }
    let span = hi - lo;
    if span <= f64::EPSILON * hi.abs().max(lo.abs()).max(1.0) {
        let w = (lo.abs() * 0.1).max(1e-3);
        return (lo - w, hi + w);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// The time axis range.
fn time_range(table: &TelemetryTable) -> (f64, f64) {
    let t = table.time();
    let (lo, hi) = (t[0], t[t.len() - 1]);
    if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    }
}

/// Drawn after the mesh and before the series (the corridor's walls).
type Underlay<'u, 'a, DB, Y> =
    &'u dyn Fn(&mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>) -> Result<(), PlotError>;

/// Draws the mesh, the series (each segment its own polyline; a lone point as a dot) and the legend.
#[allow(clippy::too_many_arguments)]
fn draw_panel<'a, DB, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    figure: &str,
    (x_desc, x_fmt): (&str, &dyn Fn(&f64) -> String),
    (y_desc, y_fmt): (&str, &dyn Fn(&f64) -> String),
    series: &[Series],
    keep: &dyn Fn(f64) -> bool,
    legend: SeriesLabelPosition,
    underlay: Option<Underlay<'_, 'a, DB, Y>>,
) -> Result<(), PlotError>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .y_label_formatter(y_fmt)
        .x_label_formatter(x_fmt)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(draw_err(figure))?;
    if let Some(underlay) = underlay {
        underlay(chart)?;
    }
    for s in series {
        let style = ShapeStyle::from(&s.color).stroke_width(s.width);
        let mut labelled = false;
        for seg in s.segments(keep) {
            let ann = if seg.len() == 1 {
                chart
                    .draw_series(std::iter::once(Circle::new(seg[0], 2, style.filled())))
                    .map_err(draw_err(figure))?
            } else {
                chart
                    .draw_series(LineSeries::new(seg, style))
                    .map_err(draw_err(figure))?
            };
            if !labelled {
                let color = s.color;
                let w = s.width;
                ann.label(s.name.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(w + 1))
                });
                labelled = true;
            }
        }
        if !labelled {
            // No value at all: still name the series in the legend, marked as absent.
            let color = s.color;
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                .map_err(draw_err(figure))?
                .label(format!("{} (no data)", s.name))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], color.mix(0.3)));
        }
    }
    chart
        .configure_series_labels()
        .position(legend)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(draw_err(figure))?;
    Ok(())
}

/// A tick label in the shortest form that shows the value (no trailing zeros).
fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.0e}");
    }
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.to_string() }
}

/// [`fmt_tick`] for an axis spanning `span`: a tick within rounding error of zero is labelled 0.
fn tick_formatter(span: f64) -> impl Fn(&f64) -> String {
    move |v: &f64| {
        if v.abs() < 1e-9 * span {
            "0".to_string()
        } else {
            fmt_tick(*v)
        }
    }
}

/// Runs `draw` on an SVG canvas of `size` and returns the document.
fn svg(
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError>,
    figure: &str,
) -> Result<String, PlotError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(figure))?;
        draw(&root)?;
        root.present().map_err(draw_err(figure))?;
    }
    Ok(buf)
}

/// A chart with a caption on `area`, x and y in the given ranges (linear).
fn linear_chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: &str,
    x: (f64, f64),
    y: (f64, f64),
    figure: &str,
) -> Result<ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>, PlotError>
{
    ChartBuilder::on(area)
        .caption(caption, (FONT, 21))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(78)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(draw_err(figure))
}

/// trajectory.svg (Figs. 9, 13): x̃ against the distance along the corridor (or time), walls, doors, surfaces.
fn trajectory(
    table: &TelemetryTable,
    scene: Option<&CorridorScene>,
    params: &PlotParams,
) -> Result<String, PlotError> {
    const FIG: &str = "trajectory.svg";
    let along = table.column("true_along_m")?;
    let true_lat = table.column("true_lateral_m")?;
    let fused = table.column_or_empty("fused_lateral_m")?;
    type Curve = (&'static str, RGBColor, u32, Vec<Option<f64>>);
    let any = |c: &[Option<f64>]| c.iter().any(Option::is_some);
    let (x, by_distance, series): (Vec<Option<f64>>, bool, Vec<Curve>) = match (along, true_lat) {
        (Some(along), Some(lat)) if any(&along) && any(&lat) => (
            along,
            true,
            vec![
                ("true x̃ (simulation)", C_TRUE, 4, lat),
                ("fused estimate x̂", C_FUSED, 1, fused),
            ],
        ),
        _ => (
            table.time().iter().map(|&t| Some(t)).collect(),
            false,
            vec![("fused estimate x̂", C_FUSED, 2, fused)],
        ),
    };
    let (x_desc, caption) = if by_distance {
        (
            "distance along the corridor y (m)",
            "Robot trajectory in the corridor",
        )
    } else {
        (
            "time (s)",
            "Fused lateral offset (no along-corridor position recorded)",
        )
    };
    // A point needs both coordinates: where x is absent it is a gap.
    let series: Vec<Series> = series
        .into_iter()
        .map(|(name, color, width, y)| Series {
            name: name.to_string(),
            color,
            width,
            points: x
                .iter()
                .zip(y)
                .map(|(&xv, yv)| (xv.unwrap_or(f64::NAN), yv.filter(|_| xv.is_some())))
                .collect(),
        })
        .collect();
    let band = scene.map_or(0.0, |s| s.width_m * params.wall_band_fraction);
    let (mut x0, mut x1) = padded_range(x.iter().flatten().copied(), time_range(table));
    if let (Some(s), true) = (scene, by_distance) {
        x0 = x0.min(0.0);
        x1 = x1.max(s.length_m);
    }
    let data_y = series.iter().flat_map(|s| s.present().map(|(_, y)| y));
    let (mut y0, mut y1) = padded_range(data_y, (-1.0, 1.0));
    if let Some(s) = scene {
        let outer = s.width_m / 2.0 + 1.6 * band;
        // Room above the right wall for the legend.
        y0 = y0.min(-outer - 0.05 * outer);
        y1 = y1.max(outer + outer);
    } else {
        y1 += 0.35 * (y1 - y0);
    }
    let caption = match scene {
        Some(s) => format!("{caption} ({} m wide)", fmt_tick(s.width_m)),
        None => format!("{caption} (no corridor scene given: walls not drawn)"),
    };
    let y_fmt = tick_formatter(y1 - y0);
    let x_fmt = tick_formatter(x1 - x0);
    svg(
        (params.width_px, params.panel_height_px),
        |root| {
            let mut chart = linear_chart(root, &caption, (x0, x1), (y0, y1), FIG)?;
            let walls: Underlay<'_, '_, _, RangedCoordf64> = &|chart| match scene {
                Some(s) => draw_walls(chart, s, band, (x0, x1), by_distance, FIG),
                None => Ok(()),
            };
            draw_panel(
                &mut chart,
                FIG,
                (x_desc, &x_fmt),
                ("lateral offset x̃ (m), + towards the right wall", &y_fmt),
                &series,
                &|_| true,
                SeriesLabelPosition::UpperRight,
                Some(walls),
            )
        },
        FIG,
    )
}

/// The walls at x̃ = ±d/2 with their surface bands (textured, plain) and the doors as gaps; the left wall
/// (world x = 0) is x̃ = −d/2. Without an along-corridor axis only the wall lines are drawn.
fn draw_walls<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    scene: &CorridorScene,
    band: f64,
    (x0, x1): (f64, f64),
    by_distance: bool,
    figure: &str,
) -> Result<(), PlotError> {
    let h = scene.width_m / 2.0;
    let sides = [(Side::Right, h, 1.0), (Side::Left, -h, -1.0)];
    let (c0, c1) = if by_distance {
        (x0.max(0.0), x1.min(scene.length_m))
    } else {
        (x0, x1)
    };
    let wall_line =
        |a: f64, b: f64, at: f64| LineSeries::new([(a, at), (b, at)], C_WALL.stroke_width(2));
    let mut used = [false; 3];
    for (side, at, out) in sides {
        let name = match side {
            Side::Left => "left wall (x = 0)",
            Side::Right => "right wall (x = d)",
        };
        // Inside the corridor, just off the wall line.
        let (dy, vpos) = if out > 0.0 {
            (4, VPos::Top)
        } else {
            (-4, VPos::Bottom)
        };
        let style = (FONT, 14)
            .into_font()
            .color(&C_WALL)
            .pos(Pos::new(HPos::Left, vpos));
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((c0, at)) + Text::new(name, (6, dy), style),
            ))
            .map_err(draw_err(figure))?;
        if !by_distance {
            chart
                .draw_series(wall_line(c0, c1, at))
                .map_err(draw_err(figure))?;
            continue;
        }
        let sections = match side {
            Side::Left => &scene.left_wall,
            Side::Right => &scene.right_wall,
        };
        // Surface bands outside the wall line: plain where no section covers (the scene's rule), then
        // the sections in order (the first section containing a position wins, so draw them last first).
        let mut rects: Vec<(f64, f64, Surface)> = vec![(c0, c1, Surface::Plain)];
        for s in sections.iter().rev() {
            let (a, b) = (s.y_start_m.max(c0), s.y_end_m.min(c1));
            if b > a {
                rects.push((a, b, s.surface));
            }
        }
        for (i, (a, b, surface)) in rects.into_iter().enumerate() {
            let (color, idx) = match surface {
                Surface::Textured => (C_TEXTURED, 0),
                Surface::Plain => (C_PLAIN, 1),
            };
            used[idx] |= i > 0 || background_shows(sections, c0, c1);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, at), (b, at + out * band)],
                    color.filled(),
                )))
                .map_err(draw_err(figure))?;
        }
        // The wall line, broken at the doors; each door a mark across the wall.
        let mut doors: Vec<(f64, f64)> = scene
            .doors
            .iter()
            .filter(|d| d.side == side)
            .map(|d| (d.y_m - d.width_m / 2.0, d.y_m + d.width_m / 2.0))
            .filter(|&(a, b)| b > c0 && a < c1)
            .collect();
        doors.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut from = c0;
        for &(a, b) in &doors {
            if a > from {
                chart
                    .draw_series(wall_line(from, a, at))
                    .map_err(draw_err(figure))?;
            }
            from = from.max(b);
        }
        if c1 > from {
            chart
                .draw_series(wall_line(from, c1, at))
                .map_err(draw_err(figure))?;
        }
        for &(a, b) in &doors {
            used[2] = true;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (a.max(c0), at - out * band * 0.3),
                        (b.min(c1), at + out * band * 1.6),
                    ],
                    C_DOOR.filled(),
                )))
                .map_err(draw_err(figure))?;
        }
    }
    // Legend entries in a fixed order, only for what is drawn.
    let entries = [
        (C_TEXTURED, "textured wall"),
        (C_PLAIN, "plain wall"),
        (C_DOOR, "open door"),
    ];
    for ((color, name), used) in entries.into_iter().zip(used) {
        if used {
            chart
                .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
                .map_err(draw_err(figure))?
                .label(name)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 22, y + 5)], color.filled())
                });
        }
    }
    Ok(())
}

/// Whether the plain background band shows: some part of `[c0, c1]` is covered by no section.
fn background_shows(sections: &[WallSection], c0: f64, c1: f64) -> bool {
    let mut spans: Vec<(f64, f64)> = sections.iter().map(|s| (s.y_start_m, s.y_end_m)).collect();
    spans.sort_by(|p, q| p.0.total_cmp(&q.0));
    let mut reach = c0;
    for (s, e) in spans {
        if s > reach {
            return true;
        }
        reach = reach.max(e);
    }
    reach < c1
}

/// variances.svg (Fig. 10): the running variances of the flow and posture controllers' commands.
fn variances(table: &TelemetryTable, params: &PlotParams) -> Result<String, PlotError> {
    const FIG: &str = "variances.svg";
    let t = table.time();
    let series = vec![
        Series::new(
            "σ² of ω_R1 (optical flow controller)",
            C_FLOW,
            2,
            t,
            table.column_or_empty("omega_flow_var_rad2_s2")?,
        ),
        Series::new(
            "σ² of ω_R2 (posture controller)",
            C_POSTURE,
            2,
            t,
            table.column_or_empty("omega_posture_var_rad2_s2")?,
        ),
    ];
    let (x0, x1) = time_range(table);
    let x_fmt = tick_formatter(x1 - x0);
    let values: Vec<f64> = series
        .iter()
        .flat_map(|s| s.present().map(|(_, y)| y))
        .collect();
    let positive: Vec<f64> = values.iter().copied().filter(|&v| v > 0.0).collect();
    let size = (params.width_px, params.panel_height_px);
    let caption = "Variances of the controllers' angular velocity commands";
    let y_desc = "variance (rad²/s²)";
    if params.log_variance && !positive.is_empty() {
        let lo = positive.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = positive.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // Whole decades around the data, and one more on top for the legend.
        // (Slightly below the bottom decade so that its tick is inside the axis and labelled.)
        let lo = 10f64.powf(lo.log10().floor()) * 0.99;
        let hi = 10f64.powf(hi.log10().ceil() + 1.0);
        svg(
            size,
            |root| {
                let mut chart = ChartBuilder::on(root)
                    .caption(
                        format!("{caption} (log scale; values ≤ 0 not shown)"),
                        (FONT, 21),
                    )
                    .margin(12)
                    .x_label_area_size(48)
                    .y_label_area_size(78)
                    .build_cartesian_2d(x0..x1, (lo..hi).log_scale())
                    .map_err(draw_err(FIG))?;
                draw_panel(
                    &mut chart,
                    FIG,
                    ("time (s)", &x_fmt),
                    (y_desc, &|v| format!("{v:.0e}")),
                    &series,
                    &|v| v > 0.0,
                    SeriesLabelPosition::UpperRight,
                    None,
                )
            },
            FIG,
        )
    } else {
        svg(
            size,
            |root| time_panel(root, table, caption, y_desc, &series, FIG),
            FIG,
        )
    }
}

/// A linear time-series panel of `series`, with room at the top for the legend.
fn time_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    table: &TelemetryTable,
    caption: &str,
    y_desc: &str,
    series: &[Series],
    figure: &str,
) -> Result<(), PlotError> {
    let values = series.iter().flat_map(|s| s.present().map(|(_, y)| y));
    let (y0, mut y1) = padded_range(values, (-1.0, 1.0));
    y1 += LEGEND_ROOM * series.len() as f64 * (y1 - y0);
    let x = time_range(table);
    let x_fmt = tick_formatter(x.1 - x.0);
    let y_fmt = tick_formatter(y1 - y0);
    let mut chart = linear_chart(area, caption, x, (y0, y1), figure)?;
    draw_panel(
        &mut chart,
        figure,
        ("time (s)", &x_fmt),
        (y_desc, &y_fmt),
        series,
        &|_| true,
        SeriesLabelPosition::UpperRight,
        None,
    )
}

/// Head room added above the data per legend entry, as a fraction of the data's span.
const LEGEND_ROOM: f64 = 0.07;

/// states.svg (Fig. 11): sonar, vision and fused lateral offset (top) and heading (bottom).
fn states(table: &TelemetryTable, params: &PlotParams) -> Result<String, PlotError> {
    const FIG: &str = "states.svg";
    let t = table.time();
    // Drawn in this order: the noisy sonar underneath, the fused estimate on top.
    let panel = |kind: &str| -> Result<Vec<Series>, PlotError> {
        let (unit, sym) = if kind == "lateral" {
            ("m", "x̃")
        } else {
            ("rad", "θ")
        };
        let mut v = vec![Series::new(
            &format!("sonar {sym}₁"),
            C_SONAR,
            1,
            t,
            table.column_or_empty(&format!("sonar_{kind}_{unit}"))?,
        )];
        let truth = table.column(&format!("true_{kind}_{unit}"))?;
        if let Some(truth) = truth.filter(|c| c.iter().any(Option::is_some)) {
            v.push(Series::new(
                &format!("true {sym} (simulation)"),
                C_TRUE,
                4,
                t,
                truth,
            ));
        }
        v.push(Series::new(
            &format!("vision (perspective lines) {sym}₂"),
            C_VISION,
            2,
            t,
            table.column_or_empty(&format!("vision_{kind}_{unit}"))?,
        ));
        v.push(Series::new(
            &format!("fused {sym}̂"),
            C_FUSED,
            1,
            t,
            table.column_or_empty(&format!("fused_{kind}_{unit}"))?,
        ));
        Ok(v)
    };
    let lateral = panel("lateral")?;
    let heading = panel("heading")?;
    svg(
        (params.width_px, 2 * params.panel_height_px),
        |root| {
            let (top, bottom) = root.split_vertically(params.panel_height_px);
            time_panel(
                &top,
                table,
                "Lateral offset: sonar, vision and fused",
                "lateral offset x̃ (m)",
                &lateral,
                FIG,
            )?;
            time_panel(
                &bottom,
                table,
                "Heading: sonar, vision and fused",
                "heading θ (rad)",
                &heading,
                FIG,
            )
        },
        FIG,
    )
}

/// control.svg (Fig. 12): the flow and posture controllers' commands and the fused command.
fn control(table: &TelemetryTable, params: &PlotParams) -> Result<String, PlotError> {
    const FIG: &str = "control.svg";
    let t = table.time();
    // The fused command wide and pale underneath, so both inputs stay visible on top of it.
    let series = vec![
        Series::new(
            "ω fused command",
            C_CMD_WIDE,
            5,
            t,
            table.column_or_empty("omega_cmd_rad_s")?,
        ),
        Series::new(
            "ω_R1 optical flow controller",
            C_FLOW,
            1,
            t,
            table.column_or_empty("omega_flow_rad_s")?,
        ),
        Series::new(
            "ω_R2 posture controller",
            C_POSTURE,
            1,
            t,
            table.column_or_empty("omega_posture_rad_s")?,
        ),
    ];
    svg(
        (params.width_px, params.panel_height_px),
        |root| {
            time_panel(
                root,
                table,
                "Control actions: flow, posture and fused",
                "angular velocity ω (rad/s)",
                &series,
                FIG,
            )
        },
        FIG,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(y: &[Option<f64>]) -> Series {
        let x: Vec<f64> = (0..y.len()).map(|i| i as f64).collect();
        Series::new("s", C_FUSED, 1, &x, y.to_vec())
    }

    #[test]
    fn segments_break_at_gaps() {
        let s = series(&[
            None,
            Some(1.0),
            Some(2.0),
            None,
            None,
            Some(3.0),
            Some(4.0),
            None,
            Some(5.0),
        ]);
        assert_eq!(
            s.segments(&|_| true),
            vec![
                vec![(1.0, 1.0), (2.0, 2.0)],
                vec![(5.0, 3.0), (6.0, 4.0)],
                vec![(8.0, 5.0)],
            ]
        );
        assert!(series(&[None, None]).segments(&|_| true).is_empty());
    }

    #[test]
    fn ranges_and_ticks() {
        assert_eq!(
            padded_range([0.0, 10.0].into_iter(), (0.0, 1.0)),
            (-0.5, 10.5)
        );
        assert_eq!(padded_range(std::iter::empty(), (-1.0, 1.0)), (-1.0, 1.0));
        assert_eq!(padded_range([2.0, 2.0].into_iter(), (0.0, 1.0)), (1.8, 2.2));
        assert_eq!(fmt_tick(0.25), "0.25");
        assert_eq!(fmt_tick(-1.5), "-1.5");
        assert_eq!(fmt_tick(30.0), "30");
        assert_eq!(fmt_tick(-0.0001), "-1e-4");
        assert_eq!(tick_formatter(0.2)(&-3e-17), "0");
        assert_eq!(tick_formatter(0.2)(&0.05), "0.05");
    }

    #[test]
    fn cells_parse_strictly() {
        assert_eq!(parse_number(""), Ok(None));
        assert_eq!(parse_number("-0.25"), Ok(Some(-0.25)));
        // The telemetry's own spellings of a non-finite value are gaps; no other spelling is accepted.
        assert_eq!(parse_number("NaN"), Ok(None));
        assert_eq!(parse_number("inf"), Ok(None));
        assert_eq!(parse_number("-inf"), Ok(None));
        assert_eq!(
            parse_number("nan").unwrap_err().to_string(),
            "`nan` is not a finite number"
        );
        assert!(parse_number("infinity").is_err());
        assert!(parse_number("+inf").is_err());
        assert!(parse_number("1.2.3").is_err());
    }
}
