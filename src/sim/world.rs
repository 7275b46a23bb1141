//! The simulated world: the corridor, the robot's plant in it, its sonar ring, its odometry, and the
//! collision check. The robot emulator drives it with the velocities agvd commanded over P2OS; the
//! renderer draws the corridor from its pose; its ground truth goes to telemetry only.

use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::check::{Checker, Violation};
use crate::p2os::emulator::EmulatorParams;
use crate::p2os::model::{self, RobotModel};
use crate::p2os::robot::SONAR_COUNT;
use crate::runtime::stage::StopReason;
use crate::sim::plant::{Plant, PlantConfig, PlantError, PlantState};
use crate::sim::random::{SimRng, seeded};
use crate::sim::scene::{CorridorScene, Vibration};
use crate::sim::sonar::SonarModel;
use crate::vision::{CameraParams, RobotPose};

/// The `[world]` config section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// The robot's starting lateral offset x̃, m (positive right of centre).
    pub start_lateral_m: f64,
    /// The robot's starting heading θ, degrees (positive toward the right wall). In [−45, 45].
    pub start_heading_deg: f64,
    /// The robot's starting distance along the corridor, m. ≥ 0.5 (the start wall is at 0).
    pub start_along_m: f64,
    /// The plant's integration step, ms. In [0.1, 20].
    pub fine_step_ms: f64,
    /// Odometry noise: relative standard deviation of the measured speeds. In [0, 0.2].
    pub odometry_noise: f64,
    /// The robot's footprint for the collision check: width, m (P2DX: 0.381). In (0, 1).
    pub robot_width_m: f64,
    /// The robot's footprint: length, m (P2DX: 0.455). In (0, 1).
    pub robot_length_m: f64,
    /// The corridor: walls, surfaces, doors, lighting, camera noise.
    pub corridor: CorridorScene,
    /// The sonar model.
    pub sonar: SonarModel,
    /// The sub-model the simulated robot is (a name from `p2os::model`: p2dx, p2de, p3dx, ...): its
    /// SYNC2 subclass, its conversion factors in the SIPs and its sonar ring. Default `p2dx`.
    pub robot_model: String,
    /// The simulated robot's own drive: rotational dynamics (static gain, natural frequency,
    /// damping), translational response, wheel-speed quantisation, deadband, slip and link latencies.
    /// Separate from `controllers.dynamics`, the controller's model of the robot; the default, a P2DX-like
    /// firmware velocity loop, is not that model (see [`PlantConfig`]). `agvd robot-sim` serves the
    /// same plant.
    pub plant: PlantConfig,
    /// How much further up the simulated camera is tilted than `vision.camera.gamma_deg` says, degrees:
    /// a mounting error the vision stage does not know about. Default 0. In [−10, 10].
    pub camera_pitch_offset_deg: f64,
    /// The simulated camera's vibration: per-frame pitch and roll jitter and pitching on floor bumps
    /// (see [`Vibration`]). Off by default.
    pub vibration: Vibration,
    /// Threads the renderer splits each frame's rows over (0: one per core, at most 4). The frames are
    /// byte-identical whatever the number. In [0, 16]. Default 0.
    pub render_threads: u32,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            start_lateral_m: 0.3,
            start_heading_deg: 0.0,
            start_along_m: 1.0,
            fine_step_ms: 2.0,
            odometry_noise: 0.01,
            robot_width_m: 0.381,
            robot_length_m: 0.455,
            corridor: CorridorScene::paper_experiment(40.0),
            sonar: SonarModel::default(),
            robot_model: "p2dx".to_string(),
            plant: PlantConfig::default(),
            camera_pitch_offset_deg: 0.0,
            vibration: Vibration::default(),
            render_threads: 0,
        }
    }
}

