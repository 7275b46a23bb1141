//! The parameters of the perspective-line stage (`[vision.lines]`) and their validation.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// Parameters of the perspective-line stage (config section `[vision.lines]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LineParams {
    /// Smallest |slope| of a floor–wall line, in (0, max_abs_slope).
    pub min_abs_slope: f64,
    /// Largest |slope| of a floor–wall line (steeper ones are door frames), in (min_abs_slope, 100].
    pub max_abs_slope: f64,
    /// A segment votes for a ray from the consensus point when its direction is within this of the
    /// ray's, degrees, in (0, 10].
    pub ray_angle_deg: f64,
    /// Rays closer than this are one candidate line, degrees, in (0, 5].
    pub ray_merge_deg: f64,
    /// The lines' intersection must lie within this angle of the consensus point (or within 2.5 of the
    /// point's σ, whichever is larger), degrees, in (0, 10].
    pub vp_agreement_deg: f64,
    /// Largest heading |θ₂| reported, degrees, in (0, 60].
    pub max_heading_deg: f64,
    /// Largest lateral offset |x̃₂| reported, metres (> 0).
    pub max_offset_m: f64,
    /// Largest difference between the corridor width the two lines imply (on the floor plane, with the
    /// frame's pitch) and the known width (`sonar.corridor_width_m`), metres, > 0. Right pairs on
    /// rendered frames are within 6 cm (`tests/vision_lines.rs`); a grout line or a floor marking
    /// taken for a floor–wall line changes it by its distance from the wall, the top of a skirting
    /// board (above the floor, so read as a floor line 35 % farther out at 8 cm on a 31 cm mount) by
    /// more than 0.1 m unless the wall is within 0.29 m of the camera.
    pub width_tolerance_m: f64,
    /// Half-width of the gradient search across a freshly acquired line, pixels at 640 px width, in [1, 30].
    pub acquire_search_px: f64,
    /// Half-width of the gradient search across a line tracked from the previous frame, pixels at 640 px
    /// width, in [1, 60].
    pub track_search_px: f64,
    /// Step between gradient samples along a line, pixels at 640 px width, in [1, 20].
    pub sample_step_px: f64,
    /// Samples near the vanishing point skipped (the lines converge there), pixels at 640 px width, in [0, 200].
    pub vp_exclusion_px: f64,
    /// Smallest gradient (grey levels per 2 pixels, central difference) of an edge sample, in (0, 255].
    pub min_edge_gradient: f64,
    /// Residual beyond which a sample is an outlier, pixels at 640 px width, in (0, 10].
    pub max_residual_px: f64,
    /// Distance from an edge sample at which the grey step across it is read, pixels at 640 px width,
    /// in [2, 40]. Beyond a grout line's width: 8 mm seen from the nearest visible floor (0.85 m
    /// for the paper's camera) is 8 px.
    pub step_reach_px: f64,
    /// Smallest ratio of the grey step across a line (at `step_reach_px` on each side) to its edge
    /// gradient, averaged over its samples, in [0, 2]. A boundary between two surfaces keeps the step
    /// (ratio about 1 and more for a blurred edge); a grout line or a painted stripe on one surface
    /// has the same grey on both sides (about 0).
    pub min_step_ratio: f64,
    /// Fewest inlier samples per line, in [3, 10000].
    pub min_inliers: u32,
    /// Smallest fraction of a line's samples that must be inliers, in (0, 1].
    pub min_inlier_fraction: f64,
    /// Largest RMS residual of a line fit, pixels at 640 px width, in (0, 10].
    pub max_rms_px: f64,
    /// Weight of the previous frame's vanishing point in choosing a pair: score loss per pixel of distance, ≥ 0.
    pub prior_weight: f64,
    /// Acquire afresh at least every this many frames even while tracking, in [1, 1000].
    pub reacquire_every: u32,
    /// Track the lines from frame to frame (false: acquire on every frame).
    pub track: bool,
}

impl Default for LineParams {
    fn default() -> Self {
        LineParams {
            min_abs_slope: 0.04,
            max_abs_slope: 8.0,
            ray_angle_deg: 2.0,
            ray_merge_deg: 0.75,
            vp_agreement_deg: 1.0,
            max_heading_deg: 30.0,
            max_offset_m: 3.0,
            width_tolerance_m: 0.1,
            acquire_search_px: 4.0,
            track_search_px: 8.0,
            sample_step_px: 2.0,
            vp_exclusion_px: 20.0,
            min_edge_gradient: 16.0,
            max_residual_px: 1.5,
            step_reach_px: 10.0,
            min_step_ratio: 0.5,
            min_inliers: 12,
            min_inlier_fraction: 0.4,
            max_rms_px: 0.8,
            prior_weight: 0.5,
            reacquire_every: 25,
            track: true,
        }
    }
}

impl LineParams {
    /// Pushes a violation for every field out of its range or relation (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.check(
            self.min_abs_slope > 0.0 && self.min_abs_slope < self.max_abs_slope,
            &k("min_abs_slope"),
            self.min_abs_slope,
            "must be > 0 and < max_abs_slope",
        );
        c.within(&k("max_abs_slope"), self.max_abs_slope, 1e-9, 100.0);
        let open = |c: &mut Checker, f: &str, v: f64, hi: f64| {
            c.check(
                v.is_finite() && v > 0.0 && v <= hi,
                &k(f),
                v,
                &format!("must be within (0, {hi}]"),
            );
        };
        open(c, "ray_angle_deg", self.ray_angle_deg, 10.0);
        open(c, "ray_merge_deg", self.ray_merge_deg, 5.0);
        open(c, "vp_agreement_deg", self.vp_agreement_deg, 10.0);
        open(c, "max_heading_deg", self.max_heading_deg, 60.0);
        c.positive(&k("max_offset_m"), self.max_offset_m);
        c.positive(&k("width_tolerance_m"), self.width_tolerance_m);
        c.within(&k("acquire_search_px"), self.acquire_search_px, 1.0, 30.0);
        c.within(&k("track_search_px"), self.track_search_px, 1.0, 60.0);
        c.within(&k("sample_step_px"), self.sample_step_px, 1.0, 20.0);
        c.within(&k("vp_exclusion_px"), self.vp_exclusion_px, 0.0, 200.0);
        open(c, "min_edge_gradient", self.min_edge_gradient, 255.0);
        open(c, "max_residual_px", self.max_residual_px, 10.0);
        c.within(&k("step_reach_px"), self.step_reach_px, 2.0, 40.0);
        c.within(&k("min_step_ratio"), self.min_step_ratio, 0.0, 2.0);
        c.within_u64(&k("min_inliers"), u64::from(self.min_inliers), 3, 10_000);
        open(c, "min_inlier_fraction", self.min_inlier_fraction, 1.0);
        open(c, "max_rms_px", self.max_rms_px, 10.0);
        c.non_negative(&k("prior_weight"), self.prior_weight);
        c.within_u64(
            &k("reacquire_every"),
            u64::from(self.reacquire_every),
            1,
            1000,
        );
    }
}
