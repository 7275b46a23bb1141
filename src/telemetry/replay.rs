//! Replaying a recording (see [`super::record`]) through the same pipeline under the virtual clock:
//! the link reads the recorded bytes at the times they were first read, the camera delivers the recorded
//! frames with their stamps, and the recorded ground truth goes to telemetry. For a simulated recording
//! the telemetry is byte-identical to the recording run's.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::clock::{Clock, Time, Wake};
use crate::p2os::transport::{Transport, TransportError};
use crate::pipeline::{Camera, CameraFault, TruthSample};
use crate::runtime::chan::Sender;
use crate::runtime::stage::{Ctx, StageResult};
use crate::vision::{Frame, GrayImage};

use super::record::files;

/// A recording, loaded.
pub struct Recording {
    /// The directory.
    pub dir: PathBuf,
    /// The recorded run's resolved config (TOML).
    pub config_toml: String,
    /// The robot's bytes: (time read, bytes).
    pub robot: Vec<(Time, Vec<u8>)>,
    /// The frames: (seq, stamp, file).
    pub frames: Vec<(u64, Time, PathBuf)>,
    /// The ground truth (simulation only).
    pub truth: Vec<TruthSample>,
}

fn read(dir: &Path, name: &str) -> Result<Vec<u8>, String> {
    std::fs::read(dir.join(name)).map_err(|e| format!("{}: {e}", dir.join(name).display()))
}

/// Parses `robot.rx`: records of [stamp_ns u64 LE][len u16 LE][len bytes].
pub fn parse_robot(bytes: &[u8]) -> Result<Vec<(Time, Vec<u8>)>, String> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let head = bytes
            .get(at..at + 10)
            .ok_or_else(|| format!("robot.rx: truncated record header at byte {at}"))?;
        let stamp = u64::from_le_bytes(head[..8].try_into().map_err(|_| "robot.rx: bad header")?);
        let len = usize::from(u16::from_le_bytes([head[8], head[9]]));
        let data = bytes.get(at + 10..at + 10 + len).ok_or_else(|| {
            format!("robot.rx: record at byte {at} claims {len} bytes past the end")
        })?;
        if let Some((prev, _)) = out.last()
            && Time::from_nanos(stamp) < *prev
        {
            return Err(format!("robot.rx: record at byte {at} goes back in time"));
        }
        out.push((Time::from_nanos(stamp), data.to_vec()));
        at += 10 + len;
    }
    Ok(out)
}

fn parse_csv<T>(
    dir: &Path,
    name: &str,
    header: &str,
    row: impl Fn(&[&str]) -> Option<T>,
) -> Result<Vec<T>, String> {
    let path = dir.join(name);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let mut lines = text.lines();
    if lines.next() != Some(header) {
        return Err(format!(
            "{}: line 1: expected the header `{header}`",
            path.display()
        ));
    }
    let n = header.split(',').count();
    lines
        .enumerate()
        .map(|(i, l)| {
            let cells: Vec<&str> = l.split(',').collect();
            (cells.len() == n)
                .then(|| row(&cells))
                .flatten()
                .ok_or_else(|| format!("{}: line {}: malformed", path.display(), i + 2))
        })
        .collect()
}

impl Recording {
    /// Loads the recording in `dir`.
    pub fn open(dir: &Path) -> Result<Recording, String> {
        let config_toml = String::from_utf8(read(dir, files::CONFIG)?)
            .map_err(|_| format!("{}: not UTF-8", files::CONFIG))?;
        let robot = parse_robot(&read(dir, files::ROBOT)?)?;
        let frames = parse_csv(dir, files::FRAMES, "seq,stamp_ns,file", |c| {
            Some((
                c[0].parse().ok()?,
                Time::from_nanos(c[1].parse().ok()?),
                dir.join(c[2]),
            ))
        })?;
        let truth = parse_csv(
            dir,
            files::TRUTH,
            "stamp_ns,lateral_m,heading_rad,along_m",
            |c| {
                Some(TruthSample {
                    stamp: Time::from_nanos(c[0].parse().ok()?),
                    lateral_m: c[1].parse().ok()?,
                    heading_rad: c[2].parse().ok()?,
                    along_m: c[3].parse().ok()?,
                })
            },
        )?;
        Ok(Recording {
            dir: dir.to_path_buf(),
            config_toml,
            robot,
            frames,
            truth,
        })
    }
}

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
    pub fn new(chunks: Vec<(Time, Vec<u8>)>, clock: Clock, dir: &Path) -> ReplayTransport {
        let mut chunks = chunks.into_iter();
        let next = chunks.next();
        ReplayTransport {
            chunks,
            next,
            clock,
            closed: false,
            name: format!("replay:{}", dir.display()),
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
    frames: std::vec::IntoIter<(u64, Time, PathBuf)>,
    max_image_pixels: u64,
}

impl ReplayCamera {
    /// Replays `frames` in order, refusing a frame file of more than `max_image_pixels` pixels
    /// (`vision.max_image_pixels`).
    pub fn new(frames: Vec<(u64, Time, PathBuf)>, max_image_pixels: u64) -> ReplayCamera {
        ReplayCamera {
            frames: frames.into_iter(),
            max_image_pixels,
        }
    }
}

impl Camera for ReplayCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        let Some((seq, stamp, path)) = self.frames.next() else {
            return Err(CameraFault::EndOfInput);
        };
        if stamp != now {
            tracing::debug!(%stamp, %now, "replayed frame off its original capture time");
        }
        let image = GrayImage::load_limited(&path, self.max_image_pixels).map_err(|e| {
            CameraFault::Failed(match e.path() {
                Some(_) => e.to_string(),
                None => format!("{}: {e}", path.display()),
            })
        })?;
        Ok(Frame {
            seq,
            stamp,
            image: Arc::new(image),
        })
    }
    fn reopen(&mut self, _now: Time) -> Result<(), CameraFault> {
        Ok(())
    }
}

/// The stage that publishes the recorded ground truth at its times.
pub fn truth_stage(ctx: &Ctx, truth: Vec<TruthSample>, out: Sender<TruthSample>) -> StageResult {
    for t in truth {
        if ctx.stop.is_requested() || ctx.clock.sleep_until(t.stamp) == Wake::Halted {
            break;
        }
        if out.send(t).is_err() {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_records_parse_and_bad_ones_are_errors() {
        let mut b = Vec::new();
        for (t, d) in [(5u64, &[1u8, 2][..]), (9, &[3][..])] {
            b.extend_from_slice(&t.to_le_bytes());
            b.extend_from_slice(&(d.len() as u16).to_le_bytes());
            b.extend_from_slice(d);
        }
        let r = parse_robot(&b).unwrap();
        assert_eq!(
            r,
            vec![
                (Time::from_nanos(5), vec![1, 2]),
                (Time::from_nanos(9), vec![3])
            ]
        );
        assert!(
            parse_robot(&b[..b.len() - 1])
                .unwrap_err()
                .contains("past the end")
        );
        assert!(parse_robot(&b[..5]).unwrap_err().contains("truncated"));
        let mut back = b.clone();
        back[12..20].copy_from_slice(&1u64.to_le_bytes());
        assert!(parse_robot(&back).unwrap_err().contains("back in time"));
    }
}