impl WorldConfig {
    /// Pushes a violation for every bad field or relation, keys under `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        let half = self.corridor.width_m / 2.0;
        c.check(
            self.start_lateral_m.is_finite()
                && self.start_lateral_m.abs() + self.robot_width_m / 2.0 < half,
            &k("start_lateral_m"),
            self.start_lateral_m,
            &format!("the robot must start inside the corridor: |x̃| + width/2 < {half} m"),
        );
        c.within(&k("start_heading_deg"), self.start_heading_deg, -45.0, 45.0);
        c.check(
            self.start_along_m.is_finite()
                && self.start_along_m >= 0.5
                && self.start_along_m < self.corridor.length_m - 0.5,
            &k("start_along_m"),
            self.start_along_m,
            "must be within [0.5, corridor.length_m − 0.5]",
        );
        c.within(&k("fine_step_ms"), self.fine_step_ms, 0.1, 20.0);
        c.within(&k("odometry_noise"), self.odometry_noise, 0.0, 0.2);
        c.check(
            self.robot_width_m > 0.0
                && self.robot_width_m < 1.0
                && self.robot_width_m < self.corridor.width_m,
            &k("robot_width_m"),
            self.robot_width_m,
            "must be within (0, 1) and narrower than the corridor",
        );
        c.check(
            self.robot_length_m > 0.0 && self.robot_length_m < 1.0,
            &k("robot_length_m"),
            self.robot_length_m,
            "must be within (0, 1)",
        );
        self.corridor.check(&k("corridor"), c);
        self.vibration.check(&k("vibration"), c);
        c.within_u64(&k("render_threads"), u64::from(self.render_threads), 0, 16);
        self.sonar.check(&k("sonar"), c);
        self.plant.check(&k("plant"), c);
        c.within(
            &k("camera_pitch_offset_deg"),
            self.camera_pitch_offset_deg,
            -10.0,
            10.0,
        );
        c.check(
            model::find(&self.robot_model).is_some(),
            &k("robot_model"),
            &self.robot_model,
            &format!("must be one of {}", model::known_names()),
        );
    }

    /// The simulated camera: the configured one (`vision.camera`), tilted by
    /// `camera_pitch_offset_deg`. Its lens (`k1`, `k2`, `p1`, `p2`) is the configured one: the world
    /// renders through the coefficients the pipeline undistorts with.
    pub fn camera(&self, configured: &CameraParams) -> CameraParams {
        CameraParams {
            gamma_deg: configured.gamma_deg + self.camera_pitch_offset_deg,
            ..configured.clone()
        }
    }

    /// The simulated robot's P2OS side: sub-model `robot_model`, with the link latencies of
    /// `[world.plant]`.
    pub fn emulator_params(&self) -> EmulatorParams {
        EmulatorParams {
            command_latency_ms: self.plant.command_latency_ms,
            sip_latency_ms: self.plant.sip_latency_ms,
            ..EmulatorParams::for_model(self.model())
        }
    }

    /// The sub-model the simulated robot is (the P2DX when the name is unknown, which the config check
    /// rejects).
    pub fn model(&self) -> &'static RobotModel {
        model::find(&self.robot_model).unwrap_or_else(model::p2dx)
    }
}

/// The world's ground truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Pose in the world frame (x from the left wall).
    pub pose: RobotPose,
    /// Lateral offset x̃ = x − d/2, m.
    pub lateral_m: f64,
    /// True angular velocity ω (paper sign), rad/s.
    pub omega_rad_s: f64,
    /// True forward speed, m/s.
    pub speed_m_s: f64,
}

/// Why the simulated world cannot be built or stepped.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// A `[world]` value is out of its range (the first one found).
    #[error("world config: {} = {}: {}", .0.key, .0.value, .0.rule)]
    Config(Violation),
    /// The robot's plant refused its parameters or a step's inputs.
    #[error("the robot plant: {0}")]
    Plant(#[from] PlantError),
}

/// What the simulated world halts a run with ([`StopReason::Halted`]) when its robot touches a wall.
pub const COLLISION: &str = "collision with a wall";

/// Whether a run stopped because the simulated robot hit a wall.
pub fn is_collision(reason: Option<&StopReason>) -> bool {
    matches!(reason, Some(StopReason::Halted(why)) if why == COLLISION)
}

