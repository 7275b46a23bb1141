//! The messages that flow between the daemon's stages, one way: sources → estimators → control → link.
//!
//! All are small `Copy` values stamped with the [`Time`] of the measurement they come from (not the time
//! they were computed), so that the control stage can age them out.

use crate::clock::Time;
use crate::control::FlowMeasurement;
use crate::fusion::PostureMeasurement;
use crate::runtime::stage::Stamped;

/// A posture estimate (x̃, θ in the convention of `method.md`) from one source: the sonar pairs or the
/// perspective lines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureSample {
    /// When the underlying measurement was taken.
    pub stamp: Time,
    /// The source's sequence number (frame or SIP).
    pub seq: u64,
    /// The estimate, or `None` when the source judged itself invalid (no lines, an open door...).
    pub posture: Option<PostureMeasurement>,
    /// The source's own quality in [0, 1] (1: best); informational, the fusion uses running variances.
    pub quality: f64,
    /// The camera's pitch that the vision measured (radians, negative down), for telemetry; `None` for
    /// the sonar and when not measured.
    pub pitch_rad: Option<f64>,
}

impl Stamped for PostureSample {
    fn stamp(&self) -> Time {
        self.stamp
    }
}

/// The optical-flow stage's output for one frame pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowSample {
    /// Stamp of the newer frame of the pair.
    pub stamp: Time,
    /// Sequence number of the newer frame.
    pub seq: u64,
    /// The two windows' flows, or `None` when too few features were tracked (a plain wall).
    pub flow: Option<FlowMeasurement>,
    /// Good tracks in the two windows (left, right).
    pub tracks: [u32; 2],
}

impl Stamped for FlowSample {
    fn stamp(&self) -> Time {
        self.stamp
    }
}

/// What the robot link decoded from one SIP: the sonar posture and the odometry the controllers need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSample {
    /// When the SIP arrived.
    pub stamp: Time,
    /// The SIP's sequence number since the link opened.
    pub seq: u64,
    /// The sonar posture estimate (x̃₁, θ₁), with its validity.
    pub sonar: PostureSample,
    /// Measured angular velocity ω in the paper's convention (rad/s, clockwise positive).
    pub omega_rad_s: f64,
    /// Measured forward speed, m/s.
    pub speed_m_s: f64,
    /// Motors enabled, as the robot reports.
    pub motors_enabled: bool,
}

impl Stamped for RobotSample {
    fn stamp(&self) -> Time {
        self.stamp
    }
}

/// The simulator's ground truth, published for telemetry only (never read by the controllers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Simulation time of the pose.
    pub stamp: Time,
    /// True lateral offset x̃, m.
    pub lateral_m: f64,
    /// True heading θ, rad.
    pub heading_rad: f64,
    /// Distance driven along the corridor, m.
    pub along_m: f64,
}

impl Stamped for TruthSample {
    fn stamp(&self) -> Time {
        self.stamp
    }
}

/// A motion command for the robot link, in the paper's convention (the link converts to P2OS units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityCommand {
    /// The control tick that produced it.
    pub stamp: Time,
    /// Forward speed v, m/s.
    pub speed_m_s: f64,
    /// Angular velocity ω, rad/s, clockwise positive (the paper's sign).
    pub omega_rad_s: f64,
}

impl VelocityCommand {
    /// Zero velocity, stamped `stamp`.
    pub fn stop(stamp: Time) -> VelocityCommand {
        VelocityCommand {
            stamp,
            speed_m_s: 0.0,
            omega_rad_s: 0.0,
        }
    }

    /// True for a zero-velocity command.
    pub fn is_stop(&self) -> bool {
        self.speed_m_s == 0.0 && self.omega_rad_s == 0.0
    }
}

impl Stamped for VelocityCommand {
    fn stamp(&self) -> Time {
        self.stamp
    }
}
