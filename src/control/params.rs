//! The controllers' parameters as one configuration section (`[controllers]`), with the paper's values
//! as defaults.

use serde::{Deserialize, Serialize};

use super::command::CommandFusionParams;
use super::dynamics::{InnerLoop, InnerMode, RobotDynamics, RobustParams};
use super::flow::FlowGains;
use super::posture::PostureGains;
use super::rate::RateParams;
use crate::check::Checker;

/// How the forward speed is lowered when the fused posture is uncertain ("smooth and cautious
/// navigation", section I): full speed up to `full_speed_std_x`, then linearly down to
/// `min_speed_fraction` of it at `min_speed_std_x` and beyond. Applies whenever the posture controller
/// takes part (modes `fused`, `posture`, `sonar-posture`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeedParams {
    /// Standard deviation of the fused x̂ up to which the nominal speed is kept, m; > 0. Default 0.1
    /// (above the start-up transient of the recursive variances, about 6 cm from 0.3 m off centre).
    pub full_speed_std_x: f64,
    /// Standard deviation of x̂ at and above which the speed is `min_speed_fraction` of the nominal,
    /// m; > `full_speed_std_x`. Default 0.5 (half of a 2 m corridor's half-width).
    pub min_speed_std_x: f64,
    /// The lowest fraction of the nominal speed; in [0, 1]. Default 0.25.
    pub min_speed_fraction: f64,
}

impl Default for SpeedParams {
    fn default() -> Self {
        SpeedParams {
            full_speed_std_x: 0.1,
            min_speed_std_x: 0.5,
            min_speed_fraction: 0.25,
        }
    }
}

impl SpeedParams {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.positive(&format!("{prefix}.full_speed_std_x"), self.full_speed_std_x);
        c.check(
            self.min_speed_std_x.is_finite() && self.min_speed_std_x > self.full_speed_std_x,
            &format!("{prefix}.min_speed_std_x"),
            self.min_speed_std_x,
            &format!(
                "must be a finite number > {prefix}.full_speed_std_x = {}",
                self.full_speed_std_x
            ),
        );
        c.within(
            &format!("{prefix}.min_speed_fraction"),
            self.min_speed_fraction,
            0.0,
            1.0,
        );
    }

    /// The speed factor in [`min_speed_fraction`, 1] for a fused lateral standard deviation `std_x`
    /// (m); a non-finite `std_x` gives the minimum.
    ///
    /// [`min_speed_fraction`]: SpeedParams::min_speed_fraction
    pub fn factor(&self, std_x: f64) -> f64 {
        if std_x <= self.full_speed_std_x {
            return 1.0;
        }
        if !std_x.is_finite() || std_x >= self.min_speed_std_x {
            return self.min_speed_fraction;
        }
        let t = (std_x - self.full_speed_std_x) / (self.min_speed_std_x - self.full_speed_std_x);
        1.0 - t * (1.0 - self.min_speed_fraction)
    }
}

/// Everything the controllers need: config section `[controllers]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
    /// The identified angular-velocity dynamics (eq. 2): k, a, b.
    pub dynamics: RobotDynamics,
    /// The inner loop from desired rotation to command: `robust` (default) or `paper` (eqs. 26–27).
    pub inner: InnerMode,
    /// The robust inner loop's design.
    pub robust: RobustParams,
    /// The posture controller (eq. 30) and its inverse-dynamics gains.
    pub posture: PostureGains,
    /// The optical-flow controller (eq. 29, centring form) and its inverse-dynamics gains.
    pub flow: FlowGains,
    /// The odometry rate estimator (ω, ω̇ from SIPs).
    pub rate: RateParams,
    /// The stage 2 command fusion.
    pub command: CommandFusionParams,
    /// Forward-speed reduction under posture uncertainty.
    pub speed: SpeedParams,
    /// Largest |ω_R| sent to the robot, rad/s (paper convention); in (0, 8.7]. Default 1.745 (100 deg/s),
    /// far above what the corridor controllers ask (|ω_d| < K_s1 + K_s2 v ≈ 0.34 rad/s) and well inside
    /// the firmware's 500 deg/s.
    pub max_omega: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        ControllerParams {
            dynamics: RobotDynamics::default(),
            inner: InnerMode::default(),
            robust: RobustParams::default(),
            posture: PostureGains::default(),
            flow: FlowGains::default(),
            rate: RateParams::default(),
            command: CommandFusionParams::default(),
            speed: SpeedParams::default(),
            max_omega: 100f64.to_radians(),
        }
    }
}

