//! Checks of an image file's bytes before OpenCV decodes them: the structure of a PNG (signature, every
//! chunk inside the file with a correct CRC, IHDR first, IDAT, IEND) and a JPEG (SOI, every segment
//! inside the file, the scans up to an end-of-image marker), and the header of a BMP and a PNM
//! (PGM/PPM/PBM) file, so that a truncated or corrupt file is refused with a clear reason and an
//! oversized one before any pixel is allocated. Other formats go to OpenCV unchecked.
//!
//! Nothing here allocates in proportion to the image: the checks walk the bytes once.

/// The file formats recognised from their first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Format {
    /// PNG (`89 50 4E 47`).
    Png,
    /// JPEG (`FF D8 FF`).
    Jpeg,
    /// Windows bitmap (`BM`).
    Bmp,
    /// Netpbm P1–P6 (PBM, PGM, PPM).
    Pnm,
    /// Anything else: left to OpenCV (TIFF, WebP, …, or not an image).
    Other,
}

impl Format {
    /// The format's name in messages.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Format::Png => "PNG",
            Format::Jpeg => "JPEG",
            Format::Bmp => "BMP",
            Format::Pnm => "PNM",
            Format::Other => "image",
        }
    }
}

/// What the checks learnt from a file's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Header {
    /// The format, from the first bytes.
    pub format: Format,
    /// Width and height, pixels, when the format's header was parsed (`None` for [`Format::Other`]).
    pub size: Option<(u64, u64)>,
    /// The full-scale sample value when the file states it: `2^s − 1` for a 16-bit PNG's sBIT chunk
    /// (`s` significant bits), the maxval of a PGM/PPM file (8- or 16-bit).
    pub full_scale: Option<u32>,
}

/// Why a file is refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Refusal {
    /// Truncated or corrupt: the reason, for a message naming the file (e.g. "truncated PNG (no IEND
    /// chunk)").
    Bad(String),
    /// The header gives a size over the pixel limit.
    TooLarge {
        /// Width, pixels.
        width: u64,
        /// Height, pixels.
        height: u64,
    },
}

impl From<String> for Refusal {
    fn from(reason: String) -> Refusal {
        Refusal::Bad(reason)
    }
}

impl From<&str> for Refusal {
    fn from(reason: &str) -> Refusal {
        Refusal::Bad(reason.to_string())
    }
}

/// [`Refusal::TooLarge`] when `width × height` exceeds `max_image_pixels`.
fn limit(width: u64, height: u64, max_image_pixels: u64) -> Result<(), Refusal> {
    if width.saturating_mul(height) > max_image_pixels {
        Err(Refusal::TooLarge { width, height })
    } else {
        Ok(())
    }
}

/// Recognises the format of `bytes` and checks its structure. The size, as soon as the header gives
/// it, is checked against `max_image_pixels` (before the rest of the file).
pub(crate) fn check(bytes: &[u8], max_image_pixels: u64) -> Result<Header, Refusal> {
    if bytes.is_empty() {
        return Err(Refusal::Bad("empty file".into()));
    }
    match format_of(bytes) {
        Format::Png => png(bytes, max_image_pixels),
        Format::Jpeg => jpeg(bytes, max_image_pixels),
        Format::Bmp => bmp(bytes, max_image_pixels),
        Format::Pnm => pnm(bytes, max_image_pixels),
        Format::Other => Ok(Header {
            format: Format::Other,
            size: None,
            full_scale: None,
        }),
    }
}

/// The format named by the first bytes.
fn format_of(b: &[u8]) -> Format {
    if b.starts_with(&[0x89, b'P', b'N', b'G']) {
        Format::Png
    } else if b.starts_with(&[0xFF, 0xD8]) {
        Format::Jpeg
    } else if b.starts_with(b"BM") {
        Format::Bmp
    } else if b.len() >= 3
        && b[0] == b'P'
        && (b'1'..=b'6').contains(&b[1])
        && (b[2].is_ascii_whitespace() || b[2] == b'#')
    {
        Format::Pnm
    } else {
        Format::Other
    }
}

