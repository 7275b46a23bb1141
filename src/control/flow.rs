//! The optical-flow controller (paper eq. 29), in a form that centres.
//!
//! # Derivation
//! Eq. (7) gives the horizontal flow at image column `r_x` as `ṙ_x = r_x v / Z − ω (λ + r_x²/λ)`, `Z` the
//! depth along the optical axis. At the two windows `r_x1 = −r_x2` (`r = |r_x1|`, `K = λ + r²/λ`), in either
//! order,
//!
//! ```text
//! ṙ_x1 + ṙ_x2 = r v (1/Z_R − 1/Z_L) − 2 K ω,   so   ω_f := −(ṙ_x1 + ṙ_x2)/(2K) = ω − I,
//! I = r v (1/Z_R − 1/Z_L) / (2K)                 (the flow imbalance, rad/s)
//! ```
//!
//! with `Z_R` the depth of the wall point seen at column `+r` (right) and `Z_L` at `−r`. In a corridor of
//! half-width `D` with the robot at `x̃` and heading `θ`, the ray through column `+r` leaves at `φ = atan ρ`,
//! `ρ = r/λ`, from the optical axis and meets the right wall (lateral distance `D − x̃`) at
//! `1/Z_R = (sin θ + ρ cos θ)/(D − x̃)`; the ray through `−r` meets the left wall at
//! `1/Z_L = (ρ cos θ − sin θ)/(D + x̃)`. To first order in `x̃`, `θ`:
//!
//! ```text
//! 1/Z_R − 1/Z_L ≈ 2 (θ + ρ x̃/D) / D,   I ≈ c (θ + ρ x̃/D),   c = v ρ / (D (1 + ρ²)).
//! ```
//!
//! The imbalance has a heading part `c θ` and a lateral part `c ρ x̃ / D`.
//!
//! **The literal law** (eq. 29: inverse dynamics with `ω_d = 0` and `ω_f` in place of `ω` in the
//! proportional term) gives `ω̈ + k_d ω̇ + k_p (ω − I) = 0`, so `ω → I`: `θ̇ = c θ + (c ρ/D) x̃`. Both parts are
//! positive feedback: the robot turns toward the nearer wall (`method.md`). [`FlowLaw::Literal`] keeps it
//! for comparison.
//!
//! **The centring law** ([`FlowLaw::Centering`]) keeps the inverse dynamics and the paper's gains but
//! demands `ω_d = −g I`, i.e. the imbalance pushes the robot away from the nearer wall. With `ω → ω_d`:
//!
//! ```text
//! θ̇ = −g c θ − g c ρ x̃ / D,   ẋ̃ = v θ   ⇒   ẍ̃ + g c ẋ̃ + (g c ρ v / D) x̃ = 0,
//! ```
//!
//! a damped oscillator whose heading part gives the damping and lateral part the stiffness:
//! `ω_n = √(g c ρ v / D)` and damping ratio `ζ = ½ √(g / (1 + ρ²))`, independent of `v` and `D`. The gain is
//! therefore set from the configured damping ratio: `g = 4 ζ² (1 + ρ²)`; `ζ = 1` (critical) gives
//! `ω_n = 2 ρ v / D`. The imbalance is measured as `I = ω − ω_f` with the odometric `ω`, so
//! `η = k_p (ω_d − ω) − k_d ω̇` regulates `ω + g (ω − ω_f)` to zero (`ω̇_d = ω̈_d = 0`, as the paper has them).

use serde::{Deserialize, Serialize};

use crate::check::Checker;

use super::dynamics::{AngularRates, DesiredRotation, InnerLoop, LoopGains};

/// Which flow law to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowLaw {
    /// The imbalance pushes away from the nearer wall (see the module doc); the default.
    #[default]
    Centering,
    /// Eq. (29) read literally: drives `ω_f → 0`, which turns toward the nearer wall. For comparison only.
    Literal,
}

/// Gains of the optical-flow controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowGains {
    /// Inverse-dynamics proportional gain `k_pω`, 1/s²; > 0. Paper: 20.
    pub k_p: f64,
    /// Inverse-dynamics derivative gain `k_dω`, 1/s; > 0. Paper: 1.
    pub k_d: f64,
    /// Damping ratio `ζ` of the centring loop (sets `g = 4 ζ² (1 + ρ²)`), dimensionless; > 0.
    /// Default 1 (critical damping). Unused by the literal law.
    pub damping_ratio: f64,
    /// The law: `centering` (default) or `literal`.
    pub law: FlowLaw,
    /// Corridor half-width `D`, m; > 0. Used only to express the law's lateral authority for the stage 2
    /// weights ([`FlowGains::lateral_authority`]); the law itself does not need it. Default 1.0 (the
    /// 2 m corridor of `method.md`).
    pub nominal_half_width: f64,
}

impl Default for FlowGains {
    fn default() -> Self {
        FlowGains {
            k_p: 20.0,
            k_d: 1.0,
            damping_ratio: 1.0,
            law: FlowLaw::Centering,
            nominal_half_width: 1.0,
        }
    }
}

/// The vision stage's flow measurement: horizontal flows at two symmetric image columns.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FlowMeasurement {
    /// Horizontal flow `ṙ_x1` in window 1, sensor m/s.
    pub rdot_x1: f64,
    /// Horizontal flow `ṙ_x2` in window 2 (at column `r_x2 = −r_x1`), sensor m/s.
    pub rdot_x2: f64,
    /// Column `r_x1` of window 1, sensor m from the principal point (either sign; nonzero).
    pub r_x1: f64,
    /// Focal length `λ`, m (> 0).
    pub focal_length: f64,
}