impl ControllerParams {
    /// The inner loop these parameters configure.
    pub fn inner_loop(&self) -> InnerLoop {
        InnerLoop::new(self.inner, &self.dynamics, &self.robust)
    }

    /// Pushes a violation for every out-of-range field of every subsection, keys
    /// `{prefix}.subsection.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        self.dynamics.check(&format!("{prefix}.dynamics"), c);
        self.robust.check(&format!("{prefix}.robust"), c);
        self.posture.check(&format!("{prefix}.posture"), c);
        self.flow.check(&format!("{prefix}.flow"), c);
        self.rate.check(&format!("{prefix}.rate"), c);
        self.command.check(&format!("{prefix}.command"), c);
        self.speed.check(&format!("{prefix}.speed"), c);
        c.check(
            self.max_omega.is_finite() && self.max_omega > 0.0 && self.max_omega <= 8.7,
            &format!("{prefix}.max_omega"),
            self.max_omega,
            "must be within (0, 8.7] rad/s (500 deg/s)",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_pass() {
        let p = ControllerParams::default();
        assert_eq!(
            (p.dynamics.k, p.dynamics.a, p.dynamics.b),
            (0.45, 104.6, 9.21)
        );
        assert_eq!((p.posture.k_p, p.posture.k_d), (10.0, 6.0));
        assert_eq!(
            (p.posture.k_s1, p.posture.a1, p.posture.k_s2, p.posture.a2),
            (0.24, 0.2, 0.48, 0.1)
        );
        assert_eq!((p.flow.k_p, p.flow.k_d), (20.0, 1.0));
        assert_eq!(p.command.variance_damping, 0.1);
        let mut c = Checker::default();
        p.check("controllers", &mut c);
        assert!(c.violations.is_empty(), "{:?}", c.violations);
    }

    #[test]
    fn every_bad_field_is_named() {
        let mut p = ControllerParams::default();
        p.dynamics.a = 0.0;
        p.posture.a2 = -1.0;
        p.flow.k_d = f64::NAN;
        p.rate.max_extrapolation = 1.0;
        p.command.variance_damping = 1.5;
        p.speed.min_speed_std_x = 0.05;
        p.max_omega = 100.0;
        let mut c = Checker::default();
        p.check("controllers", &mut c);
        let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "controllers.dynamics.a",
                "controllers.posture.a2",
                "controllers.flow.k_d",
                "controllers.rate.max_extrapolation",
                "controllers.command.variance_damping",
                "controllers.speed.min_speed_std_x",
                "controllers.max_omega",
            ]
        );
    }

    #[test]
    fn toml_round_trip_and_unknown_keys() {
        let p: ControllerParams =
            toml::from_str("max_omega = 1.0\n[posture]\nk_s1 = 0.3\n").unwrap();
        assert_eq!(p.max_omega, 1.0);
        assert_eq!(p.posture.k_s1, 0.3);
        assert_eq!(p.posture.a1, 0.2);
        assert!(toml::from_str::<ControllerParams>("[posture]\nks1 = 0.3\n").is_err());
        let back: ControllerParams = toml::from_str(&toml::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn speed_factor_is_piecewise_linear() {
        let s = SpeedParams::default();
        assert_eq!(s.factor(0.0), 1.0);
        assert_eq!(s.factor(0.1), 1.0);
        // Half way from 0.1 to 0.5 m: half way from 1 to 0.25.
        assert!((s.factor(0.3) - 0.625).abs() < 1e-12);
        assert_eq!(s.factor(0.5), 0.25);
        assert_eq!(s.factor(3.0), 0.25);
        assert_eq!(s.factor(f64::NAN), 0.25);
    }
}
