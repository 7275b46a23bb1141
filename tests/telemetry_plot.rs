//! `agvd::telemetry::plot`: figures from a telemetry CSV written by the real writer (so the column names are
//! the real ones): the four files, well-formed SVG, labels and legends, gaps where values are absent, walls
//! and doors from the scene, columns read by name, determinism, and malformed input as errors naming the line.

use std::path::{Path, PathBuf};

use agvd::pipeline::TelemetryRow;
use agvd::sim::CorridorScene;
use agvd::sim::scene::{Door, Side, Surface, WallSection};
use agvd::telemetry::plot::{FIGURES, PlotParams, TelemetryTable, render_all};
use agvd::telemetry::{CsvWriter, PlotError, plot};

/// A fresh, empty directory under the target's temporary area.
fn tmp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("agvd-plot-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `n` ticks of 0.2 s of a robot converging from x̃ = 0.3 m at 0.2 m/s; `flow_gap` ticks have no flow
/// command (and no flow variance).
fn rows(n: usize, flow_gap: std::ops::Range<usize>) -> Vec<TelemetryRow> {
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.2;
            let x = 0.3 * (-t / 5.0).exp();
            let th = -0.06 * (-t / 5.0).exp();
            let flow = !flow_gap.contains(&i);
            TelemetryRow {
                time_s: t,
                tick: i as u64,
                true_lateral_m: Some(x),
                true_heading_rad: Some(th),
                true_along_m: Some(1.0 + 0.2 * t),
                sonar_lateral_m: Some(x + 0.01 * ((i % 3) as f64 - 1.0)),
                sonar_heading_rad: Some(th + 0.02 * ((i % 2) as f64 - 0.5)),
                vision_lateral_m: Some(x + 0.002),
                vision_heading_rad: Some(th - 0.001),
                fused_lateral_m: Some(x + 0.001),
                fused_heading_rad: Some(th),
                omega_flow_rad_s: flow.then_some(-0.4 * x),
                omega_flow_var: flow.then_some(1e-4 * (1.0 + i as f64)),
                omega_posture_rad_s: Some(-0.5 * x),
                omega_posture_var: Some(2e-6),
                omega_cmd_rad_s: Some(-0.45 * x),
                speed_cmd_m_s: Some(0.2),
                ..TelemetryRow::default()
            }
        })
        .collect()
}

fn write_csv(path: &Path, rows: &[TelemetryRow]) {
    let mut w = CsvWriter::create(path).unwrap();
    for r in rows {
        w.write(r).unwrap();
    }
    w.flush().unwrap();
}

/// A 2 m × 10 m corridor: textured up to 5 m and plain after, one door on each side.
fn scene() -> CorridorScene {
    let sections = vec![
        WallSection {
            y_start_m: 0.0,
            y_end_m: 5.0,
            surface: Surface::Textured,
        },
        WallSection {
            y_start_m: 5.0,
            y_end_m: 10.0,
            surface: Surface::Plain,
        },
    ];
    CorridorScene {
        width_m: 2.0,
        length_m: 10.0,
        left_wall: sections.clone(),
        right_wall: sections,
        doors: vec![
            Door {
                side: Side::Left,
                y_m: 3.0,
                ..Door::default()
            },
            Door {
                side: Side::Right,
                y_m: 7.0,
                ..Door::default()
            },
        ],
        ..CorridorScene::default()
    }
}

/// Checks the document is one `<svg>` element with every tag closed in order; returns the element names.
fn check_well_formed(svg: &str) -> Vec<String> {
    assert!(svg.starts_with("<svg"), "starts with {:?}", &svg[..20]);
    assert!(svg.trim_end().ends_with("</svg>"));
    let mut stack: Vec<String> = Vec::new();
    let mut names = Vec::new();
    let mut rest = svg;
    while let Some(start) = rest.find('<') {
        let end = rest[start..].find('>').expect("unterminated tag") + start;
        let tag = &rest[start + 1..end];
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(stack.pop().as_deref(), Some(name), "mismatched </{name}>");
        } else {
            let name = tag.split_whitespace().next().unwrap().to_string();
            names.push(name.clone());
            if !tag.ends_with('/') {
                stack.push(name);
            }
        }
        rest = &rest[end + 1..];
        if stack.is_empty() {
            assert!(rest.trim().is_empty(), "content after the root element");
        }
    }
    assert!(stack.is_empty(), "unclosed {stack:?}");
    assert_eq!(names.iter().filter(|n| *n == "svg").count(), 1);
    names
}

