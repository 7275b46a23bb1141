//! The frame buffer type of the whole daemon: [`GrayImage`] (8-bit grey, row-major) and [`Frame`] (a stamped,
//! shared image), with zero-copy views as OpenCV `Mat`s and PNG/JPEG file I/O.

use std::path::Path;
use std::sync::Arc;

use opencv::boxed_ref::BoxedRef;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use crate::clock::Time;
use crate::vision::VisionError;
use crate::vision::imagefile::{self, Format, Refusal};

/// The default pixel limit of image files (`vision.max_image_pixels`): 40 megapixels.
pub const DEFAULT_MAX_IMAGE_PIXELS: u64 = 40_000_000;

/// An 8-bit grey image, row-major, `width × height` bytes, no padding.
#[derive(Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl std::fmt::Debug for GrayImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GrayImage({}x{})", self.width, self.height)
    }
}

/// A camera frame: sequence number, capture time on the run's clock, and the shared image.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Sequence number, counting from 0 at the first frame of the source.
    pub seq: u64,
    /// When the frame was captured (the camera thread stamps it from the clock).
    pub stamp: Time,
    /// The image, shared between the threads that read it.
    pub image: Arc<GrayImage>,
}

impl GrayImage {
    /// Wraps a row-major buffer; fails if `data.len() != width * height` or a side is zero or over i32::MAX.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<GrayImage, VisionError> {
        let ok = width > 0
            && height > 0
            && width <= i32::MAX as usize
            && height <= i32::MAX as usize
            && width.checked_mul(height) == Some(data.len());
        if !ok {
            return Err(VisionError::BadBuffer {
                width,
                height,
                len: data.len(),
            });
        }
        Ok(GrayImage {
            width,
            height,
            data,
        })
    }

    /// An image of one grey level; sides of zero are raised to one.
    pub fn filled(width: usize, height: usize, value: u8) -> GrayImage {
        let (width, height) = (width.max(1), height.max(1));
        GrayImage {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixels, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The pixels, row-major, mutable.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// The grey level at column `x`, row `y`, or `None` outside the image.
    pub fn get(&self, x: usize, y: usize) -> Option<u8> {
        if x < self.width && y < self.height {
            self.data.get(y * self.width + x).copied()
        } else {
            None
        }
    }

    /// One row of pixels, or `None` past the last row.
    pub fn row(&self, y: usize) -> Option<&[u8]> {
        self.data.get(y * self.width..(y + 1) * self.width)
    }

    /// Mean grey level.
    pub fn mean(&self) -> f64 {
        let sum: u64 = self.data.iter().map(|&p| u64::from(p)).sum();
        sum as f64 / self.data.len() as f64
    }

    /// A zero-copy `CV_8UC1` view of the pixels for OpenCV.
    pub fn as_mat(&self) -> Result<BoxedRef<'_, Mat>, VisionError> {
        Mat::new_rows_cols_with_data(self.height as i32, self.width as i32, &self.data)
            .map_err(VisionError::cv("wrapping a GrayImage as a Mat"))
    }

    /// Copies an OpenCV image (grey, BGR or BGRA, 8-bit) into a `GrayImage`, converting colour to grey.
    pub fn from_mat(mat: &Mat) -> Result<GrayImage, VisionError> {
        let (w, h) = (mat.cols(), mat.rows());
        if w <= 0 || h <= 0 {
            return Err(VisionError::Invalid("empty image".into()));
        }
        if mat.depth() != opencv::core::CV_8U {
            return Err(VisionError::Invalid(format!(
                "image depth {} is not 8-bit",
                mat.depth()
            )));
        }
        let code = match mat.channels() {
            1 => None,
            3 => Some(imgproc::COLOR_BGR2GRAY),
            4 => Some(imgproc::COLOR_BGRA2GRAY),
            n => return Err(VisionError::Invalid(format!("image with {n} channels"))),
        };
        let mut grey = Mat::default();
        let src: &Mat = match code {
            Some(code) => {
                imgproc::cvt_color(mat, &mut grey, code, 0)
                    .map_err(VisionError::cv("converting colour to grey"))?;
                &grey
            }
            None => mat,
        };
        let mut data = Vec::with_capacity(w as usize * h as usize);
        for r in 0..h {
            let row = src
                .at_row::<u8>(r)
                .map_err(VisionError::cv("reading image rows"))?;
            data.extend_from_slice(row);
        }
        GrayImage::new(w as usize, h as usize, data)
    }

    /// Reads an image file with the default pixel limit, [`DEFAULT_MAX_IMAGE_PIXELS`]; see
    /// [`GrayImage::load_limited`].
    pub fn load(path: &Path) -> Result<GrayImage, VisionError> {
        GrayImage::load_limited(path, DEFAULT_MAX_IMAGE_PIXELS)
    }

    /// Reads an image file (any format OpenCV decodes: PNG, JPEG, BMP, PGM, TIFF, …), converting colour
    /// to grey, refusing a file of more than `max_image_pixels` pixels (`vision.max_image_pixels`).
    /// See [`GrayImage::decode`] for the checks and the conversion of 16-bit images.
    pub fn load_limited(path: &Path, max_image_pixels: u64) -> Result<GrayImage, VisionError> {
        let bytes = std::fs::read(path).map_err(|source| VisionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        GrayImage::decode(&bytes, path, max_image_pixels)
    }

    /// Decodes the bytes of an image file (`path` names it in errors) into an 8-bit grey image.
    ///
    /// Refused, with a [`VisionError::Codec`] naming the file and the problem (never OpenCV's own
    /// message): an empty file; a PNG whose signature, chunk lengths or CRCs are wrong, whose IHDR is
    /// not first or is invalid, with no IDAT, or cut before its IEND chunk; a JPEG whose segments run
    /// past the end, with an invalid marker, no frame header (SOFn) or no scan, or cut before its
    /// end-of-image marker (FFD9: libjpeg would fill the missing part with grey); a BMP or binary PNM
    /// whose header is cut or that is shorter than its pixels; anything OpenCV cannot decode ("not an
    /// image OpenCV can decode", with its first bytes). A file of more than `max_image_pixels`
    /// pixels is [`VisionError::TooLarge`]: for PNG (IHDR), JPEG (SOFn), BMP and PNM the size is read
    /// from the header before anything is decoded; other formats are checked after decoding, within
    /// OpenCV's own limit (2^30 pixels unless the environment variable `OPENCV_IO_MAX_IMAGE_PIXELS`
    /// sets another).
    ///
    /// Colour is converted to grey (0.299 R + 0.587 G + 0.114 B). 8-bit samples are kept as they
    /// are, except in a PGM/PPM of maxval `M` below 255 (scaled by `M` as below). 16-bit samples are
    /// scaled by their real bit depth, not as if they used all 16 bits: a sample `v` becomes
    /// `round(v · 255 / F)`, where the full scale `F` is
    /// - the file's own statement when the samples fit in it: a PNG's sBIT chunk (`s` significant
    ///   bits: `F = 2^s − 1`), a PGM/PPM's maxval;
    /// - otherwise `2^b − 1` for the smallest `b` of 8, 10, 12, 14, 16 that holds the image's
    ///   largest sample (so a 12-bit camera's 0..4095 in a 16-bit PNG gives 0..255, 4095 → 255, and
    ///   a PNG whose samples were scaled to 16 bits as the PNG specification asks is read as 16-bit;
    ///   a true 16-bit image darker than 4096 is read as 12-bit, i.e. brightened).
    pub fn decode(
        bytes: &[u8],
        path: &Path,
        max_image_pixels: u64,
    ) -> Result<GrayImage, VisionError> {
        let codec = |what: String| VisionError::Codec {
            path: path.to_path_buf(),
            what,
        };
        let too_large = |width: u64, height: u64| VisionError::TooLarge {
            path: path.to_path_buf(),
            width,
            height,
            limit: max_image_pixels,
        };
        let header = imagefile::check(bytes, max_image_pixels).map_err(|r| match r {
            Refusal::Bad(what) => codec(what),
            Refusal::TooLarge { width, height } => too_large(width, height),
        })?;
        let undecodable = || {
            codec(match header.format {
                Format::Other => format!(
                    "not an image OpenCV can decode (first bytes {})",
                    imagefile::first_bytes(bytes)
                ),
                f => format!(
                    "corrupt {}: its structure is sound but OpenCV cannot decode its pixels",
                    f.name()
                ),
            })
        };
        let buf = Vector::<u8>::from_slice(bytes);
        let mat = match imgcodecs::imdecode(
            &buf,
            imgcodecs::IMREAD_GRAYSCALE | imgcodecs::IMREAD_ANYDEPTH,
        ) {
            Ok(m) if !m.empty() => m,
            Ok(_) => return Err(undecodable()),
            Err(e) => {
                tracing::debug!(path = %path.display(), error = %e, "imdecode failed");
                return Err(undecodable());
            }
        };
        // The formats whose header is not read here: checked now (OpenCV's own limit applied before).
        let (w, h) = (mat.cols().max(0) as u64, mat.rows().max(0) as u64);
        if w.saturating_mul(h) > max_image_pixels {
            return Err(too_large(w, h));
        }
        to_grey8(&mat, header.full_scale).map_err(|e| codec(e.to_string()))
    }

    /// Writes the image as a PNG file.
    pub fn save_png(&self, path: &Path) -> Result<(), VisionError> {
        let mat = self.as_mat()?;
        write_png(path, &mat)
    }
}

/// The full scale of 16-bit samples whose largest is `max`: `stated` (the file's own statement) when
/// the samples fit in it, otherwise `2^b − 1` for the smallest `b` of 8, 10, 12, 14, 16 that holds `max`.
pub(crate) fn full_scale(max: u16, stated: Option<u32>) -> u32 {
    if let Some(f) = stated
        && f > 0
        && u32::from(max) <= f
    {
        return f;
    }
    [8u32, 10, 12, 14, 16]
        .into_iter()
        .map(|b| (1u32 << b) - 1)
        .find(|&f| u32::from(max) <= f)
        .unwrap_or(65535)
}

/// `v` of full scale `full` in 8 bits: `round(v · 255 / full)`, at most 255.
pub(crate) fn scale_to_8bit(v: u16, full: u32) -> u8 {
    let full = u64::from(full.max(1));
    let v = u64::from(v).min(full);
    ((2 * v * 255 + full) / (2 * full)) as u8
}

/// A decoded OpenCV image (grey or colour, 8- or 16-bit) as an 8-bit grey image; 16-bit samples are
/// scaled from their full scale (see [`full_scale`]).
fn to_grey8(mat: &Mat, stated: Option<u32>) -> Result<GrayImage, VisionError> {
    let depth = mat.depth();
    if depth == opencv::core::CV_8U {
        let mut g = GrayImage::from_mat(mat)?;
        // A PGM/PPM of maxval below 255 (OpenCV keeps its samples as they are).
        if let Some(f) = stated
            && f < 255
        {
            let max = g.data().iter().copied().max().unwrap_or(0);
            if u32::from(max) <= f {
                for p in g.data_mut() {
                    *p = scale_to_8bit(u16::from(*p), f);
                }
            }
        }
        return Ok(g);
    }
    if depth != opencv::core::CV_16U {
        let what = match depth {
            opencv::core::CV_8S => "8-bit signed",
            opencv::core::CV_16S => "16-bit signed",
            opencv::core::CV_32S => "32-bit integer",
            opencv::core::CV_32F => "32-bit float",
            opencv::core::CV_64F => "64-bit float",
            _ => "unknown",
        };
        return Err(VisionError::Invalid(format!(
            "{what} samples are not supported (8- or 16-bit unsigned only)"
        )));
    }
    let (w, h) = (mat.cols(), mat.rows());
    if w <= 0 || h <= 0 {
        return Err(VisionError::Invalid("empty image".into()));
    }
    let code = match mat.channels() {
        1 => None,
        3 => Some(imgproc::COLOR_BGR2GRAY),
        4 => Some(imgproc::COLOR_BGRA2GRAY),
        n => return Err(VisionError::Invalid(format!("image with {n} channels"))),
    };
    let mut grey = Mat::default();
    let src: &Mat = match code {
        Some(code) => {
            imgproc::cvt_color(mat, &mut grey, code, 0)
                .map_err(VisionError::cv("converting colour to grey"))?;
            &grey
        }
        None => mat,
    };
    let mut max = 0u16;
    for r in 0..h {
        let row = src
            .at_row::<u16>(r)
            .map_err(VisionError::cv("reading image rows"))?;
        max = row.iter().copied().fold(max, u16::max);
    }
    let full = full_scale(max, stated);
    let mut data = Vec::with_capacity(w as usize * h as usize);
    for r in 0..h {
        let row = src
            .at_row::<u16>(r)
            .map_err(VisionError::cv("reading image rows"))?;
        data.extend(row.iter().map(|&v| scale_to_8bit(v, full)));
    }
    GrayImage::new(w as usize, h as usize, data)
}

/// Encodes any 8-bit OpenCV image as PNG and writes it to `path`.
pub(crate) fn write_png(
    path: &Path,
    mat: &impl opencv::core::ToInputArray,
) -> Result<(), VisionError> {
    let mut buf = Vector::<u8>::new();
    let ok = imgcodecs::imencode(".png", mat, &mut buf, &Vector::new()).map_err(|e| {
        VisionError::Codec {
            path: path.to_path_buf(),
            what: e.to_string(),
        }
    })?;
    if !ok {
        return Err(VisionError::Codec {
            path: path.to_path_buf(),
            what: "PNG encoding failed".into(),
        });
    }
    std::fs::write(path, buf.as_slice()).map_err(|source| VisionError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_mismatched_buffers() {
        assert!(GrayImage::new(4, 3, vec![0; 11]).is_err());
        assert!(GrayImage::new(0, 3, vec![]).is_err());
        let img = GrayImage::new(4, 3, (0..12).collect()).unwrap();
        assert_eq!(img.get(3, 2), Some(11));
        assert_eq!(img.get(4, 0), None);
        assert_eq!(img.row(1), Some(&[4u8, 5, 6, 7][..]));
        assert_eq!(img.row(3), None);
    }

    #[test]
    fn mat_view_is_zero_copy_and_png_round_trips() {
        let img = GrayImage::new(5, 2, (10..20).collect()).unwrap();
        let mat = img.as_mat().unwrap();
        assert_eq!((mat.cols(), mat.rows()), (5, 2));
        assert_eq!(mat.data_bytes().unwrap().as_ptr(), img.data().as_ptr());
        assert_eq!(*mat.at_2d::<u8>(1, 2).unwrap(), 17);
        let dir = std::env::temp_dir().join(format!("agvd-vision-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.png");
        img.save_png(&p).unwrap();
        assert_eq!(GrayImage::load(&p).unwrap(), img);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn colour_converts_to_grey() {
        // BGR (b, g, r) = (0, 0, 255): grey = 0.299 * 255 = 76.
        let bgr = Mat::new_rows_cols_with_default(
            2,
            2,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::new(0.0, 0.0, 255.0, 0.0),
        )
        .unwrap();
        let g = GrayImage::from_mat(&bgr).unwrap();
        assert_eq!(g.data(), &[76, 76, 76, 76]);
    }
}
