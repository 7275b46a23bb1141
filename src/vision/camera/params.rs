//! The camera's parameters (config section `[vision.camera]`, the paper's camera by default), their
//! validation and their scaling to another image width.

use serde::{Deserialize, Serialize};

use super::Distortion;

/// Camera parameters (config section `[vision.camera]`); defaults are the paper's camera (section VI).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraParams {
    /// Horizontal scale factor α_x, pixels per metre on the sensor (> 0).
    pub alpha_x_px_per_m: f64,
    /// Vertical scale factor α_y, pixels per metre on the sensor (> 0).
    pub alpha_y_px_per_m: f64,
    /// Focal length λ, metres (> 0).
    pub lambda_m: f64,
    /// Tilt γ, degrees; negative pitches the camera down (in (−45, 45)).
    pub gamma_deg: f64,
    /// Height h of the optical centre above the floor, metres (> 0).
    pub mount_height_m: f64,
    /// Image width, pixels (≥ 16).
    pub image_width_px: u32,
    /// Image height, pixels (≥ 16).
    pub image_height_px: u32,
    /// Principal point column c_x, pixels from the left edge (inside the image).
    pub principal_x_px: f64,
    /// Principal point row c_y, pixels from the top edge (inside the image).
    pub principal_y_px: f64,
    /// Radial distortion k₁ of the lens (Brown–Conrady, OpenCV's convention on normalised image
    /// coordinates x = r_x / (α_x λ), y = r_y / (α_y λ)): the lens images the pinhole point (x, y) at
    /// (x(1 + k₁ρ² + k₂ρ⁴) + 2p₁xy + p₂(ρ² + 2x²), y(1 + k₁ρ² + k₂ρ⁴) + p₁(ρ² + 2y²) + 2p₂xy),
    /// ρ² = x² + y². With any coefficient nonzero the pipeline undistorts every frame before the line
    /// and flow stages (see `vision::undistort`); all zero (the default) is a pinhole camera, no cost.
    /// In [−1, 1]; the model must not fold over within the image.
    pub k1: f64,
    /// Radial distortion k₂ (see `k1`). In [−1, 1]. Default 0.
    pub k2: f64,
    /// Tangential distortion p₁ (see `k1`). In [−0.05, 0.05]. Default 0.
    pub p1: f64,
    /// Tangential distortion p₂ (see `k1`). In [−0.05, 0.05]. Default 0.
    pub p2: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        CameraParams {
            alpha_x_px_per_m: 166_000.0,
            alpha_y_px_per_m: 166_000.0,
            lambda_m: 0.0054,
            gamma_deg: -5.0,
            mount_height_m: 0.31,
            image_width_px: 640,
            image_height_px: 480,
            principal_x_px: 320.0,
            principal_y_px: 240.0,
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
        }
    }
}

impl CameraParams {
    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut crate::check::Checker) {
        c.positive(&format!("{prefix}.alpha_x_px_per_m"), self.alpha_x_px_per_m);
        c.positive(&format!("{prefix}.alpha_y_px_per_m"), self.alpha_y_px_per_m);
        c.positive(&format!("{prefix}.lambda_m"), self.lambda_m);
        c.check(
            self.gamma_deg.is_finite() && self.gamma_deg.abs() < 45.0,
            &format!("{prefix}.gamma_deg"),
            self.gamma_deg,
            "must be within (-45, 45)",
        );
        c.positive(&format!("{prefix}.mount_height_m"), self.mount_height_m);
        c.within_u64(
            &format!("{prefix}.image_width_px"),
            u64::from(self.image_width_px),
            16,
            8192,
        );
        c.within_u64(
            &format!("{prefix}.image_height_px"),
            u64::from(self.image_height_px),
            16,
            8192,
        );
        c.within(
            &format!("{prefix}.principal_x_px"),
            self.principal_x_px,
            0.0,
            f64::from(self.image_width_px),
        );
        c.within(
            &format!("{prefix}.principal_y_px"),
            self.principal_y_px,
            0.0,
            f64::from(self.image_height_px),
        );
        c.within(&format!("{prefix}.k1"), self.k1, -1.0, 1.0);
        c.within(&format!("{prefix}.k2"), self.k2, -1.0, 1.0);
        c.within(&format!("{prefix}.p1"), self.p1, -0.05, 0.05);
        c.within(&format!("{prefix}.p2"), self.p2, -0.05, 0.05);
        let d = self.distortion();
        if d.in_range() && self.alpha_x_px_per_m > 0.0 && self.lambda_m > 0.0 {
            c.check(
                d.invertible_within(self.max_normalised_radius()),
                &format!("{prefix}.k1"),
                self.k1,
                "with k2, the lens model folds over (is not invertible) within the image",
            );
        }
    }

    /// The lens distortion coefficients (k₁, k₂, p₁, p₂).
    pub fn distortion(&self) -> Distortion {
        Distortion {
            k1: self.k1,
            k2: self.k2,
            p1: self.p1,
            p2: self.p2,
        }
    }

    /// The largest normalised radius ρ of a pixel of the image (its farthest corner from the principal
    /// point), with one pixel to spare.
    pub(super) fn max_normalised_radius(&self) -> f64 {
        let fx = self.alpha_x_px_per_m * self.lambda_m;
        let fy = self.alpha_y_px_per_m * self.lambda_m;
        let dx = self
            .principal_x_px
            .max(f64::from(self.image_width_px) - self.principal_x_px)
            + 1.0;
        let dy = self
            .principal_y_px
            .max(f64::from(self.image_height_px) - self.principal_y_px)
            + 1.0;
        ((dx / fx).powi(2) + (dy / fy).powi(2)).sqrt()
    }

    /// The same camera with its image scaled by `s` (e.g. 0.5 for 320×240): α, image size and principal point.
    pub fn scaled(&self, s: f64) -> CameraParams {
        CameraParams {
            alpha_x_px_per_m: self.alpha_x_px_per_m * s,
            alpha_y_px_per_m: self.alpha_y_px_per_m * s,
            image_width_px: (f64::from(self.image_width_px) * s).round() as u32,
            image_height_px: (f64::from(self.image_height_px) * s).round() as u32,
            principal_x_px: self.principal_x_px * s,
            principal_y_px: self.principal_y_px * s,
            ..self.clone()
        }
    }
}
