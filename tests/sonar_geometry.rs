//! The sonar posture estimate against ray geometry: the robot is placed at a known (x̃, θ) in a corridor
//! of known width, the four side ranges are computed by intersecting each transducer's beam axis with the
//! walls (world frame of `method.md`: corridor along +y, x across, left wall at x = 0), quantised to the
//! P2DX's 0.268 mm range unit, and the estimate must recover the pose. Doors, beam limits, missing, no-echo
//! and stale readings must make it invalid.

use agvd::clock::Time;
use agvd::p2os::robot::P2DX_SONAR_RING;
use agvd::sonar::{SonarInvalid, SonarParams, SonarTable, estimate};

/// An opening in a wall: `y` from `y0` to `y1` (m), leading to a room whose back wall lies `depth` (m)
/// behind the corridor wall.
#[derive(Clone, Copy)]
struct Door {
    left: bool,
    y0: f64,
    y1: f64,
    depth: f64,
}

/// Range (mm) from transducer `i` along its beam axis to the first wall, robot centre at lateral
/// position `x` (m from the left wall), y = 0, heading `theta` (rad, positive toward the right wall).
fn ray_range_mm(i: usize, x: f64, theta: f64, width: f64, doors: &[Door]) -> f64 {
    let s = P2DX_SONAR_RING[i];
    let fwd = (theta.sin(), theta.cos());
    let left = (-theta.cos(), theta.sin());
    let (sx, sy) = (s.x_mm / 1000.0, s.y_mm / 1000.0);
    let p = (x + sx * fwd.0 + sy * left.0, sx * fwd.1 + sy * left.1);
    let phi = s.heading_deg.to_radians();
    let d = (
        phi.cos() * fwd.0 + phi.sin() * left.0,
        phi.cos() * fwd.1 + phi.sin() * left.1,
    );
    let hit = |wall_x: f64| (wall_x - p.0) / d.0;
    let (is_left, wall) = if d.0 < 0.0 {
        (true, 0.0)
    } else {
        (false, width)
    };
    let t = hit(wall);
    let y_hit = p.1 + t * d.1;
    for door in doors {
        if door.left == is_left && (door.y0..=door.y1).contains(&y_hit) {
            let back = if is_left {
                -door.depth
            } else {
                width + door.depth
            };
            return hit(back) * 1000.0;
        }
    }
    t * 1000.0
}

fn quantise(mm: f64) -> f64 {
    (mm / 0.268).round() * 0.268
}

fn table_at(x_tilde: f64, theta: f64, width: f64, doors: &[Door], at: Time) -> SonarTable {
    let mut t = SonarTable::default();
    for i in [0, 15, 7, 8] {
        let r = quantise(ray_range_mm(i, width / 2.0 + x_tilde, theta, width, doors));
        t.record(i, r, 5000.0, at);
    }
    t
}

#[test]
fn ray_geometry_sanity() {
    // Centred, straight, 2 m: each side transducer is 1000 − 136 mm from its wall.
    for i in [0, 15, 7, 8] {
        assert!((ray_range_mm(i, 1.0, 0.0, 2.0, &[]) - 864.0).abs() < 1e-9);
    }
    // Heading right by 10°: the front-left range is longer than the rear-left, the front-right shorter.
    let th = 10f64.to_radians();
    assert!(ray_range_mm(0, 1.0, th, 2.0, &[]) > ray_range_mm(15, 1.0, th, 2.0, &[]));
    assert!(ray_range_mm(7, 1.0, th, 2.0, &[]) < ray_range_mm(8, 1.0, th, 2.0, &[]));
}

#[test]
fn recovers_pose_within_5mm_and_half_degree() {
    let mut worst_x = 0.0f64;
    let mut worst_th = 0.0f64;
    let mut n = 0;
    for width in [1.6, 2.0, 3.0] {
        let p = SonarParams {
            corridor_width_m: width,
            ..SonarParams::default()
        };
        for ix in -20..=20 {
            let x_tilde = ix as f64 * 0.025;
            for ith in -30..=30 {
                let theta = (ith as f64 * 0.5).to_radians();
                let t = table_at(x_tilde, theta, width, &[], Time::from_millis(1000));
                let e = estimate(&t, Time::from_millis(1200), &p)
                    .unwrap_or_else(|e| panic!("x̃ {x_tilde} θ {theta}: {e}"));
                worst_x = worst_x.max((e.x_tilde_m - x_tilde).abs());
                worst_th = worst_th.max((e.theta_rad - theta).abs());
                assert_eq!(e.at, Time::from_millis(1000));
                n += 1;
            }
        }
    }
    assert_eq!(n, 3 * 41 * 61);
    assert!(worst_x < 0.005, "worst x̃ error {worst_x} m");
    assert!(
        worst_th < 0.5f64.to_radians(),
        "worst θ error {worst_th} rad"
    );
    // The exact inversion is far better than the requirement: only the range quantisation remains
    // (±0.134 mm per reading: θ within 4 × 0.134 / 2 / 226 = 1.19 mrad, x̃ within a fraction of a mm).
    println!(
        "worst x̃ error {:.4} mm, worst θ error {:.4}°",
        worst_x * 1e3,
        worst_th.to_degrees()
    );
    assert!(worst_x < 0.000_5, "worst x̃ error {worst_x} m");
    assert!(worst_th < 0.001_2, "worst θ error {worst_th} rad");
}

