//! [`Undistorter`]: turns a frame of a distorting lens into the pinhole frame the line and flow stages
//! assume, from the configured coefficients (`[vision.camera]` k1, k2, p1, p2).
//!
//! The map is precomputed once: for every pixel of the pinhole (output) image, the position in the
//! distorted (input) image the lens puts it at ([`CameraModel::distort_r`]), as the input index of the
//! 2×2 block around it and two bilinear weights in 1/256ths. Each frame is then one pass of integer
//! bilinear interpolation, rounded to nearest. Positions outside the input image take its nearest
//! border pixel (replicated), so the corners of an undistorted barrel image show no black wedges with
//! edges of their own. A pinhole camera needs none of this: [`Undistorter::new`] returns `None`.

use std::sync::Arc;

use crate::vision::camera::CameraModel;
use crate::vision::{Frame, GrayImage, VisionError};

/// Fractional bits of the bilinear weights.
const BITS: u32 = 8;
const ONE: u32 = 1 << BITS;

/// A precomputed undistortion map for one camera.
#[derive(Debug, Clone)]
pub struct Undistorter {
    width: usize,
    height: usize,
    /// Per output pixel: index in the input image of the top-left pixel of its 2×2 block.
    src: Vec<u32>,
    /// Per output pixel: horizontal weight (of the right column) and vertical weight (of the lower
    /// row), in 1/256ths (0..=256).
    weights: Vec<[u16; 2]>,
    threads: usize,
}

impl Undistorter {
    /// The map for `camera`; `None` for a pinhole camera (no distortion: nothing to do).
    pub fn new(camera: &CameraModel) -> Option<Undistorter> {
        if camera.is_pinhole() {
            return None;
        }
        let (w, h) = camera.image_size();
        let mut src = Vec::with_capacity(w * h);
        let mut weights = Vec::with_capacity(w * h);
        let (max_x, max_y) = ((w - 1) as f64, (h - 1) as f64);
        for v in 0..h {
            for u in 0..w {
                let r = camera.r_from_pixel(u as f64, v as f64);
                let d = camera.pixel_from_r(camera.distort_r(r));
                // Replicate the border: clamp to the input image, then split into a block and weights.
                let (x, y) = (d.x.clamp(0.0, max_x), d.y.clamp(0.0, max_y));
                let (x0, y0) = (
                    (x.floor() as usize).min(w.saturating_sub(2)),
                    (y.floor() as usize).min(h.saturating_sub(2)),
                );
                let wx = ((x - x0 as f64) * f64::from(ONE)).round() as u16;
                let wy = ((y - y0 as f64) * f64::from(ONE)).round() as u16;
                src.push((y0 * w + x0) as u32);
                weights.push([wx, wy]);
            }
        }
        Some(Undistorter {
            width: w,
            height: h,
            src,
            weights,
            threads: std::thread::available_parallelism()
                .map_or(1, |n| n.get())
                .clamp(1, 4),
        })
    }

    /// The same map splitting each frame's rows over `threads` threads (0: one per core, at most 4);
    /// the output is the same whatever the number.
    pub fn with_threads(mut self, threads: usize) -> Undistorter {
        self.threads = if threads == 0 {
            std::thread::available_parallelism()
                .map_or(1, |n| n.get())
                .clamp(1, 4)
        } else {
            threads.min(64)
        };
        self
    }

    /// The image size the map is for.
    pub fn image_size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Undistorts `input` (the lens's image, of the camera's size) into `out` (the pinhole image).
    pub fn undistort_into(
        &self,
        input: &GrayImage,
        out: &mut GrayImage,
    ) -> Result<(), VisionError> {
        for img in [input, &*out] {
            if (img.width(), img.height()) != (self.width, self.height) {
                return Err(VisionError::SizeMismatch {
                    got_w: img.width(),
                    got_h: img.height(),
                    want_w: self.width,
                    want_h: self.height,
                });
            }
        }
        let inp = input.data();
        let w = self.width;
        let half = 1u32 << (2 * BITS - 1);
        for ((o, &s), &[wx, wy]) in out.data_mut().iter_mut().zip(&self.src).zip(&self.weights) {
            let s = s as usize;
            let (wx, wy) = (u32::from(wx), u32::from(wy));
            let px = |i: usize| inp.get(i).map_or(0, |&p| u32::from(p));
            let top = px(s) * (ONE - wx) + px(s + 1) * wx;
            let bottom = px(s + w) * (ONE - wx) + px(s + w + 1) * wx;
            *o = ((top * (ONE - wy) + bottom * wy + half) >> (2 * BITS)) as u8;
        }
        Ok(())
    }

    /// The undistorted image of `input`.
    pub fn undistort(&self, input: &GrayImage) -> Result<GrayImage, VisionError> {
        let mut out = GrayImage::filled(self.width, self.height, 0);
        self.undistort_into(input, &mut out)?;
        Ok(out)
    }

    /// `frame` with its image undistorted (same stamp and sequence number).
    pub fn undistort_frame(&self, frame: &Frame) -> Result<Frame, VisionError> {
        Ok(Frame {
            seq: frame.seq,
            stamp: frame.stamp,
            image: Arc::new(self.undistort(&frame.image)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::CameraParams;
    use nalgebra::Vector2;

    #[test]
    fn pinhole_needs_no_map_and_the_map_inverts_the_lens() {
        let pin = CameraModel::new(&CameraParams::default()).unwrap();
        assert!(Undistorter::new(&pin).is_none());
        let cam = CameraModel::new(&CameraParams {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            ..CameraParams::default()
        })
        .unwrap();
        // A ramp u + 2v in the lens's image undistorts to the ramp at the distorted positions.
        let (w, h) = cam.image_size();
        let mut ramp = GrayImage::filled(w, h, 0);
        for v in 0..h {
            for u in 0..w {
                ramp.data_mut()[v * w + u] = ((u / 4 + v / 4) % 256) as u8;
            }
        }
        let und = Undistorter::new(&cam).unwrap().undistort(&ramp).unwrap();
        // Whatever the threads, the same image.
        for t in [1, 3] {
            let again = Undistorter::new(&cam).unwrap().with_threads(t);
            assert_eq!(again.undistort(&ramp).unwrap(), und);
        }
        for (u, v) in [(320usize, 240usize), (100, 100), (600, 400), (50, 430)] {
            let d = cam.pixel_from_r(cam.distort_r(cam.r_from_pixel(u as f64, v as f64)));
            let want = d.x / 4.0 + d.y / 4.0;
            let got = f64::from(und.get(u, v).unwrap());
            // Bilinear on a ramp is exact but for the ramp's integer steps (the / 4): ±1.
            assert!((got - want).abs() <= 1.5, "({u}, {v}): {got} vs {want}");
        }
        // Distort ∘ undistort is the identity.
        let r = Vector2::new(-250.0, 190.0);
        let back = cam.undistort_r(cam.distort_r(r)).unwrap();
        assert!((back - r).norm() < 1e-9, "{back:?}");
    }
}
