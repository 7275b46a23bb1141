//! The parameters of the consensus vanishing point (`[vision.vanishing]`) and their validation.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// Parameters of the consensus vanishing point (config section `[vision.vanishing]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VanishingParams {
    /// Width the image is resampled to for segment detection, pixels, in [64, 2048]. Default 480:
    /// the trade between the segments' cost (which grows with the working area) and their
    /// precision; README, "The vanishing point on real photographs", compares widths.
    pub working_width_px: u32,
    /// Shortest segment, as a fraction of the working width, in (0, 1).
    pub min_segment_frac: f64,
    /// Segments kept (longest first), in [8, 2000].
    pub max_segments: u32,
    /// Segments within this of vertical in the image may be vertical edges, degrees, in (0, 60].
    pub vertical_segment_deg: f64,
    /// Segments within this of vertical in the image never vote for the forward point, degrees, in
    /// [0, 45].
    pub forward_exclusion_deg: f64,
    /// Longest near-vertical segments paired into vertical hypotheses, in [2, 200].
    pub vertical_hypotheses: u32,
    /// Largest angle between the vertical and the configured camera's up, degrees, in (0, 60].
    pub max_tilt_deg: f64,
    /// Candidate verticals (the best supported, distinct) each tried with its best horizontal pair,
    /// in [1, 10].
    pub frame_candidates: u32,
    /// Longest free segments paired into hypotheses for the forward point near the frame's forward
    /// direction, in [2, 200].
    pub point_hypotheses: u32,
    /// Largest angle between a segment and the line from its midpoint to a vanishing point, degrees,
    /// in (0, 10].
    pub inlier_angle_deg: f64,
    /// Segments whose midpoint is closer than this to a vanishing point do not vote for it, as a
    /// fraction of the image width, in [0, 0.5].
    pub min_vote_distance_frac: f64,
    /// Width of the kernel that smooths the horizontal-direction vote, degrees, in (0, 10].
    pub vote_kernel_deg: f64,
    /// Margin around the image inside which the forward vanishing point may lie, as a fraction of the
    /// width, in [0, 1].
    pub frame_margin_frac: f64,
    /// Largest deviation of the pitch that the vanishing point's row implies from the configured
    /// pitch, degrees, in (0, 45].
    pub max_pitch_deviation_deg: f64,
    /// Fewest distinct lines supporting the frame's three directions (segments on one line count
    /// once), in [2, 100].
    pub min_distinct_lines: u32,
    /// Fewest distinct lines through the forward point for it to be valid, in [3, 100]. Two lines
    /// always meet, anywhere: only a third tests the point, and their residuals (widened for their
    /// few degrees of freedom) then count in its σ. On the York development photos every valid
    /// point more than 30 px off, at any working width from 400 to 640 px, rested on two lines.
    /// A point on two lines that passes every other test is [`VanishingStatus::Unconfirmed`](super::VanishingStatus::Unconfirmed): the
    /// line stage may still take it as a seed, since it verifies the floor–wall lines through it
    /// itself (the corridor's width, the wall's step).
    pub min_forward_lines: u32,
    /// Smallest fraction of the frame's segment length that the three directions explain, in [0, 1].
    pub min_support_fraction: f64,
    /// Largest vote of a distinct second peak relative to the winner, in (0, 1].
    pub max_runner_up_ratio: f64,
    /// Angle beyond which two horizontal directions are distinct, degrees, in (0, 45).
    pub distinct_deg: f64,
    /// Standard deviation of a structure line's direction about its vanishing point (buildings are
    /// not exactly straight nor parallel), degrees, in (0, 5].
    pub line_angle_sigma_deg: f64,
    /// Largest standard deviation of the forward point (larger axis), pixels at 640 px width, in
    /// (0, 100]. A valid point should be within 20 px: 2.5 σ ≤ 20 px gives the default, 8.
    pub max_sigma_px: f64,
    /// Weight of the previous frame's direction in the vote, relative to the peak, in [0, 1].
    pub prior_weight: f64,
}

