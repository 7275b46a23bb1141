//! The streaming decoder ([`StreamDecoder`]): arbitrary byte chunks in, whole packets out, resynchronising
//! after garbage, a bad checksum, a truncated packet or an out-of-range count, and counting each drop.

use std::time::Duration;

use crate::clock::Time;

use super::{HEADER, MAX_COUNT, MAX_FRAME, MIN_COUNT, Packet, checksum};

/// Counters of what the stream decoder saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DecodeStats {
    /// Whole packets with a valid checksum.
    pub packets: u64,
    /// Bytes skipped while looking for a header (not part of any candidate packet).
    pub garbage_bytes: u64,
    /// Candidates dropped for a checksum mismatch (no other header inside their span).
    pub bad_checksum: u64,
    /// Candidates dropped as truncated: a checksum mismatch with a new `FA FB` inside the span, an
    /// inter-byte timeout, or the end of the input.
    pub truncated: u64,
    /// Candidates dropped for a count byte below 3 or above 200.
    pub bad_count: u64,
}

impl DecodeStats {
    /// All dropped candidate packets (garbage bytes not included).
    pub fn dropped(&self) -> u64 {
        self.bad_checksum + self.truncated + self.bad_count
    }

    /// What was counted since the snapshot `base` (field by field).
    pub fn since(&self, base: &DecodeStats) -> DecodeStats {
        DecodeStats {
            packets: self.packets.saturating_sub(base.packets),
            garbage_bytes: self.garbage_bytes.saturating_sub(base.garbage_bytes),
            bad_checksum: self.bad_checksum.saturating_sub(base.bad_checksum),
            truncated: self.truncated.saturating_sub(base.truncated),
            bad_count: self.bad_count.saturating_sub(base.bad_count),
        }
    }
}

/// Why the decoder dropped a candidate packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropKind {
    /// The checksum did not match.
    BadChecksum {
        /// The checksum computed over the received bytes.
        computed: u16,
        /// The checksum received.
        received: u16,
    },
    /// The packet was cut short (see [`DecodeStats::truncated`]).
    Truncated,
    /// The count byte was out of range.
    BadCount {
        /// The count byte received.
        count: u8,
    },
}

/// One thing the decoder found in the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeEvent {
    /// A valid packet starting at byte `offset` of the stream.
    Packet {
        /// Stream offset of its `FA` header byte.
        offset: u64,
        /// The packet.
        packet: Packet,
    },
    /// A dropped candidate starting at byte `offset` of the stream.
    Dropped {
        /// Stream offset of its `FA` header byte.
        offset: u64,
        /// Its type/command byte, when received.
        kind_byte: Option<u8>,
        /// Why it was dropped.
        kind: DropKind,
    },
    /// `len` garbage bytes starting at `offset`.
    Garbage {
        /// Stream offset of the first skipped byte.
        offset: u64,
        /// Number of bytes skipped.
        len: u64,
    },
}

/// Streaming P2OS packet decoder with a fixed internal buffer of one maximal packet.
///
/// Feed it chunks with [`StreamDecoder::decode`] (or [`StreamDecoder::events`] to see drops too); call
/// [`StreamDecoder::finish`] at the end of a finite input to drop or recover what is left.
#[derive(Clone)]
pub struct StreamDecoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    /// Stream offset of `buf[0]`.
    base: u64,
    last_byte: Option<Time>,
    timeout: Duration,
    stats: DecodeStats,
}

impl std::fmt::Debug for StreamDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamDecoder")
            .field("buffered", &self.len)
            .field("timeout", &self.timeout)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Default for StreamDecoder {
    fn default() -> Self {
        StreamDecoder::new(Duration::ZERO)
    }
}

