//! The taps that feed a recording: wrappers around the robot link's transport, the camera and the
//! telemetry sink that hand what passes through them to a [`Recorder`] and pass it on unchanged, and
//! the per-frame overlay and per-SIP sonar ranges the line stage and the link record.

use std::time::Duration;

use super::foxglove::{
    CircleAnnotation, Color, ImageAnnotations, LINE_LIST, Point2, PointsAnnotation, TextAnnotation,
};
use super::schema::{SonarRanges, Timestamp};
use super::ticks::TickPublisher;
use super::{Recorder, Topic};
use crate::clock::Time;
use crate::p2os::sonar_table::SonarTable;
use crate::p2os::transport::{Transport, TransportError};
use crate::pipeline::{Camera, CameraFault, TelemetrySink};
use crate::pipeline::{SinkError, TelemetryRow};
use crate::vision::{Frame, LineEstimate};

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

/// A telemetry sink that records every row (at the clock's time of writing), with the estimates,
/// commands and poses it holds ([`TickPublisher`]), and passes it on.
pub struct RecordingSink {
    inner: Box<dyn TelemetrySink>,
    rec: Recorder,
    ticks: TickPublisher,
}

impl RecordingSink {
    /// Records the rows written to `inner` into `rec`; with `corridor` (length, width, m) the
    /// corridor is drawn on `/agvd/scene` too.
    pub fn new(
        inner: Box<dyn TelemetrySink>,
        rec: Recorder,
        corridor: Option<(f64, f64)>,
    ) -> RecordingSink {
        let ticks = match corridor {
            Some((length, width)) => TickPublisher::with_corridor(length, width),
            None => TickPublisher::default(),
        };
        RecordingSink { inner, rec, ticks }
    }
}

impl TelemetrySink for RecordingSink {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError> {
        let now = self.rec.clock().now();
        self.rec.telemetry(now, row);
        self.ticks.publish(&self.rec, now, row);
        self.inner.write(row)
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        self.inner.flush()
    }
}

/// The overlay of one frame: the chosen floor–wall lines (green, from the vanishing point's row to the
/// bottom of the image), the vanishing point (red circle) and the frame's outcome (text), in image
/// pixels; `principal` is the principal point the estimate's coordinates are relative to.
pub fn annotations(frame: &Frame, e: &LineEstimate, principal: (f64, f64)) -> ImageAnnotations {
    let ts = Some(Timestamp::from_nanos(e.stamp.as_nanos()));
    let (cx, cy) = principal;
    let bottom = frame.image.height() as f64;
    let colour = |r, g, b| Some(Color { r, g, b, a: 1.0 });
    let mut out = ImageAnnotations::default();
    if let Some(m) = e.measurement {
        let vp = Point2 {
            x: cx + m.vanishing_point.x,
            y: cy + m.vanishing_point.y,
        };
        out.circles.push(CircleAnnotation {
            timestamp: ts,
            position: Some(vp),
            diameter: 8.0,
            thickness: 2.0,
            fill_color: None,
            outline_color: colour(1.0, 0.2, 0.2),
        });
        if let Some(lines) = m.lines {
            let mut points = Vec::with_capacity(4);
            for l in [lines.left, lines.right] {
                // r_y = m r_x + b, from the principal point: x at a row y is (y − cy − b) / m + cx.
                for y in [vp.y.clamp(0.0, bottom), bottom] {
                    if l.m.abs() > 1e-9 {
                        points.push(Point2 {
                            x: (y - cy - l.b) / l.m + cx,
                            y,
                        });
                    }
                }
            }
            if points.len() == 4 {
                out.points.push(PointsAnnotation {
                    timestamp: ts,
                    r#type: LINE_LIST,
                    points,
                    outline_color: colour(0.2, 1.0, 0.2),
                    thickness: 2.0,
                });
            }
        }
    }
    out.texts.push(TextAnnotation {
        timestamp: ts,
        position: Some(Point2 { x: 4.0, y: 14.0 }),
        text: format!(
            "frame {}: lines {:?}, vanishing point {:?}",
            e.seq, e.status, e.vanishing
        ),
        font_size: 12.0,
        text_color: colour(1.0, 1.0, 0.2),
        background_color: Some(Color {
            r: 0.0,
            g: 0.0,
            b: 0.0,
            a: 0.5,
        }),
    });
    out
}

/// What is shown each frame's line estimate (the line stage's observer: the recording's overlay).
pub type LinesObserver = Box<dyn FnMut(&Frame, &LineEstimate) + Send>;

/// An observer for [`crate::daemon::adapters::LinesStage`] that records each frame's overlay
/// ([`annotations`]) on `/agvd/camera/annotations`, at the frame's capture time.
pub fn annotations_observer(rec: Recorder, principal: (f64, f64)) -> LinesObserver {
    Box::new(move |frame, e| {
        let now = rec.clock().now();
        rec.publish(
            Topic::Annotations,
            now,
            e.stamp,
            &annotations(frame, e, principal),
        );
    })
}

/// Records the 16 transducers' latest ranges (`/agvd/sonar/ranges`) of a SIP that arrived at `at`.
pub fn sonar_ranges(rec: &Recorder, at: Time, table: &SonarTable) {
    let range_m = table
        .latest
        .iter()
        .map(|s| {
            s.and_then(|s| s.range_mm)
                .map_or(f64::NAN, |mm| mm / 1000.0)
        })
        .collect();
    rec.publish(Topic::SonarRanges, at, at, &SonarRanges { range_m });
}
