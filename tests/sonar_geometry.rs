//! The sonar posture estimate against ray-cast geometry computed here, with its own trigonometry (not the
//! simulator's echo model): the robot is placed at a known (x̃, θ) between flat walls, and each side
//! transducer of the P2DX ring (`P2DX_SONAR_RING`) hears a flat wall segment only along the segment's
//! normal (a specular reflector sends every other ray away), when that normal lies within its beam and the
//! normal ray reaches the segment before any other. It reads the shortest such echo, quantised to the
//! P2DX's 0.268 mm range unit (nothing at 5000 mm or more). World frame of `method.md`: corridor along +y,
//! x across to the right, left wall at x = 0, right wall at x = width. The estimate must recover the pose
//! from both walls, from one wall when the other side opens into a door or a recess, and be invalid when
//! neither side can be used.

use agvd::clock::Time;
use agvd::p2os::robot::P2DX_SONAR_RING;
use agvd::p2os::sonar_table::SonarTable;
use agvd::sonar::{Sides, SonarInvalid, SonarParams, estimate};

/// A flat reflecting segment from `a` to `b` (m, world frame).
#[derive(Clone, Copy, Debug)]
struct Segment {
    a: (f64, f64),
    b: (f64, f64),
}

/// An opening in one wall from `y0` to `y1` (m) into a room whose back wall is `depth` m behind it.
#[derive(Clone, Copy)]
struct Door {
    left: bool,
    y0: f64,
    y1: f64,
    depth: f64,
}

/// How far the walls run each way along the corridor, m: far beyond any beam.
const FAR: f64 = 50.0;

/// The corridor's walls as segments: each wall cut at its doors, and each door's room (back wall and two
/// side walls).
fn walls(width: f64, doors: &[Door]) -> Vec<Segment> {
    let mut out = Vec::new();
    for (left, x) in [(true, 0.0), (false, width)] {
        let mut cuts: Vec<(f64, f64)> = doors
            .iter()
            .filter(|d| d.left == left)
            .map(|d| (d.y0, d.y1))
            .collect();
        cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut from = -FAR;
        for (y0, y1) in cuts {
            out.push(Segment {
                a: (x, from),
                b: (x, y0),
            });
            from = y1;
        }
        out.push(Segment {
            a: (x, from),
            b: (x, FAR),
        });
    }
    for d in doors {
        let back = if d.left { -d.depth } else { width + d.depth };
        let wall = if d.left { 0.0 } else { width };
        out.push(Segment {
            a: (back, d.y0),
            b: (back, d.y1),
        });
        out.push(Segment {
            a: (wall, d.y0),
            b: (back, d.y0),
        });
        out.push(Segment {
            a: (wall, d.y1),
            b: (back, d.y1),
        });
    }
    out
}

/// Distance along the ray from `p` in unit direction `d` to segment `s`, if the ray meets it.
fn ray_hit(p: (f64, f64), d: (f64, f64), s: &Segment) -> Option<f64> {
    // p + t d = a + u (b − a), t > 0, u in [0, 1]: Cramer's rule on the 2×2 system.
    let e = (s.b.0 - s.a.0, s.b.1 - s.a.1);
    let det = d.0 * (-e.1) - d.1 * (-e.0);
    if det.abs() < 1e-15 {
        return None;
    }
    let w = (s.a.0 - p.0, s.a.1 - p.1);
    let t = (w.0 * (-e.1) - w.1 * (-e.0)) / det;
    let u = (d.0 * w.1 - d.1 * w.0) / det;
    (t > 1e-12 && (-1e-12..=1.0 + 1e-12).contains(&u)).then_some(t)
}

