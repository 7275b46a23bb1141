//! The perspective-line stage against the renderer's ground truth (poses, doors, invisible lines) and the
//! York Urban photographs' ground-truth vanishing points.

use std::path::Path;
use std::sync::Arc;

use agvd::clock::Time;
use agvd::sim::random::seeded;
use agvd::sim::scene::{Door, Side, Surface, WallSection};
use agvd::sim::{CorridorScene, Renderer};
use agvd::vision::{
    CameraModel, CameraParams, Frame, GrayImage, LineDetector, LineParams, LineStatus, RobotPose,
    VanishingParams,
};
use rand::RngExt;

/// The rendered corridors' width (`CorridorScene`'s default and the paper's), metres.
const WIDTH_M: f64 = 2.0;

/// The line stage with its default parameters, in the rendered corridor's width.
fn detector(model: &CameraModel) -> LineDetector {
    LineDetector::new(
        &LineParams::default(),
        &VanishingParams::default(),
        model,
        WIDTH_M,
    )
    .unwrap()
}

fn frame(img: GrayImage, seq: u64) -> Frame {
    Frame {
        seq,
        stamp: Time::from_millis(200 * seq),
        image: Arc::new(img),
    }
}

/// Outcome counts over a set of poses: accurate (|Δθ| < 0.5°, |Δx̃| < 2 cm, the pitch within 0.3° of the
/// rendering camera's), heading only (the heading accurate, no lateral offset), invalid, wrong (anything
/// reported but not accurate).
#[derive(Debug, Default)]
struct Tally {
    n: u32,
    accurate: u32,
    heading_only: u32,
    invalid: u32,
    wrong: u32,
    max_dtheta_deg: f64,
    max_dx_m: f64,
    max_dpitch_deg: f64,
    max_dwidth_m: f64,
}

impl Tally {
    fn add(&mut self, pose: &RobotPose, width: f64, est: &agvd::vision::LineEstimate) {
        self.add_pitched(pose, width, CameraParams::default().gamma_deg, est);
    }

    fn add_pitched(
        &mut self,
        pose: &RobotPose,
        width: f64,
        gamma_deg: f64,
        est: &agvd::vision::LineEstimate,
    ) {
        self.n += 1;
        match est.measurement {
            None => self.invalid += 1,
            Some(m) => {
                let dth = (m.heading_rad - pose.theta).to_degrees().abs();
                let dpitch = (m.pitch_rad.to_degrees() - gamma_deg).abs();
                self.max_dtheta_deg = self.max_dtheta_deg.max(dth);
                self.max_dpitch_deg = self.max_dpitch_deg.max(dpitch);
                let Some(x) = m.lateral_offset_m() else {
                    if dth < 0.5 && dpitch < 0.3 {
                        self.heading_only += 1;
                    } else {
                        self.wrong += 1;
                        eprintln!("wrong heading: {pose:?} → {m:?}");
                    }
                    return;
                };
                let dx = (x - (pose.x - width / 2.0)).abs();
                if let Some(l) = m.lines {
                    self.max_dwidth_m = self.max_dwidth_m.max((l.width_m - width).abs());
                }
                self.max_dx_m = self.max_dx_m.max(dx);
                if dth < 0.5 && dx < 0.02 && dpitch < 0.3 {
                    self.accurate += 1;
                } else {
                    self.wrong += 1;
                    eprintln!("wrong: {pose:?} → {m:?}");
                }
            }
        }
    }

    fn accurate_fraction(&self) -> f64 {
        f64::from(self.accurate) / f64::from(self.n)
    }
}

/// Poses over |x̃| ≤ 0.4 m, |θ| ≤ 10°: a 9×9 grid including the corners, and 40 seeded random ones.
fn sweep_poses() -> Vec<RobotPose> {
    let mut poses = Vec::new();
    for i in 0..9 {
        for j in 0..9 {
            poses.push(RobotPose {
                x: 1.0 - 0.4 + 0.1 * f64::from(i),
                y: 2.0 + 0.41 * f64::from(i * 9 + j),
                theta: (-10.0 + 2.5 * f64::from(j)).to_radians(),
            });
        }
    }
    let mut rng = seeded(7);
    for k in 0..40 {
        poses.push(RobotPose {
            x: 1.0 + 0.8 * (rng.random::<f64>() - 0.5),
            y: 3.0 + 0.9 * f64::from(k),
            theta: (20.0 * (rng.random::<f64>() - 0.5)).to_radians(),
        });
    }
    poses
}

