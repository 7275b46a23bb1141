//! A distorting lens's inverse on a coarse grid ([`LensGrid`]): the pinhole point of every rendered
//! (distorted) pixel, interpolated.

use crate::vision::camera::CameraModel;

/// A distorting lens's inverse on a coarse grid: the pinhole image point (a, b) (pixels from the
/// principal point) of the distorted pixels at every [`LensGrid::STEP`]-th column and row, from one
/// step outside the image to one past it, interpolated bilinearly in between. The map is a smooth
/// polynomial's inverse: over an 8-pixel cell the interpolation is off by ⅛·64 px²·|∂²r/∂u²|, under
/// 0.01 px for the lenses the config admits (`tests`: 0.02 px for k₁ = −0.3, k₂ = 0.1), and the grid
/// is 40 KB where a per-pixel table would be 2.5 MB of memory traffic per frame.
#[derive(Debug, Clone)]
pub(super) struct LensGrid {
    nx: usize,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl LensGrid {
    pub(super) const STEP: usize = 8;

    pub(super) fn new(cam: &CameraModel) -> LensGrid {
        let (w, h) = cam.image_size();
        let s = Self::STEP;
        let (nx, ny) = ((w + 2 * s) / s + 2, (h + 2 * s) / s + 2);
        let (mut a, mut b) = (Vec::with_capacity(nx * ny), Vec::with_capacity(nx * ny));
        for j in 0..ny {
            for i in 0..nx {
                let (u, v) = ((i * s) as f64 - s as f64, (j * s) as f64 - s as f64);
                let rd = cam.r_from_pixel(u, v);
                let r = cam.undistort_r(rd).unwrap_or(rd);
                a.push(r.x as f32);
                b.push(r.y as f32);
            }
        }
        LensGrid { nx, a, b }
    }

    /// (a, b) at fractional pixel (u, v), u and v in [−STEP, size + STEP].
    pub(super) fn at(&self, u: f64, v: f64) -> (f64, f64) {
        let s = Self::STEP as f64;
        let ny = self.a.len() / self.nx;
        let (gx, gy) = (
            ((u + s) / s).clamp(0.0, (self.nx - 1) as f64),
            ((v + s) / s).clamp(0.0, (ny - 1) as f64),
        );
        let (i, j) = ((gx as usize).min(self.nx - 2), (gy as usize).min(ny - 2));
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let lerp = |t: &[f32]| {
            let at = |i: usize, j: usize| t.get(j * self.nx + i).map_or(0.0, |&x| f64::from(x));
            let top = at(i, j) * (1.0 - fx) + at(i + 1, j) * fx;
            let bot = at(i, j + 1) * (1.0 - fx) + at(i + 1, j + 1) * fx;
            top * (1.0 - fy) + bot * fy
        };
        (lerp(&self.a), lerp(&self.b))
    }

    /// (a, b) of every pixel of row `v` into `a`, `b` (the row's width).
    pub(super) fn row(&self, v: usize, a: &mut [f32], b: &mut [f32]) {
        let s = Self::STEP;
        let ny = self.a.len() / self.nx;
        let j = ((v + s) / s).min(ny - 2);
        let fy = ((v + s) - j * s) as f32 / s as f32;
        let node = |t: &[f32], i: usize| {
            let at = |j: usize| t.get(j * self.nx + i).copied().unwrap_or(0.0);
            at(j) + fy * (at(j + 1) - at(j))
        };
        for (u, (pa, pb)) in a.iter_mut().zip(b.iter_mut()).enumerate() {
            let i = ((u + s) / s).min(self.nx - 2);
            let fx = ((u + s) - i * s) as f32 / s as f32;
            let (a0, a1) = (node(&self.a, i), node(&self.a, i + 1));
            let (b0, b1) = (node(&self.b, i), node(&self.b, i + 1));
            *pa = a0 + fx * (a1 - a0);
            *pb = b0 + fx * (b1 - b0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::camera::CameraParams;

    #[test]
    fn the_lens_grid_is_the_lens_to_a_fiftieth_of_a_pixel() {
        let cam = CameraModel::new(&CameraParams {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            ..CameraParams::default()
        })
        .unwrap();
        let grid = LensGrid::new(&cam);
        let (w, h) = cam.image_size();
        let (mut ra, mut rb) = (vec![0.0; w], vec![0.0; w]);
        let mut worst = 0.0f64;
        for v in (0..h).step_by(3) {
            grid.row(v, &mut ra, &mut rb);
            for u in (0..w).step_by(3) {
                let exact = cam
                    .undistort_r(cam.r_from_pixel(u as f64, v as f64))
                    .unwrap();
                let (a, b) = grid.at(u as f64 + 0.25, v as f64 - 0.25);
                let sub = cam
                    .undistort_r(cam.r_from_pixel(u as f64 + 0.25, v as f64 - 0.25))
                    .unwrap();
                worst = worst
                    .max((f64::from(ra[u]) - exact.x).abs())
                    .max((f64::from(rb[u]) - exact.y).abs())
                    .max((a - sub.x).abs())
                    .max((b - sub.y).abs());
            }
        }
        assert!(worst < 0.02, "{worst} px");
    }
}
