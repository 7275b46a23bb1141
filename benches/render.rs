//! Per-frame cost of the corridor renderer (the simulator's camera) at 640×480, in the paper's
//! corridor (`CorridorScene::paper_experiment(30.0)`, textured first half, plain second half), the
//! robot driving down it (the poses sweep y = 2…26 m):
//! - `plain/<n>t`: the scene as shipped, rendered on n threads (the mission renders with one per
//!   core, at most 4);
//! - `cluttered/<n>t`: every clutter kind on (door frames, posters, skirting, ceiling lights, floor
//!   tiles, reflections) and the exposure drifting;
//! - `everything/<n>t`: cluttered, the camera vibrating (pitch, roll, bumps) and rendered through a
//!   distorting lens (k1 = −0.25, k2 = 0.08);
//! - `undistort/<n>t`: the pipeline's undistortion of one such frame.
//!
//! `cargo bench --bench render`; the whole mission's real-time factor is `cargo bench --bench mission`.

use agvd::sim::{CorridorScene, Renderer, Vibration};
use agvd::vision::{CameraModel, CameraParams, RobotPose, Undistorter};
use criterion::{Criterion, criterion_group, criterion_main};

fn cluttered() -> CorridorScene {
    let mut scene = CorridorScene::paper_experiment(30.0);
    let c = &mut scene.clutter;
    c.door_frames.enabled = true;
    c.posters.enabled = true;
    c.skirting.enabled = true;
    c.ceiling_lights.enabled = true;
    c.tiles.enabled = true;
    c.reflections.enabled = true;
    scene.exposure.drift_stops = 0.3;
    scene
}

fn lens() -> CameraParams {
    CameraParams {
        k1: -0.25,
        k2: 0.08,
        ..CameraParams::default()
    }
}

fn vibration() -> Vibration {
    Vibration {
        pitch_rms_deg: 0.2,
        roll_rms_deg: 0.2,
        bump_pitch_rms_deg: 0.3,
        ..Vibration::default()
    }
}

fn pose(k: u64) -> RobotPose {
    RobotPose {
        x: 1.0 + 0.2 * ((k as f64) * 0.05).sin(),
        y: 2.0 + 0.04 * (k % 600) as f64,
        theta: 0.03 * ((k as f64) * 0.07).cos(),
    }
}

fn render(c: &mut Criterion) {
    let mut g = c.benchmark_group("render_640x480");
    for threads in [1, 2] {
        let cases = [
            (
                "plain",
                CorridorScene::paper_experiment(30.0),
                CameraParams::default(),
                Vibration::default(),
            ),
            (
                "cluttered",
                cluttered(),
                CameraParams::default(),
                Vibration::default(),
            ),
            ("everything", cluttered(), lens(), vibration()),
        ];
        for (name, scene, cam, vib) in cases {
            let r = Renderer::new(&scene, &cam)
                .and_then(|r| r.with_vibration(&vib))
                .expect("renderer")
                .with_threads(threads);
            let mut img = r.render(&pose(0), 0).expect("frame");
            let mut k = 0u64;
            g.bench_function(format!("{name}/{threads}t"), |b| {
                b.iter(|| {
                    k += 1;
                    r.render_into(&pose(k), k, &mut img).expect("frame");
                })
            });
        }
        let model = CameraModel::new(&lens()).expect("camera");
        let und = Undistorter::new(&model)
            .expect("a distorting lens")
            .with_threads(threads);
        let frame = Renderer::new(&cluttered(), &lens())
            .expect("renderer")
            .render(&pose(3), 3)
            .expect("frame");
        let mut out = frame.clone();
        g.bench_function(format!("undistort/{threads}t"), |b| {
            b.iter(|| und.undistort_into(&frame, &mut out).expect("undistorted"))
        });
    }
    g.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