/// The echo (mm) transducer `i` hears with a beam of ±`beam_deg`, robot centre at (`x`, 0) m, heading
/// `theta` (rad, positive toward the right wall); `None`: no echo.
fn echo_mm(i: usize, x: f64, theta: f64, beam_deg: f64, segments: &[Segment]) -> Option<f64> {
    let s = P2DX_SONAR_RING[i];
    // The robot's forward and left axes in the world.
    let fwd = (theta.sin(), theta.cos());
    let left = (-theta.cos(), theta.sin());
    let (sx, sy) = (s.x_mm / 1000.0, s.y_mm / 1000.0);
    let p = (x + sx * fwd.0 + sy * left.0, sx * fwd.1 + sy * left.1);
    let phi = s.heading_deg.to_radians();
    let axis = (
        phi.cos() * fwd.0 + phi.sin() * left.0,
        phi.cos() * fwd.1 + phi.sin() * left.1,
    );
    let mut best: Option<f64> = None;
    for seg in segments {
        // The normal from p to the segment's line: p's offset from a, less its component along the line.
        let e = (seg.b.0 - seg.a.0, seg.b.1 - seg.a.1);
        let len = e.0.hypot(e.1);
        let along = ((p.0 - seg.a.0) * e.0 + (p.1 - seg.a.1) * e.1) / len;
        let foot = (seg.a.0 + along * e.0 / len, seg.a.1 + along * e.1 / len);
        let n = (foot.0 - p.0, foot.1 - p.1);
        let dist = n.0.hypot(n.1);
        if dist < 1e-9 {
            continue;
        }
        let dir = (n.0 / dist, n.1 / dist);
        // Within the beam?
        if dir.0 * axis.0 + dir.1 * axis.1 < beam_deg.to_radians().cos() {
            continue;
        }
        // The normal ray's first hit must be this segment, at its foot.
        let first = segments
            .iter()
            .filter_map(|o| ray_hit(p, dir, o))
            .fold(f64::INFINITY, f64::min);
        let own = ray_hit(p, dir, seg);
        if own.is_some_and(|t| (t - first).abs() < 1e-9) && best.is_none_or(|b| dist < b) {
            best = Some(dist);
        }
    }
    best.map(|m| m * 1000.0)
}

/// 0.268 mm steps, as the P2DX's sonar board reports.
fn quantise(mm: f64) -> f64 {
    (mm / 0.268).round() * 0.268
}

/// The four side readings at (x̃, θ) in a corridor `width` m wide with `doors`, beam ±`beam_deg`, all
/// taken at `at`.
fn table_beam(
    x_tilde: f64,
    theta: f64,
    width: f64,
    doors: &[Door],
    beam_deg: f64,
    at: Time,
) -> SonarTable {
    let segments = walls(width, doors);
    let mut t = SonarTable::default();
    for i in [0, 15, 7, 8] {
        let r =
            echo_mm(i, width / 2.0 + x_tilde, theta, beam_deg, &segments).map_or(5000.0, quantise);
        t.record(i, r, 5000.0, at);
    }
    t
}

/// [`table_beam`] with the paper's ±17° beam.
fn table_at(x_tilde: f64, theta: f64, width: f64, doors: &[Door], at: Time) -> SonarTable {
    table_beam(x_tilde, theta, width, doors, 17.0, at)
}

#[test]
fn ray_cast_matches_hand_computed_ranges() {
    let segs = walls(2.0, &[]);
    // Centred, straight, 2 m: each side transducer is 1000 − 136 mm from its wall.
    for i in [0, 15, 7, 8] {
        let r = echo_mm(i, 1.0, 0.0, 17.0, &segs).unwrap();
        assert!((r - 864.0).abs() < 1e-9, "S{i}: {r}");
    }
    // Centred, heading 10° right (sin 0.173648, cos 0.984808): a left transducer at (x, 136) mm lies
    // 1000 + x sin θ − 136 cos θ from the left wall: S0 1000 + 11.982 − 133.934 = 878.048 mm, S15
    // 1000 − 27.263 − 133.934 = 838.803 mm; a right one at (x, −136) lies 1000 − x sin θ − 136 cos θ from
    // the right wall: S7 854.084 mm, S8 893.329 mm.
    let th = 10f64.to_radians();
    for (i, want) in [(0, 878.048), (15, 838.803), (7, 854.084), (8, 893.329)] {
        let r = echo_mm(i, 1.0, th, 17.0, &segs).unwrap();
        assert!((r - want).abs() < 1e-3, "S{i}: {r} want {want}");
    }
    // At 20° the walls' normals are outside a 17° beam: no echo; a 25° beam hears them.
    let th = 20f64.to_radians();
    assert_eq!(echo_mm(0, 1.0, th, 17.0, &segs), None);
    assert!(echo_mm(0, 1.0, th, 25.0, &segs).is_some());
    // A door 1 m wide under S0 (at y = 0.069 m when straight) with a room 3 m deep: S0 hears the room's
    // back wall, 3 + 1 − 0.136 m away; S15 (y = −0.157 m) still hears the wall.
    let door = Door {
        left: true,
        y0: -0.1,
        y1: 0.9,
        depth: 3.0,
    };
    let segs = walls(2.0, &[door]);
    assert!((echo_mm(0, 1.0, 0.0, 17.0, &segs).unwrap() - 3864.0).abs() < 1e-9);
    assert!((echo_mm(15, 1.0, 0.0, 17.0, &segs).unwrap() - 864.0).abs() < 1e-9);
}

