//! The renderer's realism features, each checked against an independent truth: the geometry of the
//! pinhole projection (`CameraModel::project`, which shares no code with the ray caster), the
//! scene's own layout, or a measurement made on the rendered image.
//!
//! - Clutter: skirting boards, door frames, posters, ceiling lights, floor tiles, reflections.
//! - Exposure drift: the gain measured on a flat patch is the configured law.
//! - Vibration: pitch and roll measured from the end wall's base line in each frame are the
//!   renderer's per-frame truth, and their RMS over many frames is the configured one.
//! - Lens distortion: a distorted frame, undistorted, matches the pinhole frame within a bound argued
//!   from interpolation; a straight world line is straight again after undistortion; ground truth
//!   takes the distorted image's pixel coordinates.
//! - Determinism: same seed, same bytes, whatever the number of threads.
//! - Config: every key is validated under its own name; unknown keys are denied.

use agvd::sim::render::Material;
use agvd::sim::scene::{Side, Surface, WallSection};
use agvd::sim::{CorridorScene, Renderer, Vibration};
use agvd::vision::{CameraModel, CameraParams, GrayImage, RobotPose, Undistorter};
use nalgebra::{Vector2, Vector3};

/// A corridor whose every surface is flat: plain walls, untextured floor, no lighting variation, no
/// noise, no doors. Grey levels are then exactly the albedos.
fn flat(length_m: f64) -> CorridorScene {
    CorridorScene {
        length_m,
        left_wall: vec![WallSection {
            y_start_m: 0.0,
            y_end_m: length_m,
            surface: Surface::Plain,
        }],
        right_wall: vec![WallSection {
            y_start_m: 0.0,
            y_end_m: length_m,
            surface: Surface::Plain,
        }],
        doors: Vec::new(),
        floor_texture_contrast: 0.0,
        light_variation: 0.0,
        noise_sigma: 0.0,
        ..CorridorScene::default()
    }
}

/// The paper's camera tilted 10° up, so that the walls up to door height and the ceiling are in view
/// a few metres ahead.
fn camera_up() -> CameraParams {
    CameraParams {
        gamma_deg: 10.0,
        ..CameraParams::default()
    }
}

/// Pixel (u, v) of world point `p` seen from `pose` by the pinhole camera `cam`.
fn pixel(cam: &CameraModel, pose: &RobotPose, p: [f64; 3]) -> Vector2<f64> {
    let r = cam
        .project(pose, &Vector3::new(p[0], p[1], p[2]))
        .expect("in front of the camera");
    cam.pixel_from_r(r)
}

/// The grey level of the pixel nearest to `px`.
fn at(img: &GrayImage, px: Vector2<f64>) -> f64 {
    assert!(px.x >= 0.0 && px.y >= 0.0, "{px:?} outside the image");
    let (u, v) = (px.x.round() as usize, px.y.round() as usize);
    f64::from(
        img.get(u, v)
            .unwrap_or_else(|| panic!("({u}, {v}) outside")),
    )
}

fn renderer(scene: &CorridorScene, cam: &CameraParams) -> Renderer {
    Renderer::new(scene, cam).unwrap()
}

#[test]
fn skirting_is_darker_just_above_the_floor() {
    let mut scene = flat(20.0);
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 1.0,
        theta: 0.0,
    };
    let plain = renderer(&scene, &cam).render(&pose, 0).unwrap();
    scene.clutter.skirting.enabled = true;
    let sk = &scene.clutter.skirting;
    let (height, albedo) = (sk.height_m, sk.albedo);
    let r = renderer(&scene, &cam);
    let img = r.render(&pose, 0).unwrap();
    for wall_x in [0.0, 2.0] {
        // 3.5 m to 6 m ahead (the walls 1 m away are in view beyond 2.8 m).
        for y in [4.5, 5.5, 7.0] {
            // Half-way up the board: its albedo (lit ×1); without the board, the wall's.
            let inside = pixel(&model, &pose, [wall_x, y, height / 2.0]);
            assert_eq!(at(&img, inside), albedo.round(), "x {wall_x} y {y}");
            assert_eq!(at(&plain, inside), scene.wall_albedo);
            // Above the board (by its own height again): the wall.
            let above = pixel(&model, &pose, [wall_x, y, 2.0 * height]);
            assert_eq!(at(&img, above), scene.wall_albedo, "x {wall_x} y {y}");
            let hit = r.hit_at(&pose, inside.x, inside.y).unwrap();
            assert_eq!(hit.material, Material::Skirting);
        }
    }
}

#[test]
fn door_frames_surround_the_doors() {
    let mut scene = flat(20.0);
    scene.doors = vec![agvd::sim::scene::Door {
        side: Side::Left,
        y_m: 5.5,
        ..Default::default()
    }];
    scene.clutter.door_frames.enabled = true;
    scene.clutter.door_frames.width_m = 0.15;
    let (fw, fa) = (
        scene.clutter.door_frames.width_m,
        scene.clutter.door_frames.albedo,
    );
    let cam = camera_up();
    let model = CameraModel::new(&cam).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 1.0,
        theta: 0.0,
    };
    let img = renderer(&scene, &cam).render(&pose, 0).unwrap();
    let d = &scene.doors[0];
    let half = d.width_m / 2.0;
    // Both jambs, half-way across the frame, and the lintel over the gap: the frame's grey.
    for p in [
        [0.0, d.y_m - half - fw / 2.0, 1.0],
        [0.0, d.y_m + half + fw / 2.0, 1.0],
        [0.0, d.y_m, d.height_m + fw / 2.0],
    ] {
        assert_eq!(at(&img, pixel(&model, &pose, p)), fa.round(), "{p:?}");
    }
    // The gap is the door's grey; beyond the frame, the wall's.
    assert_eq!(
        at(&img, pixel(&model, &pose, [0.0, d.y_m, 1.0])),
        scene.door_albedo
    );
    for p in [
        [0.0, d.y_m - half - fw - 0.06, 1.0],
        [0.0, d.y_m + half + fw + 0.06, 1.0],
        [0.0, d.y_m, d.height_m + fw + 0.04],
    ] {
        assert_eq!(
            at(&img, pixel(&model, &pose, p)),
            scene.wall_albedo,
            "{p:?}"
        );
    }
}

