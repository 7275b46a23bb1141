//! Odometry from successive SIPs: positions unwrapped across the 15-bit wrap, the heading unwrapped,
//! wheel speeds to v and ω, and the sonar range in millimetres, all through [`RobotParams`].

use super::{Sip, SonarReading};
use crate::p2os::robot::RobotParams;

/// Units per turn of the heading.
pub const HEADING_UNITS: i32 = 4096;
/// Mask of the 15 valid position bits.
pub const POS_MASK: u16 = 0x7FFF;
/// Jumps larger than this (in position units) are wraps.
pub const POS_JUMP: i32 = 0x1000;

/// The robot's state from one SIP, in SI-style units (mm, rad, s) in the odometry frame: +x forward
/// at the start, +y left, θ counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    /// Unwrapped odometry x, mm.
    pub x_mm: f64,
    /// Unwrapped odometry y, mm.
    pub y_mm: f64,
    /// Heading, rad, counter-clockwise: the heading units wrapped to (−2048, 2048] × AngleConvFactor.
    pub th_rad: f64,
    /// Continuous (unwrapped) heading, rad, counter-clockwise.
    pub th_unwrapped_rad: f64,
    /// Left wheel, mm/s.
    pub left_mm_s: f64,
    /// Right wheel, mm/s.
    pub right_mm_s: f64,
    /// Translational velocity (mean of the wheels), mm/s.
    pub v_mm_s: f64,
    /// Angular velocity from the wheels, rad/s, counter-clockwise.
    pub omega_ccw_rad_s: f64,
    /// The same in the paper's convention (rad/s, positive clockwise).
    pub omega_paper_rad_s: f64,
    /// Rotational velocity from the trailing field, deg/s counter-clockwise, when present.
    pub rot_vel_deg_s: Option<f64>,
    /// Battery, volts (from the 16-bit trailing field when present).
    pub battery_v: f64,
    /// Motors enabled.
    pub motors_enabled: bool,
    /// Sonar-array enable bits (FLAGS bits 1–4).
    pub sonar_arrays: u8,
    /// Left-wheel stall.
    pub left_stall: bool,
    /// Right-wheel stall.
    pub right_stall: bool,
}

/// Unwraps the 15-bit positions and 4096-unit heading of successive SIPs (ARIA's jump correction) and
/// converts to physical units.
#[derive(Debug, Clone, Default)]
pub struct Odometry {
    last: Option<(u16, u16, i32)>,
    x_units: i64,
    y_units: i64,
    th_units: i64,
}

/// Sign-extends a 15-bit position to a signed value (the first SIP's origin).
fn sign15(v: u16) -> i64 {
    let v = i64::from(v & POS_MASK);
    if v >= 0x4000 { v - 0x8000 } else { v }
}

