//! The camera's faults: a camera wrapper that withholds, blanks or freezes frames while a camera fault
//! is active, and watches its own output as a V4L2 camera does.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::clock::Time;
use crate::pipeline::{Camera, CameraFault};
use crate::runtime::stats::Stats;
use crate::sim::random::SimRng;
use crate::vision::{Frame, GrayImage};
use rand::RngExt;

use super::config::FaultKind;
use super::plan::FaultPlan;

/// A camera with the plan's camera faults injected. When the plan has camera faults the wrapper also
/// watches its output for black and frozen frames ([`crate::vision::FaultMonitor`]), as a V4L2 camera
/// does, so that an injected black or frozen picture is reported as a camera fault.
pub struct FaultyCamera {
    inner: Box<dyn Camera>,
    plan: Arc<FaultPlan>,
    monitor: crate::vision::FaultMonitor,
    last: Option<Arc<GrayImage>>,
    rng: SimRng,
    seq: u64,
    injected: Arc<AtomicU64>,
    reopens: Arc<AtomicU64>,
}

impl FaultyCamera {
    /// Wraps `inner`; `monitor` gives the black and frozen thresholds (`[vision.faults]`). Counts
    /// `faults.camera.frames` (frames altered or withheld) and `faults.camera.reopens` (reopens that
    /// succeeded).
    pub fn new(
        inner: Box<dyn Camera>,
        plan: Arc<FaultPlan>,
        monitor: &crate::vision::FaultParams,
        stats: &Stats,
    ) -> FaultyCamera {
        FaultyCamera {
            inner,
            rng: plan.rng(0x4341_4D45_5241),
            plan,
            monitor: crate::vision::FaultMonitor::new(monitor),
            last: None,
            seq: 0,
            injected: stats.counter("faults.camera.frames"),
            reopens: stats.counter("faults.camera.reopens"),
        }
    }

    fn blank(&mut self, like: &GrayImage, level: Option<u8>) -> Result<GrayImage, CameraFault> {
        let (w, h) = (like.width(), like.height());
        let data = match level {
            Some(v) => vec![v; w * h],
            // A featureless grey field with faint sensor noise (never twice the same).
            None => (0..w * h)
                .map(|_| 128 + self.rng.random_range(0..3u8))
                .collect(),
        };
        GrayImage::new(w, h, data).map_err(|e| CameraFault::Failed(format!("injected frame: {e}")))
    }
}

impl Camera for FaultyCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        if self.plan.active(FaultKind::CameraGone, now) {
            self.injected.fetch_add(1, Ordering::Relaxed);
            return Err(CameraFault::Failed(
                "injected fault: the camera disappeared".to_string(),
            ));
        }
        let mut frame = self.inner.grab(now)?;
        let plan = self.plan.clone();
        let image = if plan.active(FaultKind::CameraFrozen, now) {
            self.last.clone()
        } else if plan.active(FaultKind::CameraBlack, now) {
            Some(Arc::new(self.blank(&frame.image, Some(0))?))
        } else if plan.active(FaultKind::CameraPlain, now) {
            Some(Arc::new(self.blank(&frame.image, None)?))
        } else {
            None
        };
        match image {
            Some(img) => {
                self.injected.fetch_add(1, Ordering::Relaxed);
                frame.image = img;
            }
            None => self.last = Some(frame.image.clone()),
        }
        frame.seq = self.seq;
        self.seq += 1;
        self.monitor
            .check(&frame.image)
            .map_err(|e| CameraFault::Failed(format!("camera (fault monitor): {e}")))?;
        Ok(frame)
    }

    fn reopen(&mut self, now: Time) -> Result<(), CameraFault> {
        if self.plan.active(FaultKind::CameraGone, now) {
            return Err(CameraFault::Failed(
                "injected fault: no camera to reopen".to_string(),
            ));
        }
        self.inner.reopen(now)?;
        // The monitor keeps the last picture: a camera still delivering the frozen frame after the
        // reopen is caught at its first frame, not after `frozen_after` more.
        self.reopens.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
}