#[test]
fn posters_are_where_the_scene_says() {
    let mut scene = CorridorScene::paper_experiment(30.0);
    scene.noise_sigma = 0.0;
    scene.light_variation = 0.0;
    scene.clutter.posters.enabled = true;
    scene.clutter.door_frames.enabled = true;
    let posters = scene.posters();
    // Deterministic, on both walls, clear of the doors, contrasting with the wall.
    assert_eq!(posters, scene.posters());
    assert!(posters.len() >= 8, "{}", posters.len());
    for side in [Side::Left, Side::Right] {
        assert!(posters.iter().any(|p| p.side == side));
    }
    for p in &posters {
        assert!((p.albedo - scene.wall_albedo).abs() >= 30.0);
        for d in scene.doors.iter().filter(|d| d.side == p.side) {
            assert!(p.y1_m < d.y_m - d.width_m / 2.0 || p.y0_m > d.y_m + d.width_m / 2.0);
        }
    }
    let cam = camera_up();
    let model = CameraModel::new(&cam).unwrap();
    let r = renderer(&scene, &cam);
    let mut checked = 0;
    for p in posters.iter().filter(|p| p.y0_m > 4.0 && p.y1_m < 28.0) {
        let wall_x = match p.side {
            Side::Left => 0.0,
            Side::Right => 2.0,
        };
        let yc = (p.y0_m + p.y1_m) / 2.0;
        let pose = RobotPose {
            x: 1.0,
            y: yc - 3.5,
            theta: 0.0,
        };
        let img = r.render(&pose, 0).unwrap();
        let zc = (p.z0_m + p.z1_m) / 2.0;
        // Its centre shows its grey (on a plain wall exactly; on a textured one the poster hides
        // the texture), 0.1 m beyond its edge the wall.
        let centre = pixel(&model, &pose, [wall_x, yc, zc]);
        assert_eq!(at(&img, centre), p.albedo.round(), "{p:?}");
        let hit = r.hit_at(&pose, centre.x, centre.y).unwrap();
        assert_eq!(hit.material, Material::Poster);
        let beyond = pixel(&model, &pose, [wall_x, yc, p.z0_m - 0.1]);
        assert_eq!(
            r.hit_at(&pose, beyond.x, beyond.y).unwrap().material,
            Material::Wall
        );
        if scene.surface_at(p.side, yc) == Surface::Plain {
            assert_eq!(at(&img, beyond), scene.wall_albedo, "{p:?}");
        }
        checked += 1;
    }
    assert!(checked >= 4, "{checked}");
}

#[test]
fn ceiling_lights_are_bright_at_their_spacing() {
    let mut scene = flat(30.0);
    scene.clutter.ceiling_lights.enabled = true;
    let l = scene.clutter.ceiling_lights.clone();
    let cam = camera_up();
    let model = CameraModel::new(&cam).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 1.0,
        theta: 0.0,
    };
    let r = renderer(&scene, &cam);
    let img = r.render(&pose, 0).unwrap();
    let (h, mid) = (scene.ceiling_height_m, scene.width_m / 2.0);
    let lights = scene.light_positions();
    assert_eq!(lights[..4], [0.0, 3.0, 6.0, 9.0]);
    for &y in lights.iter().filter(|&&y| y > 7.0 && y < 16.0) {
        assert_eq!(at(&img, pixel(&model, &pose, [mid, y, h])), l.albedo, "{y}");
        // Inside its rectangle near the corners: lit; just outside: the ceiling.
        let (hw, hl) = (l.width_m / 2.0, l.length_m / 2.0);
        let inside = pixel(&model, &pose, [mid + 0.7 * hw, y + 0.8 * hl, h]);
        assert_eq!(at(&img, inside), l.albedo, "{y}");
        for p in [
            [mid + hw + 0.08, y, h],
            [mid, y + l.length_m / 2.0 + 0.2, h],
        ] {
            assert_eq!(at(&img, pixel(&model, &pose, p)), scene.ceiling_albedo);
        }
        // Half-way between lights: the ceiling.
        let between = pixel(&model, &pose, [mid, y + scene.light_spacing_m / 2.0, h]);
        assert_eq!(at(&img, between), scene.ceiling_albedo);
        assert_eq!(
            r.hit_at(
                &pose,
                pixel(&model, &pose, [mid, y, h]).x,
                pixel(&model, &pose, [mid, y, h]).y
            )
            .unwrap()
            .material,
            Material::CeilingLight
        );
    }
}

/// The column of the grout-free floor and the geometry of one image column: the floor line x = `x`
/// seen from `pose`, its row at distance `y`.
fn floor_row(model: &CameraModel, pose: &RobotPose, x: f64, y: f64) -> Vector2<f64> {
    pixel(model, pose, [x, y, 0.0])
}

