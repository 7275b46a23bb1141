//! The figures' shared drawing: colours, the [`Series`] with its gaps, axis ranges and tick labels,
//! the SVG canvas, and the panel that draws a mesh, series and legend.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::PlotError;
use super::table::TelemetryTable;

// Okabe–Ito colours (distinguishable with colour-blindness).
pub(super) const C_TRUE: RGBColor = RGBColor(0, 158, 115);
pub(super) const C_SONAR: RGBColor = RGBColor(0, 114, 178);
pub(super) const C_VISION: RGBColor = RGBColor(230, 159, 0);
pub(super) const C_FUSED: RGBColor = RGBColor(0, 0, 0);
pub(super) const C_FLOW: RGBColor = RGBColor(213, 94, 0);
pub(super) const C_POSTURE: RGBColor = RGBColor(0, 114, 178);
pub(super) const C_CMD_WIDE: RGBColor = RGBColor(150, 150, 150);
pub(super) const C_WALL: RGBColor = RGBColor(60, 60, 60);
pub(super) const C_TEXTURED: RGBColor = RGBColor(196, 150, 90);
pub(super) const C_PLAIN: RGBColor = RGBColor(225, 225, 225);
pub(super) const C_DOOR: RGBColor = RGBColor(204, 121, 167);

pub(super) const FONT: &str = "sans-serif";

/// One curve: its legend name, colour, width and points; `None` y values break it.
pub(super) struct Series {
    pub(super) name: String,
    pub(super) color: RGBColor,
    pub(super) width: u32,
    pub(super) points: Vec<(f64, Option<f64>)>,
}

impl Series {
    pub(super) fn new(
        name: &str,
        color: RGBColor,
        width: u32,
        x: &[f64],
        y: Vec<Option<f64>>,
    ) -> Series {
        Series {
            name: name.to_string(),
            color,
            width,
            points: x.iter().copied().zip(y).collect(),
        }
    }

    /// The runs of consecutive present values that `keep` accepts.
    pub(super) fn segments(&self, keep: &dyn Fn(f64) -> bool) -> Vec<Vec<(f64, f64)>> {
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

    pub(super) fn present(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points.iter().filter_map(|&(x, y)| y.map(|y| (x, y)))
    }
}

pub(super) fn draw_err<E: std::fmt::Debug>(figure: &str) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        figure: figure.to_string(),
        message: format!("{e:?}"),
    }
}

/// `[lo, hi]` covering `values` with a 5 % margin; a degenerate range is widened.
pub(super) fn padded_range(values: impl Iterator<Item = f64>, default: (f64, f64)) -> (f64, f64) {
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
pub(super) fn time_range(table: &TelemetryTable) -> (f64, f64) {
    let t = table.time();
    let (lo, hi) = (t[0], t[t.len() - 1]);
    if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    }
}

/// Drawn after the mesh and before the series (the corridor's walls).
pub(super) type Underlay<'u, 'a, DB, Y> =
    &'u dyn Fn(&mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>) -> Result<(), PlotError>;

/// Draws the mesh, the series (each segment its own polyline; a lone point as a dot) and the legend.
#[allow(clippy::too_many_arguments)]
pub(super) fn draw_panel<'a, DB, Y>(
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
pub(super) fn fmt_tick(v: f64) -> String {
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
pub(super) fn tick_formatter(span: f64) -> impl Fn(&f64) -> String {
    move |v: &f64| {
        if v.abs() < 1e-9 * span {
            "0".to_string()
        } else {
            fmt_tick(*v)
        }
    }
}

/// Runs `draw` on an SVG canvas of `size` and returns the document.
pub(super) fn svg(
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
pub(super) fn linear_chart<'a, 'b>(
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

/// A linear time-series panel of `series`, with room at the top for the legend.
pub(super) fn time_panel(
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
}
