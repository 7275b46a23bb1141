//! The vision module's error type.

use std::path::PathBuf;

/// Everything that can go wrong in the vision pipeline; no vision function panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// A pixel buffer whose length does not match its declared size.
    #[error("image buffer of {len} bytes does not match {width}x{height}")]
    BadBuffer {
        /// Declared width, pixels.
        width: usize,
        /// Declared height, pixels.
        height: usize,
        /// Actual buffer length, bytes.
        len: usize,
    },
    /// An OpenCV call failed.
    #[error("opencv failed in {context}: {source}")]
    OpenCv {
        /// What the pipeline was doing.
        context: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
    /// The camera device could not be opened (missing, busy or not a capture device).
    #[error("camera {device} could not be opened (is it connected, and is the device readable?)")]
    CameraMissing {
        /// The device path or index.
        device: String,
    },
    /// A camera that was delivering frames stopped delivering them.
    #[error("camera {device} stopped delivering frames")]
    CameraDisappeared {
        /// The device path or index.
        device: String,
    },
    /// The camera delivered the same frame repeatedly.
    #[error("camera frozen: {count} identical frames in a row")]
    Frozen {
        /// Number of consecutive identical frames seen.
        count: u32,
    },
    /// The camera delivered black frames.
    #[error("black frame: mean grey {mean:.1}, max {max}")]
    Black {
        /// Mean grey level of the frame.
        mean: f64,
        /// Brightest pixel of the frame.
        max: u8,
    },
    /// A recording (video file or image directory) has no more frames.
    #[error("end of the recorded frames")]
    EndOfStream,
    /// A frame whose size differs from the one expected.
    #[error("frame is {got_w}x{got_h}, expected {want_w}x{want_h}")]
    SizeMismatch {
        /// Width received.
        got_w: usize,
        /// Height received.
        got_h: usize,
        /// Width expected.
        want_w: usize,
        /// Height expected.
        want_h: usize,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An image or video file could not be decoded or encoded.
    #[error("{path}: {what}")]
    Codec {
        /// The file concerned.
        path: PathBuf,
        /// What failed.
        what: String,
    },
    /// An image file larger than the pixel limit, refused before decoding when its header gives the
    /// size (PNG, JPEG, BMP, PNM), after decoding otherwise.
    #[error(
        "{path}: {width}x{height} = {} exceeds the {} limit (vision.max_image_pixels = {limit})",
        megapixels(.width.saturating_mul(*.height)),
        megapixels(*.limit)
    )]
    TooLarge {
        /// The file concerned.
        path: PathBuf,
        /// Width, pixels.
        width: u64,
        /// Height, pixels.
        height: u64,
        /// The limit, pixels (`vision.max_image_pixels`).
        limit: u64,
    },
    /// A parameter outside its valid range, or an input the function cannot use.
    #[error("invalid input: {0}")]
    Invalid(String),
}

/// `n` pixels for a message: in megapixels to one decimal without a trailing ".0" ("900 MP", "40.5 MP"),
/// below 0.1 MP in pixels ("3072 px").
fn megapixels(n: u64) -> String {
    if n < 100_000 {
        return format!("{n} px");
    }
    let s = format!("{:.1}", n as f64 / 1e6);
    format!("{} MP", s.strip_suffix(".0").unwrap_or(&s))
}

impl VisionError {
    /// The file the error is about, for the errors that name one ([`VisionError::Io`],
    /// [`VisionError::Codec`], [`VisionError::TooLarge`]); their message starts with it.
    pub fn path(&self) -> Option<&std::path::Path> {
        match self {
            VisionError::Io { path, .. }
            | VisionError::Codec { path, .. }
            | VisionError::TooLarge { path, .. } => Some(path),
            _ => None,
        }
    }

    /// Wraps an OpenCV error with what the pipeline was doing.
    pub fn cv(context: &'static str) -> impl FnOnce(opencv::Error) -> VisionError {
        move |source| VisionError::OpenCv { context, source }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn too_large_names_the_file_the_size_and_the_limit() {
        let e = VisionError::TooLarge {
            path: PathBuf::from("big.png"),
            width: 30000,
            height: 30000,
            limit: 40_000_000,
        };
        assert_eq!(
            e.to_string(),
            "big.png: 30000x30000 = 900 MP exceeds the 40 MP limit (vision.max_image_pixels = 40000000)"
        );
        assert_eq!(megapixels(40_960_000), "41 MP");
        assert_eq!(megapixels(40_460_000), "40.5 MP");
        assert_eq!(megapixels(3072), "3072 px");
        assert_eq!(e.path(), Some(std::path::Path::new("big.png")));
        assert_eq!(VisionError::EndOfStream.path(), None);
    }
}
