//! Frame sources: one trait, [`FrameSource`], for a V4L2 camera ([`V4l2Camera`]), a video file
//! ([`VideoFile`]) and a directory of images in name order ([`ImageDir`], recorded fixtures); the
//! simulator's rendered camera (`sim::camera::RenderSource`) implements it too. Every frame is
//! stamped with its capture time (the clock time passed to `grab`, or for a V4L2 camera its buffer's
//! timestamp) and numbered from 0.
//!
//! Faults are reported as errors the runtime can act on, never as panics: a camera that cannot be opened
//! ([`VisionError::CameraMissing`]), one that stops delivering ([`VisionError::CameraDisappeared`]), frozen
//! ([`VisionError::Frozen`], identical frames) or black ([`VisionError::Black`]) frames, the end of a
//! recording ([`VisionError::EndOfStream`]). [`FaultMonitor`] does the frozen/black checks (a
//! [`V4l2Camera`] runs its own). Supervision is the daemon's: `daemon::open_camera` opens the configured
//! source (a camera missing at start is an error unless `camera.allow_missing`), and the camera stage
//! (`pipeline::graph`) reopens a failed one with exponential backoff (`[vision.faults]`
//! `reopen_initial_s` doubling up to `reopen_max_s`), counting every fault and failed reopening in
//! `camera.faults`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::Time;
use crate::vision::{Frame, GrayImage, VisionError};

/// The next frame of a source: `img` stamped `now` with the source's next sequence number.
fn numbered(seq: &mut u64, now: Time, img: GrayImage) -> Frame {
    let frame = Frame {
        seq: *seq,
        stamp: now,
        image: std::sync::Arc::new(img),
    };
    *seq += 1;
    frame
}

/// A source of grey frames.
pub trait FrameSource: Send {
    /// The next frame, stamped with its capture time: `now`, or earlier when the source knows when the
    /// frame was captured (a V4L2 buffer timestamp); an error says why there is none (the source may be
    /// reopened).
    fn grab(&mut self, now: Time) -> Result<Frame, VisionError>;
    /// Closes and opens the source again (after a fault).
    fn reopen(&mut self) -> Result<(), VisionError>;
    /// What the source is, for logs.
    fn describe(&self) -> String;
}

/// Fault-detection thresholds and the reopening backoff (config section `[vision.faults]`); the
/// daemon's camera stage applies the backoff.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultParams {
    /// Identical consecutive frames after which the camera counts as frozen, in [2, 1000].
    pub frozen_after: u32,
    /// A frame whose mean grey level is below this is black (with `black_max`), in [0, 255].
    pub black_mean: f64,
    /// … and whose brightest pixel is below this, in [0, 255].
    pub black_max: u8,
    /// First delay before reopening a failed camera, seconds, in (0, 60].
    pub reopen_initial_s: f64,
    /// Longest delay between reopening attempts (the delay doubles up to it), seconds, in [reopen_initial_s, 600].
    pub reopen_max_s: f64,
}

impl Default for FaultParams {
    fn default() -> Self {
        FaultParams {
            frozen_after: 5,
            black_mean: 8.0,
            black_max: 40,
            reopen_initial_s: 0.5,
            reopen_max_s: 8.0,
        }
    }
}

impl FaultParams {
    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within_u64(&k("frozen_after"), u64::from(self.frozen_after), 2, 1000);
        c.within(&k("black_mean"), self.black_mean, 0.0, 255.0);
        c.check(
            self.reopen_initial_s > 0.0 && self.reopen_initial_s <= 60.0,
            &k("reopen_initial_s"),
            self.reopen_initial_s,
            "must be within (0, 60]",
        );
        c.check(
            self.reopen_max_s >= self.reopen_initial_s && self.reopen_max_s <= 600.0,
            &k("reopen_max_s"),
            self.reopen_max_s,
            "must be within [reopen_initial_s, 600]",
        );
    }
}

/// Frozen- and black-frame detection over a stream of frames.
#[derive(Debug, Clone)]
pub struct FaultMonitor {
    params: FaultParams,
    last_hash: Option<u64>,
    same: u32,
}

