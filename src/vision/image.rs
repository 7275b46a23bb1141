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

    /// Reads an image file (any format OpenCV decodes: PNG, JPEG, …), converting colour to grey.
    pub fn load(path: &Path) -> Result<GrayImage, VisionError> {
        let bytes = std::fs::read(path).map_err(|source| VisionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let buf = Vector::<u8>::from_slice(&bytes);
        let mat = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_GRAYSCALE).map_err(|e| {
            VisionError::Codec {
                path: path.to_path_buf(),
                what: e.to_string(),
            }
        })?;
        if mat.empty() {
            return Err(VisionError::Codec {
                path: path.to_path_buf(),
                what: "not a decodable image".into(),
            });
        }
        GrayImage::from_mat(&mat)
    }

    /// Writes the image as a PNG file.
    pub fn save_png(&self, path: &Path) -> Result<(), VisionError> {
        let mat = self.as_mat()?;
        write_png(path, &mat)
    }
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