/// The simulated robot in its corridor.
pub struct World {
    config: WorldConfig,
    plant: Plant,
    speed: f64,
    rng: SimRng,
    collided: bool,
}

impl World {
    /// The world at its start pose; `seed` drives odometry noise and sonar noise.
    pub fn new(config: &WorldConfig, seed: u64) -> Result<World, WorldError> {
        let mut c = Checker::default();
        config.check("world", &mut c);
        if let Some(v) = c.violations.into_iter().next() {
            return Err(WorldError::Config(v));
        }
        let start = PlantState {
            x: config.start_lateral_m,
            y: config.start_along_m,
            theta: config.start_heading_deg.to_radians(),
            omega: 0.0,
            omega_dot: 0.0,
        };
        let plant = Plant::new(config.plant.dynamics(), config.fine_step_ms / 1000.0, start)?;
        Ok(World {
            config: config.clone(),
            plant,
            speed: 0.0,
            rng: seeded(seed ^ 0x574F_524C_4400),
            collided: false,
        })
    }

    /// What the drives make of a command: the deadband, then each wheel's speed set point rounded to
    /// the wheel-speed step (ω = (v_R − v_L)/2 × DiffConvFactor, the model's).
    fn drive_setpoint(&self, v: f64, omega_ref: f64) -> (f64, f64) {
        let p = &self.config.plant;
        let omega = if omega_ref.abs().to_degrees() < p.deadband_deg_s {
            0.0
        } else {
            omega_ref
        };
        let q = p.wheel_speed_step_mm_s;
        if q <= 0.0 {
            return (v, omega);
        }
        let diff = self.config.model().params.diff_conv_factor;
        // Wheel speeds in mm/s; the paper's ω is clockwise, so the left wheel runs faster for ω > 0.
        let half = omega / diff;
        let round = |mm_s: f64| (mm_s / q).round() * q;
        let (left, right) = (round(v * 1000.0 + half), round(v * 1000.0 - half));
        ((left + right) / 2000.0, (left - right) / 2.0 * diff)
    }

    /// The corridor.
    pub fn scene(&self) -> &CorridorScene {
        &self.config.corridor
    }

    /// Advances `dt` seconds with forward speed `v` (m/s) and commanded angular velocity `omega_ref`
    /// (paper sign, rad/s), as the robot's drives receive them. A robot that has hit a wall stays put.
    pub fn step(&mut self, v: f64, omega_ref: f64, dt: f64) -> Result<(), WorldError> {
        if self.collided || dt <= 0.0 {
            return Ok(());
        }
        let (v, omega_ref) = self.drive_setpoint(v, omega_ref);
        // The forward speed follows its target with a first-order lag (exact over the step), and the
        // robot moves (1 − slip) of what the wheels turn.
        let tau = self.config.plant.speed_time_constant_s;
        let v0 = self.speed;
        // The exponential's mean over the step drives the plant: the distance is exact.
        let (speed, mean) = if tau > 0.0 {
            let decay = (-dt / tau).exp();
            (
                v + (v0 - v) * decay,
                v + (v0 - v) * tau / dt * (1.0 - decay),
            )
        } else {
            (v, v)
        };
        self.speed = speed;
        let keep = 1.0 - self.config.plant.slip;
        self.plant.step(mean * keep, omega_ref * keep, dt)?;
        if self.touches_wall() {
            self.collided = true;
            tracing::error!(
                lateral_m = self.plant.state().x,
                "simulated robot hit a wall"
            );
        }
        Ok(())
    }

    /// True once the robot's footprint has touched a wall (the run then halts with [`COLLISION`]).
    pub fn collided(&self) -> bool {
        self.collided
    }

