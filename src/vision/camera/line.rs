//! An image line in the paper's parameters (r_y = m r_x + b, pixels from the principal point) and
//! where two of them meet.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// An image line r_y = m r_x + b in pixels from the principal point (the paper's line parameters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageLine {
    /// Slope m (dimensionless; negative for the left floor–wall line, positive for the right one).
    pub m: f64,
    /// Intercept b: r_y at r_x = 0, pixels.
    pub b: f64,
}

impl ImageLine {
    /// The line through two image points; `None` if they are (nearly) vertically aligned.
    pub fn through(a: Vector2<f64>, b: Vector2<f64>) -> Option<ImageLine> {
        let dx = b.x - a.x;
        if dx.abs() < 1e-9 {
            return None;
        }
        let m = (b.y - a.y) / dx;
        Some(ImageLine {
            m,
            b: a.y - m * a.x,
        })
    }

    /// r_y at `rx`.
    pub fn y_at(&self, rx: f64) -> f64 {
        self.m * rx + self.b
    }

    /// The intersection with another line (`None` for parallel lines).
    pub fn intersect(&self, o: &ImageLine) -> Option<Vector2<f64>> {
        let dm = self.m - o.m;
        if dm.abs() < 1e-12 {
            return None;
        }
        let x = (o.b - self.b) / dm;
        Some(Vector2::new(x, self.y_at(x)))
    }
}
