//! The robot's physical constants: unit conversion factors, limits, dimensions and the sonar ring (the
//! P2DX's by default; every sub-model's are in [`super::model`]), the `[robot]` config section that picks
//! a sub-model and overrides its values, and the one conversion between the paper's angular velocity and
//! P2OS's RVEL.

/// Unit conversion factors and limits of the robot (ARIA's p2dx parameter file by default), as resolved
/// for one connection: the sub-model's values with the config's overrides.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotParams {
    /// Radians per heading unit (> 0); 4096 units make a turn. Default 0.001534.
    pub angle_conv_factor: f64,
    /// Millimetres per odometry position unit (> 0). Default 0.84 (p2de: 0.969).
    pub dist_conv_factor: f64,
    /// Millimetres per second per wheel-velocity unit (> 0). Default 1.0.
    pub vel_conv_factor: f64,
    /// Millimetres per sonar range unit (> 0). Default 0.268 (1.0 on newer sonar boards).
    pub range_conv_factor: f64,
    /// Angular velocity factor (> 0): ω (rad/s, counter-clockwise) = (vR − vL)/2 × this, wheel speeds
    /// in mm/s. Default 0.0056.
    pub diff_conv_factor: f64,
    /// Millimetres per second per VEL2 unit (> 0). Default 20.
    pub vel2_divisor: f64,
    /// Largest translational velocity the link will command, mm/s (> 0, ≤ 32767). Default 2200.
    pub max_velocity_mm_s: f64,
    /// Largest rotational velocity the link will command, deg/s (> 0, ≤ 32767). Default 500.
    pub max_rot_velocity_deg_s: f64,
    /// Robot radius, mm (> 0). Default 250.
    pub robot_radius_mm: f64,
    /// Robot width, mm (> 0). Default 425.
    pub robot_width_mm: f64,
    /// Robot length, mm (> 0). Default 511.
    pub robot_length_mm: f64,
    /// Sonar readings at or beyond this range are "no echo", mm (> 0). Default 5000.
    pub sonar_max_range_mm: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        RobotParams {
            angle_conv_factor: 0.001534,
            dist_conv_factor: 0.84,
            vel_conv_factor: 1.0,
            range_conv_factor: 0.268,
            diff_conv_factor: 0.0056,
            vel2_divisor: 20.0,
            max_velocity_mm_s: 2200.0,
            max_rot_velocity_deg_s: 500.0,
            robot_radius_mm: 250.0,
            robot_width_mm: 425.0,
            robot_length_mm: 511.0,
            sonar_max_range_mm: 5000.0,
        }
    }
}

impl RobotParams {
    /// The p2de variant (as simulated by AMRISim/MobileSim): DistConvFactor 0.969, otherwise as P2DX.
    pub fn p2de() -> RobotParams {
        RobotParams {
            dist_conv_factor: 0.969,
            ..RobotParams::default()
        }
    }

    /// Pushes a violation for every bad range, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut crate::check::Checker) {
        for (name, v) in [
            ("angle_conv_factor", self.angle_conv_factor),
            ("dist_conv_factor", self.dist_conv_factor),
            ("vel_conv_factor", self.vel_conv_factor),
            ("range_conv_factor", self.range_conv_factor),
            ("diff_conv_factor", self.diff_conv_factor),
            ("vel2_divisor", self.vel2_divisor),
            ("robot_radius_mm", self.robot_radius_mm),
            ("robot_width_mm", self.robot_width_mm),
            ("robot_length_mm", self.robot_length_mm),
            ("sonar_max_range_mm", self.sonar_max_range_mm),
        ] {
            c.positive(&format!("{prefix}.{name}"), v);
        }
        for (name, v) in [
            ("max_velocity_mm_s", self.max_velocity_mm_s),
            ("max_rot_velocity_deg_s", self.max_rot_velocity_deg_s),
        ] {
            let key = format!("{prefix}.{name}");
            c.check(
                v.is_finite() && v > 0.0 && v <= 32767.0,
                &key,
                v,
                "must be within (0, 32767]",
            );
        }
    }
}