/// The same poses in sequence without resetting: each frame starts from the previous pose's lines (a
/// jump), so tracking must fail safe and hand over to the acquisition.
#[test]
fn pose_jumps_between_frames_never_give_wrong_numbers() {
    let scene = CorridorScene::default();
    let cam = CameraParams::default();
    let r = Renderer::new(&scene, &cam).unwrap();
    let model = CameraModel::new(&cam).unwrap();
    let mut det = detector(&model);
    let mut t = Tally::default();
    for (k, pose) in sweep_poses().iter().enumerate() {
        let e = det.process(&frame(r.render(pose, k as u64).unwrap(), k as u64));
        t.add(pose, scene.width_m, &e);
    }
    println!("640x480 jumps: {t:?}");
    assert!(t.accurate_fraction() >= 0.95, "{t:?}");
    assert_eq!(t.wrong, 0, "{t:?}");
}

fn sweep(cam: &CameraParams) -> Tally {
    let scene = CorridorScene::default();
    let r = Renderer::new(&scene, cam).unwrap();
    let model = CameraModel::new(cam).unwrap();
    let mut det = detector(&model);
    let mut t = Tally::default();
    for (k, pose) in sweep_poses().iter().enumerate() {
        let img = r.render(pose, k as u64).unwrap();
        det.reset();
        let e = det.process(&frame(img, k as u64));
        assert_eq!(e.seq, k as u64);
        assert_eq!(e.valid(), e.status == LineStatus::Valid);
        if let Some(l) = e.measurement.and_then(|m| m.lines) {
            // The paper's metric sensor coordinates: pixels ÷ α (square pixels here).
            let a = cam.alpha_y_px_per_m;
            assert!((l.sensor_lines[0].b * a - l.left.b).abs() < 1e-9);
            assert!((l.sensor_lines[1].m - l.right.m).abs() < 1e-12);
        }
        t.add(pose, scene.width_m, &e);
    }
    t
}

#[test]
fn posture_from_lines_at_the_paper_camera_640x480() {
    let t = sweep(&CameraParams::default());
    println!("640x480 sweep: {t:?}");
    assert!(t.accurate_fraction() >= 0.95, "{t:?}");
    assert_eq!(t.wrong, 0, "{t:?}");
}

#[test]
fn posture_from_lines_at_320x240() {
    let t = sweep(&CameraParams::default().scaled(0.5));
    println!("320x240 sweep: {t:?}");
    assert!(t.accurate_fraction() >= 0.95, "{t:?}");
    assert_eq!(t.wrong, 0, "{t:?}");
}

/// A drive along the paper's corridor (textured half with doors on both sides, then plain walls), weaving
/// across the centreline, with tracking between frames.
#[test]
fn tracking_along_a_corridor_with_doors() {
    let scene = CorridorScene::paper_experiment(40.0);
    let cam = CameraParams::default();
    let r = Renderer::new(&scene, &cam).unwrap();
    let model = CameraModel::new(&cam).unwrap();
    let mut det = detector(&model);
    let mut t = Tally::default();
    let mut tracked = 0;
    for k in 0..120u64 {
        let s = k as f64 * 0.3;
        let pose = RobotPose {
            x: 1.0 + 0.35 * (s / 3.0).sin(),
            y: 1.0 + s,
            theta: 0.15 * (s / 3.0).cos(),
        };
        let e = det.process(&frame(r.render(&pose, k).unwrap(), k));
        if e.measurement.is_some_and(|m| m.tracked) {
            tracked += 1;
        }
        t.add(&pose, scene.width_m, &e);
    }
    println!("corridor drive: {t:?}, tracked {tracked}");
    assert!(t.accurate_fraction() >= 0.95, "{t:?}");
    assert_eq!(t.wrong, 0, "{t:?}");
    assert!(tracked > 60, "tracking used on {tracked} frames");
}

/// A door right at the floor–wall boundary in view: the gap interrupts the left line (and flips its
/// polarity there); the estimate stays accurate or says invalid.
#[test]
fn doors_do_not_bias_the_lines() {
    let scene = CorridorScene {
        doors: (0..8)
            .map(|i| Door {
                side: if i % 2 == 0 { Side::Left } else { Side::Right },
                y_m: 4.0 + 1.3 * f64::from(i),
                ..Door::default()
            })
            .collect(),
        ..CorridorScene::default()
    };
    let cam = CameraParams::default();
    let r = Renderer::new(&scene, &cam).unwrap();
    let model = CameraModel::new(&cam).unwrap();
    let mut det = detector(&model);
    let mut t = Tally::default();
    for k in 0..30u64 {
        let pose = RobotPose {
            x: 0.8 + 0.015 * k as f64,
            y: 0.5 + 0.2 * k as f64,
            theta: (-6.0 + 0.4 * k as f64).to_radians(),
        };
        det.reset();
        t.add(
            &pose,
            scene.width_m,
            &det.process(&frame(r.render(&pose, k).unwrap(), k)),
        );
    }
    println!("doors: {t:?}");
    assert_eq!(t.wrong, 0, "{t:?}");
    assert!(t.accurate_fraction() >= 0.9, "{t:?}");
}