impl FaultMonitor {
    /// A monitor with the given thresholds.
    pub fn new(params: &FaultParams) -> FaultMonitor {
        FaultMonitor {
            params: params.clone(),
            last_hash: None,
            same: 0,
        }
    }

    /// Forgets the previous frames (after reopening).
    pub fn reset(&mut self) {
        self.last_hash = None;
        self.same = 0;
    }

    /// Checks one image: `Err(Black)` for a black frame, `Err(Frozen)` once `frozen_after` identical frames
    /// have arrived in a row (and for every further identical one).
    pub fn check(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let h = image_hash(img);
        if self.last_hash == Some(h) {
            self.same = self.same.saturating_add(1);
        } else {
            self.same = 1;
            self.last_hash = Some(h);
        }
        let max = img.data().iter().copied().max().unwrap_or(0);
        let mean = img.mean();
        if mean < self.params.black_mean && max < self.params.black_max {
            return Err(VisionError::Black { mean, max });
        }
        if self.same >= self.params.frozen_after {
            return Err(VisionError::Frozen { count: self.same });
        }
        Ok(())
    }
}

/// A 64-bit hash of an image's size and pixels (only ever compared with the previous frame's, in
/// one run).
fn image_hash(img: &GrayImage) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (img.width(), img.height()).hash(&mut h);
    img.data().hash(&mut h);
    h.finish()
}

/// Reads one frame from a capture into a grey image of the expected size.
fn read_capture(
    cap: &mut videoio::VideoCapture,
    buf: &mut Mat,
    want: (usize, usize),
) -> Result<Option<GrayImage>, VisionError> {
    let ok = cap.read(buf).map_err(VisionError::cv("reading a frame"))?;
    if !ok || buf.empty() {
        return Ok(None);
    }
    let img = GrayImage::from_mat(buf)?;
    if (img.width(), img.height()) != want {
        return Err(VisionError::SizeMismatch {
            got_w: img.width(),
            got_h: img.height(),
            want_w: want.0,
            want_h: want.1,
        });
    }
    Ok(Some(img))
}

/// The oldest a V4L2 buffer timestamp may be and still be believed, ms: older, the buffer clock is
/// not the monotonic one (a driver stamping with the wall clock) and the grab time is used instead.
pub const MAX_BUFFER_AGE_MS: f64 = 1000.0;

/// The capture time of a frame whose V4L2 buffer timestamp is `buffer_ms` (OpenCV's
/// `CAP_PROP_POS_MSEC`: the kernel's `CLOCK_MONOTONIC` stamp of the buffer, ms), read when the
/// monotonic clock showed `monotonic_now_ms` and the run's clock `now`. `None` when the timestamp is
/// missing (0), in the future, or older than [`MAX_BUFFER_AGE_MS`]: the caller keeps `now`.
pub fn buffer_capture_stamp(now: Time, monotonic_now_ms: f64, buffer_ms: f64) -> Option<Time> {
    let age_ms = monotonic_now_ms - buffer_ms;
    (buffer_ms.is_finite() && buffer_ms > 0.0 && (0.0..=MAX_BUFFER_AGE_MS).contains(&age_ms))
        .then(|| now.saturating_sub(Duration::from_secs_f64(age_ms / 1000.0)))
}

/// The monotonic clock the kernel stamps V4L2 buffers with, ms. Read only at the camera boundary, to
/// turn a buffer's stamp into an age on the run's clock.
fn monotonic_ms() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    t.tv_sec as f64 * 1000.0 + t.tv_nsec as f64 / 1e6
}

/// A V4L2 camera through OpenCV's `VideoCapture` (device path such as `/dev/video0`). Each frame is
/// stamped with its capture time from the buffer's timestamp ([`buffer_capture_stamp`]), or the grab
/// time when the driver gives none; at open the size and rate the driver negotiated are logged, with
/// a warning when they differ from the config.
pub struct V4l2Camera {
    device: PathBuf,
    size: (usize, usize),
    fps: f64,
    cap: Option<videoio::VideoCapture>,
    buf: Mat,
    seq: u64,
    faults: FaultMonitor,
    negotiated: Option<(f64, f64, f64)>,
    stamps_from_buffer: u64,
    stamps_from_grab: u64,
}