/// The `[robot]` choice `model = "auto"`: the sub-model the robot names in its SYNC2 reply.
pub const AUTO_MODEL: &str = "auto";

macro_rules! robot_config {
    ($($(#[$doc:meta])* $field:ident),* $(,)?) => {
        /// The `[robot]` config section: which sub-model the robot is, and any value that overrides the
        /// model's. Unset values come from the model (ARIA's parameter file for it, [`super::model`]); a
        /// value set here always wins.
        #[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct RobotConfig {
            /// `"auto"` (default): the sub-model named by the robot's SYNC2 subclass (AMRISim's `p2de`,
            /// a P2OS robot's `P2DX`, ...); or one of the known model names, to force it.
            pub model: String,
            $(
                $(#[$doc])*
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $field: Option<f64>,
            )*
        }

        impl Default for RobotConfig {
            fn default() -> Self {
                RobotConfig {
                    model: AUTO_MODEL.to_string(),
                    $($field: None,)*
                }
            }
        }

        impl RobotConfig {
            /// `base` with every value this section sets, and the names of those values.
            pub fn apply(&self, base: &RobotParams) -> (RobotParams, Vec<&'static str>) {
                let mut p = base.clone();
                let mut set = Vec::new();
                $(
                    if let Some(v) = self.$field {
                        p.$field = v;
                        set.push(stringify!($field));
                    }
                )*
                (p, set)
            }
        }
    };
}

robot_config! {
    /// Radians per heading unit; unset: the model's (0.001534 on every Pioneer, 4096 units a turn).
    angle_conv_factor,
    /// Millimetres per odometry position unit; unset: the model's (p2dx 0.84, p2de 0.969, p3dx 0.485).
    dist_conv_factor,
    /// Millimetres per second per wheel-velocity unit; unset: the model's (1.0).
    vel_conv_factor,
    /// Millimetres per sonar range unit; unset: the model's (0.268 on the classic sonar board, 1.0 on
    /// later ones).
    range_conv_factor,
    /// ω (rad/s) = (vR − vL)/2 × this; unset: the model's (0.0056 on the DX models).
    diff_conv_factor,
    /// Millimetres per second per VEL2 unit; unset: the model's (20).
    vel2_divisor,
    /// Largest translational velocity the link will command, mm/s (≤ 32767); unset: the model's.
    max_velocity_mm_s,
    /// Largest rotational velocity the link will command, deg/s (≤ 32767); unset: the model's.
    max_rot_velocity_deg_s,
    /// Robot radius, mm; unset: the model's.
    robot_radius_mm,
    /// Robot width, mm; unset: the model's.
    robot_width_mm,
    /// Robot length, mm; unset: the model's.
    robot_length_mm,
    /// Sonar readings at or beyond this range are "no echo", mm; unset: 5000.
    sonar_max_range_mm,
}

/// The robot as resolved for one connection: its model and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedRobot {
    /// The sub-model.
    pub model: &'static super::model::RobotModel,
    /// Its values, with the config's overrides.
    pub params: RobotParams,
    /// The names of the values the config set.
    pub overridden: Vec<&'static str>,
}

impl RobotConfig {
    /// The model the config forces, or `None` for `auto` (or a name that [`RobotConfig::check`]
    /// rejects).
    pub fn fixed_model(&self) -> Option<&'static super::model::RobotModel> {
        if self.model.eq_ignore_ascii_case(AUTO_MODEL) {
            None
        } else {
            super::model::find(&self.model)
        }
    }

    /// The robot for a SYNC2 `subclass`: the forced model, or the one the subclass names. `None` when
    /// the model is `auto` and the subclass is unknown.
    pub fn resolve(&self, subclass: &str) -> Option<ResolvedRobot> {
        let model = match self.fixed_model() {
            Some(m) => m,
            None => super::model::find(subclass)?,
        };
        let (params, overridden) = self.apply(&model.params);
        Some(ResolvedRobot {
            model,
            params,
            overridden,
        })
    }

    /// The parameters before any robot has answered: the forced model's, or the P2DX's.
    pub fn provisional(&self) -> RobotParams {
        let model = self.fixed_model().unwrap_or_else(super::model::p2dx);
        self.apply(&model.params).0
    }

    /// Pushes a violation for an unknown model or any bad value, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut crate::check::Checker) {
        c.check(
            self.model.eq_ignore_ascii_case(AUTO_MODEL)
                || super::model::find(&self.model).is_some(),
            &format!("{prefix}.model"),
            &self.model,
            &format!("must be \"auto\" or one of {}", super::model::known_names()),
        );
        self.provisional().check(prefix, c);
    }
}