#[test]
fn grout_lines_at_the_predicted_image_rows_and_columns() {
    let mut scene = flat(20.0);
    scene.clutter.tiles.enabled = true;
    let t = scene.clutter.tiles.clone();
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 1.0,
        theta: 0.0,
    };
    let img = renderer(&scene, &cam).render(&pose, 0).unwrap();
    let (floor, grout) = (scene.floor_albedo, t.grout_albedo);
    // Transverse lines (y = origin + k·size) along the floor line x = 1.3 (mid-tile: the longitudinal
    // lines are at x̃ = 0, ±0.6, i.e. x = 1.0, 1.6, 0.4).
    let x = 1.0 + t.size_m / 2.0;
    let mut lines = 0;
    for k in 1..20 {
        let y = t.origin_y_m + k as f64 * t.size_m;
        let ahead = y - pose.y;
        if !(1.2..=4.0).contains(&ahead) {
            continue;
        }
        let p = floor_row(&model, &pose, x, y);
        let u = p.x.round() as usize;
        let col = |v: usize| f64::from(img.get(u, v).unwrap());
        // The darkest pixel of the column near the predicted row is within a pixel of it.
        let v0 = p.y.round() as usize;
        let v_min = (v0 - 4..=v0 + 4)
            .min_by(|&a, &b| col(a).total_cmp(&col(b)))
            .unwrap();
        assert!(
            (v_min as f64 - p.y).abs() <= 1.0,
            "line at {y} m: darkest row {v_min}, predicted {:.2}",
            p.y
        );
        // Mid-tile the floor is untouched.
        let mid = floor_row(&model, &pose, x, y + t.size_m / 2.0);
        assert_eq!(at(&img, mid), floor, "mid-tile after {y}");
        // The grout's ink: with box-filtered coverage, Σ (floor − I)·(pixel footprint along y)
        // over the rows around the line is (floor − grout)·grout_width (±rounding).
        if ahead <= 2.5 {
            let footprint = |v: f64| {
                // Floor distance of row v, from the geometry: invert by bisection on y.
                let (mut lo, mut hi) = (pose.y + 0.5, pose.y + 20.0);
                for _ in 0..60 {
                    let m = (lo + hi) / 2.0;
                    if floor_row(&model, &pose, x, m).y > v {
                        lo = m;
                    } else {
                        hi = m;
                    }
                }
                (lo + hi) / 2.0
            };
            let ink: f64 = (v0 - 4..=v0 + 4)
                .map(|v| {
                    let w = (footprint(v as f64 - 0.5) - footprint(v as f64 + 0.5)).abs();
                    (floor - col(v)) * w
                })
                .sum();
            let want = (floor - grout) * t.grout_width_m;
            assert!(
                (ink - want).abs() < 0.25 * want,
                "line at {y} m: ink {ink:.5}, want {want:.5}"
            );
        }
        lines += 1;
    }
    assert!(lines >= 4, "{lines}");
    // Longitudinal lines (x̃ = 0.6, x = 1.6) along a row 2 m ahead: the darkest column is within a
    // pixel of the projection.
    for x_line in [1.0 + t.size_m, 1.0 - t.size_m] {
        let p = floor_row(&model, &pose, x_line, pose.y + 2.15);
        let v = p.y.round() as usize;
        let row = |u: usize| f64::from(img.get(u, v).unwrap());
        let u0 = p.x.round() as usize;
        let u_min = (u0 - 4..=u0 + 4)
            .min_by(|&a, &b| row(a).total_cmp(&row(b)))
            .unwrap();
        assert!((u_min as f64 - p.x).abs() <= 1.0, "{u_min} vs {:.2}", p.x);
        assert!(row(u_min) < floor - 3.0, "{}", row(u_min));
    }
}

#[test]
fn reflections_mirror_the_ceiling_lights() {
    let mut scene = flat(30.0);
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 1.0,
        theta: 0.0,
    };
    let dry = renderer(&scene, &cam).render(&pose, 0).unwrap();
    scene.clutter.reflections.enabled = true;
    let rf = scene.clutter.reflections.clone();
    let l = scene.clutter.ceiling_lights.clone();
    let wet = renderer(&scene, &cam).render(&pose, 0).unwrap();
    let h = scene.ceiling_height_m;
    // The mirror image of a light is the light mirrored below the floor (z = −H): the camera sees
    // it where that point projects. There the floor brightens by strength × albedo × the blurred
    // footprint at the light's centre: the ramps (half-size + blur − 0) / (2 blur), clamped to 1.
    let ramp = |half: f64| ((half + rf.blur_m) / (2.0 * rf.blur_m)).min(1.0);
    let want = rf.strength * l.albedo * ramp(l.width_m / 2.0) * ramp(l.length_m / 2.0);
    for y in [12.0, 15.0] {
        let p = pixel(&model, &pose, [1.0, y, -h]);
        let gain = at(&wet, p) - at(&dry, p);
        assert!(
            (gain - want).abs() <= 1.5,
            "light at {y}: +{gain}, want {want}"
        );
        // Between two lights' images: nothing.
        let q = pixel(&model, &pose, [1.0, y + 1.5, -h]);
        assert_eq!(at(&wet, q), at(&dry, q), "between lights after {y}");
    }
}

#[test]
fn exposure_gain_measured_on_a_flat_patch_is_the_configured_law() {
    let mut scene = flat(20.0);
    scene.exposure.drift_stops = 0.3;
    scene.exposure.period_frames = 10.0;
    let (stops, period) = (scene.exposure.drift_stops, scene.exposure.period_frames);
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let r = renderer(&scene, &cam);
    let pose = RobotPose {
        x: 1.0,
        y: 1.0,
        theta: 0.0,
    };
    // A patch of the left wall (albedo 170, lit ×1, no noise).
    let patch: Vec<Vector2<f64>> = (0..5)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| {
            pixel(
                &model,
                &pose,
                [0.0, 4.0 + 0.2 * f64::from(i), 0.3 + 0.1 * f64::from(j)],
            )
        })
        .collect();
    let mut levels = Vec::new();
    for k in 0..400u64 {
        let img = r.render(&pose, k).unwrap();
        let mean = patch.iter().map(|&p| at(&img, p)).sum::<f64>() / patch.len() as f64;
        let g = r.exposure_gain(k);
        // The patch is 170·g rounded: measured gain within half a grey level.
        assert!(
            (mean / scene.wall_albedo - g).abs() <= 0.5 / scene.wall_albedo + 1e-9,
            "frame {k}: measured {} vs {g}",
            mean / scene.wall_albedo
        );
        assert!(g >= 2f64.powf(-stops) - 1e-12 && g <= 2f64.powf(stops) + 1e-12);
        if k % period as u64 == 0 {
            levels.push(g.log2() / stops);
        }
    }
    // The law between the levels at k = m·P: smoothstep in log-gain, so half-way it is the mean.
    for m in 0..20u64 {
        let (a, b) = (r.exposure_gain(m * 10), r.exposure_gain(m * 10 + 10));
        let half = r.exposure_gain(m * 10 + 5);
        assert!((half.log2() - (a.log2() + b.log2()) / 2.0).abs() < 1e-12);
    }
    // The levels are uniform in [−1, 1]: mean ≈ 0 (σ = 0.577/√40 = 0.09), and they span it.
    let mean = levels.iter().sum::<f64>() / levels.len() as f64;
    assert!(mean.abs() < 0.3, "{mean}");
    assert!(levels.iter().any(|&l| l > 0.7) && levels.iter().any(|&l| l < -0.7));
    // Off, the gain is 1; another seed, another drift.
    assert_eq!(renderer(&flat(20.0), &cam).exposure_gain(17), 1.0);
    let other = renderer(
        &CorridorScene {
            seed: 9,
            ..scene.clone()
        },
        &cam,
    );
    assert_ne!(other.exposure_gain(17), r.exposure_gain(17));
}

