//! The lateral-flow stage against the analytic flow of eq. (7) on rendered frames with known motion.

use std::sync::Arc;

use agvd::clock::Time;
use agvd::sim::random::seeded;
use agvd::sim::scene::{Surface, WallSection};
use agvd::sim::{CorridorScene, Renderer};
use agvd::vision::flow::Track;
use agvd::vision::{
    CameraModel, CameraParams, FlowParams, FlowStatus, FlowTracker, Frame, RobotPose,
};
use rand::RngExt;

/// Eq. (7) in pixels: ṙ_x = r_x v / Z − ω (f + r_x² / f).
fn eq7(r_x: f64, z: f64, v: f64, omega: f64, f: f64) -> f64 {
    r_x * v / z - omega * (f + r_x * r_x / f)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Drive {
    v: f64,
    omega: f64,
    start: RobotPose,
    /// From this frame's interval on, ω is the second value instead (a step in the turn rate).
    step: Option<(u64, f64)>,
}

impl Drive {
    /// ω over the interval that ends at frame `k`.
    fn omega_at(&self, k: u64) -> f64 {
        match self.step {
            Some((from, w)) if k >= from => w,
            _ => self.omega,
        }
    }
}

/// Runs the tracker over `frames` frames 0.2 s apart on the unicycle of method.md eq. (1); returns the worst
/// relative error of a window's flow against eq. (7) (evaluated at the window's own tracks, with the
/// renderer's depths), the measured ω_f and ω_f from the analytic window flows, the valid frames, and
/// after each valid frame, how many windows have been tracked again with the whole pyramid so far.
fn run(
    scene: &CorridorScene,
    cam: &CameraParams,
    d: &Drive,
    frames: u64,
) -> (f64, Vec<f64>, Vec<f64>, u32, Vec<u64>) {
    let r = Renderer::new(scene, cam).unwrap();
    let model = CameraModel::new(cam).unwrap();
    let f = model.focal_px();
    let cx = model.principal_point().x;
    let mut tr = FlowTracker::new(&FlowParams::default(), &model).unwrap();
    let dt = 0.2;
    let mut pose = d.start;
    let mut worst = 0.0f64;
    let mut omegas = Vec::new();
    let mut analytic_omegas = Vec::new();
    let mut valid = 0;
    let mut retracked = Vec::new();
    for k in 0..frames {
        let img = r.render(&pose, k).unwrap();
        let e = tr.process(&Frame {
            seq: k,
            stamp: Time::from_millis(1000 + 200 * k),
            image: Arc::new(img),
        });
        assert_eq!(e.seq, k);
        if k == 0 {
            assert_eq!(e.status, FlowStatus::FirstFrame);
        } else {
            assert_eq!(e.status, FlowStatus::Valid, "frame {k}: {e:?}");
            assert!((e.dt_s - dt).abs() < 1e-9);
            valid += 1;
            let omega = d.omega_at(k);
            let prev = RobotPose {
                x: pose.x - d.v * dt * (pose.theta - omega * dt / 2.0).sin(),
                y: pose.y - d.v * dt * (pose.theta - omega * dt / 2.0).cos(),
                theta: pose.theta - omega * dt,
            };
            let mut sum = 0.0;
            for (i, w) in e.windows.iter().enumerate() {
                let tracks: &[Track] = tr.last_tracks(i);
                let analytic = median(
                    tracks
                        .iter()
                        .map(|t| {
                            let (u, v) = (f64::from(t.from[0]), f64::from(t.from[1]));
                            let z = r.hit_at(&prev, u, v).unwrap().depth_m;
                            eq7(u - cx, z, d.v, omega, f)
                        })
                        .collect(),
                );
                sum += analytic;
                let got = w.flow_px_s.unwrap();
                let rel = (got - analytic).abs() / analytic.abs();
                worst = worst.max(rel);
                assert!(
                    rel < 0.05,
                    "frame {k} window {i}: flow {got:.2} px/s, eq. (7) {analytic:.2} px/s ({} tracks)",
                    w.tracks
                );
            }
            omegas.push(e.omega_f_rad_s.unwrap());
            retracked.push(tr.windows_retracked());
            let r = e.windows[1].r_x_px;
            analytic_omegas.push(-sum / (2.0 * (f + r * r / f)));
        }
        // Advance by the exact unicycle over dt (constant v, ω).
        let omega = d.omega_at(k + 1);
        let th1 = pose.theta + omega * dt;
        pose = RobotPose {
            x: pose.x + d.v * dt * (pose.theta + omega * dt / 2.0).sin(),
            y: pose.y + d.v * dt * (pose.theta + omega * dt / 2.0).cos(),
            theta: th1,
        };
    }
    (worst, omegas, analytic_omegas, valid, retracked)
}

/// Straight along the corridor at 0.2 m/s from x = 1 m, y = 3 m, heading along it.
fn straight_ahead() -> Drive {
    Drive {
        v: 0.2,
        omega: 0.0,
        start: RobotPose {
            x: 1.0,
            y: 3.0,
            theta: 0.0,
        },
        step: None,
    }
}

#[test]
fn forward_motion_on_textured_walls_matches_eq7() {
    let drive = straight_ahead();
    let (worst, omegas, _, n, retracked) = run(
        &CorridorScene::default(),
        &CameraParams::default(),
        &drive,
        8,
    );
    println!("forward: worst relative error {worst:.4} over {n} frames; ω_f {omegas:?}");
    // A steady drive: every tracked feature is found from its own last displacement.
    assert_eq!(retracked.last(), Some(&0));
    // Centred and straight: the translational flows cancel in ω_f.
    assert!(omegas.iter().all(|w| w.abs() < 0.01), "{omegas:?}");
}

#[test]
fn turning_off_centre_matches_eq7_and_omega_f() {
    let drive = Drive {
        v: 0.2,
        omega: 0.1,
        start: RobotPose {
            x: 1.3,
            y: 3.0,
            theta: -0.05,
        },
        step: None,
    };
    let cam = CameraParams::default();
    let (worst, omegas, analytic, n, retracked) = run(&CorridorScene::default(), &cam, &drive, 8);
    println!("turning: worst relative error {worst:.4} over {n} frames; ω_f {omegas:?}");
    assert_eq!(retracked.last(), Some(&0));
    // ω_f agrees with ω_f of the analytic window flows.
    for (w, a) in omegas.iter().zip(&analytic) {
        assert!((w - a).abs() < 0.05 * 0.1, "ω_f {w} vs analytic {a}");
    }
    // Off centre (right wall nearer, and nearer still as the robot turns toward it):
    // ω_f = ω − r v (1/Z_right − 1/Z_left) / (2 (f + r²/f)) < ω.
    assert!(omegas[4..].iter().all(|&w| w < 0.1), "{omegas:?}");
    assert!(analytic[4..].iter().all(|&w| w < 0.1), "{analytic:?}");
}

#[test]
fn pure_rotation_both_ways_and_at_320x240() {
    for (omega, cam) in [
        (-0.25, CameraParams::default()),
        (0.15, CameraParams::default().scaled(0.5)),
    ] {
        let drive = Drive {
            v: 0.0,
            omega,
            start: RobotPose {
                x: 0.9,
                y: 5.0,
                theta: 0.02,
            },
            step: None,
        };
        let (worst, omegas, _, n, _) = run(&CorridorScene::default(), &cam, &drive, 6);
        println!(
            "rotation {omega}: worst relative error {worst:.4} over {n} frames; ω_f {omegas:?}"
        );
        // No translation: ω_f is the rotation itself (within the 5 % of eq. (7) on a pitched camera).
        assert!(
            omegas
                .iter()
                .all(|w| (w - omega).abs() < 0.05 * omega.abs()),
            "{omegas:?}"
        );
    }
}

/// A turn started at once: the tracked features' constant-velocity predictions are off by
/// f Δω dt = 675 × 0.3 × 0.2 ≈ 40 px, beyond what the shallow pyramid (two levels of a 19 px window:
/// about ±18 px) recovers and within the whole pyramid's reach (four levels: ±72 px). The windows are
/// tracked again with the whole pyramid, and the flow still matches eq. (7) in that frame.
#[test]
fn a_sudden_turn_is_tracked_with_the_whole_pyramid() {
    let drive = Drive {
        step: Some((4, 0.3)),
        ..straight_ahead()
    };
    let (worst, omegas, _, n, retracked) = run(
        &CorridorScene::default(),
        &CameraParams::default(),
        &drive,
        7,
    );
    println!(
        "step to 0.3 rad/s: worst relative error {worst:.4} over {n} frames, windows tracked \
         again {retracked:?}; ω_f {omegas:?}"
    );
    // None before the step (valid frames 1–3), both windows at it (frame 4). `run` has checked
    // every window's flow against eq. (7) in every frame, the step's included.
    assert_eq!(retracked[..4], [0, 0, 0, 2], "{retracked:?}");
    assert!(omegas[2].abs() < 0.01, "{omegas:?}");
    assert!(
        omegas[3..].iter().all(|w| (w - 0.3).abs() < 0.05 * 0.3),
        "{omegas:?}"
    );
}

#[test]
fn plain_walls_give_invalid_flow() {
    let plain = vec![WallSection {
        y_start_m: 0.0,
        y_end_m: 60.0,
        surface: Surface::Plain,
    }];
    let scene = CorridorScene {
        left_wall: plain.clone(),
        right_wall: plain,
        ..CorridorScene::default()
    };
    let cam = CameraParams::default();
    let r = Renderer::new(&scene, &cam).unwrap();
    let mut tr =
        FlowTracker::new(&FlowParams::default(), &CameraModel::new(&cam).unwrap()).unwrap();
    let mut rng = seeded(3);
    for k in 0..6u64 {
        let pose = RobotPose {
            x: 0.8 + 0.4 * rng.random::<f64>(),
            y: 4.0 + 0.04 * k as f64,
            theta: 0.1 * (rng.random::<f64>() - 0.5),
        };
        let e = tr.process(&Frame {
            seq: k,
            stamp: Time::from_millis(200 * k),
            image: Arc::new(r.render(&pose, k).unwrap()),
        });
        assert!(!e.valid(), "{e:?}");
        assert!(e.rdot_m_s.is_none() && e.quality == 0.0);
        if k > 0 {
            assert_eq!(e.status, FlowStatus::TooFewTracks);
            assert!(e.windows.iter().all(|w| w.flow_px_s.is_none()), "{e:?}");
        }
    }
}

#[test]
fn bad_intervals_and_sizes_are_reported() {
    let cam = CameraParams::default();
    let r = Renderer::new(&CorridorScene::default(), &cam).unwrap();
    let mut tr =
        FlowTracker::new(&FlowParams::default(), &CameraModel::new(&cam).unwrap()).unwrap();
    let img = Arc::new(
        r.render(
            &RobotPose {
                x: 1.0,
                y: 3.0,
                theta: 0.0,
            },
            0,
        )
        .unwrap(),
    );
    let fr = |seq, ms| Frame {
        seq,
        stamp: Time::from_millis(ms),
        image: img.clone(),
    };
    assert_eq!(tr.process(&fr(0, 1000)).status, FlowStatus::FirstFrame);
    // The same stamp again, then a stamp going back, then a 5 s gap.
    assert_eq!(tr.process(&fr(1, 1000)).status, FlowStatus::BadInterval);
    assert_eq!(tr.process(&fr(2, 900)).status, FlowStatus::BadInterval);
    assert_eq!(tr.process(&fr(3, 5900)).status, FlowStatus::BadInterval);
    // A still scene after a normal interval: valid, zero flow.
    let e = tr.process(&fr(4, 6100));
    assert_eq!(e.status, FlowStatus::Valid, "{e:?}");
    assert!(e.windows.iter().all(|w| w.flow_px_s.unwrap().abs() < 0.5));
    let small = Frame {
        seq: 5,
        stamp: Time::from_millis(6300),
        image: Arc::new(agvd::vision::GrayImage::filled(320, 240, 0)),
    };
    assert_eq!(tr.process(&small).status, FlowStatus::WrongSize);
}

/// Tracking keeps features across frames: far fewer detections than the baseline that detects anew in
/// every frame.
#[test]
fn tracking_redetects_only_what_is_lost() {
    let cam = CameraParams::default();
    let r = Renderer::new(&CorridorScene::default(), &cam).unwrap();
    let model = CameraModel::new(&cam).unwrap();
    let mut tracked = FlowTracker::new(&FlowParams::default(), &model).unwrap();
    let baseline_params = FlowParams {
        redetect_every_frame: true,
        ..FlowParams::default()
    };
    let mut baseline = FlowTracker::new(&baseline_params, &model).unwrap();
    for k in 0..10u64 {
        let pose = RobotPose {
            x: 1.0,
            y: 3.0 + 0.04 * k as f64,
            theta: 0.0,
        };
        let fr = Frame {
            seq: k,
            stamp: Time::from_millis(200 * k),
            image: Arc::new(r.render(&pose, k).unwrap()),
        };
        let (a, b) = (tracked.process(&fr), baseline.process(&fr));
        // Both valid (their medians differ: tracked features drift outward in the window before they
        // are dropped, so they sample other columns than fresh ones; eq. (7) is checked above).
        if k > 0 {
            assert!(a.valid() && b.valid(), "{a:?} {b:?}");
        }
    }
    println!(
        "detections over 10 frames: tracking {}, baseline {}",
        tracked.features_detected(),
        baseline.features_detected()
    );
    assert!(tracked.features_detected() * 3 < baseline.features_detected());
}
