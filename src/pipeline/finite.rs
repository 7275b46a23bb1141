//! Non-finite values are a fault, not a number: the checks at the stage boundaries. An estimate that
//! holds a NaN or an infinity is turned into "invalid" for its source (its estimate `None`) and
//! counted as `faults.nonfinite.<stage>`; a non-finite command becomes a stop (VEL 0, RVEL 0), also
//! counted. The graph applies them where a message leaves its stage (`super::graph`); the control
//! loop checks its own internal boundaries (stage 1, the controllers, stage 2) and the control stage
//! publishes those counts under the same prefix (`daemon::adapters::ControlStage::with_stats`).

use super::msg::{FlowSample, PostureSample, RobotSample, VelocityCommand};

/// The counters' names, one per stage boundary.
pub mod counter {
    /// A sonar posture estimate (the link stage's, or one the control loop brought to its tick).
    pub const SONAR: &str = "faults.nonfinite.sonar";
    /// A SIP's odometric ω or v (the rate estimator refuses the sample).
    pub const ODOMETRY: &str = "faults.nonfinite.odometry";
    /// A perspective-lines estimate (the lines stage's, or one the control loop brought to its tick).
    pub const VISION: &str = "faults.nonfinite.vision";
    /// An optical-flow measurement (the flow stage's).
    pub const FLOW: &str = "faults.nonfinite.flow";
    /// Stage 1: the fused state or covariance, or a non-finite value inside the filter.
    pub const STATE: &str = "faults.nonfinite.state";
    /// The posture controller's desired rotation or command.
    pub const POSTURE_CONTROLLER: &str = "faults.nonfinite.posture_controller";
    /// The flow controller's ω_f, imbalance or command.
    pub const FLOW_CONTROLLER: &str = "faults.nonfinite.flow_controller";
    /// Stage 2: the fused command, or a non-finite value inside the command fusion.
    pub const COMMAND_FUSION: &str = "faults.nonfinite.command_fusion";
    /// The command handed to the robot link (replaced by a stop).
    pub const COMMAND: &str = "faults.nonfinite.command";
}

/// A message whose estimate can be turned into "invalid" when it is not finite.
pub trait Finite {
    /// Turns every non-finite estimate the message carries into `None`; returns whether there was one.
    fn invalidate_nonfinite(&mut self) -> bool;
}

impl Finite for PostureSample {
    /// The posture (x̃ when present, θ) and the measured pitch; a non-finite quality becomes 0.
    fn invalidate_nonfinite(&mut self) -> bool {
        let mut found = false;
        if self.posture.is_some_and(|p| !p.is_finite()) {
            self.posture = None;
            found = true;
        }
        if self.pitch_rad.is_some_and(|p| !p.is_finite()) {
            self.pitch_rad = None;
            found = true;
        }
        if !self.quality.is_finite() {
            self.quality = 0.0;
            found = true;
        }
        found
    }
}

impl Finite for FlowSample {
    /// Both windows' flows, the window column and the focal length.
    fn invalidate_nonfinite(&mut self) -> bool {
        let bad = self.flow.is_some_and(|f| !f.is_finite());
        if bad {
            self.flow = None;
        }
        bad
    }
}

/// What was not finite in a robot sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RobotFaults {
    /// The sonar posture (now `None`).
    pub sonar: bool,
    /// The odometric ω or v (left as they are: the control loop's rate estimator refuses the sample,
    /// and the telemetry shows the value the robot reported).
    pub odometry: bool,
}

/// Invalidates a robot sample's non-finite sonar posture and reports a non-finite odometry.
pub fn check_robot(sample: &mut RobotSample) -> RobotFaults {
    RobotFaults {
        sonar: sample.sonar.invalidate_nonfinite(),
        odometry: !(sample.omega_rad_s.is_finite() && sample.speed_m_s.is_finite()),
    }
}

