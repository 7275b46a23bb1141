//! Reading a recording back for `agvd replay`: the whole file is checked when it is opened (every
//! record, every chunk's CRC, every message of the channels replay uses decoded), so a corrupt or cut
//! file is an error naming the byte where it breaks before anything runs, never a panic and never a
//! replay that silently stops early. The robot's bytes and the ground truth are small and are loaded;
//! the camera frames are decoded again chunk by chunk as the replay asks for them ([`FrameStream`]).

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{ChunkHeader, Record};
use prost::Message as _;

use super::schema::{self, CompressedImage, RobotBytes, TruthMsg};
use super::{FORMAT_VERSION, METADATA_NAME, Topic, attachment};
use crate::clock::Time;
use crate::pipeline::TruthSample;
use crate::vision::{DEFAULT_MAX_IMAGE_PIXELS, Frame, GrayImage, VisionError};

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

/// The largest uncompressed chunk a reader accepts, bytes: a chunk is closed at
/// [`super::writer::CHUNK_SIZE`] plus at most one message, and the largest message is a camera frame
/// within the pixel limit (40 MP of 8-bit grey, well under this as PNG).
pub const MAX_CHUNK_BYTES: u64 = 256 * 1024 * 1024;

/// Why a chunk cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ChunkError {
    /// The chunk declares more uncompressed bytes than [`MAX_CHUNK_BYTES`].
    #[error("it claims {0} uncompressed bytes, more than any recording holds ({MAX_CHUNK_BYTES})")]
    TooLarge(u64),
    /// Its zstd data does not decompress.
    #[error("zstd: {0}")]
    Zstd(#[source] std::io::Error),
    /// A compression agvd does not read.
    #[error("compression {0:?} (agvd writes zstd)")]
    Compression(String),
    /// It decompresses to another size than it declares.
    #[error("{got} bytes decompressed, {declared} declared")]
    Size {
        /// Bytes decompressed.
        got: usize,
        /// Bytes declared.
        declared: usize,
    },
    /// The decompressed bytes fail its CRC.
    #[error("its CRC does not match")]
    Crc,
    /// A record's header is cut short.
    #[error("a record header cut short")]
    HeaderCut,
    /// A record claims more bytes than the chunk has left.
    #[error("a record claims {claimed} bytes, {left} are left")]
    RecordCut {
        /// Bytes the record claims.
        claimed: u64,
        /// Bytes left in the chunk.
        left: usize,
    },
    /// A record inside it does not parse.
    #[error("{0}")]
    Record(#[source] mcap::McapError),
}

/// A chunk's records, decompressed and checked: the declared size within [`MAX_CHUNK_BYTES`] before
/// anything is allocated, the size and CRC of what decompresses. Why not `mcap::read::ChunkReader`:
/// it allocates whatever a record inside the chunk claims (a fuzzed file asked for 2⁵⁹ bytes).
pub(super) fn chunk_bytes(header: &ChunkHeader, compressed: &[u8]) -> Result<Vec<u8>, ChunkError> {
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(ChunkError::TooLarge(header.uncompressed_size));
    }
    let size = header.uncompressed_size as usize;
    let bytes = match header.compression.as_str() {
        "" => compressed.to_vec(),
        "zstd" => zstd::bulk::decompress(compressed, size).map_err(ChunkError::Zstd)?,
        other => return Err(ChunkError::Compression(other.to_string())),
    };
    if bytes.len() != size {
        return Err(ChunkError::Size {
            got: bytes.len(),
            declared: size,
        });
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&bytes) != header.uncompressed_crc {
        return Err(ChunkError::Crc);
    }
    Ok(bytes)
}

/// The records of a decompressed chunk, each framed as opcode, length, body with the length checked
/// against what is left.
pub(super) fn chunk_records(bytes: &[u8]) -> Result<Vec<Record<'_>>, ChunkError> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let (head, tail) = rest.split_at_checked(9).ok_or(ChunkError::HeaderCut)?;
        let mut n = [0u8; 8];
        n.copy_from_slice(&head[1..]);
        let len = u64::from_le_bytes(n);
        let (body, next) = usize::try_from(len)
            .ok()
            .and_then(|l| tail.split_at_checked(l))
            .ok_or(ChunkError::RecordCut {
                claimed: len,
                left: tail.len(),
            })?;
        out.push(mcap::parse_record(head[0], body).map_err(ChunkError::Record)?);
        rest = next;
    }
    Ok(out)
}

