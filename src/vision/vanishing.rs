//! The corridor's vanishing point by consensus of every line segment in the frame, through the
//! frame's Manhattan directions (vertical, and the two horizontal ones at right angles).
//!
//! Per frame, [`VanishingPointFinder::find`]:
//! 1. **Segments.** The image is resampled to a fixed working width (`working_width_px`, area
//!    averaging), so that what counts as a segment does not depend on the resolution, and the Line
//!    Segment Detector (LSD, a-contrario: no gradient threshold to tune per exposure) finds the
//!    segments, kept in full-image pixels, longest first. Each segment with the camera's intrinsics
//!    defines its interpretation plane (through the optical centre), of unit normal n: a vanishing
//!    direction d of that segment's line satisfies n·d = 0.
//! 2. **Vertical.** Pairs of the longest near-vertical segments give candidate vertical directions
//!    (n₁ × n₂) within `max_tilt_deg` of the configured camera's up; the one with the most support is
//!    refined by least squares (the smallest eigenvector of Σ w n nᵀ over its inliers). With too few
//!    vertical segments the configured up is used.
//! 3. **Horizontal directions.** Every direction at right angles to the vertical is d(φ) = cos φ e₁ +
//!    sin φ e₂. Each non-vertical segment meets that circle at one φ (n·d(φ) = 0), and votes for it
//!    modulo 90° (a corridor's forward and lateral directions are at right angles), weighted by its
//!    length and by how well its plane cuts the circle. The strongest peak of the smoothed vote gives
//!    both horizontal directions at once; the forward one is the one nearer the optical axis (larger
//!    |d_z|), which must project inside the image. Its point is then refined on its own inliers by
//!    weighted least squares on their angular residuals, which also gives its covariance.
//! 4. **Precision before recall.** The answer is refused, with a reason, when the forward direction is
//!    not in view, the consensus is weak (too few distinct lines, too little of the frame's support),
//!    ambiguous (a second peak at least `max_runner_up_ratio` as strong, more than `distinct_deg` away)
//!    or badly conditioned (standard deviation above `max_sigma_px`).
//!
//! Why this design: the camera's intrinsics are known, so the Manhattan constraint (three orthogonal
//! directions) is free information, and it turns the search into one dimension once the vertical is
//! known. Vertical structure is abundant in buildings, and the robot's camera has a known pitch and no
//! roll, so the vertical is found first and cheaply. A one-dimensional vote is deterministic (no random
//! sampling: replay stays byte-identical), costs O(N) per frame, and its second peak measures the
//! ambiguity directly (two buildings at different angles, a room that is not a corridor). The previous
//! frame's direction is a prior that only adds to the vote, so a wrong lock cannot persist.

use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector2, Vector3};
use opencv::core::{Mat, Ptr, Size, Vec4f, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::Checker;
use crate::vision::camera::CameraModel;
use crate::vision::{GrayImage, VisionError};

/// Parameters of the consensus vanishing point (config section `[vision.vanishing]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VanishingParams {
    /// Width the image is resampled to for segment detection, pixels, in [64, 2048].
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
    /// Longest non-vertical segments paired into hypotheses for the forward point, in [4, 200].
    pub hypothesis_segments: u32,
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
    /// Fewest distinct lines through the forward point (segments on one line count once), in [2, 100].
    pub min_distinct_lines: u32,
    /// Smallest fraction of the non-vertical segment length that supports the forward point, in [0, 1].
    pub min_support_fraction: f64,
    /// Largest vote of a distinct second peak relative to the winner, in (0, 1].
    pub max_runner_up_ratio: f64,
    /// Angle beyond which two horizontal directions are distinct, degrees, in (0, 45).
    pub distinct_deg: f64,
    /// Largest standard deviation of the forward point (larger axis), pixels at 640 px width, in
    /// (0, 100].
    pub max_sigma_px: f64,
    /// Weight of the previous frame's direction in the vote, relative to the peak, in [0, 1].
    pub prior_weight: f64,
}