/// `cmd` when both its speed and rotation are finite; otherwise a stop with its stamp.
pub fn finite_command(cmd: VelocityCommand) -> Result<VelocityCommand, VelocityCommand> {
    if cmd.speed_m_s.is_finite() && cmd.omega_rad_s.is_finite() {
        Ok(cmd)
    } else {
        Err(VelocityCommand::stop(cmd.stamp))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Time;
    use crate::control::FlowMeasurement;
    use crate::fusion::PostureMeasurement;

    fn posture(x: Option<f64>, theta: f64) -> PostureSample {
        PostureSample {
            stamp: Time::from_nanos(200_000_000),
            seq: 4,
            posture: Some(PostureMeasurement { x, theta }),
            quality: 0.75,
            pitch_rad: Some(-0.087),
        }
    }

    #[test]
    fn a_finite_posture_passes_unchanged_and_a_heading_alone_is_finite() {
        for s in [posture(Some(0.12), -0.03), posture(None, 0.2)] {
            let mut t = s;
            assert!(!t.invalidate_nonfinite());
            assert_eq!(t, s);
        }
    }

    #[test]
    fn a_non_finite_posture_component_makes_the_posture_invalid_and_keeps_the_rest() {
        for (x, theta) in [
            (Some(f64::NAN), 0.1),
            (Some(f64::INFINITY), 0.1),
            (Some(0.1), f64::NEG_INFINITY),
            (None, f64::NAN),
        ] {
            let mut s = posture(x, theta);
            assert!(s.invalidate_nonfinite(), "{x:?} {theta}");
            assert_eq!(s.posture, None);
            assert_eq!(s.pitch_rad, Some(-0.087));
            assert_eq!((s.seq, s.quality), (4, 0.75));
        }
        let mut s = PostureSample {
            pitch_rad: Some(f64::NAN),
            quality: f64::INFINITY,
            ..posture(Some(0.05), 0.01)
        };
        assert!(s.invalidate_nonfinite());
        assert_eq!(
            s.posture,
            Some(PostureMeasurement {
                x: Some(0.05),
                theta: 0.01
            })
        );
        assert_eq!((s.pitch_rad, s.quality), (None, 0.0));
    }

    #[test]
    fn a_flow_with_any_non_finite_field_is_invalid() {
        let good = FlowMeasurement {
            rdot_x1: 1.5e-4,
            rdot_x2: -1.2e-4,
            r_x1: -8e-4,
            focal_length: 0.0054,
        };
        let sample = |flow| FlowSample {
            stamp: Time::ZERO,
            seq: 1,
            flow: Some(flow),
            tracks: [12, 9],
        };
        let mut s = sample(good);
        assert!(!s.invalidate_nonfinite());
        assert_eq!(s.flow, Some(good));
        for bad in [
            FlowMeasurement {
                rdot_x1: f64::NAN,
                ..good
            },
            FlowMeasurement {
                rdot_x2: f64::INFINITY,
                ..good
            },
            FlowMeasurement {
                r_x1: f64::NEG_INFINITY,
                ..good
            },
            FlowMeasurement {
                focal_length: f64::NAN,
                ..good
            },
        ] {
            let mut s = sample(bad);
            assert!(s.invalidate_nonfinite(), "{bad:?}");
            assert_eq!(s.flow, None);
            assert_eq!(s.tracks, [12, 9]);
        }
    }

    #[test]
    fn a_robot_sample_loses_its_non_finite_sonar_and_reports_its_odometry() {
        let sample = RobotSample {
            stamp: Time::ZERO,
            seq: 0,
            sonar: posture(Some(f64::NAN), 0.0),
            omega_rad_s: 0.1,
            speed_m_s: 0.2,
            motors_enabled: true,
        };
        let mut s = sample;
        assert_eq!(
            check_robot(&mut s),
            RobotFaults {
                sonar: true,
                odometry: false
            }
        );
        assert_eq!(s.sonar.posture, None);
        let mut s = RobotSample {
            sonar: posture(Some(0.3), 0.0),
            speed_m_s: f64::INFINITY,
            ..sample
        };
        assert_eq!(
            check_robot(&mut s),
            RobotFaults {
                sonar: false,
                odometry: true
            }
        );
        assert!(s.sonar.posture.is_some());
        assert_eq!(s.speed_m_s, f64::INFINITY);
    }

    #[test]
    fn a_non_finite_command_becomes_a_stop_with_its_stamp() {
        let at = Time::from_nanos(1_400_000_000);
        let ok = VelocityCommand {
            stamp: at,
            speed_m_s: 0.2,
            omega_rad_s: -0.35,
        };
        assert_eq!(finite_command(ok), Ok(ok));
        for (v, w) in [
            (f64::NAN, 0.0),
            (0.2, f64::INFINITY),
            (f64::NEG_INFINITY, f64::NAN),
        ] {
            let stop = finite_command(VelocityCommand {
                stamp: at,
                speed_m_s: v,
                omega_rad_s: w,
            })
            .unwrap_err();
            assert!(stop.is_stop());
            assert_eq!(stop.stamp, at);
        }
    }
}
