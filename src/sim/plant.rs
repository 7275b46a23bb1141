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
//! odometry noise on top. [`corridor_flow`] gives the exact optical flow of eq. (7) at a plant state in a
//! straight corridor, for closed-loop tests of the flow controller.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::control::{FlowMeasurement, RobotDynamics};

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

/// The simulated robot's own drive: its rotational dynamics, translational response, wheel-speed
/// quantisation, deadband, slip and link latencies (`[world.plant]`). Deliberately separate from
/// `controllers.dynamics`, the controller's model of the robot.
///
/// The default is a P2DX-like firmware velocity loop: P2OS's wheel-velocity PID holds the commanded
/// rate, so the static gain is 1 (AMRISim, which emulates it, answers RVEL 10 with 10.00 °/s); its
/// response has the natural frequency and damping of the only rotational step response measured on
/// this robot, the paper's (√104.6 = 10.23 rad/s, 9.21/(2·10.23) = 0.45); the same loop drives the
/// translation (time constant 1/10.23 s ≈ 0.1 s after the firmware's acceleration ramp); the wheel
/// speeds are whole mm/s (the protocol's unit); a command takes 20 ms to arrive (a VEL + RVEL pair is 18
/// bytes, 18.75 ms at 9600 baud) and a SIP 40 ms (a SIP with four sonar readings is 42 bytes). No
/// deadband and no slip: nothing measured says how much.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Steady-state turn rate per unit of commanded rate (the k of ω̈ + b ω̇ + a ω = k a ω_R); in
    /// (0, 10]. Default 1.
    pub static_gain: f64,
    /// Natural frequency of the rotational response, rad/s (√a); in (0, 200]. Default 10.23.
    pub natural_frequency_rad_s: f64,
    /// Damping ratio of the rotational response (b / (2√a)); in (0, 5]. Default 0.45.
    pub damping_ratio: f64,
    /// Time constant of the forward speed's first-order response to the drive's (ramped) target, s; in
    /// [0, 5]. Default 0.1.
    pub speed_time_constant_s: f64,
    /// Each wheel's speed is a whole multiple of this, mm/s (0: continuous); in [0, 50]. Default 1.
    pub wheel_speed_step_mm_s: f64,
    /// Commanded turn rates below this magnitude do not turn the robot, deg/s; in [0, 20]. Default 0.
    pub deadband_deg_s: f64,
    /// Fraction of the wheels' motion lost to slip: the robot moves (1 − slip) of what its encoders
    /// report; in [0, 0.5). Default 0.
    pub slip: f64,
    /// Delay of the link's bytes to the robot, ms; in [0, 1000]. Default 20.
    pub command_latency_ms: u64,
    /// Delay of the robot's bytes (SIPs) to the link, ms; in [0, 1000]. Default 40.
    pub sip_latency_ms: u64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            static_gain: 1.0,
            natural_frequency_rad_s: 104.6f64.sqrt(),
            damping_ratio: 9.21 / (2.0 * 104.6f64.sqrt()),
            speed_time_constant_s: 1.0 / 104.6f64.sqrt(),
            wheel_speed_step_mm_s: 1.0,
            deadband_deg_s: 0.0,
            slip: 0.0,
            command_latency_ms: 20,
            sip_latency_ms: 40,
        }
    }
}

impl PlantConfig {
    /// The plant whose rotation follows `dynamics` (k, a, b) exactly, with no translational lag,
    /// quantisation, deadband, slip or latency: the controller's own model.
    pub fn ideal(dynamics: &RobotDynamics) -> PlantConfig {
        let wn = dynamics.a.sqrt();
        PlantConfig {
            static_gain: dynamics.k,
            natural_frequency_rad_s: wn,
            damping_ratio: dynamics.b / (2.0 * wn),
            speed_time_constant_s: 0.0,
            wheel_speed_step_mm_s: 0.0,
            deadband_deg_s: 0.0,
            slip: 0.0,
            command_latency_ms: 0,
            sip_latency_ms: 0,
        }
    }

