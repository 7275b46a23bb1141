//! The robot's identified angular-velocity dynamics (paper eq. 2) and the inverse-dynamics law that
//! compensates them (eqs. 26–27).

use serde::{Deserialize, Serialize};

use crate::config::Checker;

/// The identified model `ω̈ + b ω̇ + a ω = k a ω_R` from the commanded reference `ω_R` to the measured
/// angular velocity `ω` (paper eq. 2). Note the static gain `k`: a constant command reaches only `k` of
/// itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotDynamics {
    /// Static gain `k`, dimensionless; > 0. Paper: 0.45.
    pub k: f64,
    /// Stiffness `a`, 1/s²; > 0. Paper: 104.6.
    pub a: f64,
    /// Damping `b`, 1/s; ≥ 0. Paper: 9.21.
    pub b: f64,
}

impl Default for RobotDynamics {
    fn default() -> Self {
        RobotDynamics {
            k: 0.45,
            a: 104.6,
            b: 9.21,
        }
    }
}

impl RobotDynamics {
    /// `k a`, the input gain of the model; the parameters are usable when this is finite and > 0.
    pub fn input_gain(&self) -> f64 {
        self.k * self.a
    }

    /// Pushes a violation for every out-of-range field, keys `{prefix}.k`, `.a`, `.b`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.positive(&format!("{prefix}.k"), self.k);
        c.positive(&format!("{prefix}.a"), self.a);
        c.non_negative(&format!("{prefix}.b"), self.b);
    }

    /// All parameters finite, `k > 0`, `a > 0`, `b ≥ 0`.
    pub fn is_valid(&self) -> bool {
        self.k.is_finite()
            && self.a.is_finite()
            && self.b.is_finite()
            && self.k > 0.0
            && self.a > 0.0
            && self.b >= 0.0
    }

    /// The model's angular acceleration derivative: `ω̈ = k a ω_R − b ω̇ − a ω`.
    pub fn omega_ddot(&self, omega: f64, omega_dot: f64, omega_ref: f64) -> f64 {
        self.k * self.a * omega_ref - self.b * omega_dot - self.a * omega
    }
}

/// Measured angular velocity and its rate (from odometry), paper convention (clockwise positive).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AngularRates {
    /// `ω`, rad/s.
    pub omega: f64,
    /// `ω̇`, rad/s².
    pub omega_dot: f64,
}

impl AngularRates {
    /// Both finite.
    pub fn is_finite(&self) -> bool {
        self.omega.is_finite() && self.omega_dot.is_finite()
    }
}

/// A desired angular-velocity trajectory at one instant: `ω_d`, `ω̇_d`, `ω̈_d`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DesiredRotation {
    /// `ω_d`, rad/s.
    pub omega: f64,
    /// `ω̇_d`, rad/s².
    pub omega_dot: f64,
    /// `ω̈_d`, rad/s³.
    pub omega_ddot: f64,
}

/// Proportional and derivative gains of the inverse-dynamics loop (eq. 27).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopGains {
    /// `k_pω`, 1/s².
    pub k_p: f64,
    /// `k_dω`, 1/s.
    pub k_d: f64,
}

/// The inverse-dynamics command (eqs. 26–27):
/// `η = ω̈_d + k_p (ω_d − ω) + k_d (ω̇_d − ω̇)`, `ω_R = (η + b ω̇ + a ω) / (k a)`.
/// With a perfect model the loop obeys `ω̃̈ + k_d ω̃̇ + k_p ω̃ = 0`, `ω̃ = ω_d − ω`.
pub fn inverse_dynamics(
    model: &RobotDynamics,
    gains: LoopGains,
    desired: &DesiredRotation,
    measured: &AngularRates,
) -> f64 {
    let eta = desired.omega_ddot
        + gains.k_p * (desired.omega - measured.omega)
        + gains.k_d * (desired.omega_dot - measured.omega_dot);
    compensate(model, eta, measured)
}

/// `ω_R = (η + b ω̇ + a ω) / (k a)` for a given `η` (eq. 26).
pub fn compensate(model: &RobotDynamics, eta: f64, measured: &AngularRates) -> f64 {
    (eta + model.b * measured.omega_dot + model.a * measured.omega) / model.input_gain()
}
