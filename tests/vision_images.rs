//! Bad image files get a clear error naming the file and the problem, never garbage or OpenCV's own
//! message: truncated PNG and JPEG files, a corrupt chunk, an empty file, random bytes, oversized
//! headers (refused before decoding); 16-bit images are scaled by their real bit depth. Every file is
//! made here: encoded by OpenCV, then cut or patched, so the truth is known by construction.

use std::path::{Path, PathBuf};
use std::process::Command;

use agvd::clock::Time;
use agvd::pipeline::{Camera, CameraFault};
use agvd::telemetry::recording::replay::ReplayCamera;
use agvd::telemetry::recording::{Recording, schema};
use agvd::vision::{
    DEFAULT_MAX_IMAGE_PIXELS, FrameSource, GrayImage, ImageDir, VisionError, VisionParams, inspect,
};
use opencv::core::{CV_16UC1, Mat, Scalar, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("agvd-images-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 64x48 grey gradient with some texture (so JPEG has work to do).
fn gradient() -> GrayImage {
    let (w, h) = (64usize, 48usize);
    let data = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            ((x * 3 + y * 2 + (x * y) % 7) % 256) as u8
        })
        .collect();
    GrayImage::new(w, h, data).unwrap()
}

/// `img` encoded by OpenCV as `ext` (".png", ".jpg").
fn encode(img: &GrayImage, ext: &str) -> Vec<u8> {
    let mut buf = Vector::<u8>::new();
    let mat = img.as_mat().unwrap();
    assert!(imgcodecs::imencode(ext, &mat, &mut buf, &Vector::new()).unwrap());
    buf.to_vec()
}

