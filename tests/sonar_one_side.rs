//! The one-sided sonar fallback against the simulator's own echo model (`sim::sonar`, the ranges every
//! simulated run feeds the estimate): beside an open door the estimate comes from the other wall, and it
//! is as accurate as the two-sided one. `sonar_geometry.rs` checks the estimate against independent
//! ray-cast geometry.

use agvd::clock::Time;
use agvd::p2os::robot::P2DX_SONAR_RING;
use agvd::p2os::sonar_table::SonarTable;
use agvd::sim::scene::{CorridorScene, Door, Side};
use agvd::sim::sonar::SonarModel;
use agvd::sonar::{Sides, SonarParams, estimate};
use agvd::vision::RobotPose;

fn table_at(scene: &CorridorScene, pose: &RobotPose) -> SonarTable {
    let model = SonarModel::default();
    let mut t = SonarTable::default();
    for i in [0, 15, 7, 8] {
        let r = model
            .ideal_range_mm(scene, pose, &P2DX_SONAR_RING[i])
            .unwrap_or(5000.0);
        t.record(i, r, 5000.0, Time::ZERO);
    }
    t
}

#[test]
fn beside_a_door_the_estimate_uses_the_other_wall() {
    let mut scene = CorridorScene {
        width_m: 2.0,
        length_m: 30.0,
        doors: Vec::new(),
        ..CorridorScene::default()
    };
    let p = SonarParams::default();
    for side in [Side::Left, Side::Right] {
        scene.doors = vec![Door {
            side,
            y_m: 10.0,
            width_m: 0.9,
            ..Door::default()
        }];
        for (x_tilde, theta_deg) in [(0.0, 0.0), (0.3, 5.0), (-0.25, -8.0), (0.4, -12.0)] {
            let pose = RobotPose {
                x: 1.0 + x_tilde,
                y: 10.0,
                theta: f64::to_radians(theta_deg),
            };
            let e = estimate(&table_at(&scene, &pose), Time::ZERO, &p).unwrap();
            let want = if side == Side::Left {
                Sides::Right
            } else {
                Sides::Left
            };
            assert_eq!(e.sides, want, "the door must leave only the other wall");
            assert!(
                (e.x_tilde_m - x_tilde).abs() < 0.005,
                "{side:?} {x_tilde} {theta_deg}: x̃ {}",
                e.x_tilde_m
            );
            assert!(
                (e.theta_rad.to_degrees() - theta_deg).abs() < 0.5,
                "θ {}",
                e.theta_rad.to_degrees()
            );
        }
    }
    // Away from the door both sides are used and agree with the truth.
    let pose = RobotPose {
        x: 1.2,
        y: 20.0,
        theta: 0.05,
    };
    let e = estimate(&table_at(&scene, &pose), Time::ZERO, &p).unwrap();
    assert_eq!(e.sides, Sides::Both);
    assert!((e.x_tilde_m - 0.2).abs() < 0.005 && (e.theta_rad - 0.05).abs() < 0.5f64.to_radians());
}

#[test]
fn with_both_sides_unusable_it_stays_invalid() {
    let scene = CorridorScene {
        width_m: 2.0,
        length_m: 30.0,
        doors: vec![
            Door {
                side: Side::Left,
                y_m: 10.0,
                width_m: 0.9,
                ..Door::default()
            },
            Door {
                side: Side::Right,
                y_m: 10.0,
                width_m: 0.9,
                ..Door::default()
            },
        ],
        ..CorridorScene::default()
    };
    let t = table_at(
        &scene,
        &RobotPose {
            x: 1.0,
            y: 10.0,
            theta: 0.0,
        },
    );
    assert!(estimate(&t, Time::ZERO, &SonarParams::default()).is_err());
    // Beyond the beam limit (20°) no side is usable either.
    let t = table_at(
        &scene,
        &RobotPose {
            x: 1.0,
            y: 20.0,
            theta: 0.35,
        },
    );
    assert!(estimate(&t, Time::ZERO, &SonarParams::default()).is_err());
}

#[test]
fn both_sides_recover_the_true_pose_within_5_mm_and_half_a_degree() {
    let scene = CorridorScene {
        width_m: 2.0,
        length_m: 30.0,
        doors: Vec::new(),
        ..CorridorScene::default()
    };
    let p = SonarParams::default();
    let mut worst = (0.0f64, 0.0f64);
    for xi in -10..=10 {
        for ti in -15..=15 {
            let (x_tilde, theta_deg) = (0.05 * f64::from(xi), f64::from(ti));
            let pose = RobotPose {
                x: 1.0 + x_tilde,
                y: 15.0,
                theta: theta_deg.to_radians(),
            };
            let e = estimate(&table_at(&scene, &pose), Time::ZERO, &p).unwrap();
            assert_eq!(e.sides, Sides::Both, "{x_tilde} {theta_deg}");
            worst.0 = worst.0.max((e.x_tilde_m - x_tilde).abs());
            worst.1 = worst.1.max((e.theta_rad.to_degrees() - theta_deg).abs());
        }
    }
    assert!(worst.0 < 0.005 && worst.1 < 0.5, "worst errors {worst:?}");
}
