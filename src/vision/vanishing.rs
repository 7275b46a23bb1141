//! The corridor's vanishing point by consensus of every line segment in the frame, through the
//! frame's Manhattan directions (vertical, and the two horizontal ones at right angles).
//!
//! Per frame, [`VanishingPointFinder::find`]:
//! 1. **Segments.** The image is resampled to a fixed working width (`working_width_px`, area
//!    averaging), so that what counts as a segment does not depend on the resolution, and
//!    [`SegmentDetector`] finds the segments (Sobel gradient maxima grown into straight chains by gradient
//!    orientation), kept in full-image pixels, longest first. Each segment with the camera's
//!    intrinsics defines its interpretation plane (through the optical centre), of unit normal n: a
//!    vanishing direction d of that segment's line satisfies n·d = 0.
//! 2. **Verticals.** Pairs of the longest near-vertical segments give candidate vertical directions
//!    (n₁ × n₂) within `max_tilt_deg` of the configured camera's up; the `frame_candidates` best
//!    supported are refined by least squares (the smallest eigenvector of Σ w n nᵀ over their
//!    inliers). With too few vertical segments the configured up starts the search.
//! 3. **The Manhattan frame.** Every direction at right angles to a vertical is d(φ) = cos φ e₁ +
//!    sin φ e₂. Each non-vertical segment meets that circle at one φ (n·d(φ) = 0), and votes for it
//!    modulo 90° (a corridor's forward and lateral directions are at right angles), weighted by its
//!    length and by how well its plane cuts the circle. The strongest peak gives both horizontal
//!    directions at once; of the candidate frames, the one whose three directions explain the most
//!    segment length wins, and Gauss–Newton on the rotation refines it on all its segments.
//! 4. **The forward point.** The horizontal direction nearer the optical axis (larger |d_z|) is the
//!    forward one. Its point is fitted to its own segments only (weighted least squares on their
//!    image angles; segments that fit the lateral point or the vertical as well do not count), since
//!    real buildings and calibrations are not exactly orthogonal. Its covariance counts each distinct
//!    line once and is never below the a-priori line model (`line_angle_sigma_deg` plus the
//!    segment's own localisation error).
//! 5. **Precision before recall.** The answer is refused, with a reason, when the forward point is
//!    not in view, the consensus is weak (too few distinct lines in the frame or through the point,
//!    lines on fewer than two of the three directions, too little of the segment length explained),
//!    ambiguous (a distinct horizontal pair among the unexplained segments at least
//!    `max_runner_up_ratio` as strong) or badly conditioned (standard deviation above
//!    `max_sigma_px`).
//!
//! Why this design: the camera's intrinsics are known, so the Manhattan constraint (three orthogonal
//! directions) is free information for *deciding* which segments go where, and it turns the search
//! into one dimension once the vertical is known. Vertical structure is abundant in buildings, and
//! the robot's camera has a known pitch and no roll, so verticals are found first and cheaply. A
//! one-dimensional vote is deterministic (no random sampling: replay stays byte-identical), costs
//! O(N) per frame, and its runner-up measures the ambiguity directly (two buildings at different
//! angles, a room that is not a corridor). The previous frame's direction is a prior that only adds
//! to the vote, so a wrong lock cannot persist.

use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector2, Vector3};
use opencv::core::Mat;
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::vision::camera::CameraModel;
use crate::vision::resample::AreaResampler;
use crate::vision::segments::{SegmentDetector, SegmentParams};
use crate::vision::{GrayImage, VisionError};

/// Parameters of the consensus vanishing point (config section `[vision.vanishing]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VanishingParams {
    /// Width the image is resampled to for segment detection, pixels, in [64, 2048]. Default 480: on
    /// the York development photos 640 gives the same result (20 of the 25 in-frame points within
    /// 10 px, none wrong) for 1.8× the segment cost, 320 loses six of the 20.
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
    /// A point on two lines that passes every other test is [`VanishingStatus::Unconfirmed`]: the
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

/// Why a frame gave no vanishing point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VanishingStatus {
    /// Found, unambiguous and well conditioned.
    Valid,
    /// Too few segments in the frame to vote.
    FewSegments,
    /// The forward horizontal direction does not project inside the image (or far off the pitch).
    NotInView,
    /// Too few distinct lines, or too little of the frame's support, for the forward point.
    WeakConsensus,
    /// Passes every test but rests on fewer than `min_forward_lines` lines (two): nothing checks
    /// where they meet. Not valid on its own; a seed for lines that are verified otherwise.
    Unconfirmed,
    /// A distinct pair of horizontal directions is nearly as strong.
    Ambiguous,
    /// The inliers do not pin the point down (nearly parallel segments).
    IllConditioned,
    /// OpenCV failed on this frame (logged).
    Failed,
}

impl VanishingStatus {
    /// The name used in logs and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            VanishingStatus::Valid => "valid",
            VanishingStatus::FewSegments => "few_segments",
            VanishingStatus::NotInView => "not_in_view",
            VanishingStatus::WeakConsensus => "weak_consensus",
            VanishingStatus::Unconfirmed => "unconfirmed",
            VanishingStatus::Ambiguous => "ambiguous",
            VanishingStatus::IllConditioned => "ill_conditioned",
            VanishingStatus::Failed => "failed",
        }
    }
}

/// A line segment in full-image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// First end (u right, v down), pixels.
    pub a: Vector2<f64>,
    /// Second end, pixels.
    pub b: Vector2<f64>,
}

impl Segment {
    /// Length, pixels.
    pub fn length(&self) -> f64 {
        (self.b - self.a).norm()
    }

    /// Midpoint, pixels.
    pub fn midpoint(&self) -> Vector2<f64> {
        0.5 * (self.a + self.b)
    }

    /// The line through it as (a, b, c) with a² + b² = 1: a u + b v + c = 0 (`None` when degenerate).
    pub fn line(&self) -> Option<Vector3<f64>> {
        let d = self.b - self.a;
        let n = d.norm();
        (n > 1e-9).then(|| {
            let (a, b) = (-d.y / n, d.x / n);
            Vector3::new(a, b, -(a * self.a.x + b * self.a.y))
        })
    }
}

