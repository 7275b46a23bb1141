//! [`Undistorter`]: turns a frame of a distorting lens into the pinhole frame the line and flow stages
//! assume, from the configured coefficients (`[vision.camera]` k1, k2, p1, p2).
//!
//! The map is precomputed once: for every pixel of the pinhole (output) image, the position in the
//! distorted (input) image the lens puts it at ([`CameraModel::distort_r`]), as the input index of the
//! 2×2 block around it and two bilinear weights in 1/32nds of a pixel (OpenCV's `INTER_BITS`), packed
//! in one 32-bit word for images up to 2²⁰ pixels (the pass is bound by memory traffic). Each frame is
//! then one pass of integer bilinear interpolation, rounded to nearest. Positions outside the input image take its nearest
//! border pixel (replicated), so the corners of an undistorted barrel image show no black wedges with
//! edges of their own. A pinhole camera needs none of this: [`Undistorter::new`] returns `None`.

use std::sync::Arc;

use crate::vision::camera::CameraModel;
use crate::vision::{Frame, GrayImage, VisionError};

/// Fractional bits of the bilinear weights.
const BITS: u32 = 5;
const ONE: u32 = 1 << BITS;
/// Bits of a packed map word that hold the weights (6 each: 0..=32).
const WEIGHT_BITS: u32 = 12;

/// A precomputed undistortion map for one camera.
#[derive(Debug, Clone)]
pub struct Undistorter {
    width: usize,
    height: usize,
    /// Per output pixel: the index in the input image of the top-left pixel of its 2×2 block, shifted
    /// left by 12, or'ed with the horizontal weight (of the right column) shifted by 6 and the
    /// vertical weight (of the lower row), each in 1/32nds (0..=32). Images over 2²⁰ pixels: the index
    /// alone, the weights in `wide`.
    map: Vec<u32>,
    /// For images over 2²⁰ pixels, the weights (horizontal, vertical) of each output pixel.
    wide: Vec<[u8; 2]>,
    threads: usize,
}

impl Undistorter {
    /// The map for `camera`; `None` for a pinhole camera (no distortion: nothing to do).
    pub fn new(camera: &CameraModel) -> Option<Undistorter> {
        if camera.is_pinhole() {
            return None;
        }
        let (w, h) = camera.image_size();
        let packed = w * h <= 1 << (32 - WEIGHT_BITS);
        let mut map = Vec::with_capacity(w * h);
        let mut wide = Vec::new();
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
                let wx = ((x - x0 as f64) * f64::from(ONE)).round() as u32;
                let wy = ((y - y0 as f64) * f64::from(ONE)).round() as u32;
                let index = (y0 * w + x0) as u32;
                if packed {
                    map.push(index << WEIGHT_BITS | wx << 6 | wy);
                } else {
                    map.push(index);
                    wide.push([wx as u8, wy as u8]);
                }
            }
        }
        Some(Undistorter {
            width: w,
            height: h,
            map,
            wide,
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
        let blend = |s: usize, wx: u32, wy: u32| {
            let px = |i: usize| inp.get(i).map_or(0, |&p| u32::from(p));
            let top = px(s) * (ONE - wx) + px(s + 1) * wx;
            let bottom = px(s + w) * (ONE - wx) + px(s + w + 1) * wx;
            ((top * (ONE - wy) + bottom * wy + (1 << (2 * BITS - 1))) >> (2 * BITS)) as u8
        };
        let remap = |out: &mut [u8], map: &[u32], wide: &[[u8; 2]]| {
            if wide.is_empty() {
                for (o, &m) in out.iter_mut().zip(map) {
                    *o = blend((m >> WEIGHT_BITS) as usize, (m >> 6) & 63, m & 63);
                }
            } else {
                for ((o, &m), &[wx, wy]) in out.iter_mut().zip(map).zip(wide) {
                    *o = blend(m as usize, u32::from(wx), u32::from(wy));
                }
            }
        };
        let chunk = self.height.div_ceil(self.threads.max(1)) * w;
        let data = out.data_mut();
        let wide: Vec<&[[u8; 2]]> = if self.wide.is_empty() {
            vec![&[]; data.len().div_ceil(chunk)]
        } else {
            self.wide.chunks(chunk).collect()
        };
        std::thread::scope(|s| {
            let mut parts = data.chunks_mut(chunk).zip(self.map.chunks(chunk)).zip(wide);
            let mine = parts.next();
            for ((o, m), wd) in parts {
                s.spawn(move || remap(o, m, wd));
            }
            if let Some(((o, m), wd)) = mine {
                remap(o, m, wd);
            }
        });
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
        let lens = CameraParams {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            ..CameraParams::default()
        };
        // 640×480 (a packed map) and 1280×1024 (over 2²⁰ pixels: the wide map).
        for cam in [lens.clone(), lens.scaled(2.0).scaled(1.0)] {
            let cam = CameraModel::new(&CameraParams {
                image_height_px: if cam.image_width_px > 640 { 1024 } else { 480 },
                principal_y_px: if cam.image_width_px > 640 {
                    512.0
                } else {
                    240.0
                },
                ..cam
            })
            .unwrap();
            let (w, h) = cam.image_size();
            // A ramp (u + v) / 4 in the lens's image undistorts to the ramp at the distorted positions.
            let mut ramp = GrayImage::filled(w, h, 0);
            for v in 0..h {
                for u in 0..w {
                    ramp.data_mut()[v * w + u] = ((u / 4 + v / 4) % 256) as u8;
                }
            }
            let und = Undistorter::new(&cam).unwrap();
            assert_eq!(und.wide.is_empty(), w * h <= 1 << 20);
            let fixed = und.undistort(&ramp).unwrap();
            for (u, v) in [(w / 2, h / 2), (100, 100), (w - 40, h - 80), (50, h - 50)] {
                let d = cam.pixel_from_r(cam.distort_r(cam.r_from_pixel(u as f64, v as f64)));
                let want = (d.x / 4.0 + d.y / 4.0) % 256.0;
                let got = f64::from(fixed.get(u, v).unwrap());
                // Bilinear on a ramp is exact but for the ramp's integer steps (the / 4) and the
                // 1/32 px weights: ±1.5.
                assert!(
                    (got - want).abs() <= 1.5,
                    "{w}×{h} ({u}, {v}): {got} vs {want}"
                );
            }
            // Whatever the threads, the same image.
            for t in [1, 3] {
                let again = Undistorter::new(&cam).unwrap().with_threads(t);
                assert_eq!(again.undistort(&ramp).unwrap(), fixed);
            }
            // Distort ∘ undistort is the identity.
            let r = Vector2::new(-250.0, 190.0);
            let back = cam.undistort_r(cam.distort_r(r)).unwrap();
            assert!((back - r).norm() < 1e-9, "{back:?}");
        }
    }
}