/// The CRC-32 of PNG chunks, bit by bit (independent of the table-driven one in the crate).
fn crc32(parts: &[&[u8]]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in parts.iter().flat_map(|p| p.iter()) {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG chunk: length, type, data, CRC.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut c = (data.len() as u32).to_be_bytes().to_vec();
    c.extend_from_slice(kind);
    c.extend_from_slice(data);
    c.extend_from_slice(&crc32(&[kind, data]).to_be_bytes());
    c
}

/// `png` with its IHDR's width and height replaced (and the CRC recomputed).
fn patch_ihdr_size(png: &[u8], w: u32, h: u32) -> Vec<u8> {
    // Signature (8), then IHDR: length (4), "IHDR" (4), width (4), height (4), 5 more bytes, CRC (4).
    assert_eq!(&png[12..16], b"IHDR");
    let mut p = png.to_vec();
    p[16..20].copy_from_slice(&w.to_be_bytes());
    p[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32(&[&p[12..29]]);
    p[29..33].copy_from_slice(&crc.to_be_bytes());
    p
}

/// `png` with `extra` (whole chunks) inserted right after IHDR.
fn insert_after_ihdr(png: &[u8], extra: &[u8]) -> Vec<u8> {
    let mut p = png[..33].to_vec();
    p.extend_from_slice(extra);
    p.extend_from_slice(&png[33..]);
    p
}

/// A 16-bit grey PNG of 64x64 holding `value(x, y)`, encoded by OpenCV (no sBIT chunk).
fn png16(value: impl Fn(usize, usize) -> u16) -> (Vec<u8>, Vec<u16>) {
    let mut m = Mat::new_rows_cols_with_default(64, 64, CV_16UC1, Scalar::all(0.0)).unwrap();
    let mut values = Vec::new();
    for y in 0..64 {
        for x in 0..64 {
            let v = value(x, y);
            *m.at_2d_mut::<u16>(y as i32, x as i32).unwrap() = v;
            values.push(v);
        }
    }
    let mut buf = Vector::<u8>::new();
    assert!(imgcodecs::imencode(".png", &m, &mut buf, &Vector::new()).unwrap());
    let bytes = buf.to_vec();
    assert_eq!((bytes[24], bytes[25]), (16, 0), "a 16-bit grey PNG");
    (bytes, values)
}

/// The error of loading `bytes` written as `name` in `dir`, and the file's path.
fn load_err(dir: &Path, name: &str, bytes: &[u8]) -> (VisionError, String) {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    let e = GrayImage::load(&p).expect_err(name);
    (e, p.display().to_string())
}

/// A message is clear: it starts with the file, and none of OpenCV's own words are in it.
fn assert_clear(msg: &str, path: &str, what: &str) {
    assert!(msg.starts_with(&format!("{path}: ")), "{msg}");
    assert!(msg.contains(what), "{msg} (expected {what:?})");
    for opencv_text in ["OpenCV(", "Assertion", "error: (-", "cv::", "imdecode"] {
        assert!(!msg.contains(opencv_text), "{msg}");
    }
}

#[test]
fn a_whole_png_loads_and_every_truncation_is_refused_naming_the_file() {
    let dir = temp_dir("png-cut");
    let img = gradient();
    let png = encode(&img, ".png");
    let whole = dir.join("whole.png");
    std::fs::write(&whole, &png).unwrap();
    assert_eq!(GrayImage::load(&whole).unwrap(), img);
    // Cut by 1 byte (inside the IEND CRC), 12 (IEND gone), 13 (into the last IDAT), half the file, all
    // but the signature, inside the signature.
    let n = png.len();
    for cut in [1, 12, 13, n / 2, n - 8] {
        let (e, path) = load_err(&dir, &format!("cut{cut}.png"), &png[..n - cut]);
        assert!(matches!(e, VisionError::Codec { .. }), "{e:?}");
        assert_clear(&e.to_string(), &path, "truncated PNG (no IEND chunk");
    }
    let (e, path) = load_err(&dir, "sig.png", &png[..5]);
    assert_clear(&e.to_string(), &path, "truncated PNG (5 bytes");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_corrupt_png_chunk_is_refused_by_its_crc() {
    let dir = temp_dir("png-crc");
    let png = encode(&gradient(), ".png");
    // The first IDAT: after the signature and IHDR, possibly behind other chunks; find it by name.
    let idat = png.windows(4).position(|w| w == b"IDAT").unwrap() - 4;
    let mut bad = png.clone();
    bad[idat + 8 + 10] ^= 0x40; // one bit of the compressed pixels
    let (e, path) = load_err(&dir, "flipped.png", &bad);
    assert_eq!(
        e.to_string(),
        format!("{path}: corrupt PNG (CRC mismatch in chunk IDAT at byte {idat})")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_truncated_jpeg_is_refused_and_a_whole_or_padded_one_loads() {
    let dir = temp_dir("jpeg-cut");
    let img = gradient();
    let jpg = encode(&img, ".jpg");
    assert_eq!(&jpg[jpg.len() - 2..], &[0xFF, 0xD9]);
    // The whole file decodes close to the original (JPEG is lossy), with or without trailing padding.
    let mut padded = jpg.clone();
    padded.extend_from_slice(&[0; 16]);
    for (name, bytes) in [("whole.jpg", &jpg), ("padded.jpg", &padded)] {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        let back = GrayImage::load(&p).unwrap();
        assert_eq!((back.width(), back.height()), (64, 48));
        let err: f64 = back
            .data()
            .iter()
            .zip(img.data())
            .map(|(&a, &b)| f64::from(a.abs_diff(b)))
            .sum::<f64>()
            / img.data().len() as f64;
        assert!(err < 4.0, "{name}: mean error {err}");
    }
    // Cut by 2 (the end-of-image marker: libjpeg decodes this silently with a "premature end"
    // warning), by 1, by 100 (inside the scan), to half the file: each refused.
    let n = jpg.len();
    for cut in [1, 2, 100, n / 2] {
        let (e, path) = load_err(&dir, &format!("P{cut}.jpg"), &jpg[..n - cut]);
        assert!(matches!(e, VisionError::Codec { .. }), "{e:?}");
        assert_clear(
            &e.to_string(),
            &path,
            "truncated JPEG (no end-of-image marker",
        );
    }
    // Cut inside the headers (before the scan): a segment runs past the end.
    let (e, path) = load_err(&dir, "head.jpg", &jpg[..30]);
    assert_clear(&e.to_string(), &path, "runs past the end");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_empty_file_and_random_bytes_are_clear_errors() {
    let dir = temp_dir("empty");
    let (e, path) = load_err(&dir, "empty.png", &[]);
    assert_eq!(e.to_string(), format!("{path}: empty file"));
    // Random bytes (a fixed LCG), the first forced to 00 so that no format's signature can match.
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    let mut noise: Vec<u8> = (0..4096)
        .map(|_| {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (x >> 56) as u8
        })
        .collect();
    noise[0] = 0;
    let first: Vec<String> = noise[..8].iter().map(|b| format!("{b:02x}")).collect();
    let (e, path) = load_err(&dir, "noise.png", &noise);
    assert_eq!(
        e.to_string(),
        format!(
            "{path}: not an image OpenCV can decode (first bytes {})",
            first.join(" ")
        )
    );
    // A PNG signature followed by noise: corrupt, named as a PNG.
    let mut fake = encode(&gradient(), ".png")[..8].to_vec();
    fake.extend_from_slice(&noise);
    let (e, path) = load_err(&dir, "fake.png", &fake);
    assert_clear(&e.to_string(), &path, "PNG");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `v` of full scale `full` in 8 bits, rounded: the expected value, in floating point.
fn expected(v: u16, full: f64) -> u8 {
    (f64::from(v) * 255.0 / full).round() as u8
}

#[test]
fn sixteen_bit_pngs_are_scaled_by_their_real_bit_depth() {
    let dir = temp_dir("png16");
    // 12-bit values 0..4095, each once, in a 16-bit PNG without sBIT: the smallest depth holding the
    // maximum (4095) is 12 bits, so v becomes round(v * 255 / 4095).
    let (bytes, values) = png16(|x, y| (y * 64 + x) as u16);
    assert_eq!(values.iter().max(), Some(&4095));
    let p = dir.join("12bit.png");
    std::fs::write(&p, &bytes).unwrap();
    let img = GrayImage::load(&p).unwrap();
    assert_eq!((img.width(), img.height()), (64, 64));
    let want: Vec<u8> = values.iter().map(|&v| expected(v, 4095.0)).collect();
    assert_eq!(img.data(), &want[..]);
    // By hand: 0 → 0, 8 → 0.498 → 0, 9 → 0.560 → 1, 2048 → 127.53 → 128, 4095 → 255.
    for (v, g) in [
        (0usize, 0u8),
        (8, 0),
        (9, 1),
        (2048, 128),
        (4094, 255),
        (4095, 255),
    ] {
        assert_eq!(img.data()[v], g, "value {v}");
    }
    assert_eq!(img.data()[2047], 127); // 2047 * 255 / 4095 = 127.47
    // 10-bit values (max 1023): scaled by 1023.
    let (bytes, values) = png16(|x, y| ((y * 64 + x) % 1024) as u16);
    let p = dir.join("10bit.png");
    std::fs::write(&p, &bytes).unwrap();
    let want: Vec<u8> = values.iter().map(|&v| expected(v, 1023.0)).collect();
    assert_eq!(GrayImage::load(&p).unwrap().data(), &want[..]);
    // The same 10-bit values with an sBIT chunk saying 12 significant bits: the file's statement wins.
    let with_sbit = insert_after_ihdr(&bytes, &chunk(b"sBIT", &[12]));
    let p = dir.join("sbit12.png");
    std::fs::write(&p, &with_sbit).unwrap();
    let want: Vec<u8> = values.iter().map(|&v| expected(v, 4095.0)).collect();
    assert_eq!(GrayImage::load(&p).unwrap().data(), &want[..]);
    // Full 16-bit values: scaled by 65535.
    let (bytes, values) = png16(|x, y| ((y * 64 + x) * 16 + x % 16) as u16);
    assert!(*values.iter().max().unwrap() > 16383);
    let p = dir.join("16bit.png");
    std::fs::write(&p, &bytes).unwrap();
    let want: Vec<u8> = values.iter().map(|&v| expected(v, 65535.0)).collect();
    assert_eq!(GrayImage::load(&p).unwrap().data(), &want[..]);
    // PGM states its full scale (maxval): 16-bit of maxval 4095, 8-bit of maxval 15.
    let mut pgm16 = b"P5\n4 1\n4095\n".to_vec();
    for v in [0u16, 100, 2048, 4095] {
        pgm16.extend_from_slice(&v.to_be_bytes());
    }
    let p = dir.join("12bit.pgm");
    std::fs::write(&p, &pgm16).unwrap();
    let want: Vec<u8> = [0, 100, 2048, 4095].map(|v| expected(v, 4095.0)).to_vec();
    assert_eq!(GrayImage::load(&p).unwrap().data(), &want[..]);
    assert_eq!(want, [0, 6, 128, 255]);
    let p = dir.join("4bit.pgm");
    std::fs::write(&p, b"P5\n4 1\n15\n\x00\x05\x0a\x0f").unwrap();
    assert_eq!(GrayImage::load(&p).unwrap().data(), &[0, 85, 170, 255]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_oversized_header_is_refused_before_decoding() {
    let dir = temp_dir("huge");
    // A small PNG whose IHDR claims 30000x30000 (CRC correct): decoding would allocate 900 MB and
    // then fail on the 64x48 pixels; the header check refuses it first, with the size and the limit.
    let png = patch_ihdr_size(&encode(&gradient(), ".png"), 30000, 30000);
    let p = dir.join("huge.png");
    std::fs::write(&p, &png).unwrap();
    let vm_before = vm_peak_kb();
    let e = GrayImage::load(&p).unwrap_err();
    let vm_after = vm_peak_kb();
    assert!(
        matches!(
            e,
            VisionError::TooLarge {
                width: 30000,
                height: 30000,
                limit: DEFAULT_MAX_IMAGE_PIXELS,
                ..
            }
        ),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        format!(
            "{}: 30000x30000 = 900 MP exceeds the 40 MP limit (vision.max_image_pixels = 40000000)",
            p.display()
        )
    );
    // Nothing near the image's 900 MB was reserved (the process's peak virtual size, when Linux tells).
    if let (Some(b), Some(a)) = (vm_before, vm_after) {
        assert!(a - b < 300_000, "peak virtual size grew by {} kB", a - b);
    }
    // A JPEG whose frame header (SOF0) claims 30000x30000.
    let mut jpg = encode(&gradient(), ".jpg");
    let sof = jpg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    jpg[sof + 5..sof + 7].copy_from_slice(&30000u16.to_be_bytes());
    jpg[sof + 7..sof + 9].copy_from_slice(&30000u16.to_be_bytes());
    let p = dir.join("huge.jpg");
    std::fs::write(&p, &jpg).unwrap();
    assert!(matches!(
        GrayImage::load(&p),
        Err(VisionError::TooLarge {
            width: 30000,
            height: 30000,
            ..
        })
    ));
    // A PGM header claiming 30000x30000 with no pixels: the limit first.
    let p = dir.join("huge.pgm");
    std::fs::write(&p, b"P5\n30000 30000\n255\n").unwrap();
    assert!(matches!(
        GrayImage::load(&p),
        Err(VisionError::TooLarge { width: 30000, .. })
    ));
    // The limit is exact: 64x48 = 3072 pixels loads at 3072 and is refused at 3071.
    let small = dir.join("small.png");
    gradient().save_png(&small).unwrap();
    assert!(GrayImage::load_limited(&small, 3072).is_ok());
    let e = GrayImage::load_limited(&small, 3071).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}: 64x48 = 3072 px exceeds the 3071 px limit (vision.max_image_pixels = 3071)",
            small.display()
        )
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The process's peak virtual size, kB (Linux: `VmPeak` in /proc/self/status).
fn vm_peak_kb() -> Option<i64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmPeak:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[test]
fn the_configured_limit_reaches_the_image_directory_the_replay_and_inspect() {
    let dir = temp_dir("plumbed");
    gradient().save_png(&dir.join("f000.png")).unwrap();
    let png = encode(&gradient(), ".png");
    std::fs::write(dir.join("f001.png"), &png[..png.len() - 12]).unwrap();
    // The directory: the good frame, then the truncated one as a fault naming it.
    let mut src = ImageDir::open(&dir, 64, 48).unwrap();
    assert!(src.grab(Time::ZERO).is_ok());
    let e = src.grab(Time::from_millis(200)).unwrap_err();
    assert_clear(
        &e.to_string(),
        &dir.join("f001.png").display().to_string(),
        "truncated PNG (no IEND chunk)",
    );
    // A limit below the frame: refused.
    let mut limited = ImageDir::open(&dir, 64, 48)
        .unwrap()
        .with_max_image_pixels(1000);
    assert!(matches!(
        limited.grab(Time::ZERO),
        Err(VisionError::TooLarge { limit: 1000, .. })
    ));
    // A replayed recording: the bad frame is a camera fault whose message names the recording and
    // the frame once.
    let good = std::fs::read(dir.join("f000.png")).unwrap();
    let file = dir.join("frames.mcap");
    write_frames(&file, &[&good, &png[..png.len() - 12]]);
    let frames = || Recording::open(&file).unwrap().frames.unwrap();
    let mut replay = ReplayCamera::new(frames(), DEFAULT_MAX_IMAGE_PIXELS);
    assert!(replay.grab(Time::ZERO).is_ok());
    match replay.grab(Time::from_millis(200)) {
        Err(CameraFault::Failed(msg)) => assert_eq!(
            msg,
            format!(
                "{} (frame 1): truncated PNG (no IEND chunk)",
                file.display()
            )
        ),
        other => panic!("{other:?}"),
    }
    let mut limited = ReplayCamera::new(frames(), 1000);
    assert!(
        matches!(limited.grab(Time::ZERO), Err(CameraFault::Failed(m)) if m.contains("exceeds the 1000 px limit"))
    );
    // inspect uses the config's vision.max_image_pixels.
    let params = VisionParams {
        max_image_pixels: 1000,
        ..VisionParams::default()
    };
    let e = inspect(&dir.join("f000.png"), None, &params, 2.0, None, None, None).unwrap_err();
    assert!(
        matches!(e, VisionError::TooLarge { limit: 1000, .. }),
        "{e:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn agvd_inspect_of_a_bad_file_exits_non_zero_with_the_clear_message() {
    let dir = temp_dir("cli");
    let empty = dir.join("empty.png");
    std::fs::write(&empty, []).unwrap();
    let jpg = encode(&gradient(), ".jpg");
    let cut = dir.join("P1.jpg");
    std::fs::write(&cut, &jpg[..jpg.len() - 2]).unwrap();
    for (file, what) in [
        (&empty, "empty file"),
        (&cut, "truncated JPEG (no end-of-image marker)"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
            .arg("inspect")
            .arg(file)
            .output()
            .expect("agvd runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_ne!(out.status.code(), Some(0), "{err}");
        assert!(
            out.stdout.is_empty(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert_eq!(
            err.trim_end(),
            format!("agvd: inspect: {}: {what}", file.display()),
            "{err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Writes a minimal agvd recording holding `pngs` as its camera frames, 200 ms apart (with the `mcap`
/// crate; the frames are stored as they are, so a broken one stays broken).
fn write_frames(path: &std::path::Path, pngs: &[&[u8]]) {
    use prost::Message as _;
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "agvd".into(),
        metadata: [("format".to_string(), "1".to_string())].into(),
    })
    .unwrap();
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: "config.toml".into(),
        media_type: "application/toml".into(),
        data: std::borrow::Cow::Borrowed(b""),
    })
    .unwrap();
    let s = schema::compressed_image();
    let sid = w.add_schema(s.name, "protobuf", &s.data).unwrap();
    let ch = w
        .add_channel(sid, "/agvd/camera/image", "protobuf", &Default::default())
        .unwrap();
    for (i, png) in pngs.iter().enumerate() {
        let t = i as u64 * 200_000_000;
        let m = schema::CompressedImage {
            timestamp: Some(schema::Timestamp::from_nanos(t)),
            frame_id: "camera".into(),
            data: png.to_vec(),
            format: "png".into(),
        };
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header, &m.encode_to_vec())
            .unwrap();
    }
    w.finish().unwrap();
}
