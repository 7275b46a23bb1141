//! The camera on the robot: its parameters (a config section), the pinhole projection of world points at a
//! robot pose in method.md's frames, and the constants K₁, K₂, K₃ of the perspective-line equations (20)–(21).
//!
//! Frames: world x across the corridor (left wall at 0, +x right), y along it, z up. Robot pose (x, y, θ), θ
//! from +y toward +x. Camera frame: x right, y down, z along the optical axis, pitched down by |γ| (γ < 0).
//! Image coordinates r = (r_x, r_y) in pixels from the principal point, r_x right, r_y down; an image column
//! `u` and row `v` are at r_x = u − c_x, r_y = v − c_y (pixel centres at integer coordinates, as in OpenCV).

mod distortion;
mod line;
mod params;

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::vision::VisionError;

pub use distortion::Distortion;
pub use line::ImageLine;
pub use params::CameraParams;

/// A robot pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotPose {
    /// Position across the corridor, metres from the left wall (x̃ = x − d/2).
    pub x: f64,
    /// Position along the corridor, metres.
    pub y: f64,
    /// Heading θ, radians from +y, positive toward the right wall.
    pub theta: f64,
}

/// A validated camera with its derived constants.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    params: CameraParams,
    fx: f64,
    fy: f64,
    sin_g: f64,
    cos_g: f64,
}

