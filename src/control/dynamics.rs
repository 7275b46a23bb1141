//! The robot's identified angular-velocity dynamics (paper eq. 2), and the inner loop that turns a
//! controller's desired rotation into the rate command sent to the robot: the paper's inverse dynamics
//! (eqs. 26–27), or the robust static inversion that is the default (`docs/control.md` shows why).

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// The identified model `ω̈ + b ω̇ + a ω = k a ω_R` from the commanded reference `ω_R` to the measured
/// angular velocity `ω` (paper eq. 2). Note the static gain `k`: a constant command reaches only `k` of
/// itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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

/// Which inner loop turns the desired rotations into the command (`controllers.inner`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InnerMode {
    /// `ω_R = ω_d / (c k)`: the model's static gain inverted, with `c` the largest plant/model gain
    /// ratio the loop is designed for ([`RobustParams`]); no feedback of the measured rate. The
    /// default: stable at the 200 ms tick over the envelope of `docs/control.md`.
    #[default]
    Robust,
    /// The paper's inverse dynamics, eqs. (26)–(27): exact on its own model, unstable at 5 Hz on a
    /// robot twice as strong (`docs/control.md`). For comparison.
    Paper,
}

impl InnerMode {
    /// The mode's name as in the configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            InnerMode::Robust => "robust",
            InnerMode::Paper => "paper",
        }
    }
}

/// The robust inner loop's design (`[controllers.robust]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustParams {
    /// The largest ratio of the robot's static gain to the model's `k` that the loop is designed for,
    /// `c`; in [1, 10]. The command is `ω_d / (c k)`: on a robot `c` times stronger than the model the
    /// posture law runs at the paper's gain, on weaker ones proportionally slower. Default 2.5, the top
    /// of the envelope of `docs/control.md`.
    pub max_gain_ratio: f64,
}

impl Default for RobustParams {
    fn default() -> Self {
        RobustParams {
            max_gain_ratio: 2.5,
        }
    }
}

impl RobustParams {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.within(
            &format!("{prefix}.max_gain_ratio"),
            self.max_gain_ratio,
            1.0,
            10.0,
        );
    }
}

/// The inner loop in use: the mode with what it needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InnerLoop {
    /// `ω_R = ω_d / gain`, `gain = c k`.
    Robust {
        /// `c k`.
        gain: f64,
    },
    /// Eqs. (26)–(27) on the model.
    Paper {
        /// The model.
        model: RobotDynamics,
    },
}

impl InnerLoop {
    /// The inner loop of `mode` on `model`.
    pub fn new(mode: InnerMode, model: &RobotDynamics, robust: &RobustParams) -> InnerLoop {
        match mode {
            InnerMode::Robust => InnerLoop::Robust {
                gain: robust.max_gain_ratio * model.k,
            },
            InnerMode::Paper => InnerLoop::Paper { model: *model },
        }
    }

    /// The command for `desired` with the loop gains `gains` (used by the paper's loop only) and the
    /// measured rates.
    pub fn command(
        &self,
        gains: LoopGains,
        desired: &DesiredRotation,
        measured: &AngularRates,
    ) -> f64 {
        match self {
            InnerLoop::Robust { gain } => desired.omega / gain,
            InnerLoop::Paper { model } => inverse_dynamics(model, gains, desired, measured),
        }
    }

    /// The part of every command that depends on the measured rates only, shared by both controllers
    /// (stage 2 fuses what remains): `(b ω̇ + a ω)/(k a)` for the paper's loop, 0 for the robust one.
    pub fn shared_part(&self, measured: &AngularRates) -> f64 {
        match self {
            InnerLoop::Robust { .. } => 0.0,
            InnerLoop::Paper { model } => {
                (model.b * measured.omega_dot + model.a * measured.omega) / (model.k * model.a)
            }
        }
    }

    /// `ω_R` for an `η` (eq. 26) in the paper's loop; in the robust one `η` is read as a desired rotation
    /// without its rate terms (the literal flow law's `−k_p ω_f`, scaled to a rotation by `1/k_p`).
    pub fn compensate(&self, eta: f64, k_p: f64, measured: &AngularRates) -> f64 {
        match self {
            InnerLoop::Robust { gain } => eta / k_p / gain,
            InnerLoop::Paper { model } => compensate(model, eta, measured),
        }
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