/// The end wall's base line in `img` (floor below, end wall above), fitted over the columns
/// `cx ± half` by least squares: (slope dv/du, row at the principal column). Each column's row is the
/// crossing of the grey level half-way between the two albedos, interpolated between pixels.
fn end_wall_line(img: &GrayImage, model: &CameraModel, half: f64, mid_level: f64) -> (f64, f64) {
    let c = model.principal_point();
    let (mut n, mut su, mut sv, mut suu, mut suv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut u = (c.x - half).ceil() as usize;
    while (u as f64) <= c.x + half {
        let col = |v: usize| f64::from(img.get(u, v).unwrap());
        let v = (1..img.height())
            .find(|&v| col(v - 1) > mid_level && col(v) <= mid_level && v as f64 > c.y - 100.0)
            .expect("an end-wall edge in the column");
        let row = (v - 1) as f64 + (col(v - 1) - mid_level) / (col(v - 1) - col(v));
        let x = u as f64 - c.x;
        n += 1.0;
        su += x;
        sv += row;
        suu += x * x;
        suv += x * row;
        u += 1;
    }
    let slope = (n * suv - su * sv) / (n * suu - su * su);
    (slope, (sv - slope * su) / n)
}

/// Pitch jitter (rad) and roll (rad) measured from the end wall's base line at `distance` ahead,
/// camera at height h pitched by `gamma` nominally: the base is atan(h / D) below the horizon, so the
/// rolled line's row c at the principal column (c / cos φ after the roll) is f tan(atan(h/D) + γ').
fn measure_attitude(
    img: &GrayImage,
    model: &CameraModel,
    distance: f64,
    half: f64,
    mid_level: f64,
) -> (f64, f64) {
    let (slope, row) = end_wall_line(img, model, half, mid_level);
    let roll = -slope.atan();
    let ry = (row - model.principal_point().y) * roll.cos();
    let p = model.params();
    let gamma = (ry / model.focal_y_px()).atan() - (p.mount_height_m / distance).atan();
    (gamma - p.gamma_deg.to_radians(), roll)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn lag1(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var: f64 = v.iter().map(|x| (x - m).powi(2)).sum();
    v.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>() / var
}

#[test]
fn white_vibration_measured_in_the_images_has_the_configured_rms() {
    let scene = flat(10.0);
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let vib = Vibration {
        pitch_rms_deg: 0.3,
        roll_rms_deg: 0.4,
        ..Vibration::default()
    };
    let r = renderer(&scene, &cam).with_vibration(&vib).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 6.0,
        theta: 0.0,
    };
    let mid = (scene.floor_albedo + scene.end_albedo) / 2.0;
    let (mut pitch, mut roll) = (Vec::new(), Vec::new());
    const N: u64 = 400;
    for k in 0..N {
        let img = r.render(&pose, k).unwrap();
        let (dp, dr) = measure_attitude(&img, &model, 4.0, 200.0, mid);
        let truth = r.camera_jitter(&pose, k);
        // Each frame's measurement is the renderer's truth, to the edge's precision: the 2×2
        // supersampling puts a near-horizontal edge's row on a half-pixel grid, so over the 400 columns
        // a nearly level line's slope is off by up to 0.5 px / 400 px = 0.07°.
        assert!(
            (dp - truth.pitch_rad).abs().to_degrees() < 0.02,
            "frame {k}: pitch {} vs {}",
            dp.to_degrees(),
            truth.pitch_rad.to_degrees()
        );
        assert!(
            (dr - truth.roll_rad).abs().to_degrees() < 0.1,
            "frame {k}: roll {} vs {}",
            dr.to_degrees(),
            truth.roll_rad.to_degrees()
        );
        pitch.push(dp.to_degrees());
        roll.push(dr.to_degrees());
    }
    // The sample RMS of N independent N(0, σ²) draws has relative standard deviation 1/√(2N) = 3.5 %
    // for N = 400: within 14 % (4 σ) of the configured RMS. The measurement error (< 0.1°, typically
    // a few hundredths) adds under 3 % in quadrature. White: neighbouring frames are uncorrelated (|ρ₁| < 4/√N = 0.2).
    for (name, v, want) in [
        ("pitch", &pitch, vib.pitch_rms_deg),
        ("roll", &roll, vib.roll_rms_deg),
    ] {
        let got = rms(v);
        assert!(
            (got / want - 1.0).abs() < 0.14,
            "{name}: RMS {got:.3}° vs {want}°"
        );
        assert!(lag1(v).abs() < 0.2, "{name}: ρ₁ = {}", lag1(v));
    }
    // Pitch alone (the per-row ray tables, no roll): the same truth.
    let r = renderer(&scene, &cam)
        .with_vibration(&Vibration {
            pitch_rms_deg: 0.5,
            ..Vibration::default()
        })
        .unwrap();
    for k in 0..20 {
        let (dp, dr) = measure_attitude(&r.render(&pose, k).unwrap(), &model, 4.0, 200.0, mid);
        assert!(
            (dp - r.camera_jitter(&pose, k).pitch_rad)
                .abs()
                .to_degrees()
                < 0.02
        );
        assert!(dr.abs().to_degrees() < 0.02);
    }
}

#[test]
fn bump_pitching_is_low_frequency_with_the_configured_rms() {
    let scene = flat(40.0);
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).unwrap();
    let vib = Vibration {
        bump_pitch_rms_deg: 0.5,
        bump_wavelength_m: 1.5,
        ..Vibration::default()
    };
    let r = renderer(&scene, &cam).with_vibration(&vib).unwrap();
    let mid = (scene.floor_albedo + scene.end_albedo) / 2.0;
    let mut pitch = Vec::new();
    for i in 0..400u32 {
        let pose = RobotPose {
            x: 1.0,
            y: 2.0 + 0.08 * f64::from(i),
            theta: 0.0,
        };
        let distance = scene.length_m - pose.y;
        let half = 0.8 * model.focal_px() / distance;
        let truth = r.camera_jitter(&pose, u64::from(i));
        // Rendered when measured (one frame in ten, to keep the test short): the truth.
        if i % 10 == 0 {
            let img = r.render(&pose, u64::from(i)).unwrap();
            let (dp, _) = measure_attitude(&img, &model, distance, half, mid);
            assert!(
                (dp - truth.pitch_rad).abs().to_degrees() < 0.02,
                "y {}: {} vs {}",
                pose.y,
                dp.to_degrees(),
                truth.pitch_rad.to_degrees()
            );
        }
        // A function of the position only (no per-frame jitter configured).
        assert_eq!(truth, r.camera_jitter(&pose, 12345));
        assert_eq!(truth.roll_rad, 0.0);
        pitch.push(truth.pitch_rad.to_degrees());
    }
    // Four sinusoids of RMS 1/√2 each, scaled by √(2/4): RMS 0.5° over a long drive. Over 32 m
    // (≥ 15 periods of the longest, 2.1 m) each sinusoid's mean square and the cross terms are within
    // λ/(π·32 m) ≤ 2 % of their limits: the RMS within 10 %.
    let got = rms(&pitch);
    assert!((got / 0.5 - 1.0).abs() < 0.1, "{got}");
    // Low frequency: 8 cm apart the pitch hardly changes: each sinusoid of wavelength λ has lag
    // correlation cos(2π·0.08/λ), 0.78 for the shortest (0.75 m), 0.97 for the longest.
    assert!(lag1(&pitch) > 0.8, "{}", lag1(&pitch));
}