impl Default for VanishingParams {
    fn default() -> Self {
        VanishingParams {
            working_width_px: 480,
            min_segment_frac: 0.05,
            max_segments: 200,
            vertical_segment_deg: 25.0,
            forward_exclusion_deg: 10.0,
            vertical_hypotheses: 30,
            max_tilt_deg: 25.0,
            frame_candidates: 3,
            point_hypotheses: 30,
            inlier_angle_deg: 1.5,
            min_vote_distance_frac: 0.03,
            vote_kernel_deg: 0.75,
            frame_margin_frac: 0.05,
            max_pitch_deviation_deg: 25.0,
            min_distinct_lines: 2,
            min_forward_lines: 3,
            min_support_fraction: 0.3,
            max_runner_up_ratio: 0.6,
            distinct_deg: 5.0,
            line_angle_sigma_deg: 0.25,
            max_sigma_px: 8.0,
            prior_weight: 0.25,
        }
    }
}

impl VanishingParams {
    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within_u64(
            &k("working_width_px"),
            u64::from(self.working_width_px),
            64,
            2048,
        );
        c.check(
            self.min_segment_frac > 0.0 && self.min_segment_frac < 1.0,
            &k("min_segment_frac"),
            self.min_segment_frac,
            "must be within (0, 1)",
        );
        c.within_u64(&k("max_segments"), u64::from(self.max_segments), 8, 2000);
        let open = |c: &mut Checker, f: &str, v: f64, hi: f64| {
            c.check(
                v.is_finite() && v > 0.0 && v <= hi,
                &k(f),
                v,
                &format!("must be within (0, {hi}]"),
            );
        };
        open(c, "vertical_segment_deg", self.vertical_segment_deg, 60.0);
        c.within(
            &k("forward_exclusion_deg"),
            self.forward_exclusion_deg,
            0.0,
            45.0,
        );
        c.within_u64(
            &k("vertical_hypotheses"),
            u64::from(self.vertical_hypotheses),
            2,
            200,
        );
        open(c, "max_tilt_deg", self.max_tilt_deg, 60.0);
        c.within_u64(
            &k("point_hypotheses"),
            u64::from(self.point_hypotheses),
            2,
            200,
        );
        c.within_u64(
            &k("frame_candidates"),
            u64::from(self.frame_candidates),
            1,
            10,
        );
        open(c, "inlier_angle_deg", self.inlier_angle_deg, 10.0);
        c.within(
            &k("min_vote_distance_frac"),
            self.min_vote_distance_frac,
            0.0,
            0.5,
        );
        open(c, "vote_kernel_deg", self.vote_kernel_deg, 10.0);
        c.within(&k("frame_margin_frac"), self.frame_margin_frac, 0.0, 1.0);
        open(
            c,
            "max_pitch_deviation_deg",
            self.max_pitch_deviation_deg,
            45.0,
        );
        c.within_u64(
            &k("min_distinct_lines"),
            u64::from(self.min_distinct_lines),
            2,
            100,
        );
        c.within_u64(
            &k("min_forward_lines"),
            u64::from(self.min_forward_lines),
            3,
            100,
        );
        c.within(
            &k("min_support_fraction"),
            self.min_support_fraction,
            0.0,
            1.0,
        );
        open(c, "max_runner_up_ratio", self.max_runner_up_ratio, 1.0);
        c.check(
            self.distinct_deg > 0.0 && self.distinct_deg < 45.0,
            &k("distinct_deg"),
            self.distinct_deg,
            "must be within (0, 45)",
        );
        open(c, "line_angle_sigma_deg", self.line_angle_sigma_deg, 5.0);
        open(c, "max_sigma_px", self.max_sigma_px, 100.0);
        c.within(&k("prior_weight"), self.prior_weight, 0.0, 1.0);
    }
}
