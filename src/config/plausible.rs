//! Plausibility ranges of the physical keys: each key's value must lie in a range argued from the
//! robot (a Pioneer 2-DX: top speed about 1.5 m/s, top rotation about 300 °/s, a 0.24 m high body),
//! its camera (a webcam: a lens of a few millimetres, pixels of a few micrometres) and the corridors it
//! drives. A value outside is not a tuning choice but a wrong unit or a typo (a 7 m focal length, a
//! rotation limit that clamps every command to 0), so it is an error naming the key, the range and the
//! reason. The sections' own checks (`> 0`, relations between keys) still run; a key they already
//! reject is not reported twice.

use super::{Checker, Config};

/// One plausibility rule: the key, its range (inclusive), the unit and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// The dotted key.
    pub key: &'static str,
    /// The smallest plausible value.
    pub lo: f64,
    /// The largest plausible value.
    pub hi: f64,
    /// The unit, as written after the range.
    pub unit: &'static str,
    /// The physical argument for the range.
    pub why: &'static str,
}

/// The gains of the inverse-dynamics loops (`k_pω`, 1/s², and `k_dω`, 1/s): √k_pω is the loop's
/// natural frequency.
const K_P_WHY: &str = "the inverse-dynamics loop's natural frequency √k_p from 0.3 rad/s (too slow to \
                       turn within a corridor) to 31.6 rad/s (3 × the P2DX's own 10.2 rad/s); the \
                       paper's 10 and 20";
const K_D_WHY: &str = "the inverse-dynamics loop's damping: from 0.01 to 100 1/s, damping ratios \
                       k_d/(2√k_p) from nearly none to heavily overdamped; the paper's 6 and 1";

/// The fusion floors of the lateral offset's variance (σ², m²).
const FLOOR_X_WHY: &str = "a sensor's least lateral variance: σ from 0.1 mm (finer than either \
                           sensor resolves) to 0.5 m (a quarter of a 2 m corridor, a useless \
                           sensor)";
/// The fusion floors of the heading's variance (σ², rad²).
const FLOOR_THETA_WHY: &str = "a sensor's least heading variance: σ from 0.1 mrad (finer than \
                               either sensor resolves) to 0.5 rad (29°, a useless sensor)";
/// Stage 2's floors of a controller's lateral-correction variance.
const COMMAND_FLOOR_WHY: &str = "a controller's least lateral-correction variance: σ from 1 µm to \
                                 1 m of correction per m/s (default 1e-6: 1 mm)";