/// Renders `scene` at `pose` through the pinhole camera and through a distorting lens, undistorts
/// the latter and compares: (pixels compared, pixels beyond the bound, largest excess over it, mean
/// |Δ|, mean |Δ| of the distorted frame itself).
///
/// The bound: the undistorted pixel p is a bilinear blend of the 4 lens pixels around D(p); each
/// shows the ray of a pinhole point within 1.6 px of p (the lens's local scale is within 10 % of 1),
/// so where the scene is resolved (it varies no faster between pixel centres than the pixels show)
/// its radiance is within the range of the pinhole frame over p's 5×5 neighbourhood; add the
/// rounding of both renders (½ + ½), of the remap (½) and of its 1/256 weights (≤ 1): range + 2.5.
fn undistortion_error(scene: &CorridorScene, pose: &RobotPose) -> (usize, usize, f64, f64, f64) {
    let pin = CameraParams::default();
    let lens = CameraParams {
        k1: -0.25,
        k2: 0.08,
        p1: 0.001,
        p2: -0.0008,
        ..CameraParams::default()
    };
    let model = CameraModel::new(&lens).unwrap();
    let und = Undistorter::new(&model).unwrap();
    let (w, h) = model.image_size();
    let truth = renderer(scene, &pin).render(pose, 0).unwrap();
    let distorted = renderer(scene, &lens).render(pose, 0).unwrap();
    let fixed = und.undistort(&distorted).unwrap();
    let px = |img: &GrayImage, u: usize, v: usize| f64::from(img.get(u, v).unwrap());
    let (mut n, mut over, mut excess, mut sum_abs, mut sum_raw) = (0, 0, 0.0f64, 0.0, 0.0);
    for v in 2..h - 2 {
        for u in 2..w - 2 {
            let d = model.pixel_from_r(model.distort_r(model.r_from_pixel(u as f64, v as f64)));
            if d.x < 2.0 || d.y < 2.0 || d.x > (w - 3) as f64 || d.y > (h - 3) as f64 {
                continue; // outside the lens's image: replicated border
            }
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for j in v - 2..=v + 2 {
                for i in u - 2..=u + 2 {
                    lo = lo.min(px(&truth, i, j));
                    hi = hi.max(px(&truth, i, j));
                }
            }
            let err = (px(&fixed, u, v) - px(&truth, u, v)).abs();
            n += 1;
            if err > hi - lo + 2.5 {
                over += 1;
                excess = excess.max(err - (hi - lo + 2.5));
            }
            sum_abs += err;
            sum_raw += (px(&distorted, u, v) - px(&truth, u, v)).abs();
        }
    }
    assert!(n > w * h * 9 / 10, "{n}");
    (n, over, excess, sum_abs / n as f64, sum_raw / n as f64)
}

#[test]
fn an_undistorted_frame_matches_the_pinhole_frame_within_the_interpolation_bound() {
    let pose = RobotPose {
        x: 1.2,
        y: 3.0,
        theta: 0.05,
    };
    // A resolved scene (flat surfaces, door gaps, every edge anti-aliased): every pixel within it.
    let mut scene = flat(30.0);
    scene.doors = CorridorScene::paper_experiment(30.0).doors;
    scene.clutter.skirting.enabled = true;
    let (n, over, _, mean, raw) = undistortion_error(&scene, &pose);
    assert_eq!(over, 0, "{over} of {n} pixels beyond the bound");
    assert!(
        mean < 1.0 && raw > 3.0 * mean,
        "mean |Δ| {mean:.2} (distorted: {raw:.2})"
    );
    // The paper's textured walls: far down the corridor a pixel spans more than a texture cell along
    // the wall (aliasing: the pixels do not show how fast the texture varies between them), and there
    // a blend may leave the neighbourhood's range: in under 1 pixel in 10⁴, by under 16 grey levels
    // (measured: 12 pixels of 302 736, by up to 11.5).
    let mut scene = CorridorScene::paper_experiment(30.0);
    scene.noise_sigma = 0.0;
    let (n, over, excess, mean, raw) = undistortion_error(&scene, &pose);
    assert!(
        over * 10_000 <= n && excess < 16.0,
        "{over} of {n}, by up to {excess}"
    );
    assert!(
        mean < 3.0 && raw > 3.0 * mean,
        "mean |Δ| {mean:.2} (distorted: {raw:.2})"
    );
}

