//! Brown–Conrady lens distortion on normalised image coordinates: applying it, inverting it, and
//! whether it stays invertible over the image.

/// Brown–Conrady lens distortion on normalised image coordinates (see [`CameraParams::k1`](super::CameraParams::k1)).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial k₁.
    pub k1: f64,
    /// Radial k₂.
    pub k2: f64,
    /// Tangential p₁.
    pub p1: f64,
    /// Tangential p₂.
    pub p2: f64,
}

impl Distortion {
    /// True when every coefficient is zero (a pinhole camera).
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0
    }

    /// Every coefficient finite and within its configured range.
    pub(super) fn in_range(&self) -> bool {
        let within = |v: f64, m: f64| v.is_finite() && v.abs() <= m;
        within(self.k1, 1.0)
            && within(self.k2, 1.0)
            && within(self.p1, 0.05)
            && within(self.p2, 0.05)
    }

    /// The distorted normalised point of pinhole point (x, y).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * self.k2);
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The pinhole point whose distorted image is (xd, yd), by Newton's method from (xd, yd); `None`
    /// when it does not converge to 1e-13 within 50 steps.
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (xd - fx, yd - fy);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * self.k2);
            let dr = 2.0 * (self.k1 + 2.0 * self.k2 * r2);
            let jxx = radial + x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let jxy = x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let jyx = jxy;
            let jyy = radial + y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = jxx * jyy - jxy * jyx;
            if !(det.is_finite() && det.abs() > 1e-12) {
                return None;
            }
            let dx = (jyy * ex - jxy * ey) / det;
            let dy = (jxx * ey - jyx * ex) / det;
            x += dx;
            y += dy;
            if dx.abs().max(dy.abs()) < 1e-13 {
                return Some((x, y));
            }
        }
        None
    }

    /// Whether the radial part is a well-conditioned one-to-one map (slope > 0.2) over every radius
    /// the image needs: pinhole radii up to `rho_max` (undistorting the pipeline's frames) and the
    /// pinhole radii whose distorted images reach 1.1 `rho_max` (rendering a distorted frame), with
    /// tangential terms within their range.
    pub fn invertible_within(&self, rho_max: f64) -> bool {
        if self.is_zero() {
            return true;
        }
        let g = |r: f64| r * (1.0 + r * r * (self.k1 + r * r * self.k2));
        let slope = |r: f64| 1.0 + r * r * (3.0 * self.k1 + 5.0 * self.k2 * r * r);
        let steps = 4000;
        let top = 4.0 * rho_max;
        let mut reached_pinhole = false;
        for i in 0..=steps {
            let r = top * f64::from(i) / f64::from(steps);
            if slope(r) <= 0.2 {
                return false;
            }
            reached_pinhole |= r >= rho_max;
            if reached_pinhole && g(r) >= 1.1 * rho_max {
                return true;
            }
        }
        false
    }
}