/// The point counts of the `<polyline>`s stroked in `color` (e.g. "#D55E00"), in document order.
fn polylines(svg: &str, color: &str) -> Vec<usize> {
    svg.lines()
        .filter(|l| l.starts_with("<polyline") && l.contains(&format!("stroke=\"{color}\"")))
        .map(|l| {
            let pts = l
                .split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            pts.split_whitespace().count()
        })
        .collect()
}

/// The pixel points of the `<polyline>`s stroked in `color`, in document order.
fn polyline_points(svg: &str, color: &str) -> Vec<Vec<(f64, f64)>> {
    svg.lines()
        .filter(|l| l.starts_with("<polyline") && l.contains(&format!("stroke=\"{color}\"")))
        .map(|l| {
            let pts = l
                .split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            pts.split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect()
        })
        .collect()
}

fn count(svg: &str, pat: &str) -> usize {
    svg.matches(pat).count()
}

const FLOW: &str = "#D55E00";
const WALL: &str = "#3C3C3C";
const DOOR: &str = "fill=\"#CC79A7\"";

#[test]
fn writes_four_well_formed_figures_with_labels_and_legends() {
    let dir = tmp_dir("four");
    let csv = dir.join("t.csv");
    write_csv(&csv, &rows(60, 0..0));
    let out = dir.join("figs");
    let s = scene();
    let files = plot(&csv, &out, Some(&s)).unwrap();
    let expected: Vec<PathBuf> = FIGURES.iter().map(|f| out.join(f)).collect();
    assert_eq!(files, expected);
    let read = |name: &str| std::fs::read_to_string(out.join(name)).unwrap();
    for f in FIGURES {
        check_well_formed(&read(f));
    }
    let traj = read("trajectory.svg");
    for label in [
        "distance along the corridor y (m)",
        "lateral offset x̃ (m), + towards the right wall",
        "Robot trajectory in the corridor (2 m wide)",
        "true x̃ (simulation)",
        "fused estimate x̂",
        "textured wall",
        "plain wall",
        "open door",
        "left wall (x = 0)",
        "right wall (x = d)",
    ] {
        assert!(traj.contains(label), "trajectory.svg lacks {label:?}");
    }
    let var = read("variances.svg");
    for label in [
        "time (s)",
        "variance (rad²/s²)",
        "σ² of ω_R1 (optical flow controller)",
        "σ² of ω_R2 (posture controller)",
        "log scale",
    ] {
        assert!(var.contains(label), "variances.svg lacks {label:?}");
    }
    let states = read("states.svg");
    for label in [
        "lateral offset x̃ (m)",
        "heading θ (rad)",
        "sonar x̃₁",
        "vision (perspective lines) x̃₂",
        "fused x̃̂",
        "sonar θ₁",
        "vision (perspective lines) θ₂",
        "fused θ̂",
        "true θ (simulation)",
    ] {
        assert!(states.contains(label), "states.svg lacks {label:?}");
    }
    let control = read("control.svg");
    for label in [
        "time (s)",
        "angular velocity ω (rad/s)",
        "ω_R1 optical flow controller",
        "ω_R2 posture controller",
        "ω fused command",
        "Control actions",
    ] {
        assert!(control.contains(label), "control.svg lacks {label:?}");
    }
    // No gap: the flow command is one polyline of all 60 points, plus its 2-point legend sample.
    assert_eq!(polylines(&control, FLOW), vec![60, 2]);
}

#[test]
fn a_gap_breaks_the_line_into_two_polylines() {
    let dir = tmp_dir("gap");
    let csv = dir.join("t.csv");
    // Ticks 20..30 have no flow command: 20 points before, 30 after.
    write_csv(&csv, &rows(60, 20..30));
    let out = dir.join("figs");
    plot(&csv, &out, None).unwrap();
    let control = std::fs::read_to_string(out.join("control.svg")).unwrap();
    assert_eq!(polylines(&control, FLOW), vec![20, 30, 2]);
    // The flow variance has the same gap (log axis: same two runs).
    let var = std::fs::read_to_string(out.join("variances.svg")).unwrap();
    assert_eq!(polylines(&var, FLOW), vec![20, 30, 2]);
}