#[test]
fn invalid_where_the_lines_are_not_visible() {
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let mut det = detector(&model);
    // A blank (lens cap) or black frame.
    for g in [0u8, 128] {
        let e = det.process(&frame(GrayImage::filled(640, 480, g), 0));
        assert!(!e.valid(), "{e:?}");
    }
    // A frame of the wrong size.
    let e = det.process(&frame(GrayImage::filled(320, 240, 90), 1));
    assert_eq!(e.status, LineStatus::WrongSize);
    // No floor–wall contrast (floor painted like the walls, plain walls): only the ceiling lines remain,
    // above the horizon; they must not be taken for floor lines.
    let plain = vec![WallSection {
        y_start_m: 0.0,
        y_end_m: 60.0,
        surface: Surface::Plain,
    }];
    let scene = CorridorScene {
        floor_albedo: 170.0,
        floor_texture_contrast: 0.0,
        left_wall: plain.clone(),
        right_wall: plain,
        ceiling_albedo: 250.0,
        ..CorridorScene::default()
    };
    let r = Renderer::new(&scene, &cam).unwrap();
    for k in 0..10u64 {
        let pose = RobotPose {
            x: 0.7 + 0.06 * k as f64,
            y: 5.0 + k as f64,
            theta: (-8.0 + 1.6 * k as f64).to_radians(),
        };
        det.reset();
        let e = det.process(&frame(r.render(&pose, k).unwrap(), k));
        assert!(!e.valid(), "{pose:?}: {e:?}");
    }
    // Facing a wall (60°, 75°): the corridor's lines leave the view; whatever is reported must be true.
    let r = Renderer::new(&CorridorScene::default(), &cam).unwrap();
    let mut t = Tally::default();
    for (k, deg) in [60.0f64, 75.0, -60.0, -75.0].into_iter().enumerate() {
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: deg.to_radians(),
        };
        det.reset();
        t.add(
            &pose,
            2.0,
            &det.process(&frame(r.render(&pose, k as u64).unwrap(), 0)),
        );
    }
    assert_eq!(t.invalid, 4, "{t:?}");
}

/// The York Urban photographs with their intrinsics (focal length and principal point; the default −5°
/// pitch is only a prior): whatever heading the line stage reports comes from a vanishing point within
/// 20 px of the truth (the bound for a confident answer), on every photograph; and the three
/// fixture photographs, whose forward point is in the frame, give one within 10 px.
#[test]
fn york_urban_vanishing_points() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/york-urban");
    let gt: toml::Value =
        toml::from_str(&std::fs::read_to_string(dir.join("ground-truth.toml")).unwrap()).unwrap();
    let c = &gt["camera"];
    let (f, cx, cy) = (
        c["focal_px"].as_float().unwrap(),
        c["cx"].as_float().unwrap(),
        c["cy"].as_float().unwrap(),
    );
    let cam = CameraParams {
        alpha_x_px_per_m: f / 0.0054,
        alpha_y_px_per_m: f / 0.0054,
        principal_x_px: cx,
        principal_y_px: cy,
        ..CameraParams::default()
    };
    let model = CameraModel::new(&cam).unwrap();
    let mut det = detector(&model);
    let (mut reported, mut near) = (0, 0);
    for im in gt["image"].as_array().unwrap() {
        let file = im["file"].as_str().unwrap();
        let vp = im["forward_vanishing_point"].as_array().unwrap();
        let (gx, gy) = (vp[0].as_float().unwrap(), vp[1].as_float().unwrap());
        let img = GrayImage::load(&dir.join(file)).unwrap();
        let (vs, ls, m) = det.measure_once(&img);
        let fixture = ["P1040811.jpg", "P1040826.jpg", "P1020839.jpg"].contains(&file);
        let Some(m) = m else {
            assert!(!fixture, "{file}: {vs:?} {ls:?}");
            continue;
        };
        reported += 1;
        let (x, y) = (m.vanishing_point.x + cx, m.vanishing_point.y + cy);
        let err = (x - gx).hypot(y - gy);
        println!(
            "{file}: {ls:?}, vanishing point ({x:.1}, {y:.1}), truth ({gx}, {gy}), error {err:.1} px"
        );
        assert!(err <= 20.0, "{file}: a confident answer {err:.1} px off");
        if err <= 10.0 {
            near += 1;
        }
        if fixture {
            assert!(err < 10.0, "{file}: error {err:.1} px");
        }
    }
    println!("York: {reported} headings reported, {near} within 10 px");
}