impl V4l2Camera {
    /// Opens `device` at `width`×`height` and `fps`; a missing or unreadable device is
    /// [`VisionError::CameraMissing`]. The camera's own [`FaultMonitor`] (thresholds `faults`) reports
    /// frozen and black frames from `grab`.
    pub fn open(
        device: &Path,
        width: usize,
        height: usize,
        fps: f64,
        faults: &FaultParams,
    ) -> Result<V4l2Camera, VisionError> {
        let mut cam = V4l2Camera {
            device: device.to_path_buf(),
            size: (width, height),
            fps,
            cap: None,
            buf: Mat::default(),
            seq: 0,
            faults: FaultMonitor::new(faults),
            negotiated: None,
            stamps_from_buffer: 0,
            stamps_from_grab: 0,
        };
        cam.reopen()?;
        Ok(cam)
    }

    fn missing(&self) -> VisionError {
        VisionError::CameraMissing {
            device: self.device.display().to_string(),
        }
    }
}

impl FrameSource for V4l2Camera {
    fn grab(&mut self, now: Time) -> Result<Frame, VisionError> {
        let device = self.device.display().to_string();
        let cap = self
            .cap
            .as_mut()
            .ok_or_else(|| VisionError::CameraDisappeared {
                device: device.clone(),
            })?;
        let img = match read_capture(cap, &mut self.buf, self.size) {
            Ok(Some(img)) => img,
            Ok(None) | Err(VisionError::OpenCv { .. }) => {
                self.cap = None;
                return Err(VisionError::CameraDisappeared { device });
            }
            Err(e) => return Err(e),
        };
        self.faults.check(&img)?;
        let buffer_ms = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(0.0);
        let stamp = match buffer_capture_stamp(now, monotonic_ms(), buffer_ms) {
            Some(t) => {
                self.stamps_from_buffer += 1;
                t
            }
            None => {
                if self.stamps_from_grab == 0 {
                    tracing::warn!(
                        device,
                        buffer_ms,
                        "camera: no usable V4L2 buffer timestamp; frames are stamped when grabbed \
                         (later than captured)"
                    );
                }
                self.stamps_from_grab += 1;
                now
            }
        };
        Ok(numbered(&mut self.seq, stamp, img))
    }

    fn reopen(&mut self) -> Result<(), VisionError> {
        if let Some(mut c) = self.cap.take() {
            let _ = c.release();
        }
        self.faults.reset();
        if !self.device.exists() {
            return Err(self.missing());
        }
        let path = self.device.to_str().ok_or_else(|| self.missing())?;
        let mut cap = videoio::VideoCapture::from_file(path, videoio::CAP_V4L2)
            .map_err(|_| self.missing())?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(self.missing());
        }
        // Requests; the driver may choose otherwise (a different size is reported by `grab`).
        let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, self.size.0 as f64);
        let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, self.size.1 as f64);
        let _ = cap.set(videoio::CAP_PROP_FPS, self.fps);
        let got = |p| cap.get(p).unwrap_or(0.0);
        let (w, h, fps) = (
            got(videoio::CAP_PROP_FRAME_WIDTH),
            got(videoio::CAP_PROP_FRAME_HEIGHT),
            got(videoio::CAP_PROP_FPS),
        );
        if self.negotiated != Some((w, h, fps)) {
            let device = self.device.display().to_string();
            if (w, h) != (self.size.0 as f64, self.size.1 as f64) {
                tracing::warn!(
                    device,
                    "camera negotiated {w}x{h}, not the configured {}x{} \
                     (vision.camera.image_width_px/height_px): its frames will be refused",
                    self.size.0,
                    self.size.1
                );
            }
            if fps > 0.0 && fps < self.fps {
                tracing::warn!(
                    device,
                    "camera negotiated {fps} fps, slower than camera.fps = {}: vision will be older \
                     and rarer than configured",
                    self.fps
                );
            } else if fps > 0.0 && fps != self.fps {
                tracing::info!(
                    device,
                    "camera negotiated {fps} fps (camera.fps = {}): every grab takes the oldest \
                     queued buffer; its timestamp says how old",
                    self.fps
                );
            }
            self.negotiated = Some((w, h, fps));
        }
        self.cap = Some(cap);
        Ok(())
    }

    fn describe(&self) -> String {
        let negotiated = match self.negotiated {
            Some((w, h, fps)) => format!(", negotiated {w}x{h} at {fps} fps"),
            None => String::new(),
        };
        format!(
            "V4L2 camera {} ({}x{} at {} fps requested{negotiated})",
            self.device.display(),
            self.size.0,
            self.size.1,
            self.fps
        )
    }
}

