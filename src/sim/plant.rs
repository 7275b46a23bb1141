//! The robot plant: unicycle kinematics (paper eq. 1) and the identified angular-velocity dynamics
//! (eq. 2), integrated by fourth-order Runge–Kutta at a fine fixed step.
//!
//! State: lateral offset `x̃` (m, right of centre positive), distance along the corridor `y` (m),
//! heading `θ` (rad, toward the right wall positive), angular velocity `ω` (rad/s, clockwise positive)
//! and `ω̇`:
//!
//! ```text
//! ẋ̃ = v sin θ,   ẏ = v cos θ,   θ̇ = ω,   ω̈ = k a ω_R − b ω̇ − a ω
//! ```
//!
//! The inputs (`v`, `ω_R`) are held constant over each [`Plant::step`] (zero-order hold), which is split
//! into equal substeps no longer than the configured fine step. The simulator adds wheel limits and
//! odometry noise on top.

use nalgebra::SVector;

use crate::control::RobotDynamics;

/// The plant's full state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// Lateral offset `x̃`, m.
    pub x: f64,
    /// Distance along the corridor `y`, m.
    pub y: f64,
    /// Heading `θ`, rad.
    pub theta: f64,
    /// Angular velocity `ω`, rad/s.
    pub omega: f64,
    /// Angular acceleration `ω̇`, rad/s².
    pub omega_dot: f64,
}

impl PlantState {
    fn to_vec(self) -> SVector<f64, 5> {
        SVector::<f64, 5>::from([self.x, self.y, self.theta, self.omega, self.omega_dot])
    }
    fn from_vec(v: &SVector<f64, 5>) -> Self {
        PlantState {
            x: v[0],
            y: v[1],
            theta: v[2],
            omega: v[3],
            omega_dot: v[4],
        }
    }
}

/// Why the plant refused a call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlantError {
    /// A non-finite or out-of-range argument (named).
    #[error("bad plant argument: {0}")]
    BadArgument(&'static str),
}

/// The robot plant.
#[derive(Debug, Clone)]
pub struct Plant {
    model: RobotDynamics,
    fine_step: f64,
    state: PlantState,
    time: f64,
}

impl Plant {
    /// A plant with dynamics `model`, RK4 step at most `fine_step` seconds (> 0; 1–5 ms is fine for
    /// the identified dynamics, whose poles are near 10 rad/s), starting at `initial`.
    pub fn new(
        model: RobotDynamics,
        fine_step: f64,
        initial: PlantState,
    ) -> Result<Self, PlantError> {
        if !(fine_step.is_finite() && fine_step > 0.0) {
            return Err(PlantError::BadArgument("fine_step"));
        }
        if !model.is_valid() {
            return Err(PlantError::BadArgument("dynamics"));
        }
        if !initial.to_vec().iter().all(|v| v.is_finite()) {
            return Err(PlantError::BadArgument("initial state"));
        }
        Ok(Plant {
            model,
            fine_step,
            state: initial,
            time: 0.0,
        })
    }

    /// The current state.
    pub fn state(&self) -> PlantState {
        self.state
    }

    /// Overwrites the state (e.g. to start a scenario).
    pub fn set_state(&mut self, state: PlantState) -> Result<(), PlantError> {
        if !state.to_vec().iter().all(|v| v.is_finite()) {
            return Err(PlantError::BadArgument("state"));
        }
        self.state = state;
        Ok(())
    }

    /// Seconds integrated so far.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The dynamics in use.
    pub fn model(&self) -> &RobotDynamics {
        &self.model
    }

    fn derivative(&self, s: &SVector<f64, 5>, v: f64, omega_ref: f64) -> SVector<f64, 5> {
        let theta = s[2];
        let omega = s[3];
        let omega_dot = s[4];
        SVector::<f64, 5>::from([
            v * theta.sin(),
            v * theta.cos(),
            omega,
            omega_dot,
            self.model.omega_ddot(omega, omega_dot, omega_ref),
        ])
    }

    /// Advances `dt` seconds (≥ 0) with forward speed `v` (m/s) and commanded `omega_ref` (rad/s)
    /// held constant.
    pub fn step(&mut self, v: f64, omega_ref: f64, dt: f64) -> Result<(), PlantError> {
        if !v.is_finite() {
            return Err(PlantError::BadArgument("v"));
        }
        if !omega_ref.is_finite() {
            return Err(PlantError::BadArgument("omega_ref"));
        }
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(PlantError::BadArgument("dt"));
        }
        if dt == 0.0 {
            return Ok(());
        }
        let n = (dt / self.fine_step).ceil().max(1.0);
        if n > 1e9 {
            return Err(PlantError::BadArgument("dt (too many substeps)"));
        }
        let h = dt / n;
        let mut s = self.state.to_vec();
        for _ in 0..(n as u64) {
            let k1 = self.derivative(&s, v, omega_ref);
            let k2 = self.derivative(&(s + k1 * (h / 2.0)), v, omega_ref);
            let k3 = self.derivative(&(s + k2 * (h / 2.0)), v, omega_ref);
            let k4 = self.derivative(&(s + k3 * h), v, omega_ref);
            s += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        self.state = PlantState::from_vec(&s);
        self.time += dt;
        Ok(())
    }
}
