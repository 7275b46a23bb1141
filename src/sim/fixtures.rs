//! Recording rendered frame sequences with per-frame ground truth: the project's fixtures
//! (`fixtures/frames/<W>x<H>/<stretch>/frame_NNNN.png` and `truth.csv`), regenerable by anyone with
//! [`record_fixtures`].
//!
//! Three stretches of the paper's corridor, driven at the paper's 0.2 m/s with frames every 200 ms while
//! weaving gently across the centreline: `textured` (textured walls), `textureless` (plain walls: no
//! flow features) and `door` (an open door passing through the left flow window).
//!
//! `truth.csv` columns: `seq, file, t_s, x_m, y_m, theta_rad, x_tilde_m, v_m_s, omega_rad_s`, then for the
//! left and right flow windows' centre pixels (default [`FlowParams`]) the depth along the optical axis
//! `z_left_m, z_right_m` and what is seen there, `seen_left, seen_right` (`textured`, `plain`, `door`,
//! `floor`, `ceiling`, `end`).

use std::path::{Path, PathBuf};

use crate::sim::render::{HitKind, Renderer};
use crate::sim::scene::{CorridorScene, Surface};
use crate::vision::VisionError;
use crate::vision::camera::{CameraModel, CameraParams, RobotPose};
use crate::vision::flow::FlowParams;

/// One recorded stretch: a scene, a start pose and a weaving drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Stretch {
    /// Directory name of the stretch.
    pub name: &'static str,
    /// The corridor.
    pub scene: CorridorScene,
    /// Pose at the first frame.
    pub start: RobotPose,
    /// Forward speed v, m/s.
    pub v_m_s: f64,
    /// Heading weave amplitude, radians: θ(t) = θ₀ + A sin(2π t / T).
    pub weave_rad: f64,
    /// Heading weave period T, seconds.
    pub weave_period_s: f64,
}

/// The three standard stretches (textured, textureless, door).
pub fn standard_stretches() -> Vec<Stretch> {
    let paper = CorridorScene::paper_experiment(40.0);
    let drive = |name, scene: &CorridorScene, x: f64, y: f64| Stretch {
        name,
        scene: scene.clone(),
        start: RobotPose { x, y, theta: 0.0 },
        v_m_s: 0.2,
        weave_rad: 0.06,
        weave_period_s: 6.0,
    };
    vec![
        drive("textured", &CorridorScene::default(), 1.1, 10.0),
        drive("textureless", &paper, 0.9, 26.0),
        // The left door of the paper corridor is at y = 8 m: it crosses the left flow window from here.
        drive("door", &paper, 1.0, 3.3),
    ]
}

/// The pose `t` seconds into a stretch (the unicycle of method.md eq. (1), integrated finely), and ω there.
pub fn stretch_pose(s: &Stretch, t: f64) -> (RobotPose, f64) {
    let w = std::f64::consts::TAU / s.weave_period_s;
    let theta = |t: f64| s.start.theta + s.weave_rad * (w * t).sin();
    let steps = ((t / 0.005).ceil() as usize).max(1);
    let h = t / steps as f64;
    let (mut x, mut y) = (s.start.x, s.start.y);
    for i in 0..steps {
        let th = theta((i as f64 + 0.5) * h);
        x += s.v_m_s * th.sin() * h;
        y += s.v_m_s * th.cos() * h;
    }
    let omega = s.weave_rad * w * (w * t).cos();
    (
        RobotPose {
            x,
            y,
            theta: theta(t),
        },
        omega,
    )
}

fn seen(kind: HitKind, surface: Option<Surface>) -> &'static str {
    match (kind, surface) {
        (HitKind::LeftWall | HitKind::RightWall, Some(Surface::Textured)) => "textured",
        (HitKind::LeftWall | HitKind::RightWall, _) => "plain",
        (HitKind::Door, _) => "door",
        (HitKind::Floor, _) => "floor",
        (HitKind::Ceiling, _) => "ceiling",
        (HitKind::EndWall, _) => "end",
        (HitKind::Nothing, _) => "nothing",
    }
}