/// A video file, read frame by frame; its end is [`VisionError::EndOfStream`] (reopen rewinds).
pub struct VideoFile {
    path: PathBuf,
    size: (usize, usize),
    cap: Option<videoio::VideoCapture>,
    buf: Mat,
    seq: u64,
}

impl VideoFile {
    /// Opens `path`, whose frames must be `width`×`height`.
    pub fn open(path: &Path, width: usize, height: usize) -> Result<VideoFile, VisionError> {
        let mut v = VideoFile {
            path: path.to_path_buf(),
            size: (width, height),
            cap: None,
            buf: Mat::default(),
            seq: 0,
        };
        v.reopen()?;
        Ok(v)
    }
}

impl FrameSource for VideoFile {
    fn grab(&mut self, now: Time) -> Result<Frame, VisionError> {
        let cap = self.cap.as_mut().ok_or(VisionError::EndOfStream)?;
        match read_capture(cap, &mut self.buf, self.size)? {
            Some(img) => Ok(numbered(&mut self.seq, now, img)),
            None => Err(VisionError::EndOfStream),
        }
    }

    fn reopen(&mut self) -> Result<(), VisionError> {
        self.cap = None;
        let bad = |what: &str| VisionError::Codec {
            path: self.path.clone(),
            what: what.to_string(),
        };
        if !self.path.is_file() {
            return Err(VisionError::Io {
                path: self.path.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such video file"),
            });
        }
        let p = self.path.to_str().ok_or_else(|| bad("path is not UTF-8"))?;
        let cap = videoio::VideoCapture::from_file(p, videoio::CAP_ANY)
            .map_err(|e| bad(&e.to_string()))?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(bad("not a video OpenCV can decode"));
        }
        self.cap = Some(cap);
        Ok(())
    }

    fn describe(&self) -> String {
        format!("video file {}", self.path.display())
    }
}

/// A directory of images (PNG, JPEG, …) delivered in file-name order; its end is
/// [`VisionError::EndOfStream`]. `reopen` lists the directory again and restarts from the first image.
/// A truncated, corrupt or oversized file is a fault naming the file (see [`GrayImage::decode`]).
#[derive(Debug)]
pub struct ImageDir {
    dir: PathBuf,
    size: (usize, usize),
    max_image_pixels: u64,
    files: Vec<PathBuf>,
    next: usize,
    seq: u64,
}

impl ImageDir {
    /// Lists the images (`.png`, `.jpg`, `.jpeg`, `.pgm`, `.bmp`) in `dir`, which must be `width`×`height`.
    pub fn open(dir: &Path, width: usize, height: usize) -> Result<ImageDir, VisionError> {
        let mut d = ImageDir {
            dir: dir.to_path_buf(),
            size: (width, height),
            max_image_pixels: crate::vision::DEFAULT_MAX_IMAGE_PIXELS,
            files: Vec::new(),
            next: 0,
            seq: 0,
        };
        d.reopen()?;
        Ok(d)
    }

    /// Refuses image files of more than `max_image_pixels` pixels (`vision.max_image_pixels`; the
    /// default is [`crate::vision::DEFAULT_MAX_IMAGE_PIXELS`]).
    pub fn with_max_image_pixels(mut self, max_image_pixels: u64) -> ImageDir {
        self.max_image_pixels = max_image_pixels;
        self
    }