impl FlowMeasurement {
    /// Every field finite (the non-finite fault check; validity asks more).
    pub fn is_finite(&self) -> bool {
        [self.rdot_x1, self.rdot_x2, self.r_x1, self.focal_length]
            .iter()
            .all(|v| v.is_finite())
    }

    /// All fields finite, `r_x1 ≠ 0`, `λ > 0`.
    pub fn is_valid(&self) -> bool {
        self.is_finite() && self.r_x1 != 0.0 && self.focal_length > 0.0
    }

    /// `ρ = |r_x1| / λ`, the window column in units of the focal length.
    pub fn rho(&self) -> f64 {
        self.r_x1.abs() / self.focal_length
    }

    /// `K = λ + r²/λ`, the rotational flow per rad/s at the window columns.
    pub fn rotation_factor(&self) -> f64 {
        self.focal_length + self.r_x1 * self.r_x1 / self.focal_length
    }

    /// The flow rotation estimate `ω_f = −(ṙ_x1 + ṙ_x2) / (2 (λ + r²/λ))` (inverse Jacobian, eq. 28),
    /// rad/s clockwise; `None` if the measurement is not valid.
    pub fn omega_f(&self) -> Option<f64> {
        if !self.is_valid() {
            return None;
        }
        let w = -(self.rdot_x1 + self.rdot_x2) / (2.0 * self.rotation_factor());
        w.is_finite().then_some(w)
    }

    /// The flow imbalance `I = ω − ω_f = r v (1/Z_R − 1/Z_L)/(2(λ + r²/λ))` given the measured `ω`.
    pub fn imbalance(&self, omega: f64) -> Option<f64> {
        let i = omega - self.omega_f()?;
        i.is_finite().then_some(i)
    }
}

/// The flow controller's output for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowCommand {
    /// The command `ω_R1`, rad/s.
    pub command: f64,
    /// The flow rotation estimate `ω_f`, rad/s.
    pub omega_f: f64,
    /// The imbalance `I = ω − ω_f`, rad/s.
    pub imbalance: f64,
    /// The desired rotation `ω_d` (`−g I` centring; 0 literal), rad/s.
    pub omega_d: f64,
}

impl FlowGains {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.positive(&format!("{prefix}.k_p"), self.k_p);
        c.positive(&format!("{prefix}.k_d"), self.k_d);
        c.positive(&format!("{prefix}.damping_ratio"), self.damping_ratio);
        c.positive(
            &format!("{prefix}.nominal_half_width"),
            self.nominal_half_width,
        );
    }

    /// The law's lateral authority `|∂ω_d/∂x̃|` at the centreline per unit forward speed, 1/m², for
    /// windows at `ρ = r/λ`: from `I ≈ c (θ + ρ x̃/D)`, `c = v ρ/(D (1 + ρ²))` (module doc), the centring
    /// law's `ω_d = −g I` gives `g ρ²/(D² (1 + ρ²))`; the literal law (which drives `ω → I`) is given the
    /// magnitude with `g = 1`.
    pub fn lateral_authority(&self, rho: f64) -> f64 {
        let d = self.nominal_half_width;
        let g = match self.law {
            FlowLaw::Centering => self.centering_gain(rho),
            FlowLaw::Literal => 1.0,
        };
        g * rho * rho / (d * d * (1.0 + rho * rho))
    }

    /// The rotation this law steers `ω` toward, rad/s: `ω_d = −g I` (centring) or `I` (literal, whose
    /// `ω_d = 0` term acts on `ω_f = ω − I`). The stage 2 fusion tracks its variance.
    pub fn effective_desired(&self, cmd: &FlowCommand) -> f64 {
        match self.law {
            FlowLaw::Centering => cmd.omega_d,
            FlowLaw::Literal => cmd.imbalance,
        }
    }

    /// The loop gains of the inverse dynamics.
    pub fn loop_gains(&self) -> LoopGains {
        LoopGains {
            k_p: self.k_p,
            k_d: self.k_d,
        }
    }

    /// The centring gain `g = 4 ζ² (1 + ρ²)` for windows at `ρ = r/λ`.
    pub fn centering_gain(&self, rho: f64) -> f64 {
        4.0 * self.damping_ratio * self.damping_ratio * (1.0 + rho * rho)
    }

    /// The flow controller's command `ω_R1` through `inner`; `None` if the measurement or the rates are
    /// not usable. `omega_at_capture` is the robot's rotation when the frames were taken (the odometric
    /// ω at the flow's capture time): the imbalance `I = ω − ω_f` compares the two at the same instant,
    /// so that it holds the walls' asymmetry only, not the rotation since.
    pub fn command(
        &self,
        inner: &InnerLoop,
        flow: &FlowMeasurement,
        measured: &AngularRates,
        omega_at_capture: f64,
    ) -> Option<FlowCommand> {
        if !measured.is_finite() || !omega_at_capture.is_finite() {
            return None;
        }
        let omega_f = flow.omega_f()?;
        let imbalance = flow.imbalance(omega_at_capture)?;
        let (command, omega_d) = match self.law {
            FlowLaw::Centering => {
                let omega_d = -self.centering_gain(flow.rho()) * imbalance;
                let d = DesiredRotation {
                    omega: omega_d,
                    omega_dot: 0.0,
                    omega_ddot: 0.0,
                };
                (inner.command(self.loop_gains(), &d, measured), omega_d)
            }
            FlowLaw::Literal => {
                // Eq. (29): η = −k_p ω_f − k_d ω̇.
                let eta = -self.k_p * omega_f - self.k_d * measured.omega_dot;
                (inner.compensate(eta, self.k_p, measured), 0.0)
            }
        };
        command.is_finite().then_some(FlowCommand {
            command,
            omega_f,
            imbalance,
            omega_d,
        })
    }
}
