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
//!    segment's own direction error, from its line fit).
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

mod frame;
mod params;
mod point;

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::vision::camera::CameraModel;
use crate::vision::resample::AreaResampler;
use crate::vision::segments::{SegmentDetector, SegmentParams};
use crate::vision::{GrayImage, VisionError};

use frame::{frame_axes, horizon_angle};
pub use params::VanishingParams;
use point::angle_to;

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
    /// The segment's direction error, radians (its own line fit's).
    angle_sigma: f64,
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
    /// The segments with their lengths and direction errors, longest first.
    sized: Vec<(f64, Segment, f64)>,
    voters: Vec<Voter>,
    forward_inliers: Vec<Segment>,
    vote: [f64; BINS],
    smooth: [f64; BINS],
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
            sized: Vec::with_capacity(2000),
            voters: Vec::with_capacity(params.max_segments as usize),
            forward_inliers: Vec::new(),
            vote: [0.0; BINS],
            smooth: [0.0; BINS],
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
}

#[cfg(test)]
mod tests {
    use super::frame::{circular_bins, smooth_circular};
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
            angle_sigma: 0.0,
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
        let mut vote = [0.0; BINS];
        vote[0] = 1.0;
        let mut out = [0.0; BINS];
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
