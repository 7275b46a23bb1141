//! [`VisionParams`]: every parameter of the vision pipeline in one config section (`[vision]`), with the
//! paper's values as defaults.

use serde::{Deserialize, Serialize};

use crate::config::Checker;
use crate::vision::camera::CameraParams;
use crate::vision::flow::FlowParams;
use crate::vision::lines::LineParams;
use crate::vision::source::FaultParams;

/// The vision pipeline's parameters: the camera model, the perspective-line stage and the flow stage.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionParams {
    /// The pinhole camera on the robot (the paper's camera by default).
    pub camera: CameraParams,
    /// The perspective-line stage.
    pub lines: LineParams,
    /// The optical-flow stage.
    pub flow: FlowParams,
    /// Camera fault detection and reopening.
    pub faults: FaultParams,
}

impl VisionParams {
    /// Pushes a violation for every field out of its range (keys `{prefix}.camera.…`, `{prefix}.lines.…`, `{prefix}.flow.…`, `{prefix}.faults.…`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        self.camera.check(&format!("{prefix}.camera"), c);
        self.lines.check(&format!("{prefix}.lines"), c);
        self.flow.check(&format!("{prefix}.flow"), c);
        self.faults.check(&format!("{prefix}.faults"), c);
    }
}
