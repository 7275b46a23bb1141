//! The sonar posture estimate (paper section III.A, corrected in `method.md`): the lateral offset x̃₁ and
//! heading θ₁ from the side transducer pairs S0/S15 (left) and S7/S8 (right), with a validity verdict.
//!
//! Owns [`SonarParams`], the per-transducer table of latest readings ([`SonarTable`]) that the link fills
//! from SIPs, and the estimate ([`estimate`], [`estimate_with_ring`] for another sub-model's ring). Frames
//! are the project's (`method.md`): the corridor runs along +y, x̃ is positive right of the centreline, θ
//! is positive heading toward the right wall.
//!
//! Echo model: specular. A flat wall returns a ping only along its normal, so a side transducer whose
//! beam (±`beam_half_angle_deg` about its axis) holds the wall's normal hears the perpendicular foot
//! first and reads its perpendicular distance rᵢ to the wall. A left transducer at (xᵢ, yᵢ) on the robot
//! (x forward, y left) then reads rᵢ = X_L + xᵢ sin θ − |yᵢ| cos θ, a right one
//! rᵢ = X_R − xᵢ sin θ − |yᵢ| cos θ, where X_L and X_R are the perpendicular distances from the robot
//! centre to each wall. Per side, with the pair's baseline L = x_front − x_rear (226 mm on the P2DX):
//! sin θ = (r_front − r_rear)/L on the left and (r_rear − r_front)/L on the right (`method.md`'s
//! θ₁ = asin(diff/L)), and X = r̄ + |y| cos θ ∓ x̄ sin θ (− left, + right; x̄ the pair's mean forward
//! offset, −44 mm on the P2DX). Both sides: θ is the mean of the two, x̃ = (X_L − X_R)/2. When one side
//! cannot be used (an open door beyond it, a missing, stale or no-echo reading, a heading outside its
//! beam) or the two imply a corridor of the wrong width (the farther side is then the one seeing through
//! an opening: an opening only lengthens a range), x̃ comes from the other wall and the configured width,
//! so a sonar-only robot passing a door keeps its estimate.

use std::time::Duration;

use crate::check::Checker;
use crate::clock::Time;
use crate::p2os::robot::{P2DX_SONAR_RING, SONAR_COUNT, SonarPose};
use crate::p2os::sonar_table::SonarTable;

/// Front-left, rear-left, front-right, rear-right transducer numbers.
pub const LEFT_FRONT: usize = 0;
/// Rear-left transducer.
pub const LEFT_REAR: usize = 15;
/// Front-right transducer.
pub const RIGHT_FRONT: usize = 7;
/// Rear-right transducer.
pub const RIGHT_REAR: usize = 8;

/// Parameters of the sonar posture estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarParams {
    /// Corridor width d, metres (> 0, ≤ 10; must exceed the robot's width). Default 2.0 (`method.md`).
    pub corridor_width_m: f64,
    /// A reading older than this is not used, milliseconds (in [40, 10000]). Default 500: a disc is read
    /// every 320 ms and reported in the next 100 ms SIP.
    pub max_reading_age_ms: u64,
    /// Half-width of the beam within which a wall's normal must lie to echo, degrees (in (0, 45]).
    /// Default 17 (the paper's figure for this robot).
    pub beam_half_angle_deg: f64,
    /// Allowed mismatch between the measured corridor width (X_L + X_R) and `corridor_width_m`, metres
    /// (> 0, < `corridor_width_m`). Beyond it one side sees into an opening and only the nearer wall is
    /// used. Default 0.15.
    pub width_tolerance_m: f64,
}

impl Default for SonarParams {
    fn default() -> Self {
        SonarParams {
            corridor_width_m: 2.0,
            max_reading_age_ms: 500,
            beam_half_angle_deg: 17.0,
            width_tolerance_m: 0.15,
        }
    }
}