/// Where a record was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// The offset of the top-level record (the chunk, for a record inside one).
    pub offset: u64,
    /// Whether the record is inside a chunk.
    pub in_chunk: bool,
}

/// How a walk over a file ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Walked {
    /// The file's size.
    pub len: u64,
    /// Top-level records read whole.
    pub records: u64,
    /// Chunks read whole (CRC checked).
    pub chunks: u64,
    /// The offset just after the last good top-level record.
    pub good_end: u64,
    /// Whether the file ended as MCAP requires (footer, then the magic).
    pub complete: bool,
    /// Where and why it broke off, when it did.
    pub cut: Option<(u64, String)>,
}

/// Walks every record of `data` in file order (the records inside each chunk after the chunk is
/// checked whole), calling `f` for each; stops at the first damage, reporting it in
/// [`Walked::cut`] (not as an error). An error returned by `f` ends the walk with that error.
pub fn walk<E>(
    data: &[u8],
    mut f: impl FnMut(Location, Record<'_>) -> Result<(), E>,
) -> Result<Walked, E> {
    let len = data.len() as u64;
    let mut w = Walked {
        len,
        records: 0,
        chunks: 0,
        good_end: 0,
        complete: false,
        cut: None,
    };
    if data.len() < MAGIC.len() || &data[..MAGIC.len()] != MAGIC {
        w.cut = Some((0, "no MCAP magic".to_string()));
        return Ok(w);
    }
    let mut at = MAGIC.len();
    w.good_end = at as u64;
    loop {
        if at == data.len() {
            w.cut = Some((
                at as u64,
                "the file ends without the MCAP footer (cut short)".into(),
            ));
            return Ok(w);
        }
        let Some(head) = data.get(at..at + 9) else {
            w.cut = Some((
                at as u64,
                "the file ends inside a record header (cut short)".into(),
            ));
            return Ok(w);
        };
        let opcode = head[0];
        let mut n = [0u8; 8];
        n.copy_from_slice(&head[1..]);
        let body_len = u64::from_le_bytes(n);
        let start = at + 9;
        let Some(body) = usize::try_from(body_len)
            .ok()
            .and_then(|l| start.checked_add(l))
            .and_then(|end| data.get(start..end))
        else {
            w.cut = Some((
                at as u64,
                format!(
                    "a record (opcode 0x{opcode:02x}) claims {body_len} bytes but only {} are left \
                     (cut short)",
                    data.len() - start
                ),
            ));
            return Ok(w);
        };
        let loc = Location {
            offset: at as u64,
            in_chunk: false,
        };
        let record = match mcap::parse_record(opcode, body) {
            Ok(r) => r,
            Err(e) => {
                w.cut = Some((
                    at as u64,
                    format!("a malformed record (opcode 0x{opcode:02x}): {e}"),
                ));
                return Ok(w);
            }
        };
        match record {
            Record::Chunk {
                header,
                data: chunk,
            } => {
                // Check the whole chunk before handing any of its records on: its size (bounded
                // before anything is allocated), its CRC and every record's framing.
                let bytes = match chunk_bytes(&header, &chunk) {
                    Ok(b) => b,
                    Err(e) => {
                        w.cut = Some((at as u64, format!("a damaged chunk: {e}")));
                        return Ok(w);
                    }
                };
                let inner = match chunk_records(&bytes) {
                    Ok(v) => v,
                    Err(e) => {
                        w.cut = Some((at as u64, format!("a damaged chunk: {e}")));
                        return Ok(w);
                    }
                };
                for r in inner {
                    f(
                        Location {
                            offset: at as u64,
                            in_chunk: true,
                        },
                        r,
                    )?;
                }
                w.chunks += 1;
            }
            Record::Footer(_) => {
                let end = start + body.len();
                w.records += 1;
                w.good_end = end as u64;
                if data.get(end..) == Some(&MAGIC[..]) {
                    w.complete = true;
                } else {
                    w.cut = Some((end as u64, "no MCAP magic after the footer".into()));
                }
                return Ok(w);
            }
            other => f(loc, other)?,
        }
        at = start + body.len();
        w.records += 1;
        w.good_end = at as u64;
    }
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

/// Why the next recorded frame cannot be delivered (the file changed since it was checked, or the
/// frame's own PNG is bad).
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The frame's PNG does not decode, or it is over the pixel limit.
    #[error("{0}")]
    Image(#[source] VisionError),
    /// The frame's message does not decode.
    #[error("{0}")]
    Message(#[source] prost::DecodeError),
    /// The record holding the frame is not where or what it was when the file was checked.
    #[error("{}: the record at byte {offset} changed", path.display())]
    Changed {
        /// The recording.
        path: PathBuf,
        /// The record's offset.
        offset: u64,
    },
    /// That record does not parse.
    #[error("{0}")]
    Record(#[source] mcap::McapError),
    /// Its chunk is damaged.
    #[error("{0}")]
    Chunk(#[from] ChunkError),
}

/// The recorded camera frames, decoded chunk by chunk as they are asked for.
pub struct FrameStream {
    data: Arc<[u8]>,
    /// Offsets of the top-level records (chunks or messages) that hold camera messages, in order.
    records: VecDeque<u64>,
    channel: u16,
    /// The next frames of the current chunk: (sequence, capture stamp, PNG bytes).
    pending: VecDeque<(u64, Time, Vec<u8>)>,
    /// The last frame's sequence number (to unwrap MCAP's 32-bit one).
    last_seq: Option<u64>,
    remaining: u64,
    max_image_pixels: u64,
    path: PathBuf,
}

impl FrameStream {
    /// Refuses frames of more than `max` pixels (`vision.max_image_pixels`) from now on.
    pub fn set_max_image_pixels(&mut self, max: u64) {
        self.max_image_pixels = max;
    }

    /// Frames not yet delivered.
    pub fn remaining(&self) -> u64 {
        self.remaining
    }

    /// Whether the recording has no frame at all left.
    pub fn is_empty(&self) -> bool {
        self.remaining == 0
    }

    fn seq(&mut self, s32: u32) -> u64 {
        let seq = match self.last_seq {
            None => u64::from(s32),
            Some(prev) => {
                let base = prev & !0xffff_ffff;
                let cand = base | u64::from(s32);
                if cand < prev { cand + (1 << 32) } else { cand }
            }
        };
        self.last_seq = Some(seq);
        seq
    }

    /// The next frame, `Ok(None)` at the end.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        loop {
            if let Some((seq, stamp, png)) = self.pending.pop_front() {
                self.remaining = self.remaining.saturating_sub(1);
                // Decoded one at a time: a bad frame is a fault of its own, not of its chunk.
                let name = PathBuf::from(format!("{} (frame {seq})", self.path.display()));
                let image = GrayImage::decode(&png, &name, self.max_image_pixels)
                    .map_err(FrameError::Image)?;
                return Ok(Some(Frame {
                    seq,
                    stamp,
                    image: Arc::new(image),
                }));
            }
            let Some(offset) = self.records.pop_front() else {
                return Ok(None);
            };
            let data = self.data.clone();
            let at = offset as usize;
            let slice = &data[at..];
            let mut decoded: Vec<(u32, u64, CompressedImage)> = Vec::new();
            let channel = self.channel;
            let mut take = |r: Record<'_>| -> Result<(), FrameError> {
                if let Record::Message { header, data } = r
                    && header.channel_id == channel
                {
                    let m = CompressedImage::decode(&*data).map_err(FrameError::Message)?;
                    decoded.push((header.sequence, header.publish_time, m));
                }
                Ok(())
            };
            let head_err = || FrameError::Changed {
                path: self.path.clone(),
                offset,
            };
            let opcode = *slice.first().ok_or_else(head_err)?;
            let n = slice.get(1..9).ok_or_else(head_err)?;
            let mut len = [0u8; 8];
            len.copy_from_slice(n);
            let body = usize::try_from(u64::from_le_bytes(len))
                .ok()
                .and_then(|l| slice.get(9..9 + l))
                .ok_or_else(head_err)?;
            match mcap::parse_record(opcode, body).map_err(FrameError::Record)? {
                Record::Chunk {
                    header,
                    data: chunk,
                } => {
                    let bytes = chunk_bytes(&header, &chunk)?;
                    for r in chunk_records(&bytes)? {
                        take(r)?;
                    }
                }
                other @ Record::Message { .. } => take(other)?,
                _ => return Err(head_err()),
            }
            for (s32, stamp, m) in decoded {
                let seq = self.seq(s32);
                self.pending
                    .push_back((seq, Time::from_nanos(stamp), m.data));
            }
        }
    }
}