#[test]
fn recovers_pose_within_the_range_quantisation_bounds() {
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
                assert_eq!(e.sides, Sides::Both, "x̃ {x_tilde} θ {theta}");
                assert!((e.measured_width_m.unwrap() - width).abs() < 0.001);
                worst_x = worst_x.max((e.x_tilde_m - x_tilde).abs());
                worst_th = worst_th.max((e.theta_rad - theta).abs());
                assert_eq!(e.at, Time::from_millis(1000));
                n += 1;
            }
        }
    }
    assert_eq!(n, 3 * 41 * 61);
    println!(
        "worst x̃ error {:.4} mm, worst θ error {:.4}°",
        worst_x * 1e3,
        worst_th.to_degrees()
    );
    // Only the range quantisation remains (±0.134 mm per reading): a pair's difference is off by at most
    // 0.268 mm, so sin θ by 0.268 / 226 and θ by that over cos 15°, 1.23 mrad; x̃ = (r̄_L − r̄_R)/2 − x̄ sin θ
    // by at most 0.134 + 44 × 0.268 / 226 = 0.19 mm.
    let th_bound = 0.268 / 226.0 / 15f64.to_radians().cos();
    assert!(worst_th <= th_bound, "worst θ error {worst_th} rad");
    assert!(worst_x < 0.000_2, "worst x̃ error {worst_x} m");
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
        // With a 17° beam the walls are silent.
        let t = table_at(0.0, deg.to_radians(), 2.0, &[], Time::ZERO);
        let r = estimate(&t, Time::ZERO, &p);
        assert!(
            matches!(r, Err(SonarInvalid::NoEcho { sonar: 0 })),
            "{deg}°: {r:?}"
        );
        // A transducer with a wider beam hears them, and the estimate refuses the heading.
        let t = table_beam(0.0, deg.to_radians(), 2.0, &[], 35.0, Time::ZERO);
        let r = estimate(&t, Time::ZERO, &p);
        assert!(
            matches!(r, Err(SonarInvalid::BeamLimit { .. })),
            "{deg}°: {r:?}"
        );
    }
    // Just inside the limit it is valid.
    let t = table_at(0.0, 16.5f64.to_radians(), 2.0, &[], Time::ZERO);
    assert_eq!(estimate(&t, Time::ZERO, &p).unwrap().sides, Sides::Both);
}

#[test]
fn an_open_door_under_one_side_leaves_the_other_wall() {
    let p = SonarParams::default();
    // The four transducers' normals meet the walls near y = +0.069 (front) and y = −0.157 (rear).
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
            for (x_tilde, deg) in [(-0.3, 0.0), (0.0, 5.0), (0.3, -5.0)] {
                // A wide opening shallower than the robot's offset toward it is still the nearer wall
                // (see the recess test below).
                let toward = if left { -x_tilde } else { x_tilde };
                if y1 - y0 > 0.5 && depth <= 2.0 * toward {
                    continue;
                }
                let theta = f64::to_radians(deg);
                let t = table_at(x_tilde, theta, 2.0, &[door], Time::ZERO);
                let e = estimate(&t, Time::ZERO, &p)
                    .unwrap_or_else(|e| panic!("door {left} {y0}..{y1} depth {depth}: {e}"));
                let want = if left { Sides::Right } else { Sides::Left };
                assert_eq!(e.sides, want, "door {left} {y0}..{y1} depth {depth}");
                assert_eq!(e.measured_width_m, None);
                // One pair: its difference is off by up to 0.268 mm (θ), its mean by 0.134 mm plus
                // 136 × (1 − cos) and 44 × sin of θ's error (x̃): well under a millimetre.
                assert!((e.x_tilde_m - x_tilde).abs() < 0.001, "{e:?}");
                assert!((e.theta_rad - theta).abs() < 0.002, "{e:?}");
            }
        }
    }
    // Doors facing each other: neither side is usable.
    let doors = [true, false].map(|left| Door {
        left,
        y0: -0.5,
        y1: 0.5,
        depth: 3.0,
    });
    let t = table_at(0.0, 0.0, 2.0, &doors, Time::ZERO);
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
    let e = estimate(&t, Time::ZERO, &p).unwrap();
    assert_eq!(e.sides, Sides::Both);
    assert!((e.x_tilde_m - 0.2).abs() < 0.000_2);
}

