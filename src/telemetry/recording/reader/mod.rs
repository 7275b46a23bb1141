//! Reading a recording back for `agvd replay`: the whole file is checked when it is opened (every
//! record, every chunk's CRC, every message of the channels replay uses decoded), so a corrupt or cut
//! file is an error naming the byte where it breaks before anything runs, never a panic and never a
//! replay that silently stops early. The robot's bytes and the ground truth are small and are loaded;
//! the camera frames are decoded again chunk by chunk as the replay asks for them ([`FrameStream`]).

mod frames;
mod walk;

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use prost::Message as _;

use super::schema::{self, CompressedImage, RobotBytes, TruthMsg};
use super::{FORMAT_VERSION, METADATA_NAME, Topic, attachment};
use crate::clock::Time;
use crate::pipeline::TruthSample;
use crate::vision::DEFAULT_MAX_IMAGE_PIXELS;

pub use frames::{FrameError, FrameStream};
pub use walk::{ChunkError, Location, MAX_CHUNK_BYTES, Walked, walk};

/// The MCAP magic, at both ends of a file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The recording.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file is not MCAP.
    #[error("{path}: not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The recording.
        path: PathBuf,
    },
    /// The file breaks off or is damaged at `offset`.
    #[error(
        "{path}: {reason} at byte {offset} of {len}; the {chunks} complete chunks before it can be \
         kept with `agvd recording recover {path} OUT.mcap`"
    )]
    Damaged {
        /// The recording.
        path: PathBuf,
        /// Where the damage starts.
        offset: u64,
        /// The file's size.
        len: u64,
        /// Complete chunks before it.
        chunks: u64,
        /// What is wrong.
        reason: String,
    },
    /// The file is MCAP but not an agvd recording of a format this agvd reads.
    #[error("{path}: {reason}")]
    Format {
        /// The recording.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A channel replay needs is missing.
    #[error("{path}: the recording has no channel `{topic}`, which the replay needs: {why}")]
    MissingChannel {
        /// The recording.
        path: PathBuf,
        /// The channel's topic.
        topic: &'static str,
        /// Why the replay needs it.
        why: &'static str,
    },
    /// A message could not be decoded.
    #[error("{path}: message {index} of `{topic}` (log time {log_time} ns): {reason}")]
    BadMessage {
        /// The recording.
        path: PathBuf,
        /// The channel's topic.
        topic: &'static str,
        /// The message's index in its channel, from 0.
        index: u64,
        /// Its log time.
        log_time: u64,
        /// What is wrong.
        reason: String,
    },
}

/// A recording, checked and loaded for replay.
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// The recorded run's resolved config (TOML).
    pub config_toml: String,
    /// The robot's bytes: (time read, bytes), in order.
    pub robot: Vec<(Time, Vec<u8>)>,
    /// The ground truth, when the recording has the channel.
    pub truth: Option<Vec<TruthSample>>,
    /// The camera frames, when the recording has the channel.
    pub frames: Option<FrameStream>,
    /// The recorded run's telemetry CSV, when the run ended normally.
    pub telemetry_csv: Option<Vec<u8>>,
    /// Messages per channel topic (every channel, also those replay does not use).
    pub counts: BTreeMap<String, u64>,
    /// Whether the recorded run ran under the virtual clock.
    pub virtual_clock: bool,
}

/// One channel as the file declares it.
struct ChannelInfo {
    topic: String,
}

impl Recording {
    /// Reads and checks the recording at `path`.
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        let data = std::fs::read(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Recording::parse(Arc::from(data), path)
    }