/// Subpixel rows of the end wall's base (end wall above, floor below) in every column `cols`: the
/// crossing of the level half-way between the albedos.
fn base_rows(img: &GrayImage, cols: std::ops::Range<usize>, mid: f64) -> Vec<(f64, f64)> {
    cols.filter_map(|u| {
        let col = |v: usize| f64::from(img.get(u, v).unwrap());
        let v = (1..img.height()).find(|&v| col(v - 1) > mid && col(v) <= mid)?;
        Some((
            u as f64,
            (v - 1) as f64 + (col(v - 1) - mid) / (col(v - 1) - col(v)),
        ))
    })
    .collect()
}

/// Least-squares line v = a u + b through the points; (a, b, RMS residual).
fn fit(points: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = points.len() as f64;
    let (su, sv) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(u, v)| (a + u, b + v));
    let (mu, mv) = (su / n, sv / n);
    let (suu, suv) = points.iter().fold((0.0, 0.0), |(a, b), &(u, v)| {
        (a + (u - mu).powi(2), b + (u - mu) * (v - mv))
    });
    let a = suv / suu;
    let b = mv - a * mu;
    let res = points
        .iter()
        .map(|&(u, v)| (v - a * u - b).powi(2))
        .sum::<f64>()
        / n;
    (a, b, res.sqrt())
}

#[test]
fn a_straight_world_line_is_straight_after_undistortion() {
    // The end wall's base 1 m ahead: a level world line across the whole image, 194 px below the
    // principal point (a line through it would stay straight under a radial lens anyway).
    let scene = flat(10.0);
    let lens = CameraParams {
        k1: -0.3,
        k2: 0.1,
        ..CameraParams::default()
    };
    let model = CameraModel::new(&lens).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 9.0,
        theta: 0.0,
    };
    let distorted = renderer(&scene, &lens).render(&pose, 0).unwrap();
    let fixed = Undistorter::new(&model)
        .unwrap()
        .undistort(&distorted)
        .unwrap();
    let mid = (scene.end_albedo + scene.floor_albedo) / 2.0;
    let straight = base_rows(&fixed, 20..620, mid);
    let bent = base_rows(&distorted, 20..620, mid);
    assert!(straight.len() == 600 && bent.len() == 600);
    let (a, b, res) = fit(&straight);
    let (_, _, res_bent) = fit(&bent);
    // Straight to the edge's precision (the supersampling's half-pixel grid: RMS ≤ ½/√12 + …); the
    // lens's own image bows by pixels.
    assert!(res < 0.2, "undistorted: residual {res:.3} px");
    assert!(res_bent > 1.5, "distorted: residual {res_bent:.3} px");
    // And where the pinhole camera sees it: level, at f tan(atan(h / 1 m) + γ) below the centre.
    let p = model.params();
    let want = model.principal_point().y
        + model.focal_y_px() * ((p.mount_height_m / 1.0).atan() + p.gamma_deg.to_radians()).tan();
    assert!(a.abs() < 1e-3, "slope {a}");
    assert!(
        (b + a * 320.0 - want).abs() < 0.3,
        "{} vs {want}",
        b + a * 320.0
    );
}

#[test]
fn ground_truth_takes_the_distorted_images_pixels_and_the_frames_attitude() {
    let scene = CorridorScene::paper_experiment(30.0);
    let lens = CameraParams {
        k1: -0.25,
        k2: 0.08,
        p1: 0.001,
        ..CameraParams::default()
    };
    let model = CameraModel::new(&lens).unwrap();
    let vib = Vibration {
        pitch_rms_deg: 0.5,
        roll_rms_deg: 0.5,
        bump_pitch_rms_deg: 0.3,
        ..Vibration::default()
    };
    let r = renderer(&scene, &lens);
    let shaky = renderer(&scene, &lens).with_vibration(&vib).unwrap();
    let pose = RobotPose {
        x: 0.8,
        y: 3.0,
        theta: -0.1,
    };
    let depth = r.depth_map(&pose).unwrap();
    for p in [
        Vector3::new(1.3, 7.0, 0.0),
        Vector3::new(2.0, 9.0, 1.2),
        Vector3::new(0.0, 6.0, 0.5),
    ] {
        // Nominal camera: the pinhole projection, through the lens.
        let rd = model.distort_r(model.project(&pose, &p).unwrap());
        let px = model.pixel_from_r(rd);
        let hit = r.hit_at(&pose, px.x, px.y).unwrap();
        assert!((hit.point - p).norm() < 1e-3, "{p:?}: {:?}", hit.point);
        assert!((hit.depth_m - model.world_to_camera(&pose, &p).z).abs() < 1e-3);
        let (u, v) = (px.x.round(), px.y.round());
        let d = depth[v as usize * 640 + u as usize] as f64;
        assert!((d - r.hit_at(&pose, u, v).unwrap().depth_m).abs() < 1e-3);
        // A vibrating camera in frame k: tilted by the frame's pitch, rolled by its roll (the image
        // turns by −φ), then the lens.
        for k in [0u64, 5, 9] {
            let j = shaky.camera_jitter(&pose, k);
            let tilted = CameraModel::new(&CameraParams {
                gamma_deg: lens.gamma_deg + j.pitch_rad.to_degrees(),
                ..lens.clone()
            })
            .unwrap();
            let r0 = tilted.project(&pose, &p).unwrap();
            let (s, c) = j.roll_rad.sin_cos();
            let rolled = Vector2::new(c * r0.x + s * r0.y, -s * r0.x + c * r0.y);
            let px = model.pixel_from_r(model.distort_r(rolled));
            let hit = shaky.hit_at_frame(&pose, k, px.x, px.y).unwrap();
            assert!(
                (hit.point - p).norm() < 1e-3,
                "frame {k} {p:?}: {:?}",
                hit.point
            );
            let depth = shaky.depth_map_frame(&pose, k).unwrap();
            let (u, v) = (px.x.round(), px.y.round());
            let d = depth[v as usize * 640 + u as usize] as f64;
            assert!((d - shaky.hit_at_frame(&pose, k, u, v).unwrap().depth_m).abs() < 1e-3);
        }
    }
}