impl SonarParams {
    /// Pushes a violation for every bad range or relation, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.within(
            &format!("{prefix}.corridor_width_m"),
            self.corridor_width_m,
            0.5,
            10.0,
        );
        c.within_u64(
            &format!("{prefix}.max_reading_age_ms"),
            self.max_reading_age_ms,
            40,
            10_000,
        );
        let b = self.beam_half_angle_deg;
        c.check(
            b.is_finite() && b > 0.0 && b <= 45.0,
            &format!("{prefix}.beam_half_angle_deg"),
            b,
            "must be within (0, 45]",
        );
        let t = self.width_tolerance_m;
        c.check(
            t.is_finite() && t > 0.0 && t < self.corridor_width_m,
            &format!("{prefix}.width_tolerance_m"),
            t,
            "must be > 0 and < corridor_width_m",
        );
    }

    /// The reading age limit as a duration.
    pub fn max_reading_age(&self) -> Duration {
        Duration::from_millis(self.max_reading_age_ms)
    }
}

/// A valid sonar posture estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SonarPosture {
    /// Lateral error x̃₁, metres, positive right of the centreline.
    pub x_tilde_m: f64,
    /// Heading θ₁, radians, positive toward the right wall.
    pub theta_rad: f64,
    /// The corridor width the four readings imply, metres (X_L + X_R); `None` when one side was used.
    pub measured_width_m: Option<f64>,
    /// Which walls the estimate comes from.
    pub sides: Sides,
    /// When the estimate was taken: the mean time of the readings it uses (they are up to 320 ms
    /// apart, one disc per 40 ms per array).
    pub at: Time,
}

/// The mean of reading times.
fn mean_time(ts: &[Time]) -> Time {
    let Some(&oldest) = ts.iter().min() else {
        return Time::ZERO;
    };
    let sum: f64 = ts
        .iter()
        .map(|t| t.saturating_since(oldest).as_secs_f64())
        .sum();
    oldest + Duration::from_secs_f64(sum / ts.len() as f64)
}

/// Why the sonar estimate is invalid.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SonarInvalid {
    /// No reading of this transducer yet.
    #[error("sonar {sonar}: no reading")]
    Missing {
        /// Transducer number.
        sonar: usize,
    },
    /// The transducer reported no echo.
    #[error("sonar {sonar}: no echo")]
    NoEcho {
        /// Transducer number.
        sonar: usize,
    },
    /// The latest reading is older than the configured age.
    #[error("sonar {sonar}: reading {age_ms} ms old")]
    Stale {
        /// Transducer number.
        sonar: usize,
        /// Its age, ms.
        age_ms: u64,
    },
    /// A reading lies beyond the corridor (an open door).
    #[error("sonar {sonar}: wall distance {wall_m:.3} m is beyond the corridor")]
    BeyondCorridor {
        /// Transducer number.
        sonar: usize,
        /// The wall distance from the robot's centreline it implies, m.
        wall_m: f64,
    },
    /// The heading is outside the beam limit: the walls' normals are outside the beams.
    #[error("heading {theta_deg:.1} deg is outside the sonar beam limit")]
    BeamLimit {
        /// The heading the readings imply, degrees (NaN when no angle fits them).
        theta_deg: f64,
    },
}

/// One reading usable for the estimate: the wall distance from the robot's centreline (range plus the
/// transducer's lateral offset), metres.
fn wall_distance(
    table: &SonarTable,
    sonar: usize,
    pose: &SonarPose,
    now: Time,
    p: &SonarParams,
) -> Result<(f64, Time), SonarInvalid> {
    let s = table.get(sonar).ok_or(SonarInvalid::Missing { sonar })?;
    let age = now.saturating_since(s.at);
    if age > p.max_reading_age() {
        return Err(SonarInvalid::Stale {
            sonar,
            age_ms: u64::try_from(age.as_millis()).unwrap_or(u64::MAX),
        });
    }
    let range = s.range_mm.ok_or(SonarInvalid::NoEcho { sonar })?;
    let wall_m = (range + pose.y_mm.abs()) / 1000.0;
    // The farthest a corridor wall can be along a beam within the beam limit.
    let limit =
        (p.corridor_width_m + p.width_tolerance_m) / p.beam_half_angle_deg.to_radians().cos();
    if !(wall_m.is_finite() && wall_m >= 0.0 && wall_m <= limit) {
        return Err(SonarInvalid::BeyondCorridor { sonar, wall_m });
    }
    Ok((wall_m, s.at))
}

