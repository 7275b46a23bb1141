//! Recording a run's raw inputs, so that `agvd replay` can feed them back through the same pipeline:
//! the bytes the robot sent with the clock time each read returned them, the camera frames (PNG) with
//! their stamps, the simulator's ground truth (simulation only), and the resolved config.
//!
//! Layout of a recording directory:
//! ```text
//! config.toml      the resolved config of the recorded run
//! robot.rx         [stamp_ns u64 LE][len u16 LE][len bytes]... every read the link made, in order
//! frames.csv       seq,stamp_ns,file          frames/000000.png ...
//! truth.csv        stamp_ns,lateral_m,heading_rad,along_m   (simulation only)
//! ```

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::{Clock, Time};
use crate::p2os::transport::{Transport, TransportError};
use crate::pipeline::{Camera, CameraFault, TruthSample};
use crate::vision::Frame;

/// File names inside a recording.
pub mod files {
    /// The resolved config.
    pub const CONFIG: &str = "config.toml";
    /// The robot's bytes.
    pub const ROBOT: &str = "robot.rx";
    /// The frame index.
    pub const FRAMES: &str = "frames.csv";
    /// The frame images' folder.
    pub const FRAME_DIR: &str = "frames";
    /// The ground truth.
    pub const TRUTH: &str = "truth.csv";
}

/// A write failure while recording: logged and counted once, the run goes on unrecorded.
fn warn_once(failed: &mut bool, what: &str, e: &dyn std::fmt::Display) {
    if !*failed {
        tracing::error!(error = %e, "recording {what} failed; the run continues without it");
        *failed = true;
    }
}

/// Creates the recording directory and writes the config into it.
pub fn create(dir: &Path, config_toml: &str) -> Result<(), String> {
    std::fs::create_dir_all(dir.join(files::FRAME_DIR)).map_err(|e| {
        format!(
            "cannot create the recording directory {}: {e}",
            dir.display()
        )
    })?;
    std::fs::write(dir.join(files::CONFIG), config_toml)
        .map_err(|e| format!("cannot write {}: {e}", dir.join(files::CONFIG).display()))
}

/// A transport that records every byte it reads, with the clock time the read returned.
pub struct RecordingTransport {
    inner: Box<dyn Transport>,
    clock: Clock,
    out: BufWriter<File>,
    failed: bool,
}

impl RecordingTransport {
    /// Records `inner`'s reads into `dir/robot.rx`.
    pub fn new(
        inner: Box<dyn Transport>,
        clock: Clock,
        dir: &Path,
    ) -> Result<RecordingTransport, String> {
        let path = dir.join(files::ROBOT);
        let f =
            File::create(&path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        Ok(RecordingTransport {
            inner,
            clock,
            out: BufWriter::new(f),
            failed: false,
        })
    }
}

impl Transport for RecordingTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let n = self.inner.read(buf, timeout)?;
        if n > 0 {
            let now = self.clock.now().as_nanos();
            let mut written = Ok(());
            for piece in buf[..n].chunks(usize::from(u16::MAX)) {
                let len = piece.len() as u16;
                written = written
                    .and_then(|()| self.out.write_all(&now.to_le_bytes()))
                    .and_then(|()| self.out.write_all(&len.to_le_bytes()))
                    .and_then(|()| self.out.write_all(piece));
            }
            if let Err(e) = written {
                warn_once(&mut self.failed, "the robot's bytes", &e);
            }
        }
        Ok(n)
    }
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.inner.write_all(bytes)
    }
    fn reopen(&mut self) -> Result<(), TransportError> {
        self.inner.reopen()
    }
    fn close(&mut self) {
        if let Err(e) = self.out.flush() {
            warn_once(&mut self.failed, "the robot's bytes", &e);
        }
        self.inner.close();
    }
    fn describe(&self) -> &str {
        self.inner.describe()
    }
}

impl Drop for RecordingTransport {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// A camera that saves every frame it delivers as PNG, indexed with its stamp.
pub struct RecordingCamera {
    inner: Box<dyn Camera>,
    dir: PathBuf,
    index: BufWriter<File>,
    failed: bool,
}

impl RecordingCamera {
    /// Records `inner`'s frames under `dir`.
    pub fn new(inner: Box<dyn Camera>, dir: &Path) -> Result<RecordingCamera, String> {
        let path = dir.join(files::FRAMES);
        let f =
            File::create(&path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let mut index = BufWriter::new(f);
        writeln!(index, "seq,stamp_ns,file")
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        Ok(RecordingCamera {
            inner,
            dir: dir.to_path_buf(),
            index,
            failed: false,
        })
    }
}

impl Camera for RecordingCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        let frame = self.inner.grab(now)?;
        let name = format!("{}/{:06}.png", files::FRAME_DIR, frame.seq);
        let saved = frame
            .image
            .save_png(&self.dir.join(&name))
            .map_err(|e| e.to_string())
            .and_then(|()| {
                writeln!(
                    self.index,
                    "{},{},{name}",
                    frame.seq,
                    frame.stamp.as_nanos()
                )
                .map_err(|e| e.to_string())
            });
        if let Err(e) = saved {
            warn_once(&mut self.failed, "camera frames", &e);
        }
        Ok(frame)
    }
    fn reopen(&mut self, now: Time) -> Result<(), CameraFault> {
        self.inner.reopen(now)
    }
}

impl Drop for RecordingCamera {
    fn drop(&mut self) {
        let _ = self.index.flush();
    }
}

/// The simulator's ground truth log (shared with the simulated robot's stage).
#[derive(Clone)]
pub struct TruthLog(Arc<Mutex<(BufWriter<File>, bool)>>);

impl TruthLog {
    /// Creates `dir/truth.csv`.
    pub fn create(dir: &Path) -> Result<TruthLog, String> {
        let path = dir.join(files::TRUTH);
        let f =
            File::create(&path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "stamp_ns,lateral_m,heading_rad,along_m")
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        Ok(TruthLog(Arc::new(Mutex::new((w, false)))))
    }

    /// Appends one sample.
    pub fn write(&self, t: &TruthSample) {
        let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let (w, failed) = &mut *g;
        if let Err(e) = writeln!(
            w,
            "{},{},{},{}",
            t.stamp.as_nanos(),
            t.lateral_m,
            t.heading_rad,
            t.along_m
        ) {
            warn_once(failed, "the ground truth", &e);
        }
    }

    /// Flushes the file.
    pub fn flush(&self) {
        let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let _ = g.0.flush();
    }
}
