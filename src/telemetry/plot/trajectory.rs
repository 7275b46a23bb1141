//! trajectory.svg (Figs. 9, 13): the robot's path in the corridor, with the walls, their surfaces and
//! the doors drawn from the scene.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::sim::scene::CorridorScene;
use crate::sim::scene::{Side, Surface, WallSection};

use super::draw::{
    C_DOOR, C_FUSED, C_PLAIN, C_TEXTURED, C_TRUE, C_WALL, FONT, Series, Underlay, draw_err,
    draw_panel, fmt_tick, linear_chart, padded_range, svg, tick_formatter, time_range,
};
use super::table::TelemetryTable;
use super::{PlotError, PlotParams};

/// trajectory.svg (Figs. 9, 13): x̃ against the distance along the corridor (or time), walls, doors, surfaces.
pub(super) fn trajectory(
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
