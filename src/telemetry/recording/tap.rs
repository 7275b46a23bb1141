//! The taps that feed a recording: wrappers around the robot link's transport, the camera and the
//! telemetry sink that hand what passes through them to a [`Recorder`] and pass it on unchanged.

use std::time::Duration;

use super::Recorder;
use crate::clock::Time;
use crate::p2os::transport::{Transport, TransportError};
use crate::pipeline::{Camera, CameraFault, TelemetrySink};
use crate::telemetry::TelemetryRow;
use crate::vision::Frame;

/// A transport that records every byte it reads (with the clock time the read returned) and every
/// byte it writes.
pub struct RecordingTransport {
    inner: Box<dyn Transport>,
    rec: Recorder,
}

impl RecordingTransport {
    /// Records `inner`'s traffic into `rec`.
    pub fn new(inner: Box<dyn Transport>, rec: Recorder) -> RecordingTransport {
        RecordingTransport { inner, rec }
    }
}

impl Transport for RecordingTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let n = self.inner.read(buf, timeout)?;
        if n > 0 {
            self.rec.robot_rx(self.rec.clock().now(), &buf[..n]);
        }
        Ok(n)
    }
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.rec.robot_tx(self.rec.clock().now(), bytes);
        self.inner.write_all(bytes)
    }
    fn reopen(&mut self) -> Result<(), TransportError> {
        self.inner.reopen()
    }
    fn close(&mut self) {
        self.inner.close();
    }
    fn describe(&self) -> &str {
        self.inner.describe()
    }
}

/// A camera that records every frame it delivers.
pub struct RecordingCamera {
    inner: Box<dyn Camera>,
    rec: Recorder,
}

impl RecordingCamera {
    /// Records `inner`'s frames into `rec`.
    pub fn new(inner: Box<dyn Camera>, rec: Recorder) -> RecordingCamera {
        RecordingCamera { inner, rec }
    }
}

impl Camera for RecordingCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        let frame = self.inner.grab(now)?;
        self.rec.frame(now, frame.seq, frame.stamp, &frame.image);
        Ok(frame)
    }
    fn reopen(&mut self, now: Time) -> Result<(), CameraFault> {
        self.inner.reopen(now)
    }
}

/// A telemetry sink that records every row (at the clock's time of writing) and passes it on.
pub struct RecordingSink {
    inner: Box<dyn TelemetrySink>,
    rec: Recorder,
}

impl RecordingSink {
    /// Records the rows written to `inner` into `rec`.
    pub fn new(inner: Box<dyn TelemetrySink>, rec: Recorder) -> RecordingSink {
        RecordingSink { inner, rec }
    }
}

impl TelemetrySink for RecordingSink {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), String> {
        self.rec.telemetry(self.rec.clock().now(), row);
        self.inner.write(row)
    }
    fn flush(&mut self) -> Result<(), String> {
        self.inner.flush()
    }
}
