//! What a control tick adds to a recording beside its telemetry row: each stage's estimate and the
//! commands as the tick used them, and the robot's pose in the corridor as `foxglove.FrameTransform`s,
//! so that Foxglove plots the estimates by name and draws the robot in its 3D panel.
//!
//! The corridor frame `corridor` has x along the corridor axis (the direction of travel), y to the
//! left, z up (ROS's convention); `robot` is the simulator's true pose (simulation only) and
//! `robot_estimate` the fused estimate, placed along the corridor by the truth when there is one,
//! else by the odometry's distance. Both have x forward: a lateral offset x̃ (positive right) is
//! y = −x̃, a heading θ (positive toward the right wall) a yaw of −θ.

use super::foxglove::{FrameTransform, Quaternion, Vector3};
use super::schema::{CommandMsg, EstimateMsg, Timestamp};
use super::{Recorder, Topic};
use crate::clock::Time;
use crate::pipeline::TelemetryRow;

/// The parent frame of the robot's transforms.
pub const CORRIDOR_FRAME: &str = "corridor";
/// The true pose's frame (simulation).
pub const ROBOT_FRAME: &str = "robot";
/// The fused estimate's frame.
pub const ESTIMATE_FRAME: &str = "robot_estimate";

/// Publishes each tick's estimates, commands and poses; keeps the odometry's distance.
#[derive(Debug, Default)]
pub struct TickPublisher {
    along_m: f64,
    last_time_s: Option<f64>,
    /// The corridor drawn on `/agvd/scene` (length, width, m), and when it was last published.
    corridor: Option<(f64, f64)>,
    scene_at_s: Option<f64>,
}

fn transform(
    at: Time,
    child: &str,
    along_m: f64,
    lateral_m: f64,
    heading_rad: f64,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(Timestamp::from_nanos(at.as_nanos())),
        parent_frame_id: CORRIDOR_FRAME.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(Vector3 {
            x: along_m,
            y: -lateral_m,
            z: 0.0,
        }),
        rotation: Some(Quaternion::yaw(-heading_rad)),
    }
}

/// The scene is published again this often (s of run time), for a live viewer that joins late.
const SCENE_PERIOD_S: f64 = 1.0;

impl TickPublisher {
    /// Also draws the corridor, `length_m` long and `width_m` wide, on `/agvd/scene`.
    pub fn with_corridor(length_m: f64, width_m: f64) -> TickPublisher {
        TickPublisher {
            corridor: Some((length_m, width_m)),
            ..TickPublisher::default()
        }
    }

    /// Publishes what `row`, written at `now`, says beside itself.
    pub fn publish(&mut self, rec: &Recorder, now: Time, row: &TelemetryRow) {
        if let (Some(prev), Some(v)) = (self.last_time_s, row.speed_meas_m_s) {
            self.along_m += v * (row.time_s - prev).max(0.0);
        }
        self.last_time_s = Some(row.time_s);
        if let Some((length, width)) = self.corridor
            && self
                .scene_at_s
                .is_none_or(|t| row.time_s - t >= SCENE_PERIOD_S)
        {
            self.scene_at_s = Some(row.time_s);
            let scene = super::scene::corridor(now, length, width);
            rec.publish(Topic::Scene, now, now, &scene);
        }
        let r = row;
        let estimates = [
            (
                Topic::SonarEstimate,
                EstimateMsg {
                    lateral_m: r.sonar_lateral_m,
                    heading_rad: r.sonar_heading_rad,
                    lateral_var_m2: r.sonar_lateral_var_m2,
                    heading_var_rad2: r.sonar_heading_var_rad2,
                    fresh: Some(r.sonar_fresh),
                    age_ms: r.sonar_age_ms,
                    ..EstimateMsg::default()
                },
            ),
            (
                Topic::VisionEstimate,
                EstimateMsg {
                    lateral_m: r.vision_lateral_m,
                    heading_rad: r.vision_heading_rad,
                    lateral_var_m2: r.vision_lateral_var_m2,
                    heading_var_rad2: r.vision_heading_var_rad2,
                    fresh: Some(r.vision_fresh),
                    age_ms: r.vision_age_ms,
                    pitch_rad: r.vision_pitch_rad,
                    ..EstimateMsg::default()
                },
            ),
            (
                Topic::FlowEstimate,
                EstimateMsg {
                    fresh: Some(r.flow_fresh),
                    age_ms: r.flow_age_ms,
                    flow_left_m_s: r.flow_left_m_s,
                    flow_right_m_s: r.flow_right_m_s,
                    ..EstimateMsg::default()
                },
            ),
            (
                Topic::FusedEstimate,
                EstimateMsg {
                    lateral_m: r.fused_lateral_m,
                    heading_rad: r.fused_heading_rad,
                    lateral_var_m2: r.fused_lateral_var_m2,
                    heading_var_rad2: r.fused_heading_var_rad2,
                    ..EstimateMsg::default()
                },
            ),
        ];
        for (topic, e) in &estimates {
            rec.publish(*topic, now, now, e);
        }
        let command = CommandMsg {
            omega_flow_rad_s: r.omega_flow_rad_s,
            omega_posture_rad_s: r.omega_posture_rad_s,
            weight_flow: r.weight_flow,
            weight_posture: r.weight_posture,
            omega_cmd_rad_s: r.omega_cmd_rad_s,
            speed_cmd_m_s: r.speed_cmd_m_s,
            omega_meas_rad_s: r.omega_meas_rad_s,
            speed_meas_m_s: r.speed_meas_m_s,
            saturated: r.saturated,
            stop: r.stop,
            blind: r.blind,
            recovering: r.recovering,
        };
        rec.publish(Topic::Command, now, now, &command);
        if let (Some(y), Some(x), Some(th)) = (r.true_along_m, r.true_lateral_m, r.true_heading_rad)
        {
            rec.publish(
                Topic::Transform,
                now,
                now,
                &transform(now, ROBOT_FRAME, y, x, th),
            );
        }
        if let (Some(x), Some(th)) = (r.fused_lateral_m, r.fused_heading_rad) {
            let along = r.true_along_m.unwrap_or(self.along_m);
            let t = transform(now, ESTIMATE_FRAME, along, x, th);
            rec.publish(Topic::Transform, now, now, &t);
        }
    }
}
