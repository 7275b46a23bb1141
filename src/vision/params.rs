//! [`VisionParams`]: every parameter of the vision pipeline in one config section (`[vision]`), with the
//! paper's values as defaults.

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::vision::camera::CameraParams;
use crate::vision::flow::FlowParams;
use crate::vision::image::DEFAULT_MAX_IMAGE_PIXELS;
use crate::vision::lines::LineParams;
use crate::vision::source::FaultParams;
use crate::vision::vanishing::VanishingParams;

/// The vision pipeline's parameters: the image-file limit, the camera model, the perspective-line
/// stage and the flow stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionParams {
    /// The largest image file agvd decodes (an image directory, a replayed recording, `agvd inspect`),
    /// pixels (width × height). A PNG, JPEG, BMP or PNM file over it is refused from its header,
    /// before any pixel is allocated; other formats after decoding. In [1, 1 000 000 000] and at
    /// least the camera's image (`image_width_px × image_height_px`). Default 40 000 000 (40 MP).
    pub max_image_pixels: u64,
    /// The pinhole camera on the robot (the paper's camera by default).
    pub camera: CameraParams,
    /// The consensus vanishing point.
    pub vanishing: VanishingParams,
    /// The perspective-line stage.
    pub lines: LineParams,
    /// The optical-flow stage.
    pub flow: FlowParams,
    /// Camera fault detection and reopening.
    pub faults: FaultParams,
}

impl Default for VisionParams {
    fn default() -> Self {
        VisionParams {
            max_image_pixels: DEFAULT_MAX_IMAGE_PIXELS,
            camera: CameraParams::default(),
            vanishing: VanishingParams::default(),
            lines: LineParams::default(),
            flow: FlowParams::default(),
            faults: FaultParams::default(),
        }
    }
}

impl VisionParams {
    /// Pushes a violation for every field out of its range (keys `{prefix}.max_image_pixels`, `{prefix}.camera.…`, `{prefix}.lines.…`, `{prefix}.flow.…`, `{prefix}.faults.…`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        // The image-file limit: a range, then (when in it) not below one camera frame.
        let key = format!("{prefix}.max_image_pixels");
        let (lo, hi) = (1, 1_000_000_000);
        c.within_u64(&key, self.max_image_pixels, lo, hi);
        let cam = &self.camera;
        let frame = u64::from(cam.image_width_px) * u64::from(cam.image_height_px);
        if (lo..=hi).contains(&self.max_image_pixels) {
            c.check(
                self.max_image_pixels >= frame,
                &key,
                self.max_image_pixels,
                &format!(
                    "must be at least the camera's image ({} x {} = {frame} pixels)",
                    cam.image_width_px, cam.image_height_px
                ),
            );
        }
        self.camera.check(&format!("{prefix}.camera"), c);
        self.vanishing.check(&format!("{prefix}.vanishing"), c);
        self.lines.check(&format!("{prefix}.lines"), c);
        self.flow.check(&format!("{prefix}.flow"), c);
        // The flow windows (sized for 640 px, scaled with the image) must lie inside the image.
        let s = f64::from(cam.image_width_px) / 640.0;
        let f = &self.flow;
        let half_w = f.window_width_px * s / 2.0;
        let (r, cy, half_h) = (
            f.window_offset_px * s,
            cam.principal_y_px + f.window_center_y_px * s,
            f.window_height_px * s / 2.0,
        );
        let w = f64::from(cam.image_width_px);
        let h = f64::from(cam.image_height_px);
        c.check(
            cam.principal_x_px - r - half_w >= 0.0 && cam.principal_x_px + r + half_w <= w,
            &format!("{prefix}.flow.window_offset_px"),
            f.window_offset_px,
            "the flow windows (offset ± width/2) must lie inside the image",
        );
        let min = crate::vision::flow::MIN_WINDOW_PX;
        c.check(
            f.window_width_px * s >= min,
            &format!("{prefix}.flow.window_width_px"),
            f.window_width_px,
            &format!(
                "scaled to the {} px wide image (× {s}), the flow windows must be at least {min} px wide",
                cam.image_width_px
            ),
        );
        c.check(
            f.window_height_px * s >= min,
            &format!("{prefix}.flow.window_height_px"),
            f.window_height_px,
            &format!(
                "scaled to the {} px wide image (× {s}), the flow windows must be at least {min} px high",
                cam.image_width_px
            ),
        );
        c.check(
            cy - half_h >= 0.0 && cy + half_h <= h,
            &format!("{prefix}.flow.window_center_y_px"),
            f.window_center_y_px,
            "the flow windows (centre row ± height/2) must lie inside the image",
        );
        self.faults.check(&format!("{prefix}.faults"), c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_defaults_and_checks() {
        let p = VisionParams::default();
        let text = toml::to_string(&p).unwrap();
        assert_eq!(toml::from_str::<VisionParams>(&text).unwrap(), p);
        // A partial section keeps the paper's values elsewhere.
        let partial: VisionParams =
            toml::from_str("[camera]\ngamma_deg = -3.0\n[flow]\nmax_features = 60\n").unwrap();
        assert_eq!(partial.camera.gamma_deg, -3.0);
        assert_eq!(partial.camera.mount_height_m, 0.31);
        assert_eq!(partial.flow.max_features, 60);
        assert!(toml::from_str::<VisionParams>("[lines]\ncanny_lo = 3.0\n").is_err());
        let mut c = Checker::default();
        p.check("vision", &mut c);
        assert!(c.violations.is_empty(), "{:?}", c.violations);
        let mut off = p.clone();
        off.flow.window_offset_px = 300.0;
        let mut c2 = Checker::default();
        off.check("vision", &mut c2);
        assert_eq!(c2.violations[0].key, "vision.flow.window_offset_px");
        let mut bad = p.clone();
        bad.camera.mount_height_m = 0.0;
        bad.faults.reopen_max_s = 0.1;
        bad.check("vision", &mut c);
        let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            ["vision.camera.mount_height_m", "vision.faults.reopen_max_s"]
        );
        // The image-file limit: 40 MP by default, within [1, 1e9] and not below the camera's image.
        assert_eq!(p.max_image_pixels, 40_000_000);
        let limited: VisionParams = toml::from_str("max_image_pixels = 500000\n").unwrap();
        assert_eq!(limited.max_image_pixels, 500_000);
        for (v, rule) in [
            (0, "within"),
            (2_000_000_000, "within"),
            (300_000, "camera's image"),
        ] {
            let mut c = Checker::default();
            VisionParams {
                max_image_pixels: v,
                ..VisionParams::default()
            }
            .check("vision", &mut c);
            assert_eq!(c.violations[0].key, "vision.max_image_pixels", "{v}");
            assert!(
                c.violations.iter().any(|x| x.rule.contains(rule)),
                "{v}: {:?}",
                c.violations
            );
        }
    }
}