/// The paper's angular velocity ω (rad/s, positive clockwise seen from above) as a P2OS RVEL value
/// (deg/s, positive counter-clockwise): `RVEL = −ω·180/π`. The only place this conversion is made.
pub fn rvel_deg_s_from_paper_omega(omega_rad_s: f64) -> f64 {
    -omega_rad_s.to_degrees()
}

/// The inverse of [`rvel_deg_s_from_paper_omega`]: a counter-clockwise rate in deg/s as the paper's ω
/// (rad/s, positive clockwise).
pub fn paper_omega_from_rvel_deg_s(rvel_deg_s: f64) -> f64 {
    -rvel_deg_s.to_radians()
}

/// The paper's ω (rad/s, clockwise positive) from a counter-clockwise rate in rad/s (odometry's sense).
pub fn paper_omega_from_ccw_rad_s(ccw_rad_s: f64) -> f64 {
    -ccw_rad_s
}

/// The inverse of [`paper_omega_from_ccw_rad_s`]: the paper's ω as a counter-clockwise rate, rad/s.
pub fn ccw_rad_s_from_paper_omega(omega_paper_rad_s: f64) -> f64 {
    -omega_paper_rad_s
}

/// Where a sonar transducer sits on the robot: x forward, y left (mm), heading counter-clockwise from
/// the forward axis (deg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SonarPose {
    /// Forward offset from the robot centre, mm.
    pub x_mm: f64,
    /// Leftward offset from the robot centre, mm.
    pub y_mm: f64,
    /// Beam axis, degrees counter-clockwise from forward.
    pub heading_deg: f64,
}

/// A transducer's pose, for the rings' tables (here and in `model.rs`).
pub(super) const fn sp(x_mm: f64, y_mm: f64, heading_deg: f64) -> SonarPose {
    SonarPose {
        x_mm,
        y_mm,
        heading_deg,
    }
}

/// Number of sonar transducers on a Pioneer 2-DX.
pub const SONAR_COUNT: usize = 16;