impl Default for VanishingParams {
    fn default() -> Self {
        VanishingParams {
            working_width_px: 320,
            min_segment_frac: 0.05,
            max_segments: 200,
            vertical_segment_deg: 25.0,
            forward_exclusion_deg: 10.0,
            vertical_hypotheses: 30,
            max_tilt_deg: 25.0,
            hypothesis_segments: 40,
            inlier_angle_deg: 1.5,
            min_vote_distance_frac: 0.03,
            vote_kernel_deg: 0.75,
            frame_margin_frac: 0.05,
            max_pitch_deviation_deg: 25.0,
            min_distinct_lines: 4,
            min_support_fraction: 0.1,
            max_runner_up_ratio: 0.6,
            distinct_deg: 5.0,
            max_sigma_px: 3.0,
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
            &k("hypothesis_segments"),
            u64::from(self.hypothesis_segments),
            4,
            200,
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
    /// Whether the vertical was measured (false: the configured camera's up was used).
    pub vertical_measured: bool,
    /// Inlier segments of the forward point.
    pub inliers: u32,
    /// Distinct lines among them (segments on one line through the point count once).
    pub distinct_lines: u32,
    /// Fraction of the non-vertical segment length that supports it.
    pub support_fraction: f64,
    /// The strongest distinct second peak of the vote relative to the winner (0: none).
    pub runner_up_ratio: f64,
    /// RMS angular residual of the inliers, radians.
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
    small: Mat,
    raw: Vector<Vec4f>,
    widths: Mat,
    precisions: Mat,
    nfa: Mat,
    lsd: Ptr<imgproc::LineSegmentDetector>,
    segments: Vec<Segment>,
    voters: Vec<Voter>,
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
        // LSD with its published defaults, at scale 1 (the image is already at the working width).
        let lsd = imgproc::create_line_segment_detector(
            imgproc::LSD_REFINE_STD,
            1.0,
            0.6,
            2.0,
            22.5,
            0.0,
            0.7,
            1024,
        )
        .map_err(VisionError::cv("vanishing point: creating the LSD"))?;
        Ok(VanishingPointFinder {
            params: params.clone(),
            camera: camera.clone(),
            small: Mat::default(),
            raw: Vector::new(),
            widths: Mat::default(),
            precisions: Mat::default(),
            nfa: Mat::default(),
            lsd,
            segments: Vec::with_capacity(2000),
            voters: Vec::with_capacity(params.max_segments as usize),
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

    /// The pitch γ (radians, negative down) that puts the horizon at image row `v` (pixels).
    pub fn pitch_of_row(&self, v: f64) -> f64 {
        let r = self.camera.r_from_pixel(0.0, v);
        (r.y / self.camera.focal_y_px()).atan()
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
        if let Err(e) = self.detect_segments(img) {
            tracing::warn!("vanishing point: {e}");
            return refused(VanishingStatus::Failed);
        }
        let p = self.params.clone();
        if self.voters.len() < p.min_distinct_lines as usize {
            return refused(VanishingStatus::FewSegments);
        }
        let (limit, min_dist) = self.limits();
        let (up, vertical_measured) = match self.vertical(limit, min_dist) {
            Some(v) => (v, true),
            None => (self.configured_up(), false),
        };
        // Segments of vertical lines do not vote for horizontal directions.
        // Segments of vertical lines, and every segment within `forward_exclusion_deg` of the image's
        // vertical (a post or a door frame passes near any point of the horizon, and would pin the
        // forward point's column by coincidence), do not vote for horizontal directions.
        let vp_up = self.project(&up);
        let sin_excl = p.forward_exclusion_deg.to_radians().sin();
        let is_vertical: Vec<bool> = self
            .voters
            .iter()
            .map(|vt| {
                let d = vt.seg.b - vt.seg.a;
                d.x.abs() <= sin_excl * d.norm()
                    || (vt.near_vertical
                        && angle_to(vt, &vp_up, min_dist).is_some_and(|a| a < limit))
            })
            .collect();
        // The horizon circle: e₁ toward the camera's right, e₂ = up × e₁ (forward for a level camera).
        let x = Vector3::new(1.0, 0.0, 0.0);
        let e1 = (x - x.dot(&up) * up).normalize();
        let e2 = up.cross(&e1);
        self.vote.iter_mut().for_each(|v| *v = 0.0);
        let quarter = std::f64::consts::FRAC_PI_2;
        let mut total = 0.0;
        for (vt, &vert) in self.voters.iter().zip(&is_vertical) {
            if vert {
                continue;
            }
            let (c, s) = (vt.normal.dot(&e1), vt.normal.dot(&e2));
            let cut = c.hypot(s);
            if cut < 1e-6 {
                continue;
            }
            total += vt.len;
            let phi = (-c).atan2(s).rem_euclid(quarter);
            let w = vt.len * cut;
            let bin = ((phi / quarter * BINS as f64) as usize).min(BINS - 1);
            self.vote[bin] += w;
        }
        smooth_circular(
            &self.vote,
            &mut self.smooth,
            p.vote_kernel_deg / 90.0 * BINS as f64,
        );
        if let Some(pr) = self.prior {
            let peak = self.smooth.iter().copied().fold(0.0, f64::max);
            let (c, s) = (pr.dot(&e1), pr.dot(&e2));
            let phi = s.atan2(c).rem_euclid(quarter);
            let width = (2.0 * p.vote_kernel_deg / 90.0 * BINS as f64).max(1.0);
            for (i, v) in self.smooth.iter_mut().enumerate() {
                let d = circular_bins(i as f64 + 0.5, phi / quarter * BINS as f64);
                *v += p.prior_weight * peak * (-0.5 * (d / width).powi(2)).exp();
            }
        }
        let (best_bin, best) = self
            .smooth
            .iter()
            .copied()
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        if best <= 0.0 {
            return refused(VanishingStatus::FewSegments);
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
        let phi = (best_bin as f64 + 0.5 + frac) / BINS as f64 * quarter;
        let da = phi.cos() * e1 + phi.sin() * e2;
        let db = (phi + quarter).cos() * e1 + (phi + quarter).sin() * e2;
        let (forward, lateral) = if da.z.abs() >= db.z.abs() {
            (da, db)
        } else {
            (db, da)
        };
        let forward = if forward.z < 0.0 { -forward } else { forward };
        if forward.z <= 1e-9 {
            return refused(VanishingStatus::NotInView);
        }
        // Where exactly: the image-space consensus among the pair hypotheses near that direction (the
        // vote chose which direction; small errors of the vertical tilt the horizon circle).
        let cos_snap = p.distinct_deg.to_radians().cos();
        let k = self
            .voters
            .iter()
            .zip(&is_vertical)
            .filter(|(_, v)| !**v)
            .count()
            .min(p.hypothesis_segments as usize);
        let free: Vec<usize> = (0..self.voters.len())
            .filter(|&i| !is_vertical[i])
            .take(k)
            .collect();
        let mut hyps: Vec<(Vector2<f64>, Vector3<f64>)> = Vec::with_capacity(k * k / 2 + 2);
        let h0 = self.project(&forward);
        hyps.push((Vector2::new(h0.x / h0.z, h0.y / h0.z), forward));
        if let Some(pr) = self.prior {
            let hp = self.project(&pr);
            hyps.push((Vector2::new(hp.x / hp.z, hp.y / hp.z), pr));
        }
        let sin_parallel = 2f64.to_radians().sin();
        for (x, &i) in free.iter().enumerate() {
            for &j in &free[x + 1..] {
                let c = self.voters[i].line.cross(&self.voters[j].line);
                if c.z.abs() < sin_parallel {
                    continue;
                }
                let v = Vector2::new(c.x / c.z, c.y / c.z);
                if self.in_view(&v) {
                    hyps.push((v, self.ray(&v)));
                }
            }
        }
        let score = |v: &Vector2<f64>, skip: &[bool]| {
            inlier_length_masked(&self.voters, v, limit, min_dist, skip)
        };
        let mut best: Option<(f64, Vector2<f64>)> = None;
        for (v, d) in &hyps {
            if d.dot(&forward).abs() < cos_snap {
                continue;
            }
            let sc = score(v, &is_vertical);
            if best.is_none_or(|(b, _)| sc > b) {
                best = Some((sc, *v));
            }
        }
        let Some((_, v0)) = best else {
            return refused(VanishingStatus::WeakConsensus);
        };
        let Some(vp) = self.refine(v0, limit, min_dist, &is_vertical, total) else {
            return refused(VanishingStatus::WeakConsensus);
        };
        // A rival: a distinct in-view hypothesis (not the winner, not the lateral direction) counting
        // only segments that support neither the winner nor the vertical. Every point on a long line
        // is supported by that line's own segments, and that is no evidence against the winner.
        let hv = Vector3::new(vp.pixel.x, vp.pixel.y, 1.0);
        let hl = self.project(&lateral);
        let own: Vec<bool> = self
            .voters
            .iter()
            .zip(&is_vertical)
            .map(|(vt, &vert)| {
                vert || [&hv, &hl, &vp_up]
                    .iter()
                    .any(|h| angle_to(vt, h, min_dist).is_some_and(|a| a < limit))
            })
            .collect();
        let top = score(&vp.pixel, &is_vertical);
        let d_win = self.ray(&vp.pixel);
        let mut rival = 0.0f64;
        let mut rival_at = None;
        for (v, d) in &hyps {
            if d.dot(&d_win).abs() >= cos_snap || d.dot(&lateral).abs() >= cos_snap {
                continue;
            }
            let sc = score(v, &own);
            // One line supports every point along it: a rival needs lines of its own.
            if sc > rival && self.distinct_lines(v, limit, min_dist, &own) >= p.min_distinct_lines {
                rival = sc;
                rival_at = Some(*v);
            }
        }
        let vp = VanishingPoint {
            vertical: up,
            vertical_measured,
            runner_up_ratio: if top > 0.0 { rival / top } else { 1.0 },
            ..vp
        };
        let status = if !self.in_view(&vp.pixel) {
            VanishingStatus::NotInView
        } else if vp.distinct_lines < p.min_distinct_lines
            || vp.support_fraction < p.min_support_fraction
        {
            VanishingStatus::WeakConsensus
        } else if vp.runner_up_ratio > p.max_runner_up_ratio {
            VanishingStatus::Ambiguous
        } else if vp.sigma_px().is_nan()
            || vp.sigma_px() > p.max_sigma_px * self.camera.image_size().0 as f64 / 640.0
        {
            VanishingStatus::IllConditioned
        } else {
            VanishingStatus::Valid
        };
        VanishingResult {
            status,
            point: (status == VanishingStatus::Valid).then_some(vp),
            candidate: Some(vp),
            rival: rival_at,
        }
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
        (self.pitch_of_row(v.y) - sg.atan2(cg)).abs()
            <= self.params.max_pitch_deviation_deg.to_radians()
    }

    /// The vertical direction from the near-vertical segments, within `max_tilt_deg` of the
    /// configured up (`None`: too few of them agree).
    fn vertical(&self, limit: f64, min_dist: f64) -> Option<Vector3<f64>> {
        let up0 = self.configured_up();
        let cos_tilt = self.params.max_tilt_deg.to_radians().cos();
        let cands: Vec<&Voter> = self
            .voters
            .iter()
            .filter(|v| v.near_vertical)
            .take(self.params.vertical_hypotheses as usize)
            .collect();
        let mut best: Option<(f64, Vector3<f64>)> = None;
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
                if best.is_none_or(|(b, _)| s > b) {
                    best = Some((s, d));
                }
            }
        }
        let (_, mut d) = best?;
        // Least squares: the unit d minimising Σ w (n·d)² over the inliers.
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

    /// The inliers of image point `v` grouped by the direction from `v` to their midpoints (segments
    /// of one line through `v` share it): the number of groups.
    fn distinct_lines(&self, v: &Vector2<f64>, limit: f64, min_dist: f64, skip: &[bool]) -> u32 {
        let h = Vector3::new(v.x, v.y, 1.0);
        let mut dirs: Vec<f64> = self
            .voters
            .iter()
            .zip(skip)
            .filter(|(vt, sk)| !**sk && angle_to(vt, &h, min_dist).is_some_and(|a| a < limit))
            .map(|(vt, _)| (vt.mid.y - v.y).atan2(vt.mid.x - v.x))
            .collect();
        dirs.sort_by(f64::total_cmp);
        let gap = 2.0 * limit;
        let mut groups = 0u32;
        let mut start = f64::NEG_INFINITY;
        for d in dirs {
            if d - start > gap {
                groups += 1;
                start = d;
            }
        }
        groups
    }

    /// Weighted least squares on the non-vertical inliers' angular residuals, from `v0`.
    fn refine(
        &self,
        v0: Vector2<f64>,
        limit: f64,
        min_dist: f64,
        skip: &[bool],
        total: f64,
    ) -> Option<VanishingPoint> {
        let mut v = v0;
        let mut result = None;
        for _ in 0..5 {
            // Normal equations of Σ w (l·ṽ / d)², linear in v with d fixed at this iteration.
            let h = Vector3::new(v.x, v.y, 1.0);
            let mut a = Matrix2::zeros();
            let mut b = Vector2::zeros();
            let (mut n, mut wsum, mut ss, mut support) = (0u32, 0.0, 0.0, 0.0);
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
                let w = vt.len;
                let g = Vector2::new(vt.line.x, vt.line.y) / d;
                a += w * g * g.transpose();
                b -= w * g * (vt.line.z / d);
                n += 1;
                wsum += w;
                ss += w * ang * ang;
                support += vt.len;
            }
            if n < 2 {
                return result;
            }
            let inv = a.try_inverse()?;
            let next = inv * b;
            if !(next.x.is_finite() && next.y.is_finite()) {
                return result;
            }
            // Residual variance per unit weight, with 2 parameters fitted; segments on one line share
            // its error, so the information counts the distinct lines, not the segments.
            let distinct = self.distinct_lines(&next, limit, min_dist, skip);
            let dof = (f64::from(n) - 2.0).max(1.0);
            let s2 = (ss / wsum) * f64::from(n) / dof;
            let mean_w = wsum / f64::from(n);
            let effective = f64::from(n) / f64::from(distinct.max(1));
            result = Some(VanishingPoint {
                pixel: next,
                covariance: inv * (s2 * mean_w * effective),
                vertical: Vector3::zeros(),
                vertical_measured: false,
                inliers: n,
                distinct_lines: distinct,
                support_fraction: if total > 0.0 { support / total } else { 0.0 },
                runner_up_ratio: 0.0,
                rms_angle_rad: (ss / wsum).sqrt(),
            });
            let moved = (next - v).norm();
            v = next;
            if moved < 1e-3 {
                break;
            }
        }
        result
    }

    /// LSD at the working width; the voters are the longest `max_segments`, with their planes.
    fn detect_segments(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let p = &self.params;
        let (w, h) = (img.width(), img.height());
        let mat = img.as_mat()?;
        let ww = (p.working_width_px as usize).min(w).max(16);
        let f = w as f64 / ww as f64;
        let wh = ((h as f64 / f).round() as usize).max(16);
        if ww != w {
            imgproc::resize(
                &mat,
                &mut self.small,
                Size::new(ww as i32, wh as i32),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )
            .map_err(VisionError::cv("vanishing point: resize"))?;
        } else {
            mat.copy_to(&mut self.small)
                .map_err(VisionError::cv("vanishing point: copy"))?;
        }
        self.lsd
            .detect(
                &self.small,
                &mut self.raw,
                &mut self.widths,
                &mut self.precisions,
                &mut self.nfa,
            )
            .map_err(VisionError::cv("vanishing point: LSD"))?;
        let min_len = p.min_segment_frac * w as f64;
        // Pixel centres: a working pixel i covers full pixels [i f, (i + 1) f).
        let to_full = |x: f32| (f64::from(x) + 0.5) * f - 0.5;
        self.segments.clear();
        for s in self.raw.iter() {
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

/// Σ length over the voters not marked in `skip` whose angle to image point `v` is within `limit`,
/// weighted 1 − (angle/limit)².
fn inlier_length_masked(
    voters: &[Voter],
    v: &Vector2<f64>,
    limit: f64,
    min_dist: f64,
    skip: &[bool],
) -> f64 {
    let h = Vector3::new(v.x, v.y, 1.0);
    voters
        .iter()
        .zip(skip)
        .filter(|(_, sk)| !**sk)
        .filter_map(|(vt, _)| {
            let a = angle_to(vt, &h, min_dist)?;
            (a < limit).then(|| vt.len * (1.0 - (a / limit).powi(2)))
        })
        .sum()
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
    for (i, o) in out.iter_mut().enumerate() {
        let mut s = 0.0;
        for k in -reach..=reach {
            let j = (i as isize + k).rem_euclid(n) as usize;
            s += vote[j] * (-0.5 * (k as f64 / sigma).powi(2)).exp();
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
    let n = l.x.hypot(l.y);
    if n < 1e-12 {
        return None;
    }
    let s = (vt.line.x * l.y - vt.line.y * l.x).abs() / n;
    Some(s.min(1.0).asin())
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
