//! [`VisionPipeline`]: the whole per-frame vision (perspective lines and lateral flow) behind one call, as
//! the runtime's vision stage and the benchmarks run it.

use crate::vision::camera::CameraModel;
use crate::vision::flow::{FlowEstimate, FlowTracker};
use crate::vision::lines::{LineDetector, LineEstimate};
use crate::vision::undistort::Undistorter;
use crate::vision::{Frame, VisionError, VisionParams};

/// Both measurements of one frame, with the frame's stamp and sequence number inside each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionEstimate {
    /// The posture measurement (θ₂, x̃₂) from the floor–wall lines.
    pub lines: LineEstimate,
    /// The lateral flow (ṙ_x1, ṙ_x2, ω_f).
    pub flow: FlowEstimate,
}

/// The line detector and the flow tracker for one camera (and, for a distorting lens, the
/// undistortion both see the frames through).
#[derive(Debug)]
pub struct VisionPipeline {
    lines: LineDetector,
    flow: FlowTracker,
    undistort: Option<Undistorter>,
}

impl VisionPipeline {
    /// Builds both stages from the parameters for a corridor `corridor_width_m` wide (fails on any
    /// parameter out of range).
    pub fn new(
        params: &VisionParams,
        corridor_width_m: f64,
    ) -> Result<VisionPipeline, VisionError> {
        let camera = CameraModel::new(&params.camera)?;
        Ok(VisionPipeline {
            lines: LineDetector::new(&params.lines, &params.vanishing, &camera, corridor_width_m)?,
            flow: FlowTracker::new(&params.flow, &camera)?,
            undistort: Undistorter::new(&camera),
        })
    }

    /// Measures one frame (the flow is between the previous frame given and this one). With a
    /// distorting lens the frame is undistorted first; a frame of the wrong size is measured as it is
    /// (both stages then report it invalid).
    pub fn process(&mut self, frame: &Frame) -> VisionEstimate {
        let undistorted = self
            .undistort
            .as_ref()
            .and_then(|u| u.undistort_frame(frame).ok());
        let frame = undistorted.as_ref().unwrap_or(frame);
        VisionEstimate {
            lines: self.lines.process(frame),
            flow: self.flow.process(frame),
        }
    }

    /// Forgets the previous frame in both stages (after a camera fault or reopening).
    pub fn reset(&mut self) {
        self.lines.reset();
        self.flow.reset();
    }

    /// The line stage.
    pub fn lines(&self) -> &LineDetector {
        &self.lines
    }

    /// The flow stage.
    pub fn flow(&self) -> &FlowTracker {
        &self.flow
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;
    use std::sync::Arc;

    use super::*;
    use crate::clock::Time;
    use crate::vision::GrayImage;

    #[test]
    fn both_stages_on_rendered_frames() {
        // The recorded textured stretch (`fixtures/frames`, rendered by the simulator) with its truth:
        // `truth.csv` columns 5 and 6 are θ and x̃.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/frames/640x480/textured");
        let truth = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
        let params = VisionParams::default();
        let mut p = VisionPipeline::new(&params, 2.0).unwrap();
        for (k, row) in truth.lines().skip(1).take(3).enumerate() {
            let cols: Vec<&str> = row.split(',').collect();
            let (theta, x_tilde): (f64, f64) = (cols[5].parse().unwrap(), cols[6].parse().unwrap());
            let k = k as u64;
            let e = p.process(&Frame {
                seq: k,
                stamp: Time::from_millis(200 * k),
                image: Arc::new(GrayImage::load(&dir.join(cols[1])).unwrap()),
            });
            assert_eq!((e.lines.seq, e.flow.seq), (k, k));
            let m = e.lines.measurement.unwrap();
            assert!((m.heading_rad - theta).abs() < 0.5f64.to_radians());
            assert!((m.lateral_offset_m().unwrap() - x_tilde).abs() < 0.02);
            assert_eq!(e.flow.valid(), k > 0);
        }
        let mut bad = VisionParams::default();
        bad.flow.min_tracks = 0;
        assert!(VisionPipeline::new(&bad, 2.0).is_err());
    }
}
