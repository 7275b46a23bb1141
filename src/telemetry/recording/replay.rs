//! The sources a replay plugs into the pipeline in place of the robot, the camera and the simulator
//! (see [`super::reader::Recording`]): under the virtual clock the link reads the recorded bytes at
//! the times they were first read, the camera delivers the recorded frames with their stamps, and the
//! recorded ground truth goes to telemetry. For a simulated recording the telemetry is byte-identical
//! to the recording run's.

use std::path::Path;
use std::time::Duration;

use super::FrameStream;
use crate::clock::{Clock, Time, Wake};
use crate::p2os::transport::{Transport, TransportError};
use crate::pipeline::{Camera, CameraFault, TruthSample};
use crate::runtime::chan::Sender;
use crate::runtime::stage::Ctx;
use crate::vision::Frame;

/// The recorded robot: each read returns the next recorded bytes once the clock reaches their time.
/// What the link writes is discarded (the recorded robot cannot answer anew).
pub struct ReplayTransport {
    chunks: std::vec::IntoIter<(Time, Vec<u8>)>,
    next: Option<(Time, Vec<u8>)>,
    clock: Clock,
    closed: bool,
    name: String,
}

impl ReplayTransport {
    /// Replays `chunks` on `clock`.
    pub fn new(chunks: Vec<(Time, Vec<u8>)>, clock: Clock, file: &Path) -> ReplayTransport {
        let mut chunks = chunks.into_iter();
        let next = chunks.next();
        ReplayTransport {
            chunks,
            next,
            clock,
            closed: false,
            name: format!("replay:{}", file.display()),
        }
    }
}

impl Transport for ReplayTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        if self.closed {
            return Err(TransportError::closed(self.name.as_str()));
        }
        let deadline = self.clock.now() + timeout;
        let Some((at, _)) = &self.next else {
            // The recording is over: the robot falls silent.
            self.clock.sleep_until(deadline);
            return Ok(0);
        };
        if *at > deadline {
            self.clock.sleep_until(deadline);
            return Ok(0);
        }
        if self.clock.sleep_until(*at) == Wake::Halted {
            return Err(TransportError::closed(self.name.as_str()));
        }
        let Some((at, mut data)) = self.next.take() else {
            return Ok(0);
        };
        let n = buf.len().min(data.len());
        buf[..n].copy_from_slice(&data[..n]);
        if n < data.len() {
            data.drain(..n);
            self.next = Some((at, data));
        } else {
            self.next = self.chunks.next();
        }
        Ok(n)
    }
    fn write_all(&mut self, _bytes: &[u8]) -> Result<(), TransportError> {
        if self.closed {
            return Err(TransportError::closed(self.name.as_str()));
        }
        Ok(())
    }
    fn reopen(&mut self) -> Result<(), TransportError> {
        Err(TransportError::Reopen {
            endpoint: self.name.clone(),
            reason: "a recording cannot be reopened",
        })
    }
    fn close(&mut self) {
        self.closed = true;
    }
    fn describe(&self) -> &str {
        &self.name
    }
}

/// The recorded frames as a camera.
pub struct ReplayCamera {
    frames: FrameStream,
}

impl ReplayCamera {
    /// Replays `frames` in order, refusing a frame of more than `max_image_pixels` pixels
    /// (`vision.max_image_pixels`).
    pub fn new(mut frames: FrameStream, max_image_pixels: u64) -> ReplayCamera {
        frames.set_max_image_pixels(max_image_pixels);
        ReplayCamera { frames }
    }
}

impl Camera for ReplayCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        match self.frames.next_frame() {
            Ok(Some(frame)) => {
                if frame.stamp != now {
                    tracing::debug!(stamp = %frame.stamp, %now, "replayed frame off its original capture time");
                }
                Ok(frame)
            }
            Ok(None) => Err(CameraFault::EndOfInput),
            Err(e) => Err(CameraFault::Failed(e.to_string())),
        }
    }
    fn reopen(&mut self, _now: Time) -> Result<(), CameraFault> {
        Ok(())
    }
}

/// The stage that publishes the recorded ground truth at its times.
pub fn truth_stage(ctx: &Ctx, truth: Vec<TruthSample>, out: Sender<TruthSample>) {
    for t in truth {
        if ctx.stop.is_requested() || ctx.clock.sleep_until(t.stamp) == Wake::Halted {
            break;
        }
        if out.send(t).is_err() {
            break;
        }
    }
}