impl StreamDecoder {
    /// A decoder that drops a partial packet when no byte has arrived for `inter_byte_timeout`
    /// (`Duration::ZERO` disables the timeout).
    pub fn new(inter_byte_timeout: Duration) -> StreamDecoder {
        StreamDecoder {
            buf: [0; MAX_FRAME],
            len: 0,
            base: 0,
            last_byte: None,
            timeout: inter_byte_timeout,
            stats: DecodeStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Number of bytes held for an incomplete packet.
    pub fn buffered(&self) -> usize {
        self.len
    }

    /// Forgets any buffered bytes without counting them (after a deliberate flush).
    pub fn clear(&mut self) {
        self.base += self.len as u64;
        self.len = 0;
    }

    /// When a buffered partial packet will be dropped for the inter-byte timeout, if any.
    pub fn deadline(&self) -> Option<Time> {
        match self.last_byte {
            Some(t) if self.len > 0 && !self.timeout.is_zero() => Some(t + self.timeout),
            _ => None,
        }
    }

    /// Decodes `chunk` received at `now`, yielding valid packets; drops are counted.
    pub fn decode<'a>(&'a mut self, now: Time, chunk: &'a [u8]) -> Packets<'a> {
        Packets {
            inner: self.events(now, chunk),
        }
    }

    /// Like [`StreamDecoder::decode`] but also yields each drop and garbage run.
    pub fn events<'a>(&'a mut self, now: Time, chunk: &'a [u8]) -> Events<'a> {
        let expired = match self.last_byte {
            Some(t) => {
                !self.timeout.is_zero() && self.len > 0 && now.saturating_since(t) > self.timeout
            }
            None => false,
        };
        if !chunk.is_empty() {
            self.last_byte = Some(now);
        }
        Events {
            dec: self,
            chunk,
            pos: 0,
            flushing: expired,
        }
    }

    /// Ends a finite input: recovers any whole packets still buffered and drops the rest.
    pub fn finish(&mut self) -> Events<'_> {
        Events {
            dec: self,
            chunk: &[],
            pos: 0,
            flushing: true,
        }
    }

    fn shift(&mut self, n: usize) {
        let n = n.min(self.len);
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
        self.base += n as u64;
    }

    /// Tries to make progress on the buffer alone. `None`: more bytes are needed.
    fn step(&mut self) -> Option<DecodeEvent> {
        loop {
            let buf = self.buf.get(..self.len).unwrap_or(&[]);
            let first = *buf.first()?;
            let offset = self.base;
            if first != HEADER[0] {
                let skip = buf
                    .iter()
                    .position(|&b| b == HEADER[0])
                    .unwrap_or(buf.len());
                self.stats.garbage_bytes += skip as u64;
                self.shift(skip);
                return Some(DecodeEvent::Garbage {
                    offset,
                    len: skip as u64,
                });
            }
            let second = *buf.get(1)?;
            if second != HEADER[1] {
                self.stats.garbage_bytes += 1;
                self.shift(1);
                return Some(DecodeEvent::Garbage { offset, len: 1 });
            }
            let count = *buf.get(2)?;
            if !(MIN_COUNT..=MAX_COUNT).contains(&count) {
                self.stats.bad_count += 1;
                self.shift(2);
                return Some(DecodeEvent::Dropped {
                    offset,
                    kind_byte: None,
                    kind: DropKind::BadCount { count },
                });
            }
            let total = 3 + usize::from(count);
            let span = buf.get(..total)?;
            let body = span.get(3..total - 2).unwrap_or(&[]);
            let computed = checksum(body);
            let received = u16::from_be_bytes([
                span.get(total - 2).copied().unwrap_or(0),
                span.get(total - 1).copied().unwrap_or(0),
            ]);
            let kind_byte = body.first().copied();
            if computed == received {
                let packet = Packet::new(kind_byte.unwrap_or(0), body.get(1..).unwrap_or(&[]));
                self.shift(total);
                if let Ok(packet) = packet {
                    self.stats.packets += 1;
                    return Some(DecodeEvent::Packet { offset, packet });
                }
                continue;
            }
            let inner_header = span.get(3..).unwrap_or(&[]).windows(2).any(|w| w == HEADER);
            let kind = if inner_header {
                self.stats.truncated += 1;
                DropKind::Truncated
            } else {
                self.stats.bad_checksum += 1;
                DropKind::BadChecksum { computed, received }
            };
            self.shift(2);
            return Some(DecodeEvent::Dropped {
                offset,
                kind_byte,
                kind,
            });
        }
    }

    /// Drops the stale partial packet at the front of the buffer (timeout or end of input).
    fn drop_partial(&mut self) -> Option<DecodeEvent> {
        let offset = self.base;
        if self.len == 0 {
            return None;
        }
        if self.len >= 2 {
            self.stats.truncated += 1;
            let kind_byte = self.buf.get(3).copied().filter(|_| self.len > 3);
            self.shift(2);
            Some(DecodeEvent::Dropped {
                offset,
                kind_byte,
                kind: DropKind::Truncated,
            })
        } else {
            let n = self.len as u64;
            self.stats.garbage_bytes += n;
            self.shift(self.len);
            Some(DecodeEvent::Garbage { offset, len: n })
        }
    }
}

/// Iterator over the events of one chunk (see [`StreamDecoder::events`]).
pub struct Events<'a> {
    dec: &'a mut StreamDecoder,
    chunk: &'a [u8],
    pos: usize,
    flushing: bool,
}