#[test]
fn a_shallow_recess_is_a_width_mismatch_and_the_nearer_wall_is_kept() {
    // Both left transducers see a recess 0.5 m deep: the heading looks straight but the corridor 2.5 m
    // wide, beyond 2 ± 0.15. The right wall is the nearer: x̃ from it and the configured 2 m.
    let door = Door {
        left: true,
        y0: -1.0,
        y1: 1.0,
        depth: 0.5,
    };
    let p = SonarParams::default();
    for x_tilde in [-0.2, 0.0, 0.2] {
        let t = table_at(x_tilde, 0.0, 2.0, &[door], Time::ZERO);
        let e = estimate(&t, Time::ZERO, &p).unwrap();
        assert_eq!(e.sides, Sides::Right);
        assert!((e.x_tilde_m - x_tilde).abs() < 0.000_2, "{e:?}");
    }
    // The rule's limit: 0.3 m left of centre the recess's back wall (0.7 + 0.5 = 1.2 m) is nearer than the
    // right wall (1.3 m), so it is taken for the wall, and x̃ is off by the recess's depth.
    let t = table_at(-0.3, 0.0, 2.0, &[door], Time::ZERO);
    let e = estimate(&t, Time::ZERO, &p).unwrap();
    assert_eq!(e.sides, Sides::Left);
    assert!((e.x_tilde_m - (-0.3 + 0.5)).abs() < 0.000_2, "{e:?}");
}

#[test]
fn missing_no_echo_and_stale_readings_leave_the_other_side_or_make_it_invalid() {
    let p = SonarParams::default();
    let now = Time::from_millis(1000);
    let full = table_at(0.1, 0.05, 2.0, &[], now);
    assert_eq!(estimate(&full, now, &p).unwrap().sides, Sides::Both);
    // The estimate from one side alone, for comparison: the other pair removed.
    let only = |keep_left: bool| {
        let mut t = full;
        for s in if keep_left { [7, 8] } else { [0, 15] } {
            t.latest[s] = None;
        }
        estimate(&t, now, &p).unwrap()
    };
    for sonar in [0usize, 15, 7, 8] {
        let is_left = sonar == 0 || sonar == 15;
        let other = only(!is_left);
        assert_eq!(
            other.sides,
            if is_left { Sides::Right } else { Sides::Left }
        );
        let mut missing = full;
        missing.latest[sonar] = None;
        let mut no_echo = full;
        no_echo.record(sonar, 5000.0, 5000.0, now);
        // One reading older than the age limit.
        let mut stale = full;
        let r = stale.get(sonar).unwrap().range_mm.unwrap();
        stale.record(sonar, r, 5000.0, Time::from_millis(400));
        for t in [missing, no_echo, stale] {
            assert_eq!(estimate(&t, now, &p), Ok(other), "S{sonar}");
        }
    }
    // One bad reading on each side: invalid, with the left side's reason.
    let mut t = full;
    t.latest[15] = None;
    t.record(7, 5000.0, 5000.0, now);
    assert_eq!(
        estimate(&t, now, &p),
        Err(SonarInvalid::Missing { sonar: 15 })
    );
    let mut t = full;
    t.record(0, 5000.0, 5000.0, now);
    t.latest[8] = None;
    assert_eq!(
        estimate(&t, now, &p),
        Err(SonarInvalid::NoEcho { sonar: 0 })
    );
    // Every reading too old.
    assert_eq!(
        estimate(&full, Time::from_millis(1501), &p),
        Err(SonarInvalid::Stale {
            sonar: 0,
            age_ms: 501
        })
    );
}
