//! The motion command as it goes on the wire: the paper's (v, ω) as VEL and RVEL, saturated.

use crate::p2os::robot::{RobotParams, rvel_deg_s_from_paper_omega};

/// The translational and rotational command as sent: VEL (mm/s) and RVEL (deg/s, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotionCommand {
    /// VEL, mm/s, + forward.
    pub vel_mm_s: i16,
    /// RVEL, deg/s, + counter-clockwise.
    pub rvel_deg_s: i16,
    /// Whether either value was clipped to its limit.
    pub saturated: bool,
    /// Whether an input was not finite (and taken as zero).
    pub nonfinite: bool,
}

impl MotionCommand {
    /// Converts the paper's command (v in m/s forward, ω in rad/s clockwise-positive) to VEL/RVEL,
    /// rounded to whole units and saturated to the robot's limits.
    pub fn from_paper(v_m_s: f64, omega_paper_rad_s: f64, robot: &RobotParams) -> MotionCommand {
        let nonfinite = !(v_m_s.is_finite() && omega_paper_rad_s.is_finite());
        let conv = |x: f64, limit: f64| -> (i16, bool) {
            if !x.is_finite() {
                return (0, false);
            }
            let lim = limit.clamp(0.0, 32767.0).floor();
            let r = x.round();
            if r.abs() > lim {
                ((lim * r.signum()) as i16, true)
            } else {
                (r as i16, false)
            }
        };
        let (vel, sv) = conv(v_m_s * 1000.0, robot.max_velocity_mm_s);
        let (rvel, sr) = conv(
            rvel_deg_s_from_paper_omega(omega_paper_rad_s),
            robot.max_rot_velocity_deg_s,
        );
        MotionCommand {
            vel_mm_s: vel,
            rvel_deg_s: rvel,
            saturated: sv || sr,
            nonfinite,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_command_to_vel_rvel() {
        let r = RobotParams::default();
        // ω = +0.5 rad/s (clockwise, the paper) is RVEL −28.65 → −29 deg/s.
        let m = MotionCommand::from_paper(0.2, 0.5, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.saturated), (200, -29, false));
        let m = MotionCommand::from_paper(-0.1234, -0.1, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s), (-123, 6));
        // Saturation at the configured limits.
        let m = MotionCommand::from_paper(5.0, -20.0, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.saturated), (2200, 500, true));
        let tight = RobotParams {
            max_velocity_mm_s: 300.0,
            max_rot_velocity_deg_s: 20.5,
            ..RobotParams::default()
        };
        let m = MotionCommand::from_paper(-0.4, 1.0, &tight);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.saturated), (-300, -20, true));
        let m = MotionCommand::from_paper(f64::NAN, f64::INFINITY, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.nonfinite), (0, 0, true));
    }
}