impl Iterator for Events<'_> {
    type Item = DecodeEvent;

    fn next(&mut self) -> Option<DecodeEvent> {
        loop {
            if let Some(ev) = self.dec.step() {
                return Some(ev);
            }
            if self.flushing {
                if let Some(ev) = self.dec.drop_partial() {
                    return Some(ev);
                }
                self.flushing = false;
            }
            // Need more bytes: copy as many as the current candidate can use.
            let rest = self.chunk.get(self.pos..).unwrap_or(&[]);
            if rest.is_empty() {
                return None;
            }
            let room = MAX_FRAME - self.dec.len;
            let want = self.wanted().min(room).max(1).min(rest.len());
            if let (Some(dst), Some(src)) = (
                self.dec.buf.get_mut(self.dec.len..self.dec.len + want),
                rest.get(..want),
            ) {
                dst.copy_from_slice(src);
                self.dec.len += want;
                self.pos += want;
            } else {
                return None;
            }
        }
    }
}

impl Events<'_> {
    /// How many more bytes the candidate at the front of the buffer needs.
    fn wanted(&self) -> usize {
        let d = &self.dec;
        match d.len {
            0..=2 => 1,
            _ => {
                let count = d.buf.get(2).copied().unwrap_or(0);
                (3 + usize::from(count)).saturating_sub(d.len).max(1)
            }
        }
    }
}

/// Iterator over the valid packets of one chunk (see [`StreamDecoder::decode`]).
pub struct Packets<'a> {
    inner: Events<'a>,
}

impl Iterator for Packets<'_> {
    type Item = Packet;

    fn next(&mut self) -> Option<Packet> {
        for ev in self.inner.by_ref() {
            if let DecodeEvent::Packet { packet, .. } = ev {
                return Some(packet);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::p2os::packet::EncodedPacket;

    #[test]
    fn byte_by_byte_equals_whole() {
        let f = EncodedPacket::encode(0x0B, &[0x3B, 0xC8, 0x00]).unwrap();
        let mut d = StreamDecoder::default();
        let mut got = Vec::new();
        for b in f.as_bytes() {
            got.extend(d.decode(Time::ZERO, std::slice::from_ref(b)));
        }
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].kind(), 0x0B);
        assert_eq!(got[0].data(), &[0x3B, 0xC8, 0x00]);
    }

    #[test]
    fn timeout_drops_partial_then_recovers() {
        let f = EncodedPacket::encode(0x0B, &[0x3B, 0xC8, 0x00]).unwrap();
        let mut d = StreamDecoder::new(Duration::from_millis(50));
        let bytes = f.as_bytes();
        assert_eq!(d.decode(Time::from_millis(0), &bytes[..5]).count(), 0);
        assert_eq!(d.deadline(), Some(Time::from_millis(50)));
        // 60 ms later a fresh packet arrives: the stale partial is dropped as truncated first.
        let got: Vec<_> = d.decode(Time::from_millis(60), bytes).collect();
        assert_eq!(got.len(), 1);
        assert_eq!(d.stats().truncated, 1);
        assert_eq!(d.stats().packets, 1);
        // Within the timeout the bytes join up (and here make a bad packet + a good one).
        let mut d = StreamDecoder::new(Duration::from_millis(50));
        assert_eq!(d.decode(Time::from_millis(0), &bytes[..5]).count(), 0);
        assert_eq!(d.decode(Time::from_millis(40), &bytes[5..]).count(), 1);
        assert_eq!(d.stats().dropped(), 0);
    }
}