#[test]
fn sign_convention_right_of_centre_heading_right() {
    let t = table_at(0.3, 8f64.to_radians(), 2.0, &[], Time::ZERO);
    let e = estimate(&t, Time::ZERO, &SonarParams::default()).unwrap();
    assert!(e.x_tilde_m > 0.29 && e.theta_rad > 0.13, "{e:?}");
    let t = table_at(-0.3, -8f64.to_radians(), 2.0, &[], Time::ZERO);
    let e = estimate(&t, Time::ZERO, &SonarParams::default()).unwrap();
    assert!(e.x_tilde_m < -0.29 && e.theta_rad < -0.13, "{e:?}");
}

#[test]
fn beyond_the_beam_limit_is_invalid() {
    let p = SonarParams::default();
    for deg in [17.5f64, 20.0, 30.0, -17.5, -25.0] {
        let t = table_at(0.0, deg.to_radians(), 2.0, &[], Time::ZERO);
        let r = estimate(&t, Time::ZERO, &p);
        assert!(
            matches!(r, Err(SonarInvalid::BeamLimit { .. })),
            "{deg}°: {r:?}"
        );
    }
    // Just inside the limit it is valid.
    let t = table_at(0.0, 16.5f64.to_radians(), 2.0, &[], Time::ZERO);
    assert!(estimate(&t, Time::ZERO, &p).is_ok());
}

#[test]
fn an_open_door_under_any_transducer_is_invalid() {
    let p = SonarParams::default();
    // The four transducers' beams hit the walls near y = +0.069 (front) and y = −0.157 (rear).
    for (left, y0, y1) in [
        (true, 0.0, 0.5),   // front-left
        (true, -0.5, -0.1), // rear-left
        (false, 0.0, 0.5),  // front-right
        (false, -0.5, -0.1),
        (true, -0.5, 0.5), // both left transducers: a wide opening
        (false, -0.5, 0.5),
    ] {
        for depth in [0.5, 1.0, 3.0] {
            let door = Door {
                left,
                y0,
                y1,
                depth,
            };
            for x_tilde in [-0.3, 0.0, 0.3] {
                let t = table_at(x_tilde, 0.0, 2.0, &[door], Time::ZERO);
                let r = estimate(&t, Time::ZERO, &p);
                assert!(r.is_err(), "door {left} {y0}..{y1} depth {depth}: {r:?}");
            }
        }
    }
    // A deep room seen by both left transducers: beyond the corridor.
    let door = Door {
        left: true,
        y0: -1.0,
        y1: 1.0,
        depth: 3.0,
    };
    let t = table_at(0.0, 0.0, 2.0, &[door], Time::ZERO);
    assert!(matches!(
        estimate(&t, Time::ZERO, &p),
        Err(SonarInvalid::BeyondCorridor { sonar: 0, .. })
    ));
    // A door elsewhere in the corridor does not matter.
    let door = Door {
        left: true,
        y0: 1.0,
        y1: 2.0,
        depth: 3.0,
    };
    let t = table_at(0.2, 0.0, 2.0, &[door], Time::ZERO);
    assert!(estimate(&t, Time::ZERO, &p).is_ok());
}

#[test]
fn a_wide_opening_of_one_robot_width_shows_as_a_width_mismatch() {
    // Both left transducers see a recess 0.5 m deep: the heading looks straight but the corridor 2.5 m.
    let door = Door {
        left: true,
        y0: -1.0,
        y1: 1.0,
        depth: 0.5,
    };
    let t = table_at(0.0, 0.0, 2.0, &[door], Time::ZERO);
    let r = estimate(&t, Time::ZERO, &SonarParams::default());
    match r {
        Err(SonarInvalid::WidthMismatch { measured_m, .. }) => {
            assert!((measured_m - 2.5).abs() < 0.001)
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn missing_no_echo_and_stale_readings_are_invalid() {
    let p = SonarParams::default();
    let full = table_at(0.1, 0.05, 2.0, &[], Time::from_millis(1000));
    assert!(estimate(&full, Time::from_millis(1000), &p).is_ok());
    for sonar in [0usize, 15, 7, 8] {
        let mut t = full;
        t.latest[sonar] = None;
        assert_eq!(
            estimate(&t, Time::from_millis(1000), &p),
            Err(SonarInvalid::Missing { sonar })
        );
        let mut t = full;
        t.record(sonar, 5000.0, 5000.0, Time::from_millis(1000));
        assert_eq!(
            estimate(&t, Time::from_millis(1000), &p),
            Err(SonarInvalid::NoEcho { sonar })
        );
        // One reading older than the age limit.
        let mut t = full;
        let r = t.get(sonar).unwrap().range_mm.unwrap();
        t.record(sonar, r, 5000.0, Time::from_millis(400));
        assert_eq!(
            estimate(&t, Time::from_millis(1000), &p),
            Err(SonarInvalid::Stale { sonar, age_ms: 600 })
        );
    }
    // Every reading too old.
    assert!(matches!(
        estimate(&full, Time::from_millis(1501), &p),
        Err(SonarInvalid::Stale { .. })
    ));
}