    fn touches_wall(&self) -> bool {
        let s = self.plant.state();
        let half = self.config.corridor.width_m / 2.0;
        let (sn, cs) = s.theta.sin_cos();
        let (hl, hw) = (
            self.config.robot_length_m / 2.0,
            self.config.robot_width_m / 2.0,
        );
        // Corner offsets across the corridor: forward axis (sin θ, cos θ), left axis (−cos θ, sin θ).
        [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)]
            .iter()
            .any(|&(f, l)| (s.x + f * sn - l * cs).abs() >= half)
    }

    /// The ground truth now.
    pub fn truth(&self) -> Truth {
        let s = self.plant.state();
        Truth {
            pose: RobotPose {
                x: s.x + self.config.corridor.width_m / 2.0,
                y: s.y,
                theta: s.theta,
            },
            lateral_m: s.x,
            omega_rad_s: s.omega,
            speed_m_s: self.speed * (1.0 - self.config.plant.slip),
        }
    }

    /// Odometry as the robot's encoders would report it: the wheels' speed and angular velocity (slip
    /// included: the encoders count what the wheels turn), with relative noise.
    pub fn odometry(&mut self) -> (f64, f64) {
        let t = self.truth();
        let n = self.config.odometry_noise;
        let keep = 1.0 - self.config.plant.slip;
        let (gv, gw): (f64, f64) = (
            self.rng.sample(StandardNormal),
            self.rng.sample(StandardNormal),
        );
        let v = t.speed_m_s / keep * (1.0 + n * gv);
        let w = t.omega_rad_s / keep * (1.0 + n * gw);
        (v, w)
    }

    /// One firing of sonar `i` (0..16), mm, or `None` (no echo).
    pub fn fire_sonar(&mut self, i: usize) -> Option<f64> {
        if i >= SONAR_COUNT {
            return None;
        }
        let pose = self.truth().pose;
        self.config.sonar.fire(
            &self.config.corridor,
            &pose,
            &self.config.model().sonar[i],
            &mut self.rng,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn driving_straight_keeps_the_offset_and_covers_the_distance() {
        let cfg = WorldConfig {
            start_lateral_m: 0.2,
            ..WorldConfig::default()
        };
        let mut w = World::new(&cfg, 1).unwrap();
        for _ in 0..100 {
            w.step(0.2, 0.0, 0.1).unwrap();
        }
        let t = w.truth();
        assert!((t.lateral_m - 0.2).abs() < 1e-12);
        // 10 s at 0.2 m/s from rest through the first-order lag τ: 0.2 (10 − τ (1 − e^{−10/τ})) m
        // further than the 1 m start.
        let tau = cfg.plant.speed_time_constant_s;
        let expected = 1.0 + 0.2 * (10.0 - tau * (1.0 - (-10.0 / tau).exp()));
        assert!(
            (t.pose.y - expected).abs() < 1e-9,
            "{} vs {expected}",
            t.pose.y
        );
        assert!((t.pose.x - 1.2).abs() < 1e-12);
        assert!(!w.collided());
    }

    #[test]
    fn heading_into_a_wall_is_a_collision_at_the_footprint_not_the_centre() {
        let cfg = WorldConfig {
            start_lateral_m: 0.0,
            start_heading_deg: 30.0,
            ..WorldConfig::default()
        };
        let mut w = World::new(&cfg, 1).unwrap();
        let mut t = 0.0;
        while !w.collided() && t < 60.0 {
            w.step(0.2, 0.0, 0.01).unwrap();
            t += 0.01;
        }
        assert!(w.collided());
        // At θ = 30° the front-right corner reaches x̃ = 1 m when the centre is at
        // 1 − (l/2 sin θ + w/2 cos θ) = 1 − (0.2275·0.5 + 0.1905·0.866) = 0.7212 m.
        let x = w.truth().lateral_m;
        assert!((x - 0.7212).abs() < 0.005, "{x}");
        // A collided robot does not move on.
        w.step(0.2, 0.0, 1.0).unwrap();
        assert_eq!(w.truth().lateral_m, x);
    }

    #[test]
    fn bad_start_is_rejected_with_the_key() {
        let cfg = WorldConfig {
            start_lateral_m: 0.95,
            ..WorldConfig::default()
        };
        let e = World::new(&cfg, 1).err().unwrap().to_string();
        assert!(e.contains("world.start_lateral_m"), "{e}");
    }
}