/// Every feature on.
fn everything() -> (CorridorScene, CameraParams, Vibration) {
    let mut scene = CorridorScene::paper_experiment(30.0);
    let c = &mut scene.clutter;
    c.door_frames.enabled = true;
    c.posters.enabled = true;
    c.skirting.enabled = true;
    c.ceiling_lights.enabled = true;
    c.tiles.enabled = true;
    c.reflections.enabled = true;
    scene.exposure.drift_stops = 0.3;
    let cam = CameraParams {
        k1: -0.25,
        k2: 0.08,
        p2: 0.001,
        ..CameraParams::default()
    };
    let vib = Vibration {
        pitch_rms_deg: 0.2,
        roll_rms_deg: 0.2,
        bump_pitch_rms_deg: 0.3,
        bump_roll_rms_deg: 0.1,
        ..Vibration::default()
    };
    (scene, cam, vib)
}

#[test]
fn same_seed_same_bytes_whatever_the_threads() {
    let (scene, cam, vib) = everything();
    let poses = [
        RobotPose {
            x: 1.3,
            y: 2.0,
            theta: 0.1,
        },
        RobotPose {
            x: 0.6,
            y: 14.5,
            theta: -0.2,
        },
        RobotPose {
            x: 1.0,
            y: 22.0,
            theta: 0.0,
        },
    ];
    let build = |threads| {
        Renderer::new(&scene, &cam)
            .unwrap()
            .with_vibration(&vib)
            .unwrap()
            .with_threads(threads)
    };
    let one = build(1);
    for threads in [2, 3, 5] {
        let other = build(threads);
        for (k, pose) in poses.iter().enumerate() {
            assert_eq!(
                one.render(pose, k as u64).unwrap(),
                other.render(pose, k as u64).unwrap(),
                "{threads} threads, pose {k}"
            );
        }
    }
    // Another seed: other textures, posters, drift and jitter.
    let reseeded = Renderer::new(
        &CorridorScene {
            seed: 2,
            ..scene.clone()
        },
        &cam,
    )
    .unwrap()
    .with_vibration(&vib)
    .unwrap();
    assert_ne!(
        one.render(&poses[0], 0).unwrap(),
        reseeded.render(&poses[0], 0).unwrap()
    );
    // Everything off is the renderer as it was: no material but the surfaces themselves.
    let plain = Renderer::new(
        &CorridorScene::paper_experiment(30.0),
        &CameraParams::default(),
    )
    .unwrap();
    let pose = poses[0];
    for (u, v) in [(100.0, 400.0), (600.0, 200.0), (320.0, 20.0)] {
        let m = plain.hit_at(&pose, u, v).unwrap().material;
        assert!(
            matches!(
                m,
                Material::Floor | Material::Wall | Material::Ceiling | Material::EndWall
            ),
            "{m:?}"
        );
    }
}

/// Loads `config/paper-experiment.toml` with `sets`; the keys of the errors.
fn config_errors(sets: &[&str]) -> Vec<String> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-experiment.toml");
    match agvd::config::load(Some(&path), &sets) {
        Ok(_) => Vec::new(),
        Err(errors) => errors
            .iter()
            .map(|e| e.key().unwrap_or("(no key)").to_string())
            .collect(),
    }
}

#[test]
fn every_key_is_validated_under_its_name_and_unknown_keys_are_denied() {
    assert!(config_errors(&[]).is_empty());
    for (set, key) in [
        (
            "world.corridor.clutter.tiles.size_m=0",
            "world.corridor.clutter.tiles.size_m",
        ),
        (
            "world.corridor.clutter.tiles.grout_width_m=0.5",
            "world.corridor.clutter.tiles.grout_width_m",
        ),
        (
            "world.corridor.clutter.skirting.albedo=300",
            "world.corridor.clutter.skirting.albedo",
        ),
        (
            "world.corridor.clutter.posters.fill=1.5",
            "world.corridor.clutter.posters.fill",
        ),
        (
            "world.corridor.clutter.door_frames.width_m=1",
            "world.corridor.clutter.door_frames.width_m",
        ),
        (
            "world.corridor.clutter.ceiling_lights.albedo=-1",
            "world.corridor.clutter.ceiling_lights.albedo",
        ),
        (
            "world.corridor.clutter.reflections.strength=2",
            "world.corridor.clutter.reflections.strength",
        ),
        (
            "world.corridor.exposure.drift_stops=3",
            "world.corridor.exposure.drift_stops",
        ),
        (
            "world.corridor.exposure.period_frames=0",
            "world.corridor.exposure.period_frames",
        ),
        (
            "world.vibration.pitch_rms_deg=-1",
            "world.vibration.pitch_rms_deg",
        ),
        (
            "world.vibration.bump_wavelength_m=0",
            "world.vibration.bump_wavelength_m",
        ),
        ("world.render_threads=99", "world.render_threads"),
        ("vision.camera.k1=2", "vision.camera.k1"),
        ("vision.camera.p2=0.2", "vision.camera.p2"),
        // In range, but the lens folds over inside the image.
        ("vision.camera.k1=-1", "vision.camera.k1"),
    ] {
        let keys = config_errors(&[set]);
        assert!(keys.iter().any(|k| k == key), "{set}: {keys:?}");
    }
    // A skirting board as high as the ceiling is refused against the scene.
    let keys = config_errors(&[
        "world.corridor.clutter.skirting.enabled=true",
        "world.corridor.clutter.skirting.height_m=0.5",
        "world.corridor.ceiling_height_m=0.45",
    ]);
    assert!(!keys.is_empty());
    // Unknown keys are denied.
    for set in [
        "world.corridor.clutter.carpet=true",
        "world.corridor.clutter.tiles.colour=3",
        "world.vibration.yaw_rms_deg=1",
        "vision.camera.k3=0.1",
    ] {
        assert!(!config_errors(&[set]).is_empty(), "{set}");
    }
}

