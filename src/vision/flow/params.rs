//! The optical-flow stage's parameters (`[vision.flow]`): windows, tracking and feature limits for a
//! 640 px wide image, with their validation.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// Parameters of the optical-flow stage (config section `[vision.flow]`). Pixel sizes are given for a
/// 640 px wide image and scaled with the image width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowParams {
    /// |r|: horizontal distance of each window's centre from the principal point, pixels, in (0, 320).
    pub window_offset_px: f64,
    /// r_y of the windows' centre row (negative: above the principal point), pixels, in [−240, 240].
    pub window_center_y_px: f64,
    /// TrackWindow width, pixels, in [16, 320].
    pub window_width_px: f64,
    /// TrackWindow height, pixels, in [16, 480].
    pub window_height_px: f64,
    /// Largest horizontal image motion between frames searched for, pixels, in [4, 320].
    pub max_motion_px: f64,
    /// Largest vertical image motion between frames searched for, pixels, in [2, 240].
    pub max_vertical_motion_px: f64,
    /// Features kept per window, in [4, 1000].
    pub max_features: u32,
    /// Top a window up with new corners when its tracks fall below this fraction of `max_features`, in (0, 1].
    pub redetect_fraction: f64,
    /// Shi–Tomasi quality level (relative to the strongest corner), in (0, 1).
    pub corner_quality: f64,
    /// Smallest distance between features, pixels, in [1, 100].
    pub min_feature_distance_px: f64,
    /// Smallest grey-level standard deviation of the 7×7 patch around a new feature, in [0, 128].
    pub min_patch_contrast: f64,
    /// Lucas–Kanade window side, pixels (odd, in [5, 51]).
    pub lk_window_px: u32,
    /// Lucas–Kanade pyramid levels above the base image, in [0, 6].
    pub lk_levels: u32,
    /// Pyramid levels of the backward (forward–backward check) pass, which starts from the forward median
    /// displacement, in [0, lk_levels].
    pub lk_back_levels: u32,
    /// Pyramid levels of the forward pass for a feature tracked over the last interval, which starts
    /// from its own last displacement (constant velocity), in [0, lk_levels]. Features new in the
    /// window, with only the window's last median flow to start from, use `lk_levels`; a window
    /// whose tracked features mostly fail from there is tracked again at `lk_levels`.
    pub lk_tracked_levels: u32,
    /// Lucas–Kanade iterations per level, in [1, 100]. The default, 10, bounds what a feature that
    /// never converges costs (every feature between unrelated frames); on the rendered drives of
    /// `tests/vision_flow` the flows are as close to eq. (7) as with 20 (worst relative error 1.5–2.7 %,
    /// against 1.5–2.9 % with 20).
    pub lk_iterations: u32,
    /// Lucas–Kanade convergence threshold: iterations stop when the update is below this, pixels, in (0, 1].
    pub lk_epsilon_px: f64,
    /// Largest forward–backward tracking error of a good track, pixels, in (0, 10].
    pub max_fb_error_px: f64,
    /// Fewest good tracks for a valid window, in [2, 1000].
    pub min_tracks: u32,
    /// Longest frame interval accepted, seconds, in (0, 10].
    pub max_interval_s: f64,
    /// Detect features anew in every frame instead of tracking them (the plain baseline; default false).
    pub redetect_every_frame: bool,
}

/// The smallest flow window, pixels a side, once scaled to the image (too few features fit in less).
pub const MIN_WINDOW_PX: f64 = 8.0;

impl Default for FlowParams {
    fn default() -> Self {
        FlowParams {
            window_offset_px: 220.0,
            window_center_y_px: -120.0,
            window_width_px: 80.0,
            window_height_px: 150.0,
            max_motion_px: 48.0,
            max_vertical_motion_px: 12.0,
            max_features: 40,
            redetect_fraction: 0.6,
            corner_quality: 0.01,
            min_feature_distance_px: 6.0,
            min_patch_contrast: 5.0,
            lk_window_px: 19,
            lk_levels: 3,
            lk_back_levels: 1,
            lk_tracked_levels: 1,
            lk_iterations: 10,
            lk_epsilon_px: 0.01,
            max_fb_error_px: 0.5,
            min_tracks: 8,
            max_interval_s: 1.0,
            redetect_every_frame: false,
        }
    }
}