    /// Checks and loads the recording in `data` (`path` names it in errors).
    pub fn parse(data: Arc<[u8]>, path: &Path) -> Result<Recording, RecordingError> {
        let p = || path.to_path_buf();
        if data.len() < MAGIC.len() || &data[..MAGIC.len()] != MAGIC {
            return Err(RecordingError::NotMcap { path: p() });
        }
        let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
        let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
        let mut ours: BTreeMap<u16, Topic> = BTreeMap::new();
        let mut counts: BTreeMap<String, u64> = BTreeMap::new();
        let mut config = None;
        let mut telemetry_csv = None;
        let mut meta: Option<BTreeMap<String, String>> = None;
        let mut robot: Vec<(Time, Vec<u8>)> = Vec::new();
        let mut truth: Vec<TruthSample> = Vec::new();
        let mut camera_records: Vec<u64> = Vec::new();
        let mut frames_seen = 0u64;
        let walked = walk(&data, |loc, record| {
            match record {
                Record::Schema { header, .. } => {
                    schemas.insert(header.id, header.name);
                }
                Record::Channel(c) => {
                    if let Some(topic) = Topic::from_name(&c.topic) {
                        let want = topic.schema().name;
                        let got = schemas.get(&c.schema_id).map(String::as_str);
                        if got != Some(want) || c.message_encoding != schema::ENCODING {
                            return Err(RecordingError::Format {
                                path: p(),
                                reason: format!(
                                    "channel `{}` has schema {:?} encoded as `{}`; this agvd reads \
                                     `{want}` in `{}`",
                                    c.topic,
                                    got.unwrap_or("(none)"),
                                    c.message_encoding,
                                    schema::ENCODING
                                ),
                            });
                        }
                        ours.insert(c.id, topic);
                    }
                    counts.entry(c.topic.clone()).or_insert(0);
                    channels.insert(c.id, ChannelInfo { topic: c.topic });
                }
                Record::Attachment { header, data, .. } => match header.name.as_str() {
                    attachment::CONFIG => {
                        let text = String::from_utf8(data.into_owned()).map_err(|_| {
                            RecordingError::Format {
                                path: p(),
                                reason: "the `config.toml` attachment is not UTF-8".into(),
                            }
                        })?;
                        config = Some(text);
                    }
                    attachment::TELEMETRY_CSV => telemetry_csv = Some(data.into_owned()),
                    _ => {}
                },
                Record::Metadata(m) if m.name == METADATA_NAME => meta = Some(m.metadata),
                Record::Message { header, data } => {
                    let Some(info) = channels.get(&header.channel_id) else {
                        return Err(RecordingError::Format {
                            path: p(),
                            reason: format!(
                                "a message at byte {} is on channel {}, which no channel record \
                                 declares",
                                loc.offset, header.channel_id
                            ),
                        });
                    };
                    let count = counts.entry(info.topic.clone()).or_insert(0);
                    let index = *count;
                    *count += 1;
                    let Some(&topic) = ours.get(&header.channel_id) else {
                        return Ok(());
                    };
                    let bad = |reason: String| RecordingError::BadMessage {
                        path: p(),
                        topic: topic.name(),
                        index,
                        log_time: header.log_time,
                        reason,
                    };
                    let at = Time::from_nanos(header.log_time);
                    match topic {
                        Topic::RobotTx => {
                            RobotBytes::decode(&*data).map_err(|e| bad(e.to_string()))?;
                        }
                        Topic::RobotRx => {
                            let m = RobotBytes::decode(&*data).map_err(|e| bad(e.to_string()))?;
                            if let Some((prev, _)) = robot.last()
                                && at < *prev
                            {
                                return Err(bad("earlier than the message before it".into()));
                            }
                            robot.push((at, m.data));
                        }
                        Topic::Truth => {
                            let m = TruthMsg::decode(&*data).map_err(|e| bad(e.to_string()))?;
                            truth.push(TruthSample {
                                stamp: at,
                                lateral_m: m.lateral_m,
                                heading_rad: m.heading_rad,
                                along_m: m.along_m,
                            });
                        }
                        Topic::Camera => {
                            let m =
                                CompressedImage::decode(&*data).map_err(|e| bad(e.to_string()))?;
                            check_format(&m).map_err(|e| bad(e.to_string()))?;
                            frames_seen += 1;
                            if camera_records.last() != Some(&loc.offset) {
                                camera_records.push(loc.offset);
                            }
                        }
                        _ => {}
                    }
                }
                _ => {}
            }
            Ok(())
        })?;
        if let Some((offset, reason)) = walked.cut {
            return Err(RecordingError::Damaged {
                path: p(),
                offset,
                len: walked.len,
                chunks: walked.chunks,
                reason,
            });
        }
        let meta = meta.ok_or_else(|| RecordingError::Format {
            path: p(),
            reason: format!("not an agvd recording (no `{METADATA_NAME}` metadata record)"),
        })?;
        let format = meta.get("format").map(String::as_str);
        if format != Some(FORMAT_VERSION) {
            return Err(RecordingError::Format {
                path: p(),
                reason: format!(
                    "recording format {:?}; this agvd reads format {FORMAT_VERSION}",
                    format.unwrap_or("(none)")
                ),
            });
        }
        let config_toml = config.ok_or_else(|| RecordingError::Format {
            path: p(),
            reason: format!(
                "no `{}` attachment (the recorded config)",
                attachment::CONFIG
            ),
        })?;
        let has = |t: Topic| ours.values().any(|&o| o == t);
        let camera_channel = ours
            .iter()
            .find(|(_, t)| **t == Topic::Camera)
            .map(|(id, _)| *id);
        Ok(Recording {
            path: p(),
            config_toml,
            robot,
            truth: has(Topic::Truth).then_some(truth),
            frames: camera_channel.map(|channel| FrameStream {
                data: data.clone(),
                records: camera_records.into(),
                channel,
                pending: VecDeque::new(),
                last_seq: None,
                remaining: frames_seen,
                max_image_pixels: DEFAULT_MAX_IMAGE_PIXELS,
                path: p(),
            }),
            telemetry_csv,
            counts,
            virtual_clock: meta.get("clock").map(String::as_str) == Some("virtual"),
        })
    }

    /// Checks that the recording has every channel a replay needs: the robot's bytes always, the
    /// camera when the replayed run has one (`camera`: its `camera.source` is not `"none"`), the
    /// ground truth when it was simulated (`simulated`: `link.kind = "sim"`).
    pub fn check_for(&self, camera: bool, simulated: bool) -> Result<(), RecordingError> {
        let missing = |topic: Topic, why| RecordingError::MissingChannel {
            path: self.path.clone(),
            topic: topic.name(),
            why,
        };
        if !self.counts.contains_key(Topic::RobotRx.name()) {
            return Err(missing(
                Topic::RobotRx,
                "the robot link reads the recorded bytes",
            ));
        }
        if camera && self.frames.is_none() {
            return Err(missing(
                Topic::Camera,
                "the recorded run had a camera (camera.source is not \"none\")",
            ));
        }
        if simulated && self.truth.is_none() {
            return Err(missing(
                Topic::Truth,
                "the recorded run was simulated and its telemetry has the ground truth",
            ));
        }
        Ok(())
    }
}

/// A recorded frame in an encoding agvd does not record: the format it names.
#[derive(Debug, thiserror::Error)]
#[error("image format `{0}`; agvd records `png`")]
struct NotPng(String);

/// Checks that a recorded frame is a PNG (agvd records no other encoding).
fn check_format(m: &CompressedImage) -> Result<(), NotPng> {
    if m.format != "png" {
        return Err(NotPng(m.format.clone()));
    }
    Ok(())
}