impl CameraModel {
    /// Checks the parameters' ranges and precomputes the focal lengths and tilt.
    pub fn new(params: &CameraParams) -> Result<CameraModel, VisionError> {
        let p = params;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(p.alpha_x_px_per_m)
            && pos(p.alpha_y_px_per_m)
            && pos(p.lambda_m)
            && pos(p.mount_height_m))
        {
            return Err(VisionError::Invalid(format!(
                "camera: α, λ and h must be positive and finite: {p:?}"
            )));
        }
        if !(p.gamma_deg.is_finite() && p.gamma_deg.abs() < 45.0) {
            return Err(VisionError::Invalid(format!(
                "camera: γ = {}° outside (−45°, 45°)",
                p.gamma_deg
            )));
        }
        if p.image_width_px < 16 || p.image_height_px < 16 {
            return Err(VisionError::Invalid(
                "camera: image smaller than 16×16".into(),
            ));
        }
        let inside = |c: f64, n: u32| c.is_finite() && c >= 0.0 && c <= f64::from(n);
        if !(inside(p.principal_x_px, p.image_width_px)
            && inside(p.principal_y_px, p.image_height_px))
        {
            return Err(VisionError::Invalid(
                "camera: principal point outside the image".into(),
            ));
        }
        let d = p.distortion();
        if !d.in_range() || !d.invertible_within(p.max_normalised_radius()) {
            return Err(VisionError::Invalid(format!(
                "camera: lens distortion {d:?} out of range or not invertible within the image"
            )));
        }
        let g = p.gamma_deg.to_radians();
        Ok(CameraModel {
            params: p.clone(),
            fx: p.alpha_x_px_per_m * p.lambda_m,
            fy: p.alpha_y_px_per_m * p.lambda_m,
            sin_g: g.sin(),
            cos_g: g.cos(),
        })
    }

    /// The same camera pitched by `gamma_rad` (radians, negative down) instead of its configured γ:
    /// the frame's own pitch, as its vanishing point's row gives it. `None` unless |γ| < 45°.
    pub fn with_pitch(&self, gamma_rad: f64) -> Option<CameraModel> {
        (gamma_rad.is_finite() && gamma_rad.abs() < 45f64.to_radians()).then(|| {
            let mut c = self.clone();
            c.params.gamma_deg = gamma_rad.to_degrees();
            (c.sin_g, c.cos_g) = gamma_rad.sin_cos();
            c
        })
    }

    /// The pitch γ (radians, negative down) that puts the horizon at image row `v` (pixels from the
    /// top): atan(r_y / α_y λ), the inverse of [`CameraModel::horizon_ry_px`].
    pub fn pitch_of_row(&self, v: f64) -> f64 {
        ((v - self.params.principal_y_px) / self.fy).atan()
    }

    /// The parameters this model was built from.
    pub fn params(&self) -> &CameraParams {
        &self.params
    }

    /// Horizontal focal length f = α_x λ, pixels.
    pub fn focal_px(&self) -> f64 {
        self.fx
    }

    /// Vertical focal length α_y λ, pixels.
    pub fn focal_y_px(&self) -> f64 {
        self.fy
    }

    /// Image width and height, pixels.
    pub fn image_size(&self) -> (usize, usize) {
        (
            self.params.image_width_px as usize,
            self.params.image_height_px as usize,
        )
    }

    /// Principal point (c_x, c_y), pixels from the top-left corner.
    pub fn principal_point(&self) -> Vector2<f64> {
        Vector2::new(self.params.principal_x_px, self.params.principal_y_px)
    }

    /// r_y of the horizon (image of every horizontal direction at infinity), pixels: α_y λ tan γ (< 0 when pitched down).
    pub fn horizon_ry_px(&self) -> f64 {
        self.fy * self.sin_g / self.cos_g
    }

    /// sin γ and cos γ.
    pub fn tilt_sin_cos(&self) -> (f64, f64) {
        (self.sin_g, self.cos_g)
    }

    /// Image point r (pixels from the principal point) of pixel (u, v).
    pub fn r_from_pixel(&self, u: f64, v: f64) -> Vector2<f64> {
        Vector2::new(
            u - self.params.principal_x_px,
            v - self.params.principal_y_px,
        )
    }

    /// Pixel (u, v) of image point r (pixels from the principal point).
    pub fn pixel_from_r(&self, r: Vector2<f64>) -> Vector2<f64> {
        r + self.principal_point()
    }

    /// True when the lens has no distortion (every coefficient zero): image points are pinhole points.
    pub fn is_pinhole(&self) -> bool {
        self.params.distortion().is_zero()
    }

    /// Where the lens images pinhole image point `r` (pixels from the principal point): the distorted
    /// image point, pixels from the principal point. The identity for a pinhole camera.
    pub fn distort_r(&self, r: Vector2<f64>) -> Vector2<f64> {
        let d = self.params.distortion();
        if d.is_zero() {
            return r;
        }
        let (x, y) = d.distort(r.x / self.fx, r.y / self.fy);
        Vector2::new(x * self.fx, y * self.fy)
    }

    /// The pinhole image point (pixels from the principal point) that the lens images at distorted
    /// point `rd`: the inverse of [`CameraModel::distort_r`], by Newton's method; `None` if it does
    /// not converge (far outside the image). The identity for a pinhole camera.
    pub fn undistort_r(&self, rd: Vector2<f64>) -> Option<Vector2<f64>> {
        let d = self.params.distortion();
        if d.is_zero() {
            return Some(rd);
        }
        let (x, y) = d.undistort(rd.x / self.fx, rd.y / self.fy)?;
        Some(Vector2::new(x * self.fx, y * self.fy))
    }

    /// Camera-frame coordinates (metres; x right, y down, z optical axis) of world point `p` at `pose`.
    pub fn world_to_camera(&self, pose: &RobotPose, p: &Vector3<f64>) -> Vector3<f64> {
        let (st, ct) = pose.theta.sin_cos();
        let rel = p - Vector3::new(pose.x, pose.y, self.params.mount_height_m);
        let right = rel.x * ct - rel.y * st;
        let fwd = rel.x * st + rel.y * ct;
        let up = rel.z;
        // y_c = sinγ·F − cosγ·U, z_c = cosγ·F + sinγ·U (pitched down for γ < 0).
        Vector3::new(
            right,
            self.sin_g * fwd - self.cos_g * up,
            self.cos_g * fwd + self.sin_g * up,
        )
    }

    /// Image point r (pixels from the principal point) of world point `p` at `pose`; `None` behind the camera.
    pub fn project(&self, pose: &RobotPose, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        let c = self.world_to_camera(pose, p);
        (c.z > 1e-9).then(|| Vector2::new(self.fx * c.x / c.z, self.fy * c.y / c.z))
    }

    /// The viewing ray of image point r in the robot frame, as (right, forward, up) components scaled so
    /// that its component along the optical axis is f: the point at parameter t is at depth Z = t·f.
    pub fn ray_robot(&self, rx: f64, ry: f64) -> Vector3<f64> {
        let ry = ry * self.fx / self.fy;
        let f = self.fx;
        Vector3::new(
            rx,
            ry * self.sin_g + f * self.cos_g,
            -ry * self.cos_g + f * self.sin_g,
        )
    }

    /// Image line of the floor–wall boundary x = `wall_x` (world, z = 0) seen at `pose`.
    pub fn floor_line(&self, pose: &RobotPose, wall_x: f64) -> Option<ImageLine> {
        // Two points on the boundary, ahead along the corridor (the projection of a 3-D line is a line).
        let a = self.project(pose, &Vector3::new(wall_x, pose.y + 5.0, 0.0))?;
        let b = self.project(pose, &Vector3::new(wall_x, pose.y + 500.0, 0.0))?;
        ImageLine::through(a, b)
    }

    /// K₁ = −α_x λ / cos γ (eq. 20), pixels.
    pub fn k1(&self) -> f64 {
        -self.fx / self.cos_g
    }

    /// K₂ = α_x λ sin γ / h (eq. 21), pixels per metre.
    pub fn k2(&self) -> f64 {
        self.fx * self.sin_g / self.params.mount_height_m
    }

    /// K₃ = −α_x λ cos γ (eq. 21), pixels.
    pub fn k3(&self) -> f64 {
        -self.fx * self.cos_g
    }

    /// Heading θ₂ = atan(x_v / K₁) from the vanishing point's r_x (eq. 20), radians.
    pub fn heading_from_vanishing_x(&self, x_v: f64) -> f64 {
        (x_v / self.k1()).atan()
    }

    /// Lateral offset x̃₂ = cos θ (δ_x − K₃ tan θ) / K₂ (eq. 21), metres.
    pub fn offset_from_delta(&self, delta_x: f64, theta: f64) -> f64 {
        theta.cos() * (delta_x - self.k3() * theta.tan()) / self.k2()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> CameraModel {
        CameraModel::new(&CameraParams::default()).unwrap()
    }

    #[test]
    fn constants_match_the_paper_camera() {
        let c = cam();
        assert!((c.focal_px() - 896.4).abs() < 1e-9);
        // Horizon above the centre for a camera pitched down 5°: −f tan 5° = −78.43 px.
        assert!((c.horizon_ry_px() + 896.4 * 5f64.to_radians().tan()).abs() < 1e-9);
        assert!((c.k1() + 896.4 / 5f64.to_radians().cos()).abs() < 1e-9);
        assert!((c.k2() + 896.4 * 5f64.to_radians().sin() / 0.31).abs() < 1e-9);
    }

    #[test]
    fn projection_follows_the_frames() {
        let c = cam();
        let pose = RobotPose {
            x: 1.0,
            y: 0.0,
            theta: 0.0,
        };
        // A point straight ahead at camera height projects onto the horizon row above the centre.
        let r = c.project(&pose, &Vector3::new(1.0, 1000.0, 0.31)).unwrap();
        assert!(r.x.abs() < 1e-9 && (r.y - c.horizon_ry_px()).abs() < 0.01);
        // A point to the right projects right; a point below the camera projects lower (larger r_y).
        let right = c.project(&pose, &Vector3::new(1.5, 5.0, 0.31)).unwrap();
        assert!(right.x > 0.0);
        let low = c.project(&pose, &Vector3::new(1.0, 5.0, 0.0)).unwrap();
        assert!(low.y > r.y);
        // Heading right (θ > 0) moves a far point straight down the corridor to the left.
        let turned = RobotPose { theta: 0.1, ..pose };
        assert!(
            c.project(&turned, &Vector3::new(1.0, 1000.0, 0.31))
                .unwrap()
                .x
                < 0.0
        );
        assert!(c.project(&pose, &Vector3::new(1.0, -1.0, 0.31)).is_none());
    }

    #[test]
    fn ray_hits_the_projected_point() {
        let c = cam();
        let pose = RobotPose {
            x: 0.7,
            y: 2.0,
            theta: 0.0,
        };
        let p = Vector3::new(0.0, 6.0, 0.8);
        let r = c.project(&pose, &p).unwrap();
        let d = c.ray_robot(r.x, r.y);
        // Ray from the camera centre (robot frame right=x, fwd=y at θ = 0) reaches p at t = Z / f.
        let z = c.world_to_camera(&pose, &p).z;
        let t = z / c.focal_px();
        let hit = Vector3::new(pose.x + t * d.x, pose.y + t * d.y, 0.31 + t * d.z);
        assert!((hit - p).norm() < 1e-9, "{hit:?}");
    }

    /// method.md's numeric example: x̃ = 0.2 m, θ = 0.1 rad, 2 m corridor.
    #[test]
    fn method_md_numeric_example() {
        let c = cam();
        let pose = RobotPose {
            x: 1.2,
            y: 0.0,
            theta: 0.1,
        };
        let l1 = c.floor_line(&pose, 0.0).unwrap();
        let l2 = c.floor_line(&pose, 2.0).unwrap();
        assert!(l1.m < 0.0 && l2.m > 0.0);
        let vp = l1.intersect(&l2).unwrap();
        assert!((vp.x + 90.3).abs() < 0.05, "x_v = {}", vp.x);
        assert!((vp.y + 78.4).abs() < 0.05, "y_v = {}", vp.y);
        let delta = -0.5 * (l1.b / l1.m + l2.b / l2.m);
        assert!((delta + 140.3).abs() < 0.05, "δ_x = {delta}");
        let th = c.heading_from_vanishing_x(vp.x);
        assert!((th - 0.1).abs() < 1e-9);
        assert!((c.offset_from_delta(delta, th) - 0.2).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = CameraParams {
            lambda_m: 0.0,
            ..CameraParams::default()
        };
        assert!(CameraModel::new(&bad).is_err());
        let bad = CameraParams {
            gamma_deg: f64::NAN,
            ..CameraParams::default()
        };
        assert!(CameraModel::new(&bad).is_err());
        let half = CameraParams::default().scaled(0.5);
        assert_eq!((half.image_width_px, half.principal_y_px), (320, 120.0));
        assert!((CameraModel::new(&half).unwrap().focal_px() - 448.2).abs() < 1e-9);
    }
}