impl FlowParams {
    /// Pushes a violation for every field out of its range or relation (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.check(
            self.window_offset_px > 0.0 && self.window_offset_px < 320.0,
            &k("window_offset_px"),
            self.window_offset_px,
            "must be within (0, 320)",
        );
        c.within(
            &k("window_center_y_px"),
            self.window_center_y_px,
            -240.0,
            240.0,
        );
        c.within(&k("window_width_px"), self.window_width_px, 16.0, 320.0);
        c.within(&k("window_height_px"), self.window_height_px, 16.0, 480.0);
        c.check(
            self.window_width_px / 2.0 < self.window_offset_px,
            &k("window_width_px"),
            self.window_width_px,
            "must be less than 2 × window_offset_px (the windows may not overlap)",
        );
        c.within(&k("max_motion_px"), self.max_motion_px, 4.0, 320.0);
        c.within(
            &k("max_vertical_motion_px"),
            self.max_vertical_motion_px,
            2.0,
            240.0,
        );
        c.within_u64(&k("max_features"), u64::from(self.max_features), 4, 1000);
        c.check(
            self.redetect_fraction > 0.0 && self.redetect_fraction <= 1.0,
            &k("redetect_fraction"),
            self.redetect_fraction,
            "must be within (0, 1]",
        );
        c.check(
            self.corner_quality > 0.0 && self.corner_quality < 1.0,
            &k("corner_quality"),
            self.corner_quality,
            "must be within (0, 1)",
        );
        c.within(
            &k("min_feature_distance_px"),
            self.min_feature_distance_px,
            1.0,
            100.0,
        );
        c.within(
            &k("min_patch_contrast"),
            self.min_patch_contrast,
            0.0,
            128.0,
        );
        c.check(
            (5..=51).contains(&self.lk_window_px) && self.lk_window_px % 2 == 1,
            &k("lk_window_px"),
            self.lk_window_px,
            "must be odd and within [5, 51]",
        );
        c.within_u64(&k("lk_levels"), u64::from(self.lk_levels), 0, 6);
        c.check(
            self.lk_back_levels <= self.lk_levels,
            &k("lk_back_levels"),
            self.lk_back_levels,
            "must be <= lk_levels",
        );
        c.check(
            self.lk_tracked_levels <= self.lk_levels,
            &k("lk_tracked_levels"),
            self.lk_tracked_levels,
            "must be <= lk_levels",
        );
        c.within_u64(&k("lk_iterations"), u64::from(self.lk_iterations), 1, 100);
        c.check(
            self.lk_epsilon_px > 0.0 && self.lk_epsilon_px <= 1.0,
            &k("lk_epsilon_px"),
            self.lk_epsilon_px,
            "must be within (0, 1]",
        );
        c.check(
            self.max_fb_error_px > 0.0 && self.max_fb_error_px <= 10.0,
            &k("max_fb_error_px"),
            self.max_fb_error_px,
            "must be within (0, 10]",
        );
        c.check(
            (2..=1000).contains(&self.min_tracks) && self.min_tracks <= self.max_features,
            &k("min_tracks"),
            self.min_tracks,
            "must be within [2, 1000] and <= max_features",
        );
        c.check(
            self.max_interval_s > 0.0 && self.max_interval_s <= 10.0,
            &k("max_interval_s"),
            self.max_interval_s,
            "must be within (0, 10]",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_their_own_check_and_bad_values_are_named() {
        let mut c = Checker::default();
        FlowParams::default().check("vision.flow", &mut c);
        assert!(c.violations.is_empty(), "{:?}", c.violations);
        FlowParams {
            lk_window_px: 14,
            min_tracks: 50,
            ..FlowParams::default()
        }
        .check("vision.flow", &mut c);
        let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(keys, ["vision.flow.lk_window_px", "vision.flow.min_tracks"]);
    }
}