    /// The image files, in delivery order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for ImageDir {
    fn grab(&mut self, now: Time) -> Result<Frame, VisionError> {
        let path = self.files.get(self.next).ok_or(VisionError::EndOfStream)?;
        self.next += 1;
        let img = GrayImage::load_limited(path, self.max_image_pixels)?;
        if (img.width(), img.height()) != self.size {
            return Err(VisionError::SizeMismatch {
                got_w: img.width(),
                got_h: img.height(),
                want_w: self.size.0,
                want_h: self.size.1,
            });
        }
        Ok(numbered(&mut self.seq, now, img))
    }

    fn reopen(&mut self) -> Result<(), VisionError> {
        let io = |source| VisionError::Io {
            path: self.dir.clone(),
            source,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(&self.dir).map_err(io)? {
            let p = entry
                .map_err(|source| VisionError::Io {
                    path: self.dir.clone(),
                    source,
                })?
                .path();
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg" | "pgm" | "bmp")) {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(VisionError::Invalid(format!(
                "{}: no images (png, jpg, jpeg, pgm, bmp) in the directory",
                self.dir.display()
            )));
        }
        self.files = files;
        self.next = 0;
        Ok(())
    }

    fn describe(&self) -> String {
        format!(
            "image directory {} ({} images)",
            self.dir.display(),
            self.files.len()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffer_timestamps_give_the_capture_time_or_nothing() {
        let now = Time::from_millis(10_000);
        // Captured 37.5 ms before the grab: stamped 9.9625 s on the run's clock.
        assert_eq!(
            buffer_capture_stamp(now, 500_037.5, 500_000.0),
            Some(Time::from_nanos(9_962_500_000))
        );
        // Exactly now, and the oldest believed.
        assert_eq!(buffer_capture_stamp(now, 500_000.0, 500_000.0), Some(now));
        assert_eq!(
            buffer_capture_stamp(now, 501_000.0, 500_000.0),
            Some(Time::from_millis(9_000))
        );
        // No timestamp (OpenCV gives 0 before the first buffer), a wall-clock stamp (decades "old"), a
        // stamp from the future, garbage.
        assert_eq!(buffer_capture_stamp(now, 500_000.0, 0.0), None);
        assert_eq!(buffer_capture_stamp(now, 500_000.0, 1.7e12), None);
        assert_eq!(buffer_capture_stamp(now, 500_000.0, 500_001.0), None);
        assert_eq!(buffer_capture_stamp(now, 501_000.1, 500_000.0), None);
        assert_eq!(buffer_capture_stamp(now, 500_000.0, f64::NAN), None);
        // Early in a run the capture may precede the clock's epoch: saturates there.
        assert_eq!(
            buffer_capture_stamp(Time::from_millis(10), 500_050.0, 500_000.0),
            Some(Time::ZERO)
        );
    }

    #[test]
    fn the_monotonic_clock_counts_milliseconds() {
        // Units: a 20 ms sleep advances it by at least 20 (not 0.02 or 20 000 000).
        let a = monotonic_ms();
        std::thread::sleep(Duration::from_millis(20));
        let b = monotonic_ms();
        assert!(a > 0.0 && b - a >= 20.0 && b - a < 10_000.0, "{a} {b}");
    }

    #[test]
    fn monitor_flags_frozen_and_black_frames() {
        let mut m = FaultMonitor::new(&FaultParams::default());
        let a = GrayImage::new(4, 2, vec![10, 200, 30, 40, 50, 60, 70, 80]).unwrap();
        for _ in 0..4 {
            assert!(m.check(&a).is_ok());
        }
        assert!(matches!(m.check(&a), Err(VisionError::Frozen { count: 5 })));
        let mut b = a.clone();
        b.data_mut()[0] = 11;
        assert!(m.check(&b).is_ok());
        let black = GrayImage::new(4, 2, vec![0, 3, 1, 0, 20, 2, 0, 1]).unwrap();
        assert!(matches!(
            m.check(&black),
            Err(VisionError::Black { max: 20, .. })
        ));
        // A dark but not black frame (a bright spot) passes.
        let dark = GrayImage::new(4, 2, vec![0, 3, 1, 0, 250, 2, 0, 1]).unwrap();
        assert!(m.check(&dark).is_ok());
    }
}
