//! The posture controller (paper eq. 30) with saturating gains, behind the inverse-dynamics loop.
//!
//! `ω_d = −K_θ(θ) θ − K_x(x̃) x̃ v sin θ / θ`, `K_θ(θ) = K_s1/(a₁ + |θ|)`, `K_x(x̃) = K_s2/(a₂ + |x̃|)`.
//! With the kinematics `ẋ̃ = v sin θ`, `θ̇ = ω` and `ω = ω_d`, the Lyapunov function
//! `V = θ²/2 + ∫₀^x̃ K_x(s) s ds` has `V̇ = θ ω_d + K_x x̃ v sin θ = −K_θ θ² ≤ 0`.
//! Because the gains saturate, `|ω_d| < K_s1 + K_s2 v` whatever the error.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

use super::dynamics::{AngularRates, DesiredRotation, InnerLoop, LoopGains};

/// Gains of the posture controller and of its inverse-dynamics loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PostureGains {
    /// Inverse-dynamics proportional gain `k_pω`, 1/s²; > 0. Paper: 10.
    pub k_p: f64,
    /// Inverse-dynamics derivative gain `k_dω`, 1/s; > 0. Paper: 6.
    pub k_d: f64,
    /// Heading gain numerator `K_s1`, rad/s; > 0. Paper: 0.24.
    pub k_s1: f64,
    /// Heading gain softening `a₁`, rad; > 0. Paper: 0.2.
    pub a1: f64,
    /// Lateral gain numerator `K_s2`, rad/m (so that `K_x x̃ v` is in rad/s); > 0. Paper: 0.48.
    pub k_s2: f64,
    /// Lateral gain softening `a₂`, m; > 0. Paper: 0.1.
    pub a2: f64,
}

impl Default for PostureGains {
    fn default() -> Self {
        PostureGains {
            k_p: 10.0,
            k_d: 6.0,
            k_s1: 0.24,
            a1: 0.2,
            k_s2: 0.48,
            a2: 0.1,
        }
    }
}

/// `sin θ / θ`, exact at and near 0 (Taylor series below 1e-4 rad).
pub fn sinc(theta: f64) -> f64 {
    if theta.abs() < 1e-4 {
        1.0 - theta * theta / 6.0
    } else {
        theta.sin() / theta
    }
}

/// `d/dθ (sin θ / θ) = (θ cos θ − sin θ)/θ²`, exact near 0 (`≈ −θ/3`).
pub fn sinc_derivative(theta: f64) -> f64 {
    if theta.abs() < 1e-3 {
        -theta / 3.0 + theta * theta * theta / 30.0
    } else {
        (theta * theta.cos() - theta.sin()) / (theta * theta)
    }
}

impl PostureGains {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.positive(&format!("{prefix}.k_p"), self.k_p);
        c.positive(&format!("{prefix}.k_d"), self.k_d);
        c.positive(&format!("{prefix}.k_s1"), self.k_s1);
        c.positive(&format!("{prefix}.a1"), self.a1);
        c.positive(&format!("{prefix}.k_s2"), self.k_s2);
        c.positive(&format!("{prefix}.a2"), self.a2);
    }

    /// The loop gains of the inverse dynamics.
    pub fn loop_gains(&self) -> LoopGains {
        LoopGains {
            k_p: self.k_p,
            k_d: self.k_d,
        }
    }

    /// The lateral authority `|∂ω_d/∂x̃| = K_x(0) = K_s2/a₂` at the centreline (x̃ = θ = 0) per unit
    /// forward speed, 1/m², for the stage 2 weights.
    pub fn lateral_authority(&self) -> f64 {
        self.k_s2 / self.a2
    }

    /// `K_θ(θ) = K_s1 / (a₁ + |θ|)`.
    pub fn k_theta(&self, theta: f64) -> f64 {
        self.k_s1 / (self.a1 + theta.abs())
    }

    /// `K_x(x̃) = K_s2 / (a₂ + |x̃|)`.
    pub fn k_x(&self, x: f64) -> f64 {
        self.k_s2 / (self.a2 + x.abs())
    }

    /// The Lyapunov function `V = θ²/2 + ∫₀^x̃ K_x(s) s ds = θ²/2 + K_s2 (|x̃| − a₂ ln(1 + |x̃|/a₂))`.
    pub fn lyapunov(&self, x: f64, theta: f64) -> f64 {
        let ax = x.abs();
        0.5 * theta * theta + self.k_s2 * (ax - self.a2 * (ax / self.a2).ln_1p())
    }

    /// The desired rotation of eq. (30) at (x̃, θ) and forward speed `v`, with its time derivative
    /// along the kinematics (`θ̇ = ω` measured, `ẋ̃ = v sin θ`, `v` constant); `ω̈_d` is taken as 0.
    pub fn desired(&self, x: f64, theta: f64, v: f64, omega: f64) -> DesiredRotation {
        // ω_d = −f(θ) − g(x̃) v sinc(θ), f(θ) = K_θ(θ) θ, g(x̃) = K_x(x̃) x̃.
        let f = self.k_theta(theta) * theta;
        let g = self.k_x(x) * x;
        let s = sinc(theta);
        let wd = -f - g * v * s;
        // f'(θ) = K_s1 a₁/(a₁+|θ|)², g'(x̃) = K_s2 a₂/(a₂+|x̃|)².
        let df = self.k_s1 * self.a1 / (self.a1 + theta.abs()).powi(2);
        let dg = self.k_s2 * self.a2 / (self.a2 + x.abs()).powi(2);
        let dwd_dtheta = -df - g * v * sinc_derivative(theta);
        let dwd_dx = -dg * v * s;
        DesiredRotation {
            omega: wd,
            omega_dot: dwd_dtheta * omega + dwd_dx * v * theta.sin(),
            omega_ddot: 0.0,
        }
    }

    /// The posture controller's command `ω_R2`: eq. (30) through the inner loop.
    pub fn command(
        &self,
        inner: &InnerLoop,
        x: f64,
        theta: f64,
        v: f64,
        measured: &AngularRates,
    ) -> f64 {
        let d = self.desired(x, theta, v, measured.omega);
        inner.command(self.loop_gains(), &d, measured)
    }
}