/// Which walls an estimate used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sides {
    /// Both pairs.
    Both,
    /// The left pair alone, with the configured corridor width.
    Left,
    /// The right pair alone, with the configured corridor width.
    Right,
}

/// One side's pair under the specular echo model (module doc): θ from the front–rear difference,
/// the robot centre's perpendicular distance to this wall from the mean reading.
/// Returns (θ, distance from the robot's centre to this wall, mean reading time).
fn one_side(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
    ring: &[SonarPose; SONAR_COUNT],
    left: bool,
) -> Result<(f64, f64, Time), SonarInvalid> {
    let (front, rear) = if left {
        (LEFT_FRONT, LEFT_REAR)
    } else {
        (RIGHT_FRONT, RIGHT_REAR)
    };
    let (f, r) = (ring[front], ring[rear]);
    let (wf, tf) = wall_distance(table, front, &f, now, p)?;
    let (wr, tr) = wall_distance(table, rear, &r, now, p)?;
    // wall_distance adds the lateral offset; take the raw ranges back.
    let (rf, rr) = (wf - f.y_mm.abs() / 1000.0, wr - r.y_mm.abs() / 1000.0);
    let base = (f.x_mm - r.x_mm) / 1000.0;
    // Heading right (θ > 0) lengthens the front-left range and shortens the front-right one.
    let sin_th = if left {
        (rf - rr) / base
    } else {
        (rr - rf) / base
    };
    let theta = sin_th.asin();
    if theta.is_nan() || theta.abs() > p.beam_half_angle_deg.to_radians() {
        return Err(SonarInvalid::BeamLimit {
            theta_deg: theta.to_degrees(),
        });
    }
    let lateral = (f.y_mm.abs() + r.y_mm.abs()) / 2000.0;
    let xbar = (f.x_mm + r.x_mm) / 2000.0;
    let mean = (rf + rr) / 2.0;
    // Left wall: X = r + |y| cos θ − x sin θ; right wall: X = r + |y| cos θ + x sin θ.
    let dist = if left {
        mean + lateral * theta.cos() - xbar * sin_th
    } else {
        mean + lateral * theta.cos() + xbar * sin_th
    };
    Ok((theta, dist, mean_time(&[tf, tr])))
}

/// The sonar posture estimate at `now` from the latest readings, with the P2DX ring: both side pairs,
/// or one of them and the configured corridor width when the other cannot be used (module doc).
///
/// When both sides are readable but imply the wrong width, the side reading the nearer wall is kept.
/// When neither side is usable, the left side's reason is returned.
pub fn estimate(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
) -> Result<SonarPosture, SonarInvalid> {
    estimate_with_ring(table, now, p, &P2DX_SONAR_RING)
}

