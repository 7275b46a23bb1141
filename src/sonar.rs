//! The sonar posture estimate (paper section III.A, corrected in `method.md`): the lateral offset x̃₁ and
//! heading θ₁ from the side transducer pairs S0/S15 (left) and S7/S8 (right), with a validity verdict.
//!
//! Owns [`SonarParams`], the per-transducer table of latest readings ([`SonarTable`]) that the link fills
//! from SIPs, and [`estimate`]. Frames are the project's (`method.md`): the corridor runs along +y, x̃ is
//! positive right of the centreline, θ is positive heading toward the right wall.
//!
//! Geometry (exact for flat walls, derived from the transducer poses rather than the paper's small-angle
//! forms). A side transducer at (xᵢ, yᵢ) on the robot (x forward, y left) whose beam is perpendicular to
//! the robot's axis sees the left wall at range rᵢ with rᵢ + |yᵢ| = x_L / cos θ + xᵢ tan θ, and the right
//! wall with rᵢ + |yᵢ| = x_R / cos θ − xᵢ tan θ, where x_L and x_R are the perpendicular distances from the
//! robot centre to each wall. Hence, with the pair baseline L = x_front − x_rear (226 mm on the P2DX),
//! `tan θ = ((w0 − w15) − (w7 − w8)) / (2L)` (`method.md`'s difference, with atan instead of its asin:
//! the range difference grows as tan θ, and asin is off by 0.54° at 15°), and
//! `x̃ = (x_L − x_R)/2` with x_L = cos θ (w̄_left − x̄_left tan θ), x_R = cos θ (w̄_right + x̄_right tan θ),
//! x̄ the pair's mean forward offset (−44 mm: the pairs' centre lies behind the robot centre).

use std::time::Duration;

use crate::check::Checker;
use crate::clock::Time;
use crate::p2os::robot::{P2DX_SONAR_RING, SONAR_COUNT, SonarPose};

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
    /// Allowed mismatch between the measured corridor width (x_L + x_R) and `corridor_width_m`, metres
    /// (> 0, < `corridor_width_m`). A reading beyond the corridor (an open door) breaks it. Default 0.15.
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

/// One sonar reading converted to millimetres, with the time it was received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SonarSample {
    /// Range from the transducer, mm. `None`: no echo (at or beyond the robot's maximum range).
    pub range_mm: Option<f64>,
    /// When the SIP carrying it arrived.
    pub at: Time,
}

/// The latest reading of each of the 16 transducers.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SonarTable {
    /// Indexed by transducer number; `None` until a first reading.
    pub latest: [Option<SonarSample>; SONAR_COUNT],
}

impl SonarTable {
    /// Records a reading of transducer `number` (ignored when out of range: P2OS numbers go to 31).
    /// Ranges at or beyond `no_echo_mm`, or not finite, are stored as "no echo".
    pub fn record(&mut self, number: usize, range_mm: f64, no_echo_mm: f64, at: Time) {
        if let Some(slot) = self.latest.get_mut(number) {
            let range_mm = (range_mm.is_finite() && range_mm < no_echo_mm).then_some(range_mm);
            *slot = Some(SonarSample { range_mm, at });
        }
    }

    /// Forgets every reading (after a reconnect).
    pub fn clear(&mut self) {
        *self = SonarTable::default();
    }

    /// The latest reading of transducer `number`.
    pub fn get(&self, number: usize) -> Option<SonarSample> {
        self.latest.get(number).copied().flatten()
    }
}

