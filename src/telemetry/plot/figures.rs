//! The time-series figures: variances.svg (Fig. 10), states.svg (Fig. 11) and control.svg (Fig. 12).

use plotters::prelude::*;

use super::draw::{
    C_CMD_WIDE, C_FLOW, C_FUSED, C_POSTURE, C_SONAR, C_TRUE, C_VISION, FONT, Series, draw_err,
    draw_panel, svg, tick_formatter, time_panel, time_range,
};
use super::table::TelemetryTable;
use super::{PlotError, PlotParams};

/// variances.svg (Fig. 10): the running variances of the flow and posture controllers' commands.
pub(super) fn variances(table: &TelemetryTable, params: &PlotParams) -> Result<String, PlotError> {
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

/// states.svg (Fig. 11): sonar, vision and fused lateral offset (top) and heading (bottom).
pub(super) fn states(table: &TelemetryTable, params: &PlotParams) -> Result<String, PlotError> {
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
pub(super) fn control(table: &TelemetryTable, params: &PlotParams) -> Result<String, PlotError> {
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