/// The first bytes of a file, in hex, for a message about an unrecognised file.
pub(crate) fn first_bytes(b: &[u8]) -> String {
    let hex: Vec<String> = b.iter().take(8).map(|x| format!("{x:02x}")).collect();
    hex.join(" ")
}

/// The CRC-32 table (ISO 3309 / PNG: polynomial 0xEDB88320, reflected).
const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut n = 0;
    while n < 256 {
        let mut c = n as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[n] = c;
        n += 1;
    }
    t
};

/// Runs the CRC-32 register `c` over `data`.
fn crc32_update(mut c: u32, data: &[u8]) -> u32 {
    for &b in data {
        c = CRC_TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    c
}

/// The CRC-32 of `data`.
#[cfg(test)]
fn crc32(data: &[u8]) -> u32 {
    !crc32_update(!0, data)
}

/// The CRC a PNG chunk of type `kind` and contents `data` carries (over the type and the data).
pub(crate) fn png_chunk_crc(kind: &[u8; 4], data: &[u8]) -> u32 {
    !crc32_update(crc32_update(!0, kind), data)
}

fn be16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_be_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

fn be32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_be_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

fn le16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

fn le32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// The printable name of a PNG chunk type.
fn chunk_name(kind: &[u8]) -> String {
    if kind.iter().all(u8::is_ascii_alphabetic) {
        String::from_utf8_lossy(kind).into_owned()
    } else {
        format!(
            "0x{}",
            kind.iter().map(|b| format!("{b:02x}")).collect::<String>()
        )
    }
}

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// Walks the chunks of a PNG: each inside the file, its CRC right, IHDR first and valid, an IDAT, an
/// IEND. Bytes after IEND are ignored (as libpng does).
fn png(b: &[u8], max_image_pixels: u64) -> Result<Header, Refusal> {
    if b.len() < PNG_SIGNATURE.len() {
        return Err(Refusal::Bad(format!(
            "truncated PNG ({} bytes, shorter than the signature)",
            b.len()
        )));
    }
    if b[..8] != PNG_SIGNATURE {
        return Err(Refusal::Bad(
            "corrupt PNG (bad signature: line endings converted by a text-mode transfer?)".into(),
        ));
    }
    let mut at = 8usize;
    let mut ihdr: Option<(u32, u32, u8, u8)> = None;
    let mut sbit: Option<u8> = None;
    let mut idat = false;
    loop {
        if at == b.len() {
            return Err(Refusal::Bad("truncated PNG (no IEND chunk)".into()));
        }
        let (Some(len), Some(kind)) = (be32(b, at), b.get(at + 4..at + 8)) else {
            return Err(Refusal::Bad(format!(
                "truncated PNG (no IEND chunk; the file ends inside a chunk header at byte {at})"
            )));
        };
        let name = chunk_name(kind);
        if len > 0x7FFF_FFFF {
            return Err(Refusal::Bad(format!(
                "corrupt PNG (chunk {name} at byte {at} claims {len} bytes)"
            )));
        }
        let len = len as usize;
        let end = at + 12 + len;
        if end > b.len() {
            return Err(Refusal::Bad(format!(
                "truncated PNG (no IEND chunk; the file ends inside chunk {name} at byte {at})"
            )));
        }
        let data = &b[at + 8..at + 8 + len];
        let stored = be32(b, at + 8 + len).unwrap_or(0);
        let mut k = [0u8; 4];
        k.copy_from_slice(kind);
        if png_chunk_crc(&k, data) != stored {
            return Err(Refusal::Bad(format!(
                "corrupt PNG (CRC mismatch in chunk {name} at byte {at})"
            )));
        }
        match (&k, ihdr) {
            (b"IHDR", None) => {
                if len != 13 {
                    return Err(Refusal::Bad(format!(
                        "corrupt PNG (IHDR of {len} bytes, not 13)"
                    )));
                }
                let (w, h) = (be32(data, 0).unwrap_or(0), be32(data, 4).unwrap_or(0));
                let (depth, colour) = (data[8], data[9]);
                if w == 0 || h == 0 || w > 0x7FFF_FFFF || h > 0x7FFF_FFFF {
                    return Err(Refusal::Bad(format!("corrupt PNG (IHDR size {w}x{h})")));
                }
                let ok = match colour {
                    0 => [1, 2, 4, 8, 16].contains(&depth),
                    3 => [1, 2, 4, 8].contains(&depth),
                    2 | 4 | 6 => [8, 16].contains(&depth),
                    _ => false,
                };
                if !ok {
                    return Err(Refusal::Bad(format!(
                        "corrupt PNG (IHDR: bit depth {depth} with colour type {colour})"
                    )));
                }
                limit(u64::from(w), u64::from(h), max_image_pixels)?;
                ihdr = Some((w, h, depth, colour));
            }
            (_, None) => {
                return Err(Refusal::Bad(format!(
                    "corrupt PNG (the first chunk is {name}, not IHDR)"
                )));
            }
            (b"IHDR", Some(_)) => {
                return Err(Refusal::Bad("corrupt PNG (a second IHDR chunk)".into()));
            }
            (b"sBIT", Some((_, _, _, colour))) => {
                // The significant bits of the colour channels (alpha, the last of 2 or 4, is left out).
                let channels = match colour {
                    0 | 4 => 1,
                    _ => 3,
                };
                sbit = data.iter().take(channels).copied().max();
            }
            (b"IDAT", Some(_)) => idat = true,
            (b"IEND", Some((w, h, depth, _))) => {
                if !idat {
                    return Err(Refusal::Bad(
                        "corrupt PNG (no image data: no IDAT chunk)".into(),
                    ));
                }
                // An sBIT outside 1..=depth is invalid and ignored (libpng ignores it too).
                let full_scale = sbit
                    .filter(|&s| s >= 1 && s <= depth && depth == 16)
                    .map(|s| (1u32 << s) - 1);
                return Ok(Header {
                    format: Format::Png,
                    size: Some((u64::from(w), u64::from(h))),
                    full_scale,
                });
            }
            _ => {}
        }
        at = end;
    }
}

/// True for the start-of-frame markers SOF0–SOF15 (not DHT C4, JPG C8, DAC CC).
fn is_sof(m: u8) -> bool {
    matches!(m, 0xC0..=0xCF) && !matches!(m, 0xC4 | 0xC8 | 0xCC)
}

/// Walks the markers of a JPEG: SOI, every segment inside the file (skipped by its length), the
/// frame header (SOFn: the size), the entropy-coded data of each scan up to the next marker, and an
/// end-of-image marker (EOI). Fill bytes (`FF`) before a marker are skipped; bytes after EOI (padding,
/// an appended preview) are ignored, as libjpeg ignores them.
fn jpeg(b: &[u8], max_image_pixels: u64) -> Result<Header, Refusal> {
    let mut at = 2usize;
    let mut size: Option<(u64, u64)> = None;
    let mut scans = 0u32;
    loop {
        // A marker: FF, any fill FFs, then the code.
        match b.get(at) {
            None => {
                return Err(Refusal::Bad(
                    "truncated JPEG (no end-of-image marker)".into(),
                ));
            }
            Some(0xFF) => {}
            Some(x) => {
                return Err(Refusal::Bad(format!(
                    "corrupt JPEG (byte {x:02x} at {at} where a marker should be)"
                )));
            }
        }
        while b.get(at + 1) == Some(&0xFF) {
            at += 1;
        }
        let Some(&m) = b.get(at + 1) else {
            return Err(Refusal::Bad(
                "truncated JPEG (no end-of-image marker)".into(),
            ));
        };
        let marker_at = at;
        at += 2;
        match m {
            0xD9 => {
                if scans == 0 {
                    return Err(Refusal::Bad(
                        "corrupt JPEG (end-of-image marker before any scan)".into(),
                    ));
                }
                let (w, h) = size.ok_or("corrupt JPEG (no frame header SOFn)")?;
                return Ok(Header {
                    format: Format::Jpeg,
                    size: Some((w, h)),
                    full_scale: None,
                });
            }
            0xD8 => {
                return Err(Refusal::Bad(format!(
                    "corrupt JPEG (a second start-of-image marker at byte {marker_at})"
                )));
            }
            0xD0..=0xD7 | 0x01 => continue,
            0x00 | 0x02..=0xBF => {
                return Err(Refusal::Bad(format!(
                    "corrupt JPEG (invalid marker ff{m:02x} at byte {marker_at})"
                )));
            }
            _ => {}
        }
        let Some(len) = be16(b, at) else {
            return Err(Refusal::Bad(
                "truncated JPEG (no end-of-image marker)".into(),
            ));
        };
        let len = usize::from(len);
        if len < 2 {
            return Err(Refusal::Bad(format!(
                "corrupt JPEG (segment ff{m:02x} at byte {marker_at} of length {len})"
            )));
        }
        if at + len > b.len() {
            return Err(Refusal::Bad(format!(
                "truncated JPEG (no end-of-image marker; segment ff{m:02x} at byte {marker_at} runs past the end)"
            )));
        }
        if is_sof(m) && size.is_none() {
            let (Some(h), Some(w)) = (be16(b, at + 3), be16(b, at + 5)) else {
                return Err(Refusal::Bad(format!(
                    "corrupt JPEG (frame header ff{m:02x} of {len} bytes)"
                )));
            };
            if len < 8 {
                return Err(Refusal::Bad(format!(
                    "corrupt JPEG (frame header ff{m:02x} of {len} bytes)"
                )));
            }
            if h == 0 {
                return Err(Refusal::Bad(
                    "JPEG of height 0 (set by a DNL marker), not supported".into(),
                ));
            }
            if w == 0 {
                return Err(Refusal::Bad(
                    "corrupt JPEG (frame header of width 0)".into(),
                ));
            }
            limit(u64::from(w), u64::from(h), max_image_pixels)?;
            size = Some((u64::from(w), u64::from(h)));
        }
        at += len;
        if m == 0xDA {
            if size.is_none() {
                return Err(Refusal::Bad(
                    "corrupt JPEG (a scan before the frame header SOFn)".into(),
                ));
            }
            scans += 1;
            // The entropy-coded data: up to the next FF that is neither stuffing (FF 00), a restart
            // marker (FF D0–D7) nor fill (FF FF).
            loop {
                let Some(off) = b.get(at..).and_then(|r| r.iter().position(|&x| x == 0xFF)) else {
                    return Err(Refusal::Bad(
                        "truncated JPEG (no end-of-image marker)".into(),
                    ));
                };
                at += off;
                match b.get(at + 1) {
                    None => {
                        return Err(Refusal::Bad(
                            "truncated JPEG (no end-of-image marker)".into(),
                        ));
                    }
                    Some(0x00 | 0xD0..=0xD7) => at += 2,
                    Some(_) => break,
                }
            }
        }
    }
}

/// Reads the header of a BMP: the size (BITMAPCOREHEADER or BITMAPINFOHEADER and later), and for
/// uncompressed pixels checks that the file holds them all.
fn bmp(b: &[u8], max_image_pixels: u64) -> Result<Header, Refusal> {
    let short = || format!("truncated BMP ({} bytes, shorter than its header)", b.len());
    let offset = le32(b, 10).ok_or_else(short)? as usize;
    let info = le32(b, 14).ok_or_else(short)?;
    let (w, h, bpp, compression) = if info == 12 {
        let w = i64::from(le16(b, 18).ok_or_else(short)?);
        let h = i64::from(le16(b, 20).ok_or_else(short)?);
        (w, h, le16(b, 24).ok_or_else(short)?, 0)
    } else if info >= 40 {
        let w = i64::from(le32(b, 18).ok_or_else(short)? as i32);
        let h = i64::from(le32(b, 22).ok_or_else(short)? as i32);
        (
            w,
            h,
            le16(b, 28).ok_or_else(short)?,
            le32(b, 30).ok_or_else(short)?,
        )
    } else {
        return Err(Refusal::Bad(format!(
            "corrupt BMP (info header of {info} bytes)"
        )));
    };
    if w <= 0 || h == 0 {
        return Err(Refusal::Bad(format!("corrupt BMP (size {w}x{h})")));
    }
    let (w, h) = (w.unsigned_abs(), h.unsigned_abs());
    limit(w, h, max_image_pixels)?;
    if compression == 0 && [1, 4, 8, 16, 24, 32].contains(&bpp) {
        let stride = (w * u64::from(bpp)).div_ceil(32) * 4;
        let need = stride.saturating_mul(h);
        let have = (b.len() as u64).saturating_sub(offset as u64);
        if need > have {
            return Err(Refusal::Bad(format!(
                "truncated BMP (its {w}x{h} pixels need {need} bytes, the file has {have})"
            )));
        }
    }
    Ok(Header {
        format: Format::Bmp,
        size: Some((w, h)),
        full_scale: None,
    })
}

/// Reads the header of a PBM/PGM/PPM (P1–P6): width, height and maxval (comments skipped), and for
/// the binary kinds checks that the file holds every pixel.
fn pnm(b: &[u8], max_image_pixels: u64) -> Result<Header, Refusal> {
    let kind = b[1];
    let name = match kind {
        b'1' | b'4' => "PBM",
        b'2' | b'5' => "PGM",
        _ => "PPM",
    };
    let mut at = 2usize;
    let mut fields = [0u64; 3];
    let count = if matches!(kind, b'1' | b'4') { 2 } else { 3 };
    for (i, field) in fields.iter_mut().take(count).enumerate() {
        // Whitespace and comments, then digits.
        loop {
            match b.get(at) {
                Some(c) if c.is_ascii_whitespace() => at += 1,
                Some(b'#') => {
                    while b.get(at).is_some_and(|&c| c != b'\n' && c != b'\r') {
                        at += 1;
                    }
                }
                _ => break,
            }
        }
        let start = at;
        while b.get(at).is_some_and(u8::is_ascii_digit) {
            at += 1;
        }
        let what = ["width", "height", "maxval"][i];
        if at == start {
            return Err(Refusal::Bad(if at >= b.len() {
                format!("truncated {name} (the header ends before its {what})")
            } else {
                format!("corrupt {name} (no {what} in the header)")
            }));
        }
        *field = std::str::from_utf8(&b[start..at])
            .ok()
            .and_then(|s| s.parse().ok())
            .filter(|&v| v > 0 && v <= u64::from(u32::MAX))
            .ok_or_else(|| format!("corrupt {name} ({what} out of range)"))?;
    }
    let [w, h, maxval] = fields;
    limit(w, h, max_image_pixels)?;
    if count == 3 && maxval > 65535 {
        return Err(Refusal::Bad(format!(
            "corrupt {name} (maxval {maxval} above 65535)"
        )));
    }
    // One whitespace byte separates the header from binary pixels.
    let data = (b.len() as u64).saturating_sub(at as u64 + 1);
    let bytes_per_sample = if maxval > 255 { 2 } else { 1 };
    let need = match kind {
        b'4' => Some(w.div_ceil(8).saturating_mul(h)),
        b'5' => Some(w.saturating_mul(h).saturating_mul(bytes_per_sample)),
        b'6' => Some(
            w.saturating_mul(h)
                .saturating_mul(3)
                .saturating_mul(bytes_per_sample),
        ),
        _ => None,
    };
    if let Some(need) = need
        && need > data
    {
        return Err(Refusal::Bad(format!(
            "truncated {name} (its {w}x{h} pixels need {need} bytes, the file has {data})"
        )));
    }
    Ok(Header {
        format: Format::Pnm,
        size: Some((w, h)),
        full_scale: (count == 3).then_some(maxval as u32),
    })
}

#[cfg(test)]
mod tests;