#[test]
fn a_zero_variance_is_a_gap_on_the_log_axis_and_a_point_on_the_linear_one() {
    let mut r = rows(40, 0..0);
    r[10].omega_flow_var = Some(0.0);
    let dir = tmp_dir("zero");
    let csv = dir.join("t.csv");
    write_csv(&csv, &r);
    let table = TelemetryTable::read(&csv).unwrap();
    let log = render_all(&table, None, &PlotParams::default()).unwrap();
    assert_eq!(polylines(&log[1], FLOW), vec![10, 29, 2]);
    let linear = PlotParams {
        log_variance: false,
        ..PlotParams::default()
    };
    let lin = render_all(&table, None, &linear).unwrap();
    assert!(!lin[1].contains("log scale"));
    assert_eq!(polylines(&lin[1], FLOW), vec![40, 2]);
}

#[test]
fn walls_are_broken_at_the_doors_and_the_doors_marked() {
    let dir = tmp_dir("walls");
    let csv = dir.join("t.csv");
    write_csv(&csv, &rows(60, 0..0));
    let table = TelemetryTable::read(&csv).unwrap();
    let s = scene();
    let figs = render_all(&table, Some(&s), &PlotParams::default()).unwrap();
    // One door per wall: each wall line is two segments (before and after its door).
    assert_eq!(polylines(&figs[0], WALL), vec![2, 2, 2, 2]);
    // Two door marks and the legend's swatch.
    assert_eq!(count(&figs[0], DOOR), 3);

    // Two doors on the left, none on the right: 3 + 1 segments.
    let mut two = s.clone();
    two.doors = vec![
        Door {
            side: Side::Left,
            y_m: 2.0,
            ..Door::default()
        },
        Door {
            side: Side::Left,
            y_m: 6.0,
            ..Door::default()
        },
    ];
    let figs = render_all(&table, Some(&two), &PlotParams::default()).unwrap();
    assert_eq!(polylines(&figs[0], WALL).len(), 4);
    assert_eq!(count(&figs[0], DOOR), 3);

    // No scene: no walls, no doors, said in the title.
    let figs = render_all(&table, None, &PlotParams::default()).unwrap();
    assert!(polylines(&figs[0], WALL).is_empty());
    assert_eq!(count(&figs[0], DOOR), 0);
    assert!(figs[0].contains("no corridor scene given: walls not drawn"));
    assert!(!figs[0].contains("textured wall"));
}

#[test]
fn the_trajectory_is_placed_between_the_walls_by_its_lateral_offset_and_distance() {
    let dir = tmp_dir("place");
    let csv = dir.join("t.csv");
    write_csv(&csv, &rows(60, 0..0));
    let table = TelemetryTable::read(&csv).unwrap();
    let figs = render_all(&table, Some(&scene()), &PlotParams::default()).unwrap();
    // Right wall (x̃ = +1) first: [0, 6.55] and [7.45, 10] m; then the left wall (x̃ = −1): [0, 2.55], [3.45, 10].
    let walls = polyline_points(&figs[0], WALL);
    let (right, left) = (walls[0][0].1, walls[2][0].1);
    assert!(right < left, "the right wall is drawn above the left one");
    let (px0, px655) = (walls[0][0].0, walls[0][1].0);
    let px = |y_m: f64| px0 + y_m / 6.55 * (px655 - px0);
    assert!((walls[2][1].0 - px(2.55)).abs() <= 1.0);
    assert!((walls[3][0].0 - px(3.45)).abs() <= 1.0);
    // The true trajectory starts at y = 1 m, x̃ = 0.3 m: 35 % of the way from the right wall to the left.
    let truth = &polyline_points(&figs[0], "#009E73")[0];
    assert_eq!(truth.len(), 60);
    let (x, y) = truth[0];
    assert!((x - px(1.0)).abs() <= 1.0, "x {x} vs {}", px(1.0));
    let expected = right + (1.0 - 0.3) / 2.0 * (left - right);
    assert!((y - expected).abs() <= 1.0, "y {y} vs {expected}");
    // And ends near the centreline at y = 1 + 0.2·11.8 m.
    let (x, y) = truth[59];
    let x_end = 0.3 * (-11.8f64 / 5.0).exp();
    assert!((x - px(1.0 + 0.2 * 11.8)).abs() <= 1.0);
    assert!((y - (right + (1.0 - x_end) / 2.0 * (left - right))).abs() <= 1.0);
}

