//! P2OS packet framing: `FA FB`, count, type/command byte, data, 16-bit checksum (high byte first).
//!
//! Owns the checksum rule, a fixed-buffer encoder ([`EncodedPacket`]) and the streaming decoder
//! ([`StreamDecoder`]) that takes arbitrary byte chunks, yields whole packets, resynchronises on the next
//! `FA FB` after garbage, a bad checksum, a truncated packet or an out-of-range count, and counts each
//! kind of drop. Nothing here allocates or panics on any input.

mod data;
mod decoder;

pub(crate) use data::DataReader;
pub use decoder::{DecodeEvent, DecodeStats, DropKind, Events, Packets, StreamDecoder};

/// The two header bytes that start every packet.
pub const HEADER: [u8; 2] = [0xFA, 0xFB];
/// The largest count byte P2OS accepts (bytes after the count byte, checksum included).
pub const MAX_COUNT: u8 = 200;
/// The smallest valid count byte: the type/command byte and the two checksum bytes.
pub const MIN_COUNT: u8 = 3;
/// The largest payload (type/command byte + data) a packet can carry: `MAX_COUNT - 2`.
pub const MAX_PAYLOAD: usize = MAX_COUNT as usize - 2;
/// The largest data part (after the type/command byte).
pub const MAX_DATA: usize = MAX_PAYLOAD - 1;
/// The largest whole packet on the wire: header, count byte and `MAX_COUNT` bytes.
pub const MAX_FRAME: usize = 3 + MAX_COUNT as usize;

/// The P2OS checksum of `bytes` (the type/command byte through the last data byte).
///
/// A 16-bit sum starting at 0 over byte pairs, the first byte of a pair as the high byte, masked to 16
/// bits; a final odd byte is XORed into the low byte.
pub fn checksum(bytes: &[u8]) -> u16 {
    let mut sum: u16 = 0;
    let mut pairs = bytes.chunks_exact(2);
    for pair in &mut pairs {
        if let [hi, lo] = pair {
            sum = sum.wrapping_add(u16::from_be_bytes([*hi, *lo]));
        }
    }
    if let [last] = pairs.remainder() {
        sum ^= u16::from(*last);
    }
    sum
}

/// Errors building a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The data part is longer than a packet can carry.
    #[error("packet data of {len} bytes exceeds the maximum of {MAX_DATA}")]
    TooLong {
        /// Data length asked for.
        len: usize,
    },
}

/// A decoded packet: its type (robot→client) or command (client→robot) byte and its data, without
/// header, count or checksum. Fixed size, `Copy`.
#[derive(Clone, Copy)]
pub struct Packet {
    kind: u8,
    len: u8,
    data: [u8; MAX_DATA],
}

impl Packet {
    /// A packet of type/command `kind` carrying `data`.
    pub fn new(kind: u8, data: &[u8]) -> Result<Packet, PacketError> {
        let mut p = Packet {
            kind,
            len: 0,
            data: [0; MAX_DATA],
        };
        let dst = p
            .data
            .get_mut(..data.len())
            .ok_or(PacketError::TooLong { len: data.len() })?;
        dst.copy_from_slice(data);
        p.len = data.len() as u8;
        Ok(p)
    }

    /// The type (robot→client) or command (client→robot) byte.
    pub fn kind(&self) -> u8 {
        self.kind
    }

    /// The data bytes after the type/command byte.
    pub fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// The whole packet on the wire, with header, count and checksum.
    pub fn frame(&self) -> EncodedPacket {
        // The data length is bounded by construction, so this cannot fail.
        EncodedPacket::encode(self.kind, self.data()).unwrap_or(EncodedPacket::EMPTY)
    }
}

impl PartialEq for Packet {
    fn eq(&self, other: &Packet) -> bool {
        self.kind == other.kind && self.data() == other.data()
    }
}
impl Eq for Packet {}

impl std::fmt::Debug for Packet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Packet {{ kind: 0x{:02X}, data: [", self.kind)?;
        for (i, b) in self.data().iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02X}")?;
        }
        f.write_str("] }")
    }
}

/// An encoded packet in a fixed buffer: the exact bytes to write.
#[derive(Clone, Copy)]
pub struct EncodedPacket {
    len: u8,
    buf: [u8; MAX_FRAME],
}

impl EncodedPacket {
    const EMPTY: EncodedPacket = EncodedPacket {
        len: 0,
        buf: [0; MAX_FRAME],
    };

    /// Encodes a packet of type/command `kind` with `data` (no allocation).
    pub fn encode(kind: u8, data: &[u8]) -> Result<EncodedPacket, PacketError> {
        if data.len() > MAX_DATA {
            return Err(PacketError::TooLong { len: data.len() });
        }
        let mut f = EncodedPacket::EMPTY;
        let count = 1 + data.len() + 2;
        let total = 3 + count;
        f.buf[0] = HEADER[0];
        f.buf[1] = HEADER[1];
        f.buf[2] = count as u8;
        f.buf[3] = kind;
        let body_end = 4 + data.len();
        if let Some(dst) = f.buf.get_mut(4..body_end) {
            dst.copy_from_slice(data);
        }
        let sum = f.buf.get(3..body_end).map(checksum).unwrap_or(0);
        let [hi, lo] = sum.to_be_bytes();
        if let Some(dst) = f.buf.get_mut(body_end..total) {
            dst.copy_from_slice(&[hi, lo]);
        }
        f.len = total as u8;
        Ok(f)
    }

    /// The bytes to send.
    pub fn as_bytes(&self) -> &[u8] {
        self.buf.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

impl PartialEq for EncodedPacket {
    fn eq(&self, other: &EncodedPacket) -> bool {
        self.as_bytes() == other.as_bytes()
    }
}
impl Eq for EncodedPacket {}

impl std::fmt::Debug for EncodedPacket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("EncodedPacket[")?;
        for (i, b) in self.as_bytes().iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02X}")?;
        }
        f.write_str("]")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_pairs_and_odd_byte() {
        // Hand-computed: 0x0B3B + 0xC800 = 0xD33B.
        assert_eq!(checksum(&[0x0B, 0x3B, 0xC8, 0x00]), 0xD33B);
        // Odd byte XORed into the low byte: 0x0102 ^ 0x03 = 0x0101.
        assert_eq!(checksum(&[0x01, 0x02, 0x03]), 0x0101);
        // Wrapping: 0xFFFF + 0x0002 = 0x0001.
        assert_eq!(checksum(&[0xFF, 0xFF, 0x00, 0x02]), 0x0001);
        assert_eq!(checksum(&[]), 0);
    }

    #[test]
    fn encode_rejects_oversize() {
        assert!(EncodedPacket::encode(0, &[0; MAX_DATA]).is_ok());
        assert_eq!(
            EncodedPacket::encode(0, &[0; MAX_DATA + 1]),
            Err(PacketError::TooLong { len: MAX_DATA + 1 })
        );
    }
}