/// [`estimate`] with the sonar ring of another sub-model ([`crate::p2os::model`]); its side transducers
/// 0/15 and 7/8 must look sideways (heading ±90°).
pub fn estimate_with_ring(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
    ring: &[SonarPose; SONAR_COUNT],
) -> Result<SonarPosture, SonarInvalid> {
    let half = p.corridor_width_m / 2.0;
    let make = |(theta, dist, at): (f64, f64, Time), left: bool| {
        let x = if left { dist - half } else { half - dist };
        SonarPosture {
            x_tilde_m: x,
            theta_rad: theta,
            measured_width_m: None,
            sides: if left { Sides::Left } else { Sides::Right },
            at,
        }
    };
    match (
        one_side(table, now, p, ring, true),
        one_side(table, now, p, ring, false),
    ) {
        (Ok(l), Ok(r)) => {
            let width = l.1 + r.1;
            if (width - p.corridor_width_m).abs() <= p.width_tolerance_m {
                Ok(SonarPosture {
                    x_tilde_m: (l.1 - r.1) / 2.0,
                    theta_rad: (l.0 + r.0) / 2.0,
                    measured_width_m: Some(width),
                    sides: Sides::Both,
                    at: mean_time(&[l.2, r.2]),
                })
            } else if l.1 <= r.1 {
                Ok(make(l, true))
            } else {
                Ok(make(r, false))
            }
        }
        (Ok(l), Err(_)) => Ok(make(l, true)),
        (Err(_), Ok(r)) => Ok(make(r, false)),
        (Err(e), Err(_)) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::p2os::model::MODELS;
    use crate::p2os::robot::SonarPose;

    /// A table with S0, S15, S7, S8 reading `r` (mm, in that order), all taken at `at`.
    fn table(r: [f64; 4], at: Time) -> SonarTable {
        let mut t = SonarTable::default();
        for (i, n) in [0, 15, 7, 8].iter().enumerate() {
            t.record(*n, r[i], 5000.0, at);
        }
        t
    }

    #[test]
    fn centred_and_straight_by_hand() {
        // Centred in 2 m: each wall 1000 mm from the centreline, 864 mm from a transducer.
        let t = table([864.0; 4], Time::ZERO);
        let e = estimate(&t, Time::from_millis(100), &SonarParams::default()).unwrap();
        assert!(e.x_tilde_m.abs() < 1e-12 && e.theta_rad.abs() < 1e-12);
        assert_eq!(e.sides, Sides::Both);
        assert!((e.measured_width_m.unwrap() - 2.0).abs() < 1e-12);
        // 0.1 m right of centre, straight: left walls 1.1 m, right 0.9 m.
        let t = table([964.0, 964.0, 764.0, 764.0], Time::ZERO);
        let e = estimate(&t, Time::ZERO, &SonarParams::default()).unwrap();
        assert!((e.x_tilde_m - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_worked_example_by_hand() {
        // P2DX ring: S0 (69, 136), S15 (−157, 136), S7 (69, −136), S8 (−157, −136) mm; baseline
        // L = 69 − (−157) = 226 mm, mean forward offset x̄ = (69 − 157)/2 = −44 mm.
        // Readings S0 1100, S15 1077.4, S7 700, S8 722.6 mm.
        // Left: sin θ = (1100 − 1077.4)/226 = 0.1; right: sin θ = (722.6 − 700)/226 = 0.1.
        // θ = asin 0.1 = 0.100167421 rad (5.739°), cos θ = 0.994987437.
        // X_L = 1088.7 + 136 cos θ − (−44)(0.1) = 1088.7 + 135.318291 + 4.4 = 1228.418291 mm.
        // X_R = 711.3 + 135.318291 + (−44)(0.1) = 842.218291 mm.
        // x̃ = (X_L − X_R)/2 = 193.1 mm (the cos θ terms cancel); width X_L + X_R = 2070.636583 mm,
        // within 2000 ± 150: both sides are used.
        let p = SonarParams::default();
        let t = table([1100.0, 1077.4, 700.0, 722.6], Time::from_millis(40));
        let e = estimate(&t, Time::from_millis(100), &p).unwrap();
        assert_eq!(e.sides, Sides::Both);
        assert!((e.theta_rad - 0.100_167_421).abs() < 1e-9, "{e:?}");
        assert!((e.x_tilde_m - 0.193_1).abs() < 1e-9, "{e:?}");
        assert!(
            (e.measured_width_m.unwrap() - 2.070_636_583).abs() < 1e-9,
            "{e:?}"
        );
        assert_eq!(e.at, Time::from_millis(40));
        // The right pair sees through a door (4 m): 4.136 m is beyond the farthest a wall can be along a
        // beam, (2 + 0.15)/cos 17° = 2.248 m, so the left pair alone gives x̃ = X_L − 1000 = 228.418 mm.
        let t = table([1100.0, 1077.4, 4000.0, 4000.0], Time::ZERO);
        let e = estimate(&t, Time::ZERO, &p).unwrap();
        assert_eq!((e.sides, e.measured_width_m), (Sides::Left, None));
        assert!((e.x_tilde_m - 0.228_418_291).abs() < 1e-9, "{e:?}");
        assert!((e.theta_rad - 0.100_167_421).abs() < 1e-9, "{e:?}");
        // A recess on the right: S7 1000, S8 1022.6 give X_R = 1011.3 + 135.318 − 4.4 = 1142.218 mm, a
        // 2370.6 mm corridor. The nearer wall is kept, here the right one (1142 < 1228):
        // x̃ = 1000 − 1142.218 = −142.218 mm.
        let t = table([1100.0, 1077.4, 1000.0, 1022.6], Time::ZERO);
        let e = estimate(&t, Time::ZERO, &p).unwrap();
        assert_eq!(e.sides, Sides::Right);
        assert!((e.x_tilde_m + 0.142_218_291).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn age_limit_is_inclusive_and_checked() {
        let t = table([864.0; 4], Time::ZERO);
        let p = SonarParams::default();
        assert!(estimate(&t, Time::from_millis(500), &p).is_ok());
        assert_eq!(
            estimate(&t, Time::from_millis(501), &p),
            Err(SonarInvalid::Stale {
                sonar: 0,
                age_ms: 501
            })
        );
    }

    #[test]
    fn params_check_names_keys() {
        let mut c = Checker::default();
        SonarParams::default().check("sonar", &mut c);
        assert!(c.violations.is_empty());
        let bad = SonarParams {
            corridor_width_m: 0.1,
            max_reading_age_ms: 5,
            beam_half_angle_deg: 0.0,
            width_tolerance_m: 0.2,
        };
        bad.check("sonar", &mut c);
        let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "sonar.corridor_width_m",
                "sonar.max_reading_age_ms",
                "sonar.beam_half_angle_deg",
                "sonar.width_tolerance_m"
            ]
        );
    }

    /// Specular echo (mm) of side transducer `s` in a corridor `width` m wide, robot centre `x_tilde` m
    /// right of the centreline, heading `theta` rad toward the right wall: the perpendicular distance
    /// from the transducer to the wall it faces.
    fn echo_mm(s: SonarPose, x_tilde: f64, theta: f64, width: f64) -> f64 {
        // Corridor frame: x across to the right (left wall at 0); the robot's left axis is (−cos θ, sin θ).
        let px = width / 2.0 + x_tilde + (s.x_mm * theta.sin() - s.y_mm * theta.cos()) / 1000.0;
        let facing_left = s.heading_deg > 0.0;
        (if facing_left { px } else { width - px }) * 1000.0
    }

    #[test]
    fn every_ring_feeds_the_sonar_estimate() {
        let p = SonarParams::default();
        for m in MODELS {
            let unit = m.params.range_conv_factor;
            for x_tilde in [-0.2, 0.0, 0.15] {
                for theta_deg in [-8.0f64, 0.0, 5.0] {
                    let theta = theta_deg.to_radians();
                    let mut t = SonarTable::default();
                    for i in [0, 15, 7, 8] {
                        let raw = (echo_mm(m.sonar[i], x_tilde, theta, 2.0) / unit).round();
                        t.record(i, raw * unit, m.params.sonar_max_range_mm, Time::ZERO);
                    }
                    let e = estimate_with_ring(&t, Time::ZERO, &p, &m.sonar)
                        .unwrap_or_else(|e| panic!("{} x̃ {x_tilde} θ {theta_deg}: {e}", m.name));
                    assert_eq!(e.sides, Sides::Both, "{}: {e:?}", m.name);
                    assert!((e.x_tilde_m - x_tilde).abs() < 0.002, "{}: {e:?}", m.name);
                    assert!((e.theta_rad - theta).abs() < 0.005, "{}: {e:?}", m.name);
                }
            }
        }
    }
}