/// Records `frames` frames, `interval_s` apart, of every standard stretch with `camera` into
/// `dir/<W>x<H>/<stretch>/` (PNG frames and `truth.csv`); returns the stretch directories.
pub fn record_fixtures(
    dir: &Path,
    camera: &CameraParams,
    frames: u32,
    interval_s: f64,
) -> Result<Vec<PathBuf>, VisionError> {
    if !(interval_s.is_finite() && interval_s > 0.0) {
        return Err(VisionError::Invalid(format!(
            "record_fixtures: interval {interval_s} s must be > 0"
        )));
    }
    let model = CameraModel::new(camera)?;
    let (w, h) = model.image_size();
    let scale = w as f64 / 640.0;
    let fp = FlowParams::default();
    let pp = model.principal_point();
    let centres = [-1.0, 1.0].map(|sgn| {
        (
            pp.x + sgn * fp.window_offset_px * scale,
            pp.y + fp.window_center_y_px * scale,
        )
    });
    let mut out = Vec::new();
    for s in standard_stretches() {
        let sdir = dir.join(format!("{w}x{h}")).join(s.name);
        std::fs::create_dir_all(&sdir).map_err(|source| VisionError::Io {
            path: sdir.clone(),
            source,
        })?;
        let r = Renderer::new(&s.scene, camera)?;
        let p = sdir.join("truth.csv");
        let io = |p: &Path, e: csv::Error| VisionError::Codec {
            path: p.to_path_buf(),
            what: e.to_string(),
        };
        let mut csv = csv::Writer::from_path(&p).map_err(|e| io(&p, e))?;
        csv.write_record(TRUTH_COLUMNS).map_err(|e| io(&p, e))?;
        for k in 0..frames {
            let t = f64::from(k) * interval_s;
            let (pose, omega) = stretch_pose(&s, t);
            let file = format!("frame_{k:04}.png");
            r.render(&pose, u64::from(k))?.save_png(&sdir.join(&file))?;
            let hits = [
                r.hit_at(&pose, centres[0].0, centres[0].1)?,
                r.hit_at(&pose, centres[1].0, centres[1].1)?,
            ];
            csv.write_record([
                k.to_string(),
                file,
                format!("{t:.3}"),
                format!("{:.6}", pose.x),
                format!("{:.6}", pose.y),
                format!("{:.6}", pose.theta),
                format!("{:.6}", pose.x - s.scene.width_m / 2.0),
                format!("{:.3}", s.v_m_s),
                format!("{omega:.6}"),
                format!("{:.4}", hits[0].depth_m),
                format!("{:.4}", hits[1].depth_m),
                seen(hits[0].kind, hits[0].surface).to_string(),
                seen(hits[1].kind, hits[1].surface).to_string(),
            ])
            .map_err(|e| io(&p, e))?;
        }
        csv.flush().map_err(|source| VisionError::Io {
            path: p.clone(),
            source,
        })?;
        out.push(sdir);
    }
    Ok(out)
}

/// One row of a fixture's `truth.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRow {
    /// Frame number.
    pub seq: u64,
    /// Image file name (in the stretch directory).
    pub file: String,
    /// Time since the first frame, seconds.
    pub t_s: f64,
    /// True pose.
    pub pose: RobotPose,
    /// Lateral offset x̃ = x − d/2, metres.
    pub x_tilde_m: f64,
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Angular velocity ω, rad/s (positive clockwise from above).
    pub omega_rad_s: f64,
    /// Depths at the left and right flow-window centres, metres.
    pub z_m: [f64; 2],
    /// What the left and right window centres see.
    pub seen: [String; 2],
}

/// The columns of `truth.csv`, in order.
pub const TRUTH_COLUMNS: [&str; 13] = [
    "seq",
    "file",
    "t_s",
    "x_m",
    "y_m",
    "theta_rad",
    "x_tilde_m",
    "v_m_s",
    "omega_rad_s",
    "z_left_m",
    "z_right_m",
    "seen_left",
    "seen_right",
];

/// One `truth.csv` line as the csv crate reads it (by header name).
#[derive(serde::Deserialize)]
struct TruthRecord {
    seq: u64,
    file: String,
    t_s: f64,
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
    x_tilde_m: f64,
    v_m_s: f64,
    omega_rad_s: f64,
    z_left_m: f64,
    z_right_m: f64,
    seen_left: String,
    seen_right: String,
}

/// Reads a stretch's `truth.csv`.
pub fn read_truth(stretch_dir: &Path) -> Result<Vec<TruthRow>, VisionError> {
    let p = stretch_dir.join("truth.csv");
    let bad = |e: csv::Error| VisionError::Codec {
        path: p.clone(),
        what: e.to_string(),
    };
    let mut reader = csv::Reader::from_path(&p).map_err(|e| match e.into_kind() {
        csv::ErrorKind::Io(source) => VisionError::Io {
            path: p.clone(),
            source,
        },
        other => VisionError::Codec {
            path: p.clone(),
            what: format!("{other:?}"),
        },
    })?;
    if reader.headers().map_err(bad)?.iter().ne(TRUTH_COLUMNS) {
        return Err(VisionError::Codec {
            path: p.clone(),
            what: format!("the header is not {}", TRUTH_COLUMNS.join(",")),
        });
    }
    reader
        .deserialize::<TruthRecord>()
        .map(|r| {
            let r = r.map_err(bad)?;
            Ok(TruthRow {
                seq: r.seq,
                file: r.file,
                t_s: r.t_s,
                pose: RobotPose {
                    x: r.x_m,
                    y: r.y_m,
                    theta: r.theta_rad,
                },
                x_tilde_m: r.x_tilde_m,
                v_m_s: r.v_m_s,
                omega_rad_s: r.omega_rad_s,
                z_m: [r.z_left_m, r.z_right_m],
                seen: [r.seen_left, r.seen_right],
            })
        })
        .collect()
}
