//! The simulated camera: the corridor renderer behind the [`FrameSource`] trait, rendering the pose the
//! simulator gives for each grab.

use std::sync::Arc;

use crate::clock::Time;
use crate::sim::render::Renderer;
use crate::vision::camera::RobotPose;
use crate::vision::{Frame, FrameSource, VisionError};

/// The corridor renderer as a camera: each grab renders the pose the pose function gives for `now`.
pub struct RenderSource {
    renderer: Renderer,
    pose: Box<dyn FnMut(Time) -> RobotPose + Send>,
    seq: u64,
}

impl RenderSource {
    /// A source rendering `renderer`'s corridor at `pose(now)` (e.g. the simulator's true pose).
    pub fn new(renderer: Renderer, pose: Box<dyn FnMut(Time) -> RobotPose + Send>) -> RenderSource {
        RenderSource {
            renderer,
            pose,
            seq: 0,
        }
    }

    /// The renderer (its scene and camera; ground truth through `hit_at` and `depth_map`).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }
}

impl FrameSource for RenderSource {
    fn grab(&mut self, now: Time) -> Result<Frame, VisionError> {
        let pose = (self.pose)(now);
        // The sequence number keys the sensor noise: every frame has fresh noise, deterministically.
        let img = self.renderer.render(&pose, self.seq)?;
        let frame = Frame {
            seq: self.seq,
            stamp: now,
            image: Arc::new(img),
        };
        self.seq += 1;
        Ok(frame)
    }

    fn reopen(&mut self) -> Result<(), VisionError> {
        Ok(())
    }

    fn describe(&self) -> String {
        let (w, h) = self.renderer.camera().image_size();
        format!("rendered corridor camera ({w}x{h})")
    }
}
