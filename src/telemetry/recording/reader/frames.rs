//! The recorded camera frames for replay ([`FrameStream`]): decoded again chunk by chunk as the replay
//! asks for them, each frame's PNG checked against the pixel limit.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;

use mcap::records::Record;
use prost::Message as _;

use super::super::schema::CompressedImage;
use super::walk::{ChunkError, chunk_bytes, chunk_records};
use crate::clock::Time;
use crate::vision::{Frame, GrayImage, VisionError};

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
    pub(super) data: Arc<[u8]>,
    /// Offsets of the top-level records (chunks or messages) that hold camera messages, in order.
    pub(super) records: VecDeque<u64>,
    pub(super) channel: u16,
    /// The next frames of the current chunk: (sequence, capture stamp, PNG bytes).
    pub(super) pending: VecDeque<(u64, Time, Vec<u8>)>,
    /// The last frame's sequence number (to unwrap MCAP's 32-bit one).
    pub(super) last_seq: Option<u64>,
    pub(super) remaining: u64,
    pub(super) max_image_pixels: u64,
    pub(super) path: PathBuf,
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