/// The Pioneer 2-DX sonar ring (ARIA's values), indexed by sonar number.
pub const P2DX_SONAR_RING: [SonarPose; SONAR_COUNT] = [
    sp(69.0, 136.0, 90.0),
    sp(114.0, 119.0, 50.0),
    sp(148.0, 78.0, 30.0),
    sp(166.0, 27.0, 10.0),
    sp(166.0, -27.0, -10.0),
    sp(148.0, -78.0, -30.0),
    sp(114.0, -119.0, -50.0),
    sp(69.0, -136.0, -90.0),
    sp(-157.0, -136.0, -90.0),
    sp(-203.0, -119.0, -130.0),
    sp(-237.0, -78.0, -150.0),
    sp(-255.0, -27.0, -170.0),
    sp(-255.0, 27.0, 170.0),
    sp(-237.0, 78.0, 150.0),
    sp(-203.0, 119.0, 130.0),
    sp(-157.0, 136.0, 90.0),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_omega_to_rvel_sign_and_scale() {
        // Paper ω = +0.5 rad/s is clockwise: P2OS needs a negative (clockwise) RVEL of 28.6479 deg/s.
        assert!((rvel_deg_s_from_paper_omega(0.5) - (-28.647_889_756_541_16)).abs() < 1e-9);
        assert!((rvel_deg_s_from_paper_omega(-std::f64::consts::PI) - 180.0).abs() < 1e-9);
        assert_eq!(rvel_deg_s_from_paper_omega(0.0), 0.0);
        for w in [-1.3, -0.01, 0.2, 2.0] {
            assert!(
                (paper_omega_from_rvel_deg_s(rvel_deg_s_from_paper_omega(w)) - w).abs() < 1e-12
            );
            assert_eq!(paper_omega_from_ccw_rad_s(ccw_rad_s_from_paper_omega(w)), w);
        }
        // Counter-clockwise (P2OS) is the opposite of the paper's clockwise-positive ω.
        assert_eq!(ccw_rad_s_from_paper_omega(0.3), -0.3);
    }

    #[test]
    fn params_check_names_keys() {
        let mut c = crate::check::Checker::default();
        RobotParams::default().check("robot", &mut c);
        assert!(c.violations.is_empty());
        let bad = RobotParams {
            range_conv_factor: 0.0,
            max_velocity_mm_s: 40000.0,
            ..RobotParams::default()
        };
        bad.check("robot", &mut c);
        let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(keys, ["robot.range_conv_factor", "robot.max_velocity_mm_s"]);
    }

    #[test]
    fn the_robot_names_its_model_and_a_key_set_in_the_config_wins() {
        // auto: the subclass picks the model (case as the robot sends it).
        let auto = RobotConfig::default();
        let r = auto.resolve("p2de").unwrap();
        assert_eq!(r.model.name, "p2de");
        assert_eq!(r.params.dist_conv_factor, 0.969);
        assert!(r.overridden.is_empty());
        assert_eq!(auto.resolve("P2DX").unwrap().params.dist_conv_factor, 0.84);
        assert!(auto.resolve("p9zz").is_none());
        // A key set in [robot] wins over the model's value; the others stay the model's.
        let set = RobotConfig {
            range_conv_factor: Some(1.0),
            ..RobotConfig::default()
        };
        let r = set.resolve("p2de").unwrap();
        assert_eq!(
            (r.params.range_conv_factor, r.params.dist_conv_factor),
            (1.0, 0.969)
        );
        assert_eq!(r.overridden, ["range_conv_factor"]);
        // A forced model wins over what the robot says, and over an unknown subclass.
        let forced = RobotConfig {
            model: "p3dx".to_string(),
            ..RobotConfig::default()
        };
        assert_eq!(
            forced.resolve("p2de").unwrap().params.dist_conv_factor,
            0.485
        );
        assert_eq!(forced.resolve("p9zz").unwrap().model.name, "p3dx");
        // Before any robot answers: the forced model's values, else the P2DX's.
        assert_eq!(forced.provisional().dist_conv_factor, 0.485);
        assert_eq!(auto.provisional(), RobotParams::default());
    }

    #[test]
    fn robot_config_check_names_the_bad_model_and_values() {
        let mut c = crate::check::Checker::default();
        RobotConfig::default().check("robot", &mut c);
        assert!(c.violations.is_empty());
        let bad = RobotConfig {
            model: "p2dz".to_string(),
            dist_conv_factor: Some(-1.0),
            ..RobotConfig::default()
        };
        bad.check("robot", &mut c);
        let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(keys, ["robot.model", "robot.dist_conv_factor"]);
        assert!(
            c.violations[0].rule.contains("p2dx, p2de"),
            "{:?}",
            c.violations[0]
        );
    }

    #[test]
    fn ring_pairs_have_the_226_mm_baseline() {
        let r = &P2DX_SONAR_RING;
        assert_eq!(r[0].x_mm - r[15].x_mm, 226.0);
        assert_eq!(r[7].x_mm - r[8].x_mm, 226.0);
        assert_eq!(r[0].y_mm, 136.0);
        assert_eq!(r[8].y_mm, -136.0);
    }
}