/// Every plausibility rule, with its key's value in `cfg`.
pub fn ranges(cfg: &Config) -> Vec<(Range, f64)> {
    let cam = &cfg.vision.camera;
    let ctl = &cfg.controllers;
    let r = |key, lo, hi, unit, why, v: f64| {
        (
            Range {
                key,
                lo,
                hi,
                unit,
                why,
            },
            v,
        )
    };
    let density_why =
        "an image sensor's pixel pitch is 0.5–50 µm (the paper's camera: 6 µm, 166000 px/m)";
    vec![
        r(
            "vision.camera.lambda_m",
            0.001,
            0.05,
            "m",
            "a robot camera's lens has a millimetre-scale focal length (webcams 2–8 mm; the paper's 5.4 mm)",
            cam.lambda_m,
        ),
        r(
            "vision.camera.alpha_x_px_per_m",
            2.0e4,
            2.0e6,
            "px/m",
            density_why,
            cam.alpha_x_px_per_m,
        ),
        r(
            "vision.camera.alpha_y_px_per_m",
            2.0e4,
            2.0e6,
            "px/m",
            density_why,
            cam.alpha_y_px_per_m,
        ),
        r(
            "vision.camera.mount_height_m",
            0.05,
            2.0,
            "m",
            "the camera rides on the robot (the P2DX's body is 0.24 m high; the paper's 0.31 m), below a corridor's ceiling",
            cam.mount_height_m,
        ),
        r(
            "controllers.max_omega",
            10f64.to_radians(),
            300f64.to_radians(),
            "rad/s",
            "at least 10 °/s (RVEL has 1 °/s steps and the blind recovery turns at 10 °/s: a smaller limit clamps nearly every command to 0), at most the P2DX's ~300 °/s",
            ctl.max_omega,
        ),
        r(
            "controllers.dynamics.k",
            0.05,
            5.0,
            "",
            "the static gain of the robot's velocity loop (the paper's 0.45, a P2DX-like loop's 1); outside, the drive is broken or the units are wrong",
            ctl.dynamics.k,
        ),
        r(
            "controllers.dynamics.a",
            1.0,
            2500.0,
            "1/s²",
            "the rotational stiffness ω_n² with ω_n from 1 to 50 rad/s (the paper's 104.6: 10.2 rad/s)",
            ctl.dynamics.a,
        ),
        r(
            "controllers.dynamics.b",
            0.0,
            200.0,
            "1/s",
            "the rotational damping 2ζω_n, ζ ≤ 2 at ω_n ≤ 50 rad/s (the paper's 9.21)",
            ctl.dynamics.b,
        ),
        r(
            "controllers.posture.k_p",
            0.1,
            1000.0,
            "1/s²",
            K_P_WHY,
            ctl.posture.k_p,
        ),
        r(
            "controllers.posture.k_d",
            0.01,
            100.0,
            "1/s",
            K_D_WHY,
            ctl.posture.k_d,
        ),
        r(
            "controllers.posture.k_s1",
            0.01,
            300f64.to_radians(),
            "rad/s",
            "the heading term's saturation, a rotation rate: up to the P2DX's ~300 °/s (the paper's 0.24)",
            ctl.posture.k_s1,
        ),
        r(
            "controllers.posture.a1",
            0.01,
            std::f64::consts::FRAC_PI_2,
            "rad",
            "the heading at which the heading term softens, within ±90° (the paper's 0.2)",
            ctl.posture.a1,
        ),
        r(
            "controllers.posture.k_s2",
            0.01,
            10.0,
            "rad/m",
            "the lateral term's saturation per unit speed: at 1 m/s up to 10 rad/s (the paper's 0.48)",
            ctl.posture.k_s2,
        ),
        r(
            "controllers.posture.a2",
            0.005,
            5.0,
            "m",
            "the lateral offset at which the lateral term softens, within half of a 10 m corridor (the paper's 0.1)",
            ctl.posture.a2,
        ),
        r(
            "controllers.flow.k_p",
            0.1,
            1000.0,
            "1/s²",
            K_P_WHY,
            ctl.flow.k_p,
        ),
        r(
            "controllers.flow.k_d",
            0.01,
            100.0,
            "1/s",
            K_D_WHY,
            ctl.flow.k_d,
        ),
        r(
            "controllers.flow.damping_ratio",
            0.1,
            10.0,
            "",
            "the centring loop's damping ratio, from lightly damped to heavily overdamped (default 1)",
            ctl.flow.damping_ratio,
        ),
        r(
            "controllers.flow.nominal_half_width",
            0.25,
            5.0,
            "m",
            "half a corridor's width (sonar.corridor_width_m: 0.5–10 m)",
            ctl.flow.nominal_half_width,
        ),
        r(
            "controllers.rate.measurement_std",
            1e-4,
            1.0,
            "rad/s",
            "the noise of one odometric rotation rate: from below the P2DX's 2.8 mrad/s wheel-speed step to 57 °/s",
            ctl.rate.measurement_std,
        ),
        r(
            "controllers.rate.max_age",
            0.05,
            5.0,
            "s",
            "from half a SIP period (SIPs every 100 ms) to 50 missed SIPs",
            ctl.rate.max_age,
        ),
        r(
            "fusion.process_noise_x",
            1e-8,
            1.0,
            "m²/s",
            "unmodelled lateral motion from 0.05 mm (below the odometry's resolution) to 0.45 m (a quarter of a 2 m corridor) per 200 ms tick (default 1e-4: 4.5 mm)",
            cfg.fusion.process_noise_x,
        ),
        r(
            "fusion.process_noise_theta",
            1e-8,
            1.0,
            "rad²/s",
            "unmodelled heading change from 0.003° to 26° per 200 ms tick (default 1e-4: 0.26°)",
            cfg.fusion.process_noise_theta,
        ),
        r(
            "fusion.sonar_floor_x",
            1e-8,
            0.25,
            "m²",
            FLOOR_X_WHY,
            cfg.fusion.sonar_floor_x,
        ),
        r(
            "fusion.sonar_floor_theta",
            1e-8,
            0.25,
            "rad²",
            FLOOR_THETA_WHY,
            cfg.fusion.sonar_floor_theta,
        ),
        r(
            "fusion.vision_floor_x",
            1e-8,
            0.25,
            "m²",
            FLOOR_X_WHY,
            cfg.fusion.vision_floor_x,
        ),
        r(
            "fusion.vision_floor_theta",
            1e-8,
            0.25,
            "rad²",
            FLOOR_THETA_WHY,
            cfg.fusion.vision_floor_theta,
        ),
        r(
            "fusion.initial_std_x",
            0.01,
            5.0,
            "m",
            "the lateral offset at the start is known to between 1 cm and half a 10 m corridor (default 1 m: half a 2 m one)",
            cfg.fusion.initial_std_x,
        ),
        r(
            "fusion.initial_std_theta",
            0.01,
            std::f64::consts::FRAC_PI_2,
            "rad",
            "the heading at the start is known to between 0.6° and ±90° (default 0.5)",
            cfg.fusion.initial_std_theta,
        ),
        r(
            "controllers.command.omega_floor",
            1e-12,
            1.0,
            "(rad/s)²",
            "a controller's least command variance: σ from 1 µrad/s to 1 rad/s (57 °/s, beyond which no command would be trusted; default 1e-6)",
            ctl.command.omega_floor,
        ),
        r(
            "controllers.command.flow_floor",
            1e-12,
            1.0,
            "(m·m/s)²",
            COMMAND_FLOOR_WHY,
            ctl.command.flow_floor,
        ),
        r(
            "controllers.command.posture_floor",
            1e-12,
            1.0,
            "(m·m/s)²",
            COMMAND_FLOOR_WHY,
            ctl.command.posture_floor,
        ),
        r(
            "world.corridor.width_m",
            0.5,
            10.0,
            "m",
            "a corridor the P2DX (0.38 m wide) fits in, at most twice the sonar's 5 m reach (as sonar.corridor_width_m)",
            cfg.world.corridor.width_m,
        ),
        r(
            "world.corridor.length_m",
            2.0,
            1000.0,
            "m",
            "from a few robot lengths to a kilometre of corridor (83 minutes at 0.2 m/s)",
            cfg.world.corridor.length_m,
        ),
        r(
            "world.sonar.noise_mm",
            0.0,
            500.0,
            "mm",
            "a Polaroid transducer's range noise is millimetres to centimetres; 0.5 m would hide a 2 m corridor's walls",
            cfg.world.sonar.noise_mm,
        ),
        r(
            "world.sonar.room_depth_m",
            0.2,
            50.0,
            "m",
            "the room behind an open door, from a cupboard to a hall (beyond the sonar's 5 m it reads as open either way)",
            cfg.world.sonar.room_depth_m,
        ),
        r(
            "robot.max_velocity_mm_s",
            50.0,
            3000.0,
            "mm/s",
            "the Pioneer models' top speeds are 0.7–2.2 m/s (ARIA's parameter files; the P2DX about 1.5 m/s)",
            cfg.robot.provisional().max_velocity_mm_s,
        ),
        r(
            "robot.max_rot_velocity_deg_s",
            10.0,
            600.0,
            "deg/s",
            "the Pioneer models' top rotation rates are 300–500 °/s (ARIA's parameter files)",
            cfg.robot.provisional().max_rot_velocity_deg_s,
        ),
        r(
            "robot.sonar_max_range_mm",
            500.0,
            10000.0,
            "mm",
            "a Polaroid sonar ranges to about 5 m",
            cfg.robot.provisional().sonar_max_range_mm,
        ),
        r(
            "robot.robot_width_mm",
            100.0,
            1500.0,
            "mm",
            "the Pioneer models are 0.38–0.5 m wide",
            cfg.robot.provisional().robot_width_mm,
        ),
    ]
}