/// The forward vanishing point found, with the evidence for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VanishingPoint {
    /// The point (u right, v down), pixels from the top-left corner.
    pub pixel: Vector2<f64>,
    /// Its covariance, pixels².
    pub covariance: Matrix2<f64>,
    /// The frame's vertical direction (camera frame: x right, y down, z forward; pointing up).
    pub vertical: Vector3<f64>,
    /// The lateral horizontal direction, at right angles to the forward one and the vertical.
    pub lateral: Vector3<f64>,
    /// Whether a vertical was measured (false: the configured camera's up started the search).
    pub vertical_measured: bool,
    /// Inlier segments of the forward point.
    pub inliers: u32,
    /// Distinct lines through the forward point (segments on one line count once).
    pub forward_lines: u32,
    /// Distinct lines supporting the frame's three directions.
    pub distinct_lines: u32,
    /// Fraction of the frame's segment length that the three directions explain.
    pub support_fraction: f64,
    /// Support of the strongest distinct horizontal pair among the unexplained segments, relative
    /// to the winner's horizontal support (0: none).
    pub runner_up_ratio: f64,
    /// RMS image angle between the inliers and the lines to their directions' points, radians.
    pub rms_angle_rad: f64,
}

impl VanishingPoint {
    /// Standard deviation along the worse-determined axis, pixels.
    pub fn sigma_px(&self) -> f64 {
        let c = &self.covariance;
        let tr = c[(0, 0)] + c[(1, 1)];
        let det = c[(0, 0)] * c[(1, 1)] - c[(0, 1)] * c[(1, 0)];
        let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
        (0.5 * tr + disc).max(0.0).sqrt()
    }
}

/// What a frame gave: the point when valid, and in any case the status and the best candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct VanishingResult {
    /// Outcome.
    pub status: VanishingStatus,
    /// The point; `Some` exactly when `status` is `Valid`.
    pub point: Option<VanishingPoint>,
    /// The best candidate even when refused (for diagnostics; never to be used as a measurement).
    pub candidate: Option<VanishingPoint>,
    /// The strongest rival of the candidate, pixels (for diagnostics).
    pub rival: Option<Vector2<f64>>,
}

#[derive(Debug, Clone, Copy)]
struct Voter {
    seg: Segment,
    /// Image line, a² + b² = 1.
    line: Vector3<f64>,
    /// Unit normal of the interpretation plane (camera frame).
    normal: Vector3<f64>,
    mid: Vector2<f64>,
    len: f64,
    near_vertical: bool,
}

/// Bins of the horizontal-direction vote over 90°.
const BINS: usize = 360;

/// The consensus vanishing-point finder; keeps its buffers between frames.
pub struct VanishingPointFinder {
    params: VanishingParams,
    camera: CameraModel,
    resampler: AreaResampler,
    raw: Vec<[f32; 4]>,
    detector: SegmentDetector,
    segments: Vec<Segment>,
    voters: Vec<Voter>,
    forward_inliers: Vec<Segment>,
    vote: Vec<f64>,
    smooth: Vec<f64>,
    prior: Option<Vector3<f64>>,
}