#[test]
fn without_the_along_position_the_trajectory_is_drawn_against_time() {
    let mut r = rows(30, 0..0);
    for row in &mut r {
        row.true_along_m = None;
        row.true_lateral_m = None;
        row.true_heading_rad = None;
    }
    let dir = tmp_dir("robot");
    let csv = dir.join("t.csv");
    write_csv(&csv, &r);
    let table = TelemetryTable::read(&csv).unwrap();
    let figs = render_all(&table, Some(&scene()), &PlotParams::default()).unwrap();
    assert!(figs[0].contains("time (s)"));
    assert!(!figs[0].contains("distance along the corridor"));
    assert!(!figs[0].contains("true x̃"));
    // Both walls as whole lines; door positions are in metres, so no door marks.
    assert_eq!(polylines(&figs[0], WALL), vec![2, 2]);
    assert_eq!(count(&figs[0], DOOR), 0);
    // states.svg has no truth series either.
    assert!(!figs[2].contains("(simulation)"));
}

#[test]
fn columns_are_read_by_name_not_position() {
    let dir = tmp_dir("order");
    let csv = dir.join("t.csv");
    write_csv(&csv, &rows(40, 5..9));
    let text = std::fs::read_to_string(&csv).unwrap();
    // The same table with its columns in reverse order.
    let reversed: String = text
        .lines()
        .map(|l| {
            let mut cells: Vec<&str> = l.split(',').collect();
            cells.reverse();
            cells.join(",") + "\n"
        })
        .collect();
    let a = TelemetryTable::parse(&text, Path::new("a.csv")).unwrap();
    let b = TelemetryTable::parse(&reversed, Path::new("b.csv")).unwrap();
    let s = scene();
    let p = PlotParams::default();
    assert_eq!(
        render_all(&a, Some(&s), &p).unwrap(),
        render_all(&b, Some(&s), &p).unwrap()
    );
    assert_eq!(
        b.column("omega_flow_rad_s").unwrap().unwrap()[5..10],
        [
            None,
            None,
            None,
            None,
            Some(-0.4 * (0.3 * (-(9.0 * 0.2) / 5.0f64).exp()))
        ]
    );
}

#[test]
fn same_csv_gives_the_same_bytes() {
    let dir = tmp_dir("det");
    let csv = dir.join("t.csv");
    write_csv(&csv, &rows(50, 10..12));
    let s = scene();
    let first: Vec<Vec<u8>> = plot(&csv, &dir.join("a"), Some(&s))
        .unwrap()
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let second: Vec<Vec<u8>> = plot(&csv, &dir.join("b"), Some(&s))
        .unwrap()
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert_eq!(first, second);
}

/// The error's message for `text`, which must fail to parse.
fn parse_error(text: &str) -> String {
    match TelemetryTable::parse(text, Path::new("bad.csv")) {
        Err(e @ PlotError::Csv { .. }) => e.to_string(),
        other => panic!("expected a CSV error, got {other:?}"),
    }
}