/// The rule text for `r`: the range, its unit and the reason.
pub fn rule(r: &Range) -> String {
    let unit = if r.unit.is_empty() {
        String::new()
    } else {
        format!(" {}", r.unit)
    };
    format!("must be within [{}, {}]{unit}: {}", r.lo, r.hi, r.why)
}

/// Pushes a violation for every physical key outside its plausible range, unless `c` already holds
/// one for that key.
pub fn check(cfg: &Config, c: &mut Checker) {
    for (r, v) in ranges(cfg) {
        if c.violations.iter().any(|x| x.key == r.key) {
            continue;
        }
        c.check(
            v.is_finite() && (r.lo..=r.hi).contains(&v),
            r.key,
            v,
            &rule(&r),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_plausible_and_every_range_is_ordered() {
        let cfg = Config::default();
        for (r, v) in ranges(&cfg) {
            assert!(r.lo < r.hi, "{r:?}");
            assert!(
                (r.lo..=r.hi).contains(&v),
                "{}: default {v} outside {r:?}",
                r.key
            );
        }
    }

    #[test]
    fn every_known_robot_model_is_plausible() {
        for m in crate::p2os::model::MODELS {
            let mut cfg = Config::default();
            cfg.robot.model = m.name.to_string();
            let mut c = Checker::default();
            check(&cfg, &mut c);
            assert!(c.violations.is_empty(), "{}: {:?}", m.name, c.violations);
        }
    }

    #[test]
    fn a_7_m_focal_length_is_rejected_naming_the_key_and_the_range() {
        let mut cfg = Config::default();
        cfg.vision.camera.lambda_m = 7.0;
        let mut c = Checker::default();
        check(&cfg, &mut c);
        assert_eq!(c.violations.len(), 1, "{:?}", c.violations);
        let v = &c.violations[0];
        assert_eq!(v.key, "vision.camera.lambda_m");
        assert_eq!(v.value, "7");
        assert!(
            v.rule.starts_with("must be within [0.001, 0.05] m: "),
            "{}",
            v.rule
        );
    }

    #[test]
    fn each_fusion_and_world_key_out_of_range_is_named_with_its_range() {
        type Set = fn(&mut Config, f64);
        let cases: [(&str, Set, f64, &str); 16] = [
            (
                "fusion.process_noise_x",
                |c, v| c.fusion.process_noise_x = v,
                5.0,
                "[0.00000001, 1] m²/s",
            ),
            (
                "fusion.process_noise_theta",
                |c, v| c.fusion.process_noise_theta = v,
                2.0,
                "[0.00000001, 1] rad²/s",
            ),
            (
                "fusion.sonar_floor_x",
                |c, v| c.fusion.sonar_floor_x = v,
                1e-9,
                "[0.00000001, 0.25] m²",
            ),
            (
                "fusion.sonar_floor_theta",
                |c, v| c.fusion.sonar_floor_theta = v,
                0.3,
                "[0.00000001, 0.25] rad²",
            ),
            (
                "fusion.vision_floor_x",
                |c, v| c.fusion.vision_floor_x = v,
                4.0,
                "[0.00000001, 0.25] m²",
            ),
            (
                "fusion.vision_floor_theta",
                |c, v| c.fusion.vision_floor_theta = v,
                1e-10,
                "[0.00000001, 0.25] rad²",
            ),
            (
                "fusion.initial_std_x",
                |c, v| c.fusion.initial_std_x = v,
                20.0,
                "[0.01, 5] m",
            ),
            (
                "fusion.initial_std_theta",
                |c, v| c.fusion.initial_std_theta = v,
                3.0,
                "[0.01, 1.5707963267948966] rad",
            ),
            (
                "controllers.command.omega_floor",
                |c, v| c.controllers.command.omega_floor = v,
                2.0,
                "[0.000000000001, 1] (rad/s)²",
            ),
            (
                "controllers.command.flow_floor",
                |c, v| c.controllers.command.flow_floor = v,
                1e-13,
                "[0.000000000001, 1] (m·m/s)²",
            ),
            (
                "controllers.command.posture_floor",
                |c, v| c.controllers.command.posture_floor = v,
                10.0,
                "[0.000000000001, 1] (m·m/s)²",
            ),
            (
                "world.corridor.width_m",
                |c, v| c.world.corridor.width_m = v,
                12.0,
                "[0.5, 10] m",
            ),
            (
                "world.corridor.length_m",
                |c, v| c.world.corridor.length_m = v,
                5000.0,
                "[2, 1000] m",
            ),
            (
                "world.corridor.length_m",
                |c, v| c.world.corridor.length_m = v,
                1.5,
                "[2, 1000] m",
            ),
            (
                "world.sonar.noise_mm",
                |c, v| c.world.sonar.noise_mm = v,
                800.0,
                "[0, 500] mm",
            ),
            (
                "world.sonar.room_depth_m",
                |c, v| c.world.sonar.room_depth_m = v,
                0.1,
                "[0.2, 50] m",
            ),
        ];
        for (key, set, bad, range) in cases {
            let mut cfg = Config::default();
            set(&mut cfg, bad);
            let mut c = Checker::default();
            check(&cfg, &mut c);
            assert_eq!(c.violations.len(), 1, "{key}: {:?}", c.violations);
            let v = &c.violations[0];
            assert_eq!(v.key, key);
            assert_eq!(v.value, format!("{bad}"));
            assert!(
                v.rule.starts_with(&format!("must be within {range}: ")),
                "{key}: {}",
                v.rule
            );
        }
    }

    #[test]
    fn a_key_the_section_already_rejects_is_not_reported_twice() {
        let mut cfg = Config::default();
        cfg.vision.camera.lambda_m = -1.0;
        let v = cfg.violations();
        let n = v
            .iter()
            .filter(|v| v.key == "vision.camera.lambda_m")
            .count();
        assert_eq!(n, 1, "{v:?}");
    }
}