/// A valid sonar posture estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SonarPosture {
    /// Lateral error x̃₁, metres, positive right of the centreline.
    pub x_tilde_m: f64,
    /// Heading θ₁, radians, positive toward the right wall.
    pub theta_rad: f64,
    /// The corridor width the four readings imply, metres (x_L + x_R).
    pub measured_width_m: f64,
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
    /// The readings imply a corridor of the wrong width (one side sees through a door).
    #[error("the readings imply a {measured_m:.3} m wide corridor, not {expected_m:.3} m")]
    WidthMismatch {
        /// Measured width, m.
        measured_m: f64,
        /// Configured width, m.
        expected_m: f64,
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

/// The sonar posture estimate at `now` from the latest readings, with the P2DX ring.
pub fn estimate(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
) -> Result<SonarPosture, SonarInvalid> {
    estimate_with_ring(table, now, p, &P2DX_SONAR_RING)
}

/// [`estimate`] with explicit transducer poses (the four side transducers must look sideways: heading
/// ±90°).
pub fn estimate_with_ring(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
    ring: &[SonarPose; SONAR_COUNT],
) -> Result<SonarPosture, SonarInvalid> {
    let [lf, lr, rf, rr] = [LEFT_FRONT, LEFT_REAR, RIGHT_FRONT, RIGHT_REAR].map(|i| ring[i]);
    let (w0, t0) = wall_distance(table, LEFT_FRONT, &lf, now, p)?;
    let (w15, t15) = wall_distance(table, LEFT_REAR, &lr, now, p)?;
    let (w7, t7) = wall_distance(table, RIGHT_FRONT, &rf, now, p)?;
    let (w8, t8) = wall_distance(table, RIGHT_REAR, &rr, now, p)?;
    // Forward offsets in metres; the baseline is the mean of the two pairs' (226 mm on the P2DX).
    let base_l = (lf.x_mm - lr.x_mm) / 1000.0;
    let base_r = (rf.x_mm - rr.x_mm) / 1000.0;
    let tan_th = ((w0 - w15) / base_l - (w7 - w8) / base_r) / 2.0;
    let theta = tan_th.atan();
    let limit = p.beam_half_angle_deg.to_radians();
    if theta.is_nan() || theta.abs() > limit {
        return Err(SonarInvalid::BeamLimit {
            theta_deg: theta.to_degrees(),
        });
    }
    let xbar_l = (lf.x_mm + lr.x_mm) / 2000.0;
    let xbar_r = (rf.x_mm + rr.x_mm) / 2000.0;
    let c = theta.cos();
    let x_left = c * ((w0 + w15) / 2.0 - xbar_l * tan_th);
    let x_right = c * ((w7 + w8) / 2.0 + xbar_r * tan_th);
    let measured = x_left + x_right;
    let mismatch = (measured - p.corridor_width_m).abs();
    if mismatch.is_nan() || mismatch > p.width_tolerance_m {
        return Err(SonarInvalid::WidthMismatch {
            measured_m: measured,
            expected_m: p.corridor_width_m,
        });
    }
    Ok(SonarPosture {
        x_tilde_m: (x_left - x_right) / 2.0,
        theta_rad: theta,
        measured_width_m: measured,
        at: mean_time(&[t0, t15, t7, t8]),
    })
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

/// One side's pair under the specular echo model: a transducer whose beam holds the wall's normal hears
/// the perpendicular foot first, so it reads its perpendicular distance to the wall. The front and rear
/// readings then differ by L·sin θ (L the pair's baseline, `method.md`'s θ₁ = asin(diff/L)), and the
/// robot centre's distance to the wall is the mean reading plus the transducers' lateral offset
/// projected by cos θ, minus their mean forward offset projected by sin θ.
/// Returns (θ, distance from the robot's centre to this wall, oldest reading time).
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
    // Left wall: X = r + |y| cos θ − x sin θ; right wall: d − X = r + |y| cos θ + x sin θ.
    let dist = if left {
        mean + lateral * theta.cos() - xbar * sin_th
    } else {
        mean + lateral * theta.cos() + xbar * sin_th
    };
    Ok((theta, dist, mean_time(&[tf, tr])))
}

/// The sonar posture estimate the daemon uses: both lateral pairs under the specular echo model (see
/// `one_side`), falling back to one side when the other cannot be used (an open door, a missing or
/// stale reading on that side, or two sides that imply the wrong corridor width): the lateral offset then
/// comes from the one wall and the configured corridor width. Passing a door on one side keeps the
/// estimate alive instead of stopping a sonar-only robot beside the door.
///
/// When both sides are readable but disagree on the width, the side reading the nearer wall is kept: an
/// open door or a niche only ever lengthens a range.
pub fn estimate_robust(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
) -> Result<(SonarPosture, Sides), SonarInvalid> {
    estimate_robust_with_ring(table, now, p, &P2DX_SONAR_RING)
}

/// [`estimate_robust`] with the sonar ring of another sub-model ([`crate::p2os::model`]).
pub fn estimate_robust_with_ring(
    table: &SonarTable,
    now: Time,
    p: &SonarParams,
    ring: &[SonarPose; SONAR_COUNT],
) -> Result<(SonarPosture, Sides), SonarInvalid> {
    let half = p.corridor_width_m / 2.0;
    let make = |(theta, dist, at): (f64, f64, Time), left: bool| {
        let x = if left { dist - half } else { half - dist };
        let posture = SonarPosture {
            x_tilde_m: x,
            theta_rad: theta,
            measured_width_m: f64::NAN,
            at,
        };
        (posture, if left { Sides::Left } else { Sides::Right })
    };
    match (
        one_side(table, now, p, ring, true),
        one_side(table, now, p, ring, false),
    ) {
        (Ok(l), Ok(r)) => {
            let width = l.1 + r.1;
            if (width - p.corridor_width_m).abs() <= p.width_tolerance_m {
                let posture = SonarPosture {
                    x_tilde_m: (l.1 - r.1) / 2.0,
                    theta_rad: (l.0 + r.0) / 2.0,
                    measured_width_m: width,
                    at: mean_time(&[l.2, r.2]),
                };
                Ok((posture, Sides::Both))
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
        assert!((e.measured_width_m - 2.0).abs() < 1e-12);
        // 0.1 m right of centre, straight: left walls 1.1 m, right 0.9 m.
        let t = table([964.0, 964.0, 764.0, 764.0], Time::ZERO);
        let e = estimate(&t, Time::ZERO, &SonarParams::default()).unwrap();
        assert!((e.x_tilde_m - 0.1).abs() < 1e-12);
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
}