#[test]
fn malformed_csv_is_an_error_naming_line_and_column() {
    let header = TelemetryRow::header();
    let mut record = csv::StringRecord::new();
    rows(1, 0..0)[0].to_record(&mut record);
    let good = record.iter().collect::<Vec<_>>().join(",");
    let cols: Vec<&str> = header.split(',').collect();
    let flow = cols.iter().position(|c| *c == "omega_flow_rad_s").unwrap();
    let with = |col: usize, value: &str| {
        let mut cells: Vec<String> = good.split(',').map(str::to_string).collect();
        cells[col] = value.to_string();
        cells.join(",")
    };

    // A bad number on line 3 of an otherwise good file (read when plotting that column).
    let text = format!("{header}\n{good}\n{}\n", with(flow, "0.1x"));
    let table = TelemetryTable::parse(&text, Path::new("bad.csv")).unwrap();
    let e = table.column("omega_flow_rad_s").unwrap_err().to_string();
    assert_eq!(
        e,
        "bad.csv:3: column `omega_flow_rad_s`: `0.1x` is not a finite number"
    );
    assert!(render_all(&table, None, &PlotParams::default()).is_err());
    // A non-finite value as the telemetry writes it is a gap in the figure, not an error; any other
    // spelling of one is not the telemetry's and is refused.
    for spelled in ["NaN", "inf", "-inf"] {
        let text = format!(
            "{header}\n{}\n{}\n",
            with(flow, "0.25"),
            with(flow, spelled)
        );
        let table = TelemetryTable::parse(&text, Path::new("bad.csv")).unwrap();
        assert_eq!(
            table.column("omega_flow_rad_s").unwrap(),
            Some(vec![Some(0.25), None]),
            "{spelled}"
        );
    }
    let nan = format!("{header}\n{}\n", with(flow, "nan"));
    let table = TelemetryTable::parse(&nan, Path::new("bad.csv")).unwrap();
    assert!(
        table
            .column("omega_flow_rad_s")
            .unwrap_err()
            .to_string()
            .starts_with("bad.csv:2: column `omega_flow_rad_s`")
    );
    // A non-finite time is refused as one.
    let e = parse_error(&format!("{header}\n{}\n", with(0, "NaN")));
    assert_eq!(
        e,
        "bad.csv:2: column `time_s`: `NaN` is not a finite number"
    );

    // A short line.
    let e = parse_error(&format!("{header}\n{good}\n{good}\n0.6,3\n"));
    assert_eq!(
        e,
        format!("bad.csv:4: 2 cells, the header has {}", cols.len())
    );
    // A bad or missing time.
    let e = parse_error(&format!("{header}\n{}\n", with(0, "abc")));
    assert_eq!(
        e,
        "bad.csv:2: column `time_s`: `abc` is not a finite number"
    );
    let e = parse_error(&format!("{header}\n{}\n", with(0, "")));
    assert!(e.starts_with("bad.csv:2: column `time_s`: empty"), "{e}");
    let e = parse_error(&format!("{header}\n{}\n{}\n", with(0, "1"), with(0, "0.8")));
    assert!(
        e.starts_with("bad.csv:3: column `time_s`: 0.8 is earlier"),
        "{e}"
    );
    // Header problems.
    assert_eq!(parse_error(""), "bad.csv:1: empty file: no header row");
    assert_eq!(
        parse_error("tick,omega_cmd_rad_s\n0,0.1\n"),
        "bad.csv:1: the header has no `time_s` column"
    );
    assert_eq!(
        parse_error("time_s,tick,time_s\n0,0,0\n"),
        "bad.csv:1: column `time_s` appears twice in the header"
    );
    assert_eq!(
        parse_error(&format!("{header}\n")),
        "bad.csv:2: no data rows after the header"
    );

    // Through plot(): the error names the file and the line, and nothing is written.
    let dir = tmp_dir("bad");
    let csv = dir.join("t.csv");
    std::fs::write(&csv, format!("{header}\n{good}\n{good}\n0.6,3\n")).unwrap();
    let out = dir.join("figs");
    let e = plot(&csv, &out, None).unwrap_err().to_string();
    assert!(e.contains("t.csv:4: 2 cells"), "{e}");
    assert!(!out.exists());
    let e = plot(&dir.join("missing.csv"), &out, None).unwrap_err();
    assert!(matches!(e, PlotError::Io { .. }), "{e:?}");
}

#[test]
fn a_bad_scene_or_parameter_is_refused() {
    let dir = tmp_dir("params");
    let csv = dir.join("t.csv");
    write_csv(&csv, &rows(5, 0..0));
    let mut s = scene();
    s.width_m = -1.0;
    assert!(matches!(
        plot(&csv, &dir.join("o"), Some(&s)),
        Err(PlotError::Params(_))
    ));
    let p = PlotParams {
        width_px: 10,
        ..PlotParams::default()
    };
    let e = agvd::telemetry::plot::plot_with(&csv, &dir.join("o"), None, &p).unwrap_err();
    assert!(e.to_string().contains("plot.width_px"), "{e}");
    let mut c = agvd::check::Checker::default();
    PlotParams {
        wall_band_fraction: 0.9,
        panel_height_px: 100,
        ..PlotParams::default()
    }
    .check("plot", &mut c);
    let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
    assert_eq!(keys, ["plot.panel_height_px", "plot.wall_band_fraction"]);
    PlotParams::default().check("plot", &mut c);
    assert_eq!(c.violations.len(), 2);
}