/// The change from `last` to `now` of a 15-bit counter, corrected for a wrap.
fn pos_delta(last: u16, now: u16) -> i64 {
    let mut d = i32::from(now & POS_MASK) - i32::from(last & POS_MASK);
    if d > POS_JUMP {
        d -= 0x8000;
    } else if d < -POS_JUMP {
        d += 0x8000;
    }
    i64::from(d)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

impl Odometry {
    /// A tracker with no SIP seen yet.
    pub fn new() -> Odometry {
        Odometry::default()
    }

    /// Forgets the history (after a reconnect): the next SIP starts afresh.
    pub fn reset(&mut self) {
        *self = Odometry::default();
    }

    /// Folds in one SIP and returns the converted state.
    pub fn update(&mut self, sip: &Sip, p: &RobotParams) -> RobotState {
        let th = i32::from(sip.th_raw).rem_euclid(HEADING_UNITS);
        match self.last {
            None => {
                self.x_units = sign15(sip.x_raw);
                self.y_units = sign15(sip.y_raw);
                self.th_units = i64::from(th);
            }
            Some((lx, ly, lth)) => {
                self.x_units += pos_delta(lx, sip.x_raw);
                self.y_units += pos_delta(ly, sip.y_raw);
                let mut d = th - lth;
                if d > HEADING_UNITS / 2 {
                    d -= HEADING_UNITS;
                } else if d < -HEADING_UNITS / 2 {
                    d += HEADING_UNITS;
                }
                self.th_units += i64::from(d);
            }
        }
        self.last = Some((sip.x_raw, sip.y_raw, th));
        let left = f64::from(sip.left_vel_raw) * p.vel_conv_factor;
        let right = f64::from(sip.right_vel_raw) * p.vel_conv_factor;
        let omega = (right - left) / 2.0 * p.diff_conv_factor;
        RobotState {
            x_mm: self.x_units as f64 * p.dist_conv_factor,
            y_mm: self.y_units as f64 * p.dist_conv_factor,
            th_rad: f64::from(if th > HEADING_UNITS / 2 {
                th - HEADING_UNITS
            } else {
                th
            }) * p.angle_conv_factor,
            th_unwrapped_rad: self.th_units as f64 * p.angle_conv_factor,
            left_mm_s: left,
            right_mm_s: right,
            v_mm_s: (left + right) / 2.0,
            omega_ccw_rad_s: omega,
            omega_paper_rad_s: crate::p2os::robot::paper_omega_from_ccw_rad_s(omega),
            rot_vel_deg_s: sip.trailing.rot_vel_raw.map(|r| f64::from(r) / 10.0),
            battery_v: match sip.trailing.battery_decivolts {
                Some(dv) => f64::from(dv) / 10.0,
                None => f64::from(sip.battery_dv) / 10.0,
            },
            motors_enabled: sip.motors_enabled(),
            sonar_arrays: sip.sonar_arrays_enabled(),
            left_stall: sip.left_stall(),
            right_stall: sip.right_stall(),
        }
    }
}

/// A sonar range in millimetres from a raw reading.
pub fn sonar_range_mm(r: &SonarReading, p: &RobotParams) -> f64 {
    f64::from(r.range_raw) * p.range_conv_factor
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sip_at(x: u16, y: u16, th: i16) -> Sip {
        Sip {
            x_raw: x,
            y_raw: y,
            th_raw: th,
            ..Sip::default()
        }
    }

    #[test]
    fn position_wraps_forward_and_backward() {
        let p = RobotParams {
            dist_conv_factor: 1.0,
            ..RobotParams::default()
        };
        let mut o = Odometry::new();
        assert_eq!(o.update(&sip_at(0x7FF0, 10, 0), &p).x_mm, -16.0); // sign-extended origin
        // 0x7FF0 → 0x0010 is +0x20 across the wrap.
        assert_eq!(o.update(&sip_at(0x0010, 10, 0), &p).x_mm, 16.0);
        // The high bit is ignored (AMRISim sends signed 16-bit values).
        assert_eq!(o.update(&sip_at(0x8010 | 0x0005, 10, 0), &p).x_mm, 21.0);
        // Backward across zero: 0x0015 → 0x7FFB is −0x1A.
        assert_eq!(o.update(&sip_at(0x7FFB, 10, 0), &p).x_mm, -5.0);
        assert_eq!(o.update(&sip_at(0x7FFB, 10, 0), &p).y_mm, 10.0);
    }

    #[test]
    fn heading_modulo_4096_and_unwrapped() {
        let p = RobotParams::default();
        let mut o = Odometry::new();
        let s = o.update(&sip_at(0, 0, 4090), &p);
        assert!((s.th_rad - (-6.0 * 0.001534)).abs() < 1e-12);
        let s = o.update(&sip_at(0, 0, 4), &p); // +10 units across the wrap
        assert!((s.th_rad - 4.0 * 0.001534).abs() < 1e-12);
        assert!((s.th_unwrapped_rad - 4100.0 * 0.001534).abs() < 1e-9);
        let s = o.update(&sip_at(0, 0, -2044), &p); // same as 2052
        assert!((s.th_unwrapped_rad - (4096.0 + 2052.0) * 0.001534).abs() < 1e-9);
    }

    #[test]
    fn wheel_speeds_to_v_and_omega() {
        let p = RobotParams::default();
        let s = Sip {
            left_vel_raw: 100,
            right_vel_raw: 120,
            ..Sip::default()
        };
        let st = Odometry::new().update(&s, &p);
        assert_eq!(st.v_mm_s, 110.0);
        // (120 − 100)/2 × 0.0056 = 0.056 rad/s counter-clockwise; the paper's ω is −0.056.
        assert!((st.omega_ccw_rad_s - 0.056).abs() < 1e-12);
        assert!((st.omega_paper_rad_s + 0.056).abs() < 1e-12);
    }
}