    /// The rotational dynamics in the form of eq. (2): k, a = ω_n², b = 2 ζ ω_n.
    pub fn dynamics(&self) -> RobotDynamics {
        let wn = self.natural_frequency_rad_s;
        RobotDynamics {
            k: self.static_gain,
            a: wn * wn,
            b: 2.0 * self.damping_ratio * wn,
        }
    }

    /// Pushes a violation for every bad field, keys under `prefix`.
    pub fn check(&self, prefix: &str, c: &mut crate::check::Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.check(
            self.static_gain.is_finite() && self.static_gain > 0.0 && self.static_gain <= 10.0,
            &k("static_gain"),
            self.static_gain,
            "must be within (0, 10]",
        );
        c.check(
            self.natural_frequency_rad_s.is_finite()
                && self.natural_frequency_rad_s > 0.0
                && self.natural_frequency_rad_s <= 200.0,
            &k("natural_frequency_rad_s"),
            self.natural_frequency_rad_s,
            "must be within (0, 200]",
        );
        c.check(
            self.damping_ratio.is_finite() && self.damping_ratio > 0.0 && self.damping_ratio <= 5.0,
            &k("damping_ratio"),
            self.damping_ratio,
            "must be within (0, 5]",
        );
        c.within(
            &k("speed_time_constant_s"),
            self.speed_time_constant_s,
            0.0,
            5.0,
        );
        c.within(
            &k("wheel_speed_step_mm_s"),
            self.wheel_speed_step_mm_s,
            0.0,
            50.0,
        );
        c.within(&k("deadband_deg_s"), self.deadband_deg_s, 0.0, 20.0);
        c.check(
            self.slip.is_finite() && self.slip >= 0.0 && self.slip < 0.5,
            &k("slip"),
            self.slip,
            "must be within [0, 0.5)",
        );
        c.within_u64(&k("command_latency_ms"), self.command_latency_ms, 0, 1000);
        c.within_u64(&k("sip_latency_ms"), self.sip_latency_ms, 0, 1000);
    }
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

/// The horizontal optical flow of eq. (7), `ṙ_x = r_x v/Z − ω (λ + r_x²/λ)`, at the two image columns
/// `r_x1 = +r` (window 1) and `r_x2 = −r` (window 2) of a camera on the robot's axis, for the plant state
/// `s` at forward speed `v` in a straight, endless corridor of half-width `half_width` (m). `r` (sensor
/// m, > 0) and the focal length `λ` (m, > 0) are the camera's.
///
/// The ray through column `±r` leaves at `β = θ ± φ` from the corridor axis, `φ = atan(r/λ)`; it meets
/// the right wall (lateral distance `D − x̃`) when `sin β > 0` and the left wall (`D + x̃`) when
/// `sin β < 0`, at depth along the optical axis `1/Z = |sin β| / (distance · cos φ)` (`1/Z = 0` along
/// the axis). Near the centreline window 1 sees the right wall, `1/Z_R = (sin θ + ρ cos θ)/(D − x̃)`, and
/// window 2 the left one, `1/Z_L = (ρ cos θ − sin θ)/(D + x̃)`, `ρ = r/λ`. `None` when an argument is out
/// of range, the robot is outside the corridor, or a ray points backwards (`|β| ≥ π/2`).
pub fn corridor_flow(
    s: &PlantState,
    v: f64,
    half_width: f64,
    r: f64,
    focal_length: f64,
) -> Option<FlowMeasurement> {
    let ok = |x: f64| x.is_finite() && x > 0.0;
    if !(ok(half_width) && ok(r) && ok(focal_length) && v.is_finite() && s.theta.is_finite()) {
        return None;
    }
    let (dr, dl) = (half_width - s.x, half_width + s.x);
    if !(dr > 0.0 && dl > 0.0) {
        return None;
    }
    let phi = (r / focal_length).atan();
    let inv_depth = |beta: f64| -> Option<f64> {
        if beta.abs() >= std::f64::consts::FRAC_PI_2 {
            return None;
        }
        let sb = beta.sin();
        let dist = if sb >= 0.0 { dr } else { dl };
        Some(sb.abs() / (dist * phi.cos()))
    };
    let inv_z1 = inv_depth(s.theta + phi)?;
    let inv_z2 = inv_depth(s.theta - phi)?;
    let k = focal_length + r * r / focal_length;
    let m = FlowMeasurement {
        rdot_x1: r * v * inv_z1 - s.omega * k,
        rdot_x2: -r * v * inv_z2 - s.omega * k,
        r_x1: r,
        focal_length,
    };
    m.is_valid().then_some(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flow_at_the_centreline_is_symmetric_and_rotation_is_recovered() {
        // On the centreline heading straight, the flows are opposite and ω_f = ω exactly.
        let s = PlantState {
            omega: 0.05,
            ..PlantState::default()
        };
        let f = corridor_flow(&s, 0.2, 1.0, 1.2e-3, 5.4e-3).unwrap();
        let k = 5.4e-3 + 1.2e-3 * 1.2e-3 / 5.4e-3;
        assert!((f.rdot_x1 + f.rdot_x2 + 2.0 * 0.05 * k).abs() < 1e-15);
        assert!((f.omega_f().unwrap() - 0.05).abs() < 1e-12);
        // Right of centre the right wall is nearer: positive imbalance I = ω − ω_f.
        let s = PlantState {
            x: 0.3,
            ..PlantState::default()
        };
        let f = corridor_flow(&s, 0.2, 1.0, 1.2e-3, 5.4e-3).unwrap();
        let rho: f64 = 1.2e-3 / 5.4e-3;
        // 1/Z_R − 1/Z_L = ρ (1/0.7 − 1/1.3).
        let expected = 1.2e-3 * 0.2 * rho * (1.0 / 0.7 - 1.0 / 1.3) / (2.0 * k);
        assert!((f.imbalance(0.0).unwrap() - expected).abs() < 1e-15);
        assert!(expected > 0.0);
        // Heading right by more than φ, window 2 sees the right wall too: 1/Z₂ = sin(θ − φ)/(0.7 cos φ).
        let s = PlantState {
            x: 0.3,
            theta: 0.5,
            ..PlantState::default()
        };
        let f = corridor_flow(&s, 0.2, 1.0, 1.2e-3, 5.4e-3).unwrap();
        let phi = rho.atan();
        let inv_z2 = (0.5 - phi).sin() / (0.7 * phi.cos());
        assert!((f.rdot_x2 - (-1.2e-3 * 0.2 * inv_z2)).abs() < 1e-15);
        // Outside the corridor, or a ray pointing backwards: no measurement.
        let out = PlantState {
            x: 1.2,
            ..PlantState::default()
        };
        assert!(corridor_flow(&out, 0.2, 1.0, 1.2e-3, 5.4e-3).is_none());
        let back = PlantState {
            theta: 1.5,
            ..PlantState::default()
        };
        assert!(corridor_flow(&back, 0.2, 1.0, 1.2e-3, 5.4e-3).is_none());
    }

    #[test]
    fn rk4_matches_the_analytic_step_response() {
        // ω̈ + b ω̇ + a ω = k a ω_R from rest, ω_R = 1: ω(t) = k (1 − e^{−ζω_n t}(cos ω_d t +
        // ζ/√(1−ζ²) sin ω_d t)), ω_n = √a, ζ = b/(2√a), ω_d = ω_n √(1−ζ²).
        let m = RobotDynamics::default();
        let mut p = Plant::new(m, 1e-3, PlantState::default()).unwrap();
        p.step(0.0, 1.0, 0.5).unwrap();
        let wn = m.a.sqrt();
        let z = m.b / (2.0 * wn);
        let wd = wn * (1.0 - z * z).sqrt();
        let t: f64 = 0.5;
        let expected = m.k
            * (1.0
                - (-z * wn * t).exp()
                    * ((wd * t).cos() + z / (1.0 - z * z).sqrt() * (wd * t).sin()));
        assert!(
            (p.state().omega - expected).abs() < 1e-9,
            "{} vs {expected}",
            p.state().omega
        );
        assert!((p.time() - 0.5).abs() < 1e-15);
        assert!(p.step(f64::NAN, 0.0, 0.1).is_err());
        assert!(p.step(0.0, 0.0, -0.1).is_err());
    }
}