/// `config/paper-experiment.toml` as shipped draws every kind of clutter, lets the exposure drift,
/// shakes the camera, mounts it off its configured pitch and renders through a lens (issue 13: the
/// closed-loop targets hold with all of it, `tests/paper_experiment.rs`, `tests/experiment_sweep.rs`).
#[test]
fn the_paper_experiment_turns_every_realism_on() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-experiment.toml");
    let cfg = agvd::config::load(Some(&path), &[]).unwrap_or_else(|e| panic!("{e:?}"));
    let c = &cfg.world.corridor.clutter;
    assert!(
        c.door_frames.enabled
            && c.posters.enabled
            && c.skirting.enabled
            && c.ceiling_lights.enabled
            && c.tiles.enabled
            && c.reflections.enabled
    );
    assert!(cfg.world.corridor.exposure.drift_stops > 0.0 && cfg.world.vibration.any());
    assert!(cfg.vision.camera.k1 != 0.0);
    assert!(cfg.world.camera_pitch_offset_deg != 0.0);
    // The default scenario stays the plain one.
    let plain = agvd::config::load(None, &[]).unwrap();
    assert!(!plain.world.corridor.clutter.any() && !plain.world.vibration.any());
    assert_eq!(plain.vision.camera.k1, 0.0);
}

#[test]
fn the_pipeline_undistorts_before_the_line_stage() {
    // The daemon's camera path (`daemon::adapters::UndistortCamera`): frames through the lens's
    // `Undistorter`, then the line stage on the pinhole frames; against the same line stage on the
    // raw, bent frames.
    use agvd::clock::Time;
    use agvd::vision::{CameraModel, Frame, LineDetector, Undistorter, VisionParams};
    use std::sync::Arc;
    let mut params = VisionParams::default();
    params.camera.k1 = -0.25;
    params.camera.k2 = 0.08;
    let scene = CorridorScene::paper_experiment(30.0);
    let r = renderer(&scene, &params.camera);
    let lens = CameraModel::new(&params.camera).unwrap();
    let map = Undistorter::new(&lens).expect("a distorting lens has a map");
    let pinhole = CameraModel::new(&VisionParams::default().camera).unwrap();
    let line_stage = |model: &CameraModel| {
        LineDetector::new(&params.lines, &params.vanishing, model, scene.width_m).unwrap()
    };
    // As the daemon builds it (the lens's model), and one that takes the camera for a pinhole.
    let (mut knows, mut ignores) = (line_stage(&lens), line_stage(&pinhole));
    let (mut err_knows, mut err_ignores) = (0.0f64, 0.0f64);
    // Heading 0.12 rad puts the vanishing point 120 px left of the principal point: the floor–wall
    // lines do not pass through the lens's centre, so the lens bends them (lines through the centre
    // stay straight under a radial lens).
    for k in 0..6u64 {
        let pose = RobotPose {
            x: 1.15,
            y: 4.0 + 0.04 * k as f64,
            theta: 0.12,
        };
        let frame = Frame {
            seq: k,
            stamp: Time::from_millis(200 * k),
            image: Arc::new(r.render(&pose, k).unwrap()),
        };
        let truth = pose.x - scene.width_m / 2.0;
        if let Some(x) = knows
            .process(&map.undistort_frame(&frame).unwrap())
            .measurement
            .and_then(|m| m.lateral_offset_m())
        {
            err_knows = err_knows.max((x - truth).abs());
        } else {
            panic!("frame {k}: no lines through the lens");
        }
        if let Some(x) = ignores
            .process(&frame)
            .measurement
            .and_then(|m| m.lateral_offset_m())
        {
            err_ignores = err_ignores.max((x - truth).abs());
        }
    }
    // Undistorted, the lines give the offset as on a pinhole camera (to 2 cm, the accuracy the line
    // sweeps hold on pinhole frames); read as if pinhole, the bent lines do not.
    println!("undistorted: {err_knows:.4} m, as if pinhole: {err_ignores:.4} m");
    assert!(err_knows < 0.02, "{err_knows}");
    assert!(
        err_ignores > 2.0 * err_knows,
        "{err_ignores} vs {err_knows}"
    );
}

#[test]
fn a_simulated_mission_through_a_lens_sees_as_well_as_a_pinhole_one() {
    // 20 s of the default mission with the lens on: the daemon's camera path undistorts, and the
    // vision estimate stays on the truth (telemetry: vision_lateral_m against true_lateral_m).
    let dir = std::env::temp_dir().join(format!("agvd-render-reality-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("lens.csv");
    let sets: Vec<String> = [
        "run.duration_s=20".to_string(),
        "vision.camera.k1=-0.25".to_string(),
        "vision.camera.k2=0.08".to_string(),
        format!("telemetry.csv={}", csv.display()),
        "telemetry.figures=".to_string(),
    ]
    .into();
    let cfg = agvd::config::load(None, &sets).unwrap();
    agvd::daemon::run(&cfg, agvd::daemon::Inputs::Live).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (vis, truth) = (col("vision_lateral_m"), col("true_lateral_m"));
    let errors: Vec<f64> = lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some(f.get(vis)?.parse::<f64>().ok()? - f.get(truth)?.parse::<f64>().ok()?)
        })
        .collect();
    assert!(errors.len() > 80, "{} vision rows", errors.len());
    let worst = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(worst < 0.02, "worst vision lateral error {worst} m");
    let _ = std::fs::remove_dir_all(&dir);
}
