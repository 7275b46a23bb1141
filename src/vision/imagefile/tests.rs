//! Unit tests of the image file checks: the CRC, the PNG chunk walk, the early size check, the JPEG
//! markers, and the BMP and PNM headers.

use super::*;

/// The reason `bytes` are refused as bad (not as too large: no limit).
fn reason(bytes: &[u8]) -> String {
    match check(bytes, u64::MAX) {
        Err(Refusal::Bad(r)) => r,
        other => panic!("{other:?}"),
    }
}

/// A chunk: length, type, data, CRC.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut c = (data.len() as u32).to_be_bytes().to_vec();
    c.extend_from_slice(kind);
    c.extend_from_slice(data);
    c.extend_from_slice(&png_chunk_crc(kind, data).to_be_bytes());
    c
}

fn ihdr(w: u32, h: u32, depth: u8, colour: u8) -> Vec<u8> {
    let mut d = w.to_be_bytes().to_vec();
    d.extend_from_slice(&h.to_be_bytes());
    d.extend_from_slice(&[depth, colour, 0, 0, 0]);
    chunk(b"IHDR", &d)
}

#[test]
fn crc_matches_the_png_specification() {
    // The CRC of "IEND" with no data is the constant every PNG ends with.
    assert_eq!(png_chunk_crc(b"IEND", &[]), 0xAE42_6082);
    // The standard check value of CRC-32.
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
}

#[test]
fn png_structure_is_walked_chunk_by_chunk() {
    let mut f = PNG_SIGNATURE.to_vec();
    f.extend(ihdr(7, 5, 16, 0));
    f.extend(chunk(b"sBIT", &[12]));
    f.extend(chunk(b"IDAT", &[1, 2, 3]));
    let no_iend = f.clone();
    f.extend(chunk(b"IEND", &[]));
    let h = check(&f, u64::MAX).unwrap();
    assert_eq!(h.format, Format::Png);
    assert_eq!(h.size, Some((7, 5)));
    assert_eq!(h.full_scale, Some(4095));
    assert_eq!(reason(&no_iend), "truncated PNG (no IEND chunk)");
    let end = f.len() - 12;
    assert_eq!(
        reason(&f[..f.len() - 2]),
        format!("truncated PNG (no IEND chunk; the file ends inside chunk IEND at byte {end})")
    );
    assert_eq!(
        reason(&f[..f.len() - 9]),
        format!("truncated PNG (no IEND chunk; the file ends inside a chunk header at byte {end})")
    );
    let mut bad_crc = f.clone();
    bad_crc[8 + 25 + 8] ^= 1; // the sBIT byte
    assert_eq!(
        reason(&bad_crc),
        "corrupt PNG (CRC mismatch in chunk sBIT at byte 33)"
    );
    let mut text_mode = f.clone();
    text_mode[4] = b'\n';
    assert!(reason(&text_mode).contains("bad signature"));
    let mut no_idat = PNG_SIGNATURE.to_vec();
    no_idat.extend(ihdr(7, 5, 8, 0));
    no_idat.extend(chunk(b"IEND", &[]));
    assert!(reason(&no_idat).contains("no IDAT"));
    let mut bad_depth = PNG_SIGNATURE.to_vec();
    bad_depth.extend(ihdr(7, 5, 16, 3));
    assert!(reason(&bad_depth).contains("bit depth 16 with colour type 3"));
}

#[test]
fn the_size_is_checked_as_soon_as_the_header_gives_it() {
    // An IHDR of 30000x30000 and nothing after it: too large, before the missing IEND.
    let mut f = PNG_SIGNATURE.to_vec();
    f.extend(ihdr(30000, 30000, 8, 0));
    assert_eq!(
        check(&f, 40_000_000),
        Err(Refusal::TooLarge {
            width: 30000,
            height: 30000
        })
    );
    assert_eq!(reason(&f), "truncated PNG (no IEND chunk)");
    assert_eq!(
        check(b"P5 6000 7000 255\n", 40_000_000),
        Err(Refusal::TooLarge {
            width: 6000,
            height: 7000
        })
    );
    // At the limit exactly: not too large (then truncated).
    assert!(matches!(
        check(b"P5 5000 8000 255\n", 40_000_000),
        Err(Refusal::Bad(_))
    ));
}

#[test]
fn jpeg_markers_are_walked_to_the_end_of_image() {
    // SOI, APP0 (4 bytes of data), SOF0 (8-bit, 3x2, one component), SOS, entropy data with
    // stuffing and a restart marker, EOI, padding.
    let mut f = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x06, 1, 2, 3, 4];
    f.extend([0xFF, 0xC0, 0x00, 0x0B, 8, 0, 2, 0, 3, 1, 1, 0x11, 0]);
    f.extend([0xFF, 0xDA, 0x00, 0x08, 1, 1, 0, 0, 0x3F, 0]);
    f.extend([0x12, 0xFF, 0x00, 0x34, 0xFF, 0xD0, 0x56]);
    let cut = f.clone();
    f.extend([0xFF, 0xFF, 0xD9, 0, 0]);
    let h = check(&f, u64::MAX).unwrap();
    assert_eq!((h.format, h.size), (Format::Jpeg, Some((3, 2))));
    assert_eq!(reason(&cut), "truncated JPEG (no end-of-image marker)");
    assert!(reason(&f[..8]).contains("runs past the end"));
    let mut bad = f.clone();
    bad[24] = 0x05; // the SOS marker becomes a reserved one
    assert!(reason(&bad).contains("invalid marker ff05"));
}

#[test]
fn bmp_and_pnm_headers_give_the_size_and_truncation() {
    let mut pgm = b"P5\n# a comment\n3 2\n4095\n".to_vec();
    pgm.extend([0u8; 12]);
    let h = check(&pgm, u64::MAX).unwrap();
    assert_eq!(
        (h.format, h.size, h.full_scale),
        (Format::Pnm, Some((3, 2)), Some(4095))
    );
    assert!(reason(&pgm[..pgm.len() - 1]).starts_with("truncated PGM"));
    assert!(reason(b"P5\n30000 ").contains("before its height"));
    // A 2x2 24-bit BMP: 14 + 40 header bytes, rows of 8 bytes.
    let mut bmp = b"BM".to_vec();
    bmp.extend(70u32.to_le_bytes());
    bmp.extend([0; 4]);
    bmp.extend(54u32.to_le_bytes());
    bmp.extend(40u32.to_le_bytes());
    bmp.extend(2i32.to_le_bytes());
    bmp.extend((-2i32).to_le_bytes());
    bmp.extend(1u16.to_le_bytes());
    bmp.extend(24u16.to_le_bytes());
    bmp.extend([0; 24]);
    bmp.extend([0; 16]);
    assert_eq!(check(&bmp, u64::MAX).unwrap().size, Some((2, 2)));
    assert!(reason(&bmp[..69]).starts_with("truncated BMP"));
    assert_eq!(reason(&[]), "empty file");
    assert_eq!(check(b"GIF89a", u64::MAX).unwrap().format, Format::Other);
}