impl std::fmt::Debug for VanishingPointFinder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VanishingPointFinder")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl VanishingPointFinder {
    /// A finder for frames of `camera`; fails on parameters out of range.
    pub fn new(
        params: &VanishingParams,
        camera: &CameraModel,
    ) -> Result<VanishingPointFinder, VisionError> {
        let mut c = Checker::default();
        params.check("vanishing", &mut c);
        if let Some(v) = c.violations.first() {
            return Err(VisionError::Invalid(format!(
                "{} = {}: {}",
                v.key, v.value, v.rule
            )));
        }
        Ok(VanishingPointFinder {
            params: params.clone(),
            camera: camera.clone(),
            resampler: AreaResampler::default(),
            raw: Vec::with_capacity(2000),
            detector: SegmentDetector::new(SegmentParams::default()),
            segments: Vec::with_capacity(2000),
            voters: Vec::with_capacity(params.max_segments as usize),
            forward_inliers: Vec::new(),
            vote: vec![0.0; BINS],
            smooth: vec![0.0; BINS],
            prior: None,
        })
    }

    /// Forgets the previous frame's direction.
    pub fn reset(&mut self) {
        self.prior = None;
    }

    /// The segments of the last frame, longest first (full-image pixels).
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// The segments the last frame's forward point was fitted to (its candidate's, valid or not).
    pub fn forward_inliers(&self) -> &[Segment] {
        &self.forward_inliers
    }

    /// The last frame's voting segments that support the image point `v` (for drawing).
    pub fn inliers(&self, v: &Vector2<f64>) -> Vec<Segment> {
        let h = Vector3::new(v.x, v.y, 1.0);
        let (limit, min_dist) = self.limits();
        self.voters
            .iter()
            .filter(|vt| angle_to(vt, &h, min_dist).is_some_and(|a| a < limit))
            .map(|vt| vt.seg)
            .collect()
    }

    fn limits(&self) -> (f64, f64) {
        (
            self.params.inlier_angle_deg.to_radians(),
            self.params.min_vote_distance_frac * self.camera.image_size().0 as f64,
        )
    }

    /// The configured camera's up direction in the camera frame: (0, −cos γ, sin γ).
    fn configured_up(&self) -> Vector3<f64> {
        let (sg, cg) = self.camera.tilt_sin_cos();
        Vector3::new(0.0, -cg, sg)
    }

    /// Homogeneous image point of direction `d` (camera frame).
    fn project(&self, d: &Vector3<f64>) -> Vector3<f64> {
        let pp = self.camera.principal_point();
        let (fx, fy) = (self.camera.focal_px(), self.camera.focal_y_px());
        Vector3::new(fx * d.x + pp.x * d.z, fy * d.y + pp.y * d.z, d.z)
    }

    /// The unit ray of pixel `p`.
    fn ray(&self, p: &Vector2<f64>) -> Vector3<f64> {
        let pp = self.camera.principal_point();
        Vector3::new(
            (p.x - pp.x) / self.camera.focal_px(),
            (p.y - pp.y) / self.camera.focal_y_px(),
            1.0,
        )
        .normalize()
    }

    /// Finds the forward vanishing point of `img` (which must be the camera's size). The previous
    /// valid frame's direction is a prior in the vote.
    pub fn find(&mut self, img: &GrayImage) -> VanishingResult {
        let r = self.find_inner(img);
        self.prior = r.point.map(|p| {
            let pp = self.camera.principal_point();
            Vector3::new(
                (p.pixel.x - pp.x) / self.camera.focal_px(),
                (p.pixel.y - pp.y) / self.camera.focal_y_px(),
                1.0,
            )
            .normalize()
        });
        r
    }

    fn find_inner(&mut self, img: &GrayImage) -> VanishingResult {
        let refused = |status| VanishingResult {
            status,
            point: None,
            candidate: None,
            rival: None,
        };
        self.forward_inliers.clear();
        if let Err(e) = self.detect_segments(img) {
            tracing::warn!("vanishing point: {e}");
            return refused(VanishingStatus::Failed);
        }
        let p = self.params.clone();
        if self.voters.len() < p.min_distinct_lines as usize {
            return refused(VanishingStatus::FewSegments);
        }
        let (limit, min_dist) = self.limits();
        // Segments within `forward_exclusion_deg` of the image's vertical never support a horizontal
        // direction: a post or a door frame passes near any point of the horizon, and would pin the
        // forward point's column by coincidence.
        let sin_excl = p.forward_exclusion_deg.to_radians().sin();
        let excluded: Vec<bool> = self
            .voters
            .iter()
            .map(|vt| {
                let d = vt.seg.b - vt.seg.a;
                d.x.abs() <= sin_excl * d.norm()
            })
            .collect();
        // Hypotheses: each candidate vertical, with the strongest horizontal pair on its horizon.
        let verticals = self.vertical_candidates(limit, min_dist);
        let vertical_measured = !verticals.is_empty();
        // The configured camera's up is always a candidate too: a few short texture streaks can
        // outvote it among the verticals, but not in the frame's total support.
        let mut ups = verticals;
        ups.push(self.configured_up());
        let none = vec![false; self.voters.len()];
        let mut best: Option<(f64, Matrix3<f64>)> = None;
        for up in &ups {
            let vp_up = self.project(up);
            let skip: Vec<bool> = self
                .voters
                .iter()
                .zip(&excluded)
                .map(|(vt, &ex)| ex || angle_to(vt, &vp_up, min_dist).is_some_and(|a| a < limit))
                .collect();
            let Some((phi, _)) = self.horizontal_peak(up, &skip, None) else {
                continue;
            };
            let axes = frame_axes(up, phi);
            let (score, _) = self.frame_support(&axes, &excluded, &none, limit, min_dist);
            if best.is_none_or(|(b, _)| score > b) {
                best = Some((score, axes));
            }
        }
        let Some((_, axes0)) = best else {
            return refused(VanishingStatus::FewSegments);
        };
        let Some(fit) = self.refine_frame(axes0, &excluded, limit, min_dist) else {
            return refused(VanishingStatus::IllConditioned);
        };
        let axes = fit.axes;
        // The forward direction: the horizontal axis nearer the optical axis, pointing ahead.
        let (kf, kl) = if axes[(2, 1)].abs() >= axes[(2, 2)].abs() {
            (1, 2)
        } else {
            (2, 1)
        };
        let mut forward: Vector3<f64> = axes.column(kf).into_owned();
        if forward.z < 0.0 {
            forward = -forward;
        }
        let lateral: Vector3<f64> = axes.column(kl).into_owned();
        if forward.z <= 1e-9 {
            return refused(VanishingStatus::NotInView);
        }
        let h = self.project(&forward);
        let v0 = Vector2::new(h.x / h.z, h.y / h.z);
        // The point itself from its own lines: the frame chose the direction and which segments
        // belong to the other two; real corridors are not exactly at right angles, nor is a
        // calibration exact, so orthogonality only seeds the fit.
        // Segments that fit the lateral direction or the vertical as well do not vote: near the
        // horizon a segment passes near both horizontal points and says nothing about either.
        let near = [kl, 0].map(|k| self.project(&axes.column(k).into_owned()));
        let others: Vec<bool> = self
            .voters
            .iter()
            .zip(&excluded)
            .map(|(vt, &ex)| {
                ex || near
                    .iter()
                    .any(|h| angle_to(vt, h, min_dist).is_some_and(|a| a < limit))
            })
            .collect();
        let total: f64 = self.voters.iter().map(|v| v.len).sum();
        // The frame gives the direction to a few degrees (a vertical from short texture streaks tilts
        // the horizon); the point is where the segments near that direction actually meet: the
        // intersection of two of the longest free segments, within `distinct_deg` of it, that the
        // most segment length supports.
        let v0 = self.best_intersection(&forward, v0, &others, limit, min_dist);
        let own = self.refine(v0, limit, min_dist, &others, total);
        self.forward_inliers.clear();
        if let Some(o) = &own {
            let h = Vector3::new(o.pixel.x, o.pixel.y, 1.0);
            for (vt, &sk) in self.voters.iter().zip(&others) {
                if !sk && angle_to(vt, &h, min_dist).is_some_and(|a| a < limit) {
                    self.forward_inliers.push(vt.seg);
                }
            }
        }
        // A rival: the strongest horizontal pair among the segments the frame does not explain,
        // distinct from the winner, scored on those segments only.
        let up: Vector3<f64> = axes.column(0).into_owned();
        let explained: Vec<bool> = fit.assigned.iter().map(Option::is_some).collect();
        let skip: Vec<bool> = explained
            .iter()
            .zip(&excluded)
            .map(|(a, b)| *a || *b)
            .collect();
        let phi_win = horizon_angle(&up, &axes.column(1).into_owned());
        let mut rival_score = 0.0;
        let mut rival = None;
        if let Some((phi_r, _)) = self.horizontal_peak(&up, &skip, Some(phi_win)) {
            let r_axes = frame_axes(&up, phi_r);
            let (_, per_axis) = self.frame_support(&r_axes, &excluded, &explained, limit, min_dist);
            rival_score = per_axis[1] + per_axis[2];
            let (kr, _) = if r_axes[(2, 1)].abs() >= r_axes[(2, 2)].abs() {
                (1, 2)
            } else {
                (2, 1)
            };
            let hr = self.project(&r_axes.column(kr).into_owned());
            if hr.z.abs() > 1e-9 {
                rival = Some(Vector2::new(hr.x / hr.z, hr.y / hr.z));
            }
        }
        let horizontal = fit.support[1] + fit.support[2];
        let distinct = fit.distinct.iter().sum::<u32>();
        let Some(own) = own else {
            return VanishingResult {
                status: VanishingStatus::WeakConsensus,
                point: None,
                candidate: None,
                rival,
            };
        };
        let vp = VanishingPoint {
            vertical: up,
            lateral,
            vertical_measured,
            distinct_lines: distinct,
            support_fraction: if total > 0.0 {
                fit.support.iter().sum::<f64>() / total
            } else {
                0.0
            },
            runner_up_ratio: if horizontal > 0.0 {
                rival_score / horizontal
            } else {
                1.0
            },
            ..own
        };
        let status = if !self.in_view(&vp.pixel) {
            VanishingStatus::NotInView
        } else if distinct < p.min_distinct_lines
            || vp.forward_lines < 2
            || vp.support_fraction < p.min_support_fraction
        {
            VanishingStatus::WeakConsensus
        } else if vp.runner_up_ratio > p.max_runner_up_ratio {
            VanishingStatus::Ambiguous
        } else if vp.sigma_px().is_nan()
            || vp.sigma_px() > p.max_sigma_px * self.camera.image_size().0 as f64 / 640.0
        {
            VanishingStatus::IllConditioned
        } else if vp.forward_lines < p.min_forward_lines {
            VanishingStatus::Unconfirmed
        } else {
            VanishingStatus::Valid
        };
        tracing::trace!(
            status = status.as_str(),
            u = vp.pixel.x,
            v = vp.pixel.y,
            sigma_px = vp.sigma_px(),
            forward_lines = vp.forward_lines,
            distinct_lines = vp.distinct_lines,
            support = vp.support_fraction,
            runner_up = vp.runner_up_ratio,
            "vanishing point"
        );
        VanishingResult {
            status,
            point: (status == VanishingStatus::Valid).then_some(vp),
            candidate: Some(vp),
            rival,
        }
    }

    /// The strongest peak of the horizontal-direction vote around `up` (angle φ of the horizon
    /// circle, modulo 90°, and its smoothed vote) over the voters not in `skip`; with `avoid`, only
    /// peaks more than `distinct_deg` from that angle count. The previous frame's direction adds to
    /// the vote.
    fn horizontal_peak(
        &mut self,
        up: &Vector3<f64>,
        skip: &[bool],
        avoid: Option<f64>,
    ) -> Option<(f64, f64)> {
        let (e1, e2) = horizon_basis(up);
        let quarter = std::f64::consts::FRAC_PI_2;
        self.vote.iter_mut().for_each(|v| *v = 0.0);
        for (vt, &sk) in self.voters.iter().zip(skip) {
            if sk {
                continue;
            }
            let (c, s) = (vt.normal.dot(&e1), vt.normal.dot(&e2));
            let cut = c.hypot(s);
            if cut < 1e-6 {
                continue;
            }
            let phi = (-c).atan2(s).rem_euclid(quarter);
            let bin = ((phi / quarter * BINS as f64) as usize).min(BINS - 1);
            self.vote[bin] += vt.len * cut;
        }
        let p = &self.params;
        smooth_circular(
            &self.vote,
            &mut self.smooth,
            p.vote_kernel_deg / 90.0 * BINS as f64,
        );
        if let (Some(pr), None) = (self.prior, avoid) {
            let peak = self.smooth.iter().copied().fold(0.0, f64::max);
            let phi = horizon_angle(up, &pr);
            let width = (2.0 * p.vote_kernel_deg / 90.0 * BINS as f64).max(1.0);
            for (i, v) in self.smooth.iter_mut().enumerate() {
                let d = circular_bins(i as f64 + 0.5, phi / quarter * BINS as f64);
                *v += p.prior_weight * peak * (-0.5 * (d / width).powi(2)).exp();
            }
        }
        let away = p.distinct_deg / 90.0 * BINS as f64;
        let (best_bin, best) = self
            .smooth
            .iter()
            .copied()
            .enumerate()
            .filter(|(i, _)| {
                avoid.is_none_or(|a| {
                    circular_bins(*i as f64 + 0.5, a / quarter * BINS as f64) > away
                })
            })
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        if best <= 0.0 {
            return None;
        }
        // Sub-bin peak by a parabola through the neighbours.
        let at = |i: isize| self.smooth[i.rem_euclid(BINS as isize) as usize];
        let (l, c0, r) = (at(best_bin as isize - 1), best, at(best_bin as isize + 1));
        let den = l - 2.0 * c0 + r;
        let frac = if den.abs() > 1e-12 {
            (0.5 * (l - r) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some(((best_bin as f64 + 0.5 + frac) / BINS as f64 * quarter, best))
    }

    /// Of `seed` and the intersections of pairs of the longest `frame_hypotheses` voters not in
    /// `skip` whose direction is within `distinct_deg` of `forward`, the one with the most inlier
    /// length.
    fn best_intersection(
        &self,
        forward: &Vector3<f64>,
        seed: Vector2<f64>,
        skip: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> Vector2<f64> {
        let cos_near = self.params.distinct_deg.to_radians().cos();
        let score = |v: &Vector2<f64>| {
            let h = Vector3::new(v.x, v.y, 1.0);
            self.voters
                .iter()
                .zip(skip)
                .filter(|(_, sk)| !**sk)
                .filter_map(|(vt, _)| {
                    let a = angle_to(vt, &h, min_dist)?;
                    (a < limit).then(|| vt.len * (1.0 - (a / limit).powi(2)))
                })
                .sum::<f64>()
        };
        let free: Vec<&Voter> = self
            .voters
            .iter()
            .zip(skip)
            .filter(|(_, sk)| !**sk)
            .map(|(vt, _)| vt)
            .take(self.params.point_hypotheses as usize)
            .collect();
        let mut best = (score(&seed), seed);
        let sin_parallel = 2f64.to_radians().sin();
        for (i, a) in free.iter().enumerate() {
            for b in &free[i + 1..] {
                let c = a.line.cross(&b.line);
                if c.z.abs() < sin_parallel {
                    continue;
                }
                let v = Vector2::new(c.x / c.z, c.y / c.z);
                if self.ray(&v).dot(forward).abs() < cos_near {
                    continue;
                }
                let sc = score(&v);
                if sc > best.0 {
                    best = (sc, v);
                }
            }
        }
        best.1
    }

    /// Each voter's axis of `axes` (0 vertical, 1 and 2 horizontal), the one it is nearest within
    /// the inlier angle, with that angle; `excluded` voters may only support the vertical.
    fn assign(
        &self,
        axes: &Matrix3<f64>,
        excluded: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> Vec<Option<(usize, f64)>> {
        let hs = [0, 1, 2].map(|k| self.project(&axes.column(k).into_owned()));
        self.voters
            .iter()
            .zip(excluded)
            .map(|(vt, &ex)| {
                let mut best: Option<(usize, f64)> = None;
                for (k, h) in hs.iter().enumerate() {
                    if k > 0 && ex {
                        continue;
                    }
                    if let Some(a) = angle_to(vt, h, min_dist)
                        && a < limit
                        && best.is_none_or(|(_, b)| a < b)
                    {
                        best = Some((k, a));
                    }
                }
                best
            })
            .collect()
    }

    /// The frame's support: Σ length × (1 − (angle/limit)²) over the voters not in `skip`, in total
    /// and per axis.
    fn frame_support(
        &self,
        axes: &Matrix3<f64>,
        excluded: &[bool],
        skip: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> (f64, [f64; 3]) {
        let mut per = [0.0; 3];
        for ((vt, a), &sk) in self
            .voters
            .iter()
            .zip(self.assign(axes, excluded, limit, min_dist))
            .zip(skip)
        {
            if let (Some((k, ang)), false) = (a, sk) {
                per[k] += vt.len * (1.0 - (ang / limit).powi(2));
            }
        }
        (per.iter().sum(), per)
    }

    /// Gauss–Newton on the rotation: the orthonormal axes minimising Σ w r² over every voter
    /// assigned to an axis, r = n·d_k / |m̂ × d_k| (≈ the image angle between the segment and the
    /// line from its midpoint to the axis' point), w = length² (a segment's angular precision grows
    /// with its length) with a bisquare taper. The frame decides which segments belong to which
    /// direction; the forward point is then fitted to its own segments ([`Self::refine`]).
    fn refine_frame(
        &self,
        mut axes: Matrix3<f64>,
        excluded: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> Option<FrameFit> {
        let mut fit = None;
        for _ in 0..8 {
            let assigned = self.assign(&axes, excluded, limit, min_dist);
            let mut hess = Matrix3::zeros();
            let mut grad = Vector3::zeros();
            let mut n = 0u32;
            let mut support = [0.0; 3];
            for (vt, a) in self.voters.iter().zip(&assigned) {
                let Some((k, ang)) = *a else { continue };
                let d: Vector3<f64> = axes.column(k).into_owned();
                let m = self.ray(&vt.mid);
                let s = m.cross(&d).norm().max(1e-6);
                let r = vt.normal.dot(&d) / s;
                let mut e = Vector3::zeros();
                e[k] = 1.0;
                let jac = e.cross(&(axes.transpose() * vt.normal)) / s;
                let taper = (1.0 - (ang / limit).powi(2)).powi(2);
                let w = vt.len * vt.len * taper;
                hess += w * jac * jac.transpose();
                grad += w * jac * r;
                n += 1;
                support[k] += vt.len * (1.0 - (ang / limit).powi(2));
            }
            if n < 2 {
                return fit;
            }
            // Damping: a rotation the segments do not observe (a corridor whose lines all run to
            // one point says nothing of the roll about it) stays where the vote put it.
            let damping = 1e-6 * (hess.trace() / 3.0).max(1e-12);
            let inv = (hess + Matrix3::identity() * damping).try_inverse()?;
            let delta = -(inv * grad);
            if !delta.iter().all(|x| x.is_finite()) {
                return fit;
            }
            let distinct = [0, 1, 2].map(|k| self.axis_lines(&axes, k, &assigned, limit));
            fit = Some(FrameFit {
                axes,
                assigned,
                distinct,
                support,
            });
            let step = nalgebra::Rotation3::new(delta);
            axes *= step.matrix();
            if delta.norm() < 1e-8 {
                break;
            }
        }
        fit
    }

    /// Distinct lines among the voters assigned to axis `k`: their interpretation planes all contain
    /// the axis, and segments of one line share a plane, so planes are grouped by their angle about
    /// the axis (within `limit`).
    fn axis_lines(
        &self,
        axes: &Matrix3<f64>,
        k: usize,
        assigned: &[Option<(usize, f64)>],
        limit: f64,
    ) -> u32 {
        let d: Vector3<f64> = axes.column(k).into_owned();
        let b1: Vector3<f64> = axes.column((k + 1) % 3).into_owned();
        let b2 = d.cross(&b1);
        let mut angles: Vec<f64> = self
            .voters
            .iter()
            .zip(assigned)
            .filter(|(_, a)| a.is_some_and(|(kk, _)| kk == k))
            .map(|(vt, _)| {
                vt.normal
                    .dot(&b2)
                    .atan2(vt.normal.dot(&b1))
                    .rem_euclid(std::f64::consts::PI)
            })
            .collect();
        angles.sort_by(f64::total_cmp);
        let mut groups = 0u32;
        let mut last = f64::NEG_INFINITY;
        let first = angles.first().copied();
        for a in &angles {
            if a - last > limit {
                groups += 1;
            }
            last = *a;
        }
        // The circle of plane angles wraps at π.
        if let (Some(f), true) = (first, groups > 1)
            && f + std::f64::consts::PI - last <= limit
        {
            groups -= 1;
        }
        groups
    }

    /// Inside the image (with the margin) and within the pitch limit of the configured horizon.
    fn in_view(&self, v: &Vector2<f64>) -> bool {
        let (w, h) = self.camera.image_size();
        let m = self.params.frame_margin_frac * w as f64;
        if !(v.x.is_finite() && v.y.is_finite()) {
            return false;
        }
        if v.x < -m || v.x > w as f64 + m || v.y < -m || v.y > h as f64 + m {
            return false;
        }
        let (sg, cg) = self.camera.tilt_sin_cos();
        (self.camera.pitch_of_row(v.y) - sg.atan2(cg)).abs()
            <= self.params.max_pitch_deviation_deg.to_radians()
    }

    /// Candidate vertical directions from pairs of the longest near-vertical segments, within
    /// `max_tilt_deg` of the configured up, each refined by least squares on its inliers: the
    /// `frame_candidates` best supported, at least `distinct_deg` apart (empty: too few agree).
    fn vertical_candidates(&self, limit: f64, min_dist: f64) -> Vec<Vector3<f64>> {
        let up0 = self.configured_up();
        let cos_tilt = self.params.max_tilt_deg.to_radians().cos();
        let cos_distinct = self.params.distinct_deg.to_radians().cos();
        let cands: Vec<&Voter> = self
            .voters
            .iter()
            .filter(|v| v.near_vertical)
            .take(self.params.vertical_hypotheses as usize)
            .collect();
        let mut scored: Vec<(f64, Vector3<f64>)> = Vec::new();
        for i in 0..cands.len() {
            for j in (i + 1)..cands.len() {
                let d = cands[i].normal.cross(&cands[j].normal);
                let n = d.norm();
                if n < 1e-6 {
                    continue;
                }
                let mut d = d / n;
                if d.dot(&up0) < 0.0 {
                    d = -d;
                }
                if d.dot(&up0) < cos_tilt {
                    continue;
                }
                let s = inlier_length(&self.voters, &self.project(&d), limit, min_dist, true);
                scored.push((s, d));
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut out: Vec<Vector3<f64>> = Vec::new();
        for (_, d0) in scored {
            if out.len() >= self.params.frame_candidates as usize {
                break;
            }
            if out.iter().any(|o| o.dot(&d0) >= cos_distinct) {
                continue;
            }
            if let Some(d) = self.refine_vertical(d0, limit, min_dist)
                && !out.iter().any(|o| o.dot(&d) >= cos_distinct)
            {
                out.push(d);
            }
        }
        out
    }

    /// Least squares on the near-vertical inliers of `d`: the unit d minimising Σ w (n·d)².
    fn refine_vertical(
        &self,
        mut d: Vector3<f64>,
        limit: f64,
        min_dist: f64,
    ) -> Option<Vector3<f64>> {
        let up0 = self.configured_up();
        let cos_tilt = self.params.max_tilt_deg.to_radians().cos();
        for _ in 0..3 {
            let h = self.project(&d);
            let mut m = Matrix3::zeros();
            let mut n_in = 0;
            for v in self.voters.iter().filter(|v| v.near_vertical) {
                if angle_to(v, &h, min_dist).is_some_and(|a| a < limit) {
                    m += v.len * v.normal * v.normal.transpose();
                    n_in += 1;
                }
            }
            if n_in < 2 {
                return None;
            }
            let eig = SymmetricEigen::new(m);
            let (k, _) =
                eig.eigenvalues
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::INFINITY),
                        |a, (i, &e)| if e < a.1 { (i, e) } else { a },
                    );
            let mut next: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
            if next.dot(&up0) < 0.0 {
                next = -next;
            }
            if next.dot(&up0) < cos_tilt {
                return None;
            }
            d = next;
        }
        Some(d)
    }

    /// Weighted least squares on the angular residuals of the inliers of the point (the voters not in
    /// `skip` within the inlier angle), from `v0`.
    ///
    /// Each segment's angle has the variance σ_m² + (σ_px / L)²: a line-direction error of the
    /// structure itself (`line_angle_sigma_deg`), and the localisation error of a segment of length L
    /// (σ_px, one working pixel). Segments of one line through the point share its error, so the
    /// covariance counts each distinct line once (its best segment), and is scaled by the residuals'
    /// variance factor when they are larger than that model, never below it.
    fn refine(
        &self,
        v0: Vector2<f64>,
        limit: f64,
        min_dist: f64,
        skip: &[bool],
        total: f64,
    ) -> Option<VanishingPoint> {
        let (w_img, _) = self.camera.image_size();
        let sigma_px =
            0.5 * w_img as f64 / f64::from(self.params.working_width_px).min(w_img as f64);
        let sigma_m = self.params.line_angle_sigma_deg.to_radians();
        let weight = |len: f64| 1.0 / (sigma_m * sigma_m + (sigma_px / len).powi(2));
        let mut v = v0;
        let mut result = None;
        // (direction from the point, weight, residual angle, gradient of the angle) per inlier.
        let mut inl: Vec<(f64, f64, f64, Vector2<f64>)> = Vec::new();
        for _ in 0..8 {
            // Normal equations of Σ w (l·ṽ / d)², linear in v with d fixed at this iteration.
            let h = Vector3::new(v.x, v.y, 1.0);
            let mut a = Matrix2::zeros();
            let mut b = Vector2::zeros();
            let mut support = 0.0;
            inl.clear();
            for (vt, &sk) in self.voters.iter().zip(skip) {
                if sk {
                    continue;
                }
                let Some(ang) = angle_to(vt, &h, min_dist) else {
                    continue;
                };
                if ang >= limit {
                    continue;
                }
                let d = (vt.mid - v).norm();
                let w = weight(vt.len);
                let g = Vector2::new(vt.line.x, vt.line.y) / d;
                a += w * g * g.transpose();
                b -= w * g * (vt.line.z / d);
                support += vt.len;
                let dir = (vt.mid.y - v.y).atan2(vt.mid.x - v.x);
                inl.push((dir, w, ang, g));
            }
            if inl.len() < 2 {
                return result;
            }
            let next = a.try_inverse()? * b;
            if !(next.x.is_finite() && next.y.is_finite()) {
                return result;
            }
            // Distinct lines: inliers grouped by their direction from the point; each group's best
            // segment stands for it.
            inl.sort_by(|x, y| x.0.total_cmp(&y.0));
            let mut hg = Matrix2::zeros();
            let (mut groups, mut chi2) = (0u32, 0.0);
            let mut best: Option<(f64, f64, Vector2<f64>)> = None;
            let mut start = f64::NEG_INFINITY;
            for &(dir, w, ang, g) in &inl {
                if dir - start > 2.0 * limit {
                    if let Some((bw, ba, bg)) = best.take() {
                        hg += bw * bg * bg.transpose();
                        chi2 += bw * ba * ba;
                    }
                    groups += 1;
                    start = dir;
                }
                if best.is_none_or(|(bw, _, _)| w > bw) {
                    best = Some((w, ang, g));
                }
            }
            if let Some((bw, ba, bg)) = best {
                hg += bw * bg * bg.transpose();
                chi2 += bw * ba * ba;
            }
            // The residuals' variance factor, estimated with (lines − 2) degrees of freedom: with few
            // lines it is itself uncertain, so it is scaled by (t₀.₉₇₅(dof) / z₀.₉₇₅)², which keeps a
            // 95 % bound a 95 % bound. Never below the a-priori model.
            let dof = (f64::from(groups) - 2.0).max(1.0);
            let factor = (chi2 / dof * t_inflation(dof)).max(1.0);
            let covariance = hg.try_inverse().map(|c| c * factor);
            let n = inl.len() as u32;
            let rms = (inl.iter().map(|x| x.2 * x.2).sum::<f64>() / f64::from(n)).sqrt();
            result = Some(VanishingPoint {
                pixel: next,
                covariance: covariance.unwrap_or(Matrix2::from_diagonal_element(f64::INFINITY)),
                vertical: Vector3::zeros(),
                lateral: Vector3::zeros(),
                vertical_measured: false,
                inliers: n,
                forward_lines: groups,
                distinct_lines: 0,
                support_fraction: if total > 0.0 { support / total } else { 0.0 },
                runner_up_ratio: 0.0,
                rms_angle_rad: rms,
            });
            let moved = (next - v).norm();
            v = next;
            if moved < 1e-3 {
                break;
            }
        }
        result
    }

    /// Segments at the working width; the voters are the longest `max_segments`, with their planes.
    fn detect_segments(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let (w, h) = (img.width(), img.height());
        let p = &self.params;
        let ww = (p.working_width_px as usize).min(w).max(16);
        let f = w as f64 / ww as f64;
        let wh = ((h as f64 / f).round() as usize).max(16);
        // Area averaging: every input pixel counts once, whatever the factor.
        let small = self.resampler.reduce(img.data(), w, h, ww, wh);
        let small = Mat::new_rows_cols_with_data(wh as i32, ww as i32, small)
            .map_err(VisionError::cv("vanishing point: working image"))?;
        // The detector drops regions too short to be kept here before fitting them.
        self.detector
            .set_min_length((p.min_segment_frac * ww as f64) as f32);
        self.detector.detect(&small, &mut self.raw)?;
        let min_len = p.min_segment_frac * w as f64;
        // Pixel centres: a working pixel i covers full pixels [i f, (i + 1) f).
        let to_full = |x: f32| (f64::from(x) + 0.5) * f - 0.5;
        self.segments.clear();
        for s in &self.raw {
            let seg = Segment {
                a: Vector2::new(to_full(s[0]), to_full(s[1])),
                b: Vector2::new(to_full(s[2]), to_full(s[3])),
            };
            if seg.length() >= min_len && self.segments.len() < self.segments.capacity() {
                self.segments.push(seg);
            }
        }
        self.segments
            .sort_by(|a, b| b.length().total_cmp(&a.length()));
        let sin_vertical = p.vertical_segment_deg.to_radians().sin();
        let max = p.max_segments as usize;
        self.voters.clear();
        for s in self.segments.iter().take(max) {
            let Some(line) = s.line() else { continue };
            let normal = self.ray(&s.a).cross(&self.ray(&s.b));
            let nn = normal.norm();
            if nn < 1e-12 {
                continue;
            }
            let d = s.b - s.a;
            self.voters.push(Voter {
                seg: *s,
                line,
                normal: normal / nn,
                mid: s.midpoint(),
                len: s.length(),
                near_vertical: d.x.abs() <= sin_vertical * d.norm(),
            });
        }
        Ok(())
    }
}

/// A refined Manhattan frame.
struct FrameFit {
    /// Columns: the vertical, then the two horizontal directions.
    axes: Matrix3<f64>,
    /// Each voter's axis and angle.
    assigned: Vec<Option<(usize, f64)>>,
    /// Distinct lines per axis.
    distinct: [u32; 3],
    /// Support per axis (Σ length × taper).
    support: [f64; 3],
}

/// (t₀.₉₇₅(dof) / z₀.₉₇₅)²: how much wider a 95 % interval is when the variance is estimated
/// from `dof` degrees of freedom (Student's t) than when it is known.
fn t_inflation(dof: f64) -> f64 {
    // t₀.₉₇₅ for 1–10 degrees of freedom; beyond, the Cornish–Fisher expansion z + (z³ + z)/(4 dof).
    const T: [f64; 10] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    ];
    let z = 1.959_964;
    let t = if dof < 10.5 {
        T[(dof.round().max(1.0) as usize - 1).min(9)]
    } else {
        z + (z * z * z + z) / (4.0 * dof)
    };
    (t / z).powi(2)
}

/// The horizon circle's basis for `up`: e₁ toward the camera's right, e₂ = up × e₁ (forward for a
/// level camera).
fn horizon_basis(up: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = Vector3::new(1.0, 0.0, 0.0);
    let e1 = (x - x.dot(up) * up).normalize();
    (e1, up.cross(&e1))
}

/// The angle φ (modulo 90°) of horizontal direction `d` on the horizon circle of `up`.
fn horizon_angle(up: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    let (e1, e2) = horizon_basis(up);
    d.dot(&e2)
        .atan2(d.dot(&e1))
        .rem_euclid(std::f64::consts::FRAC_PI_2)
}

/// The frame [up, d(φ), d(φ + 90°)] as matrix columns.
fn frame_axes(up: &Vector3<f64>, phi: f64) -> Matrix3<f64> {
    let (e1, e2) = horizon_basis(up);
    let a = phi.cos() * e1 + phi.sin() * e2;
    let b = up.cross(&a);
    Matrix3::from_columns(&[*up, a, b])
}

/// Σ length over the voters (near-vertical ones only with `vertical`) whose angle to `h` is within
/// `limit`, weighted 1 − (angle/limit)².
fn inlier_length(
    voters: &[Voter],
    h: &Vector3<f64>,
    limit: f64,
    min_dist: f64,
    vertical: bool,
) -> f64 {
    voters
        .iter()
        .filter(|v| !vertical || v.near_vertical)
        .filter_map(|v| {
            let a = angle_to(v, h, min_dist)?;
            (a < limit).then(|| v.len * (1.0 - (a / limit).powi(2)))
        })
        .sum()
}

/// Distance between two bin positions on the circle of [`BINS`] bins.
fn circular_bins(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(BINS as f64);
    d.min(BINS as f64 - d)
}

/// `out` = `vote` convolved with a circular Gaussian of `sigma` bins.
fn smooth_circular(vote: &[f64], out: &mut [f64], sigma: f64) {
    let sigma = sigma.max(0.5);
    let reach = (3.0 * sigma).ceil() as isize;
    let n = vote.len() as isize;
    // The kernel's taps once, not per bin.
    let mut taps = [0.0f64; 64];
    let reach = reach.min(31);
    for k in -reach..=reach {
        taps[(k + reach) as usize] = (-0.5 * (k as f64 / sigma).powi(2)).exp();
    }
    for (i, o) in out.iter_mut().enumerate() {
        let mut s = 0.0;
        for k in -reach..=reach {
            let j = (i as isize + k).rem_euclid(n) as usize;
            s += vote[j] * taps[(k + reach) as usize];
        }
        *o = s;
    }
}

/// The angle (radians, in [0, π/2]) between voter `vt` and the image line from its midpoint to the
/// homogeneous point `h` (at infinity when h.z = 0); `None` when a finite `h` is within `min_dist` of
/// the midpoint or on the segment itself.
fn angle_to(vt: &Voter, h: &Vector3<f64>, min_dist: f64) -> Option<f64> {
    if h.z.abs() > 1e-12 {
        let p = Vector2::new(h.x / h.z, h.y / h.z);
        let dist = (p - vt.mid).norm();
        if dist < min_dist.max(1e-9) || dist < 0.5 * vt.len {
            return None;
        }
    }
    // The line through the midpoint and h: m̃ × h; its normal against the segment's.
    let m = Vector3::new(vt.mid.x, vt.mid.y, 1.0);
    let l = m.cross(h);
    let n = (l.x * l.x + l.y * l.y).sqrt();
    if n < 1e-12 {
        return None;
    }
    let s = (vt.line.x * l.y - vt.line.y * l.x).abs() / n;
    // asin by its series below 0.2 (error under 1e-6 of the angle, 11.5°: every inlier test), the
    // library's beyond (this runs for every segment against every hypothesis).
    Some(if s < 0.2 {
        let s2 = s * s;
        s * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (15.0 / 336.0))))
    } else {
        s.min(1.0).asin()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn voter(a: (f64, f64), b: (f64, f64)) -> Voter {
        let seg = Segment {
            a: Vector2::new(a.0, a.1),
            b: Vector2::new(b.0, b.1),
        };
        Voter {
            seg,
            line: seg.line().unwrap(),
            normal: Vector3::new(0.0, 0.0, 1.0),
            mid: seg.midpoint(),
            len: seg.length(),
            near_vertical: false,
        }
    }

    #[test]
    fn angles_to_a_point_by_hand() {
        // A horizontal segment from (0, 0) to (10, 0): a point 100 px along its line is at angle 0, one
        // at (105, 100) from the midpoint (5, 0) is at 45°; a point at infinity along (1, 1) too.
        let v = voter((0.0, 0.0), (10.0, 0.0));
        let h = |x: f64, y: f64| Vector3::new(x, y, 1.0);
        assert!(angle_to(&v, &h(100.0, 0.0), 1.0).unwrap().abs() < 1e-12);
        let a = angle_to(&v, &h(105.0, 100.0), 1.0).unwrap();
        assert!((a - std::f64::consts::FRAC_PI_4).abs() < 1e-12, "{a}");
        let a = angle_to(&v, &Vector3::new(1.0, 1.0, 0.0), 1.0).unwrap();
        assert!((a - std::f64::consts::FRAC_PI_4).abs() < 1e-12, "{a}");
        // On the segment itself, or too close: no vote.
        assert_eq!(angle_to(&v, &h(6.0, 0.0), 1.0), None);
        assert_eq!(angle_to(&v, &h(5.0, 3.0), 10.0), None);
    }

    #[test]
    fn segment_lines_are_normalised() {
        let s = Segment {
            a: Vector2::new(1.0, 2.0),
            b: Vector2::new(4.0, 6.0),
        };
        let l = s.line().unwrap();
        assert!((l.x.hypot(l.y) - 1.0).abs() < 1e-12);
        for p in [s.a, s.b] {
            assert!((l.x * p.x + l.y * p.y + l.z).abs() < 1e-12);
        }
        assert_eq!(s.length(), 5.0);
    }

    #[test]
    fn circular_smoothing_wraps() {
        let mut vote = vec![0.0; BINS];
        vote[0] = 1.0;
        let mut out = vec![0.0; BINS];
        smooth_circular(&vote, &mut out, 2.0);
        assert!((out[1] - out[BINS - 1]).abs() < 1e-15);
        assert!(out[0] > out[1] && out[1] > out[2]);
        assert_eq!(circular_bins(1.0, BINS as f64 - 1.0), 2.0);
    }

    #[test]
    fn defaults_pass_their_own_check() {
        let mut c = Checker::default();
        VanishingParams::default().check("vision.vanishing", &mut c);
        assert!(c.violations.is_empty(), "{:?}", c.violations);
    }
}