/// A glossy floor: below each floor–wall boundary the floor mirrors the wall above it (reflections of the
/// wall texture, door frames and ceiling lines, and a weaker boundary). The lines stay accurate or invalid.
#[test]
fn floor_reflections_are_not_taken_for_lines() {
    let scene = CorridorScene::paper_experiment(40.0);
    let cam = CameraParams::default();
    let r = Renderer::new(&scene, &cam).unwrap();
    let model = CameraModel::new(&cam).unwrap();
    let pp = model.principal_point();
    let mut det = detector(&model);
    let mut t = Tally::default();
    for k in 0..20u64 {
        let pose = RobotPose {
            x: 0.75 + 0.025 * k as f64,
            y: 2.0 + 0.7 * k as f64,
            theta: (-8.0 + 0.8 * k as f64).to_radians(),
        };
        let mut img = r.render(&pose, k).unwrap();
        let l = model.floor_line(&pose, 0.0).unwrap();
        let rl = model.floor_line(&pose, scene.width_m).unwrap();
        let vp = l.intersect(&rl).unwrap();
        let (w, h) = (img.width(), img.height());
        let src = img.clone();
        for u in 0..w {
            let rx = u as f64 - pp.x;
            let line = if rx < vp.x { l } else { rl };
            let vb = line.y_at(rx) + pp.y;
            for v in (vb.ceil().max(0.0) as usize)..h {
                let vm = 2.0 * vb - v as f64;
                if vm < 0.0 {
                    break;
                }
                let (a, b) = (
                    f64::from(src.get(u, v).unwrap()),
                    f64::from(src.get(u, vm.round() as usize).unwrap()),
                );
                img.data_mut()[v * w + u] = (0.75 * a + 0.35 * b).round().clamp(0.0, 255.0) as u8;
            }
        }
        det.reset();
        t.add(&pose, scene.width_m, &det.process(&frame(img, k)));
    }
    println!("reflections: {t:?}");
    // Mirrored in the image about each boundary line (not about the floor plane, as a real floor
    // would), every structure below the boundaries doubles into a second corridor whose own
    // vanishing point lies below the horizon. Two competing vanishing points must be refused, never
    // answered wrongly (issue 13, item 3): nothing reported is wrong. Where the real corridor's
    // upper half outweighs the mirror, it still measures: at least half the frames give the heading.
    assert_eq!(t.wrong, 0, "{t:?}");
    assert!(2 * (t.accurate + t.heading_only) >= t.n, "{t:?}");
}

/// Floor tiles and a skirting board: grout lines every 0.6 m (one on the centreline) and the board's
/// top edge 8 cm up the walls all run to the vanishing point, below it, left and right, as the
/// floor–wall lines do. Taken for a floor–wall line, a grout line 0.4 m inside the wall makes the
/// floor 1.6 m wide instead of 2 m (and the skirting's top, read as a floor line, 35 % wider), so the
/// width check refuses them: the sweep stays accurate, and nothing wrong is reported.
#[test]
fn tiles_and_skirting_are_not_taken_for_floor_wall_lines() {
    let mut scene = CorridorScene::default();
    scene.clutter.tiles.enabled = true;
    scene.clutter.skirting.enabled = true;
    let cam = CameraParams::default();
    let r = Renderer::new(&scene, &cam).unwrap();
    let model = CameraModel::new(&cam).unwrap();
    let mut det = detector(&model);
    let mut t = Tally::default();
    let mut worst_width = 0.0f64;
    for (k, pose) in sweep_poses().iter().enumerate() {
        det.reset();
        let img = r.render(pose, k as u64).unwrap();
        let e = det.process(&frame(img, k as u64));
        if let Some(l) = e.measurement.and_then(|m| m.lines) {
            worst_width = worst_width.max((l.width_m - WIDTH_M).abs());
        }
        t.add(pose, scene.width_m, &e);
    }
    println!("tiles and skirting: {t:?}, worst width error {worst_width:.3} m");
    assert_eq!(t.wrong, 0, "{t:?}");
    assert!(t.accurate_fraction() >= 0.9, "{t:?}");
}
