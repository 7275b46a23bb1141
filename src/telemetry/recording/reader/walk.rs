//! The walk over a recording's records in file order: each chunk decompressed and checked whole (its
//! declared size, its CRC, records inside it), stopping at the first damage and saying where.

use mcap::records::{ChunkHeader, Record};

use super::MAGIC;

/// The largest uncompressed chunk a reader accepts, bytes: a chunk is closed at
/// [`super::super::writer::CHUNK_SIZE`] plus at most one message, and the largest message is a camera frame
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
