//! Perspective lines (paper sections II.D and III.B) on the frame's consensus vanishing point: the camera's
//! pitch from the point's row, the heading θ₂ from its column, and the two floor–wall boundary lines below
//! it, which give the lateral offset x̃₂ (eqs. 13–21 as restated in method.md).
//!
//! Per frame, [`LineDetector::process`]:
//! 1. **Consensus** ([`VanishingPointFinder`]): every segment of the frame votes for the corridor's
//!    vanishing point. Without a candidate (too few segments, a rival direction, a scene that is not a
//!    corridor) the frame gives nothing: no line is looked for where nothing agrees on the direction.
//! 2. **Tracking** (when the previous frame gave lines and a re-acquisition is not due): each line is
//!    re-fitted from the previous one by a sub-pixel search of the image gradient across it. The tracked
//!    pair must meet at this frame's consensus point, so a wrong lock cannot persist.
//! 3. **Acquisition** (otherwise, or when tracking fails): the frame's segments that point at the consensus
//!    point from below it vote, by length, for rays from the point; the strongest rays on the left (image
//!    slope m < 0) and on the right (m > 0) are refined and the pair with the most edge support whose
//!    intersection agrees with the consensus point is chosen. Ceiling lines are above the point and never
//!    enter; near-vertical door frames and near-horizontal skirting fail the slope bounds.
//! 4. **Refinement**: along each chosen line, the gradient extremum of the line's polarity is located to
//!    sub-pixel precision across it; a least-squares line is fitted with iterative rejection of outliers
//!    (door gaps, reflections, texture).
//! 5. **Checks and derivation**: enough inliers, a small residual, plausible slopes, the lines'
//!    intersection within `vp_agreement_deg` (or 2.5 σ) of the consensus point. The pitch γ̂ comes from
//!    the intersection's row and replaces the configured γ in K₁, K₂, K₃; |θ₂| and |x̃₂| within limits.
//!
//! Heading and lateral offset have their own validity: a valid consensus point without floor–wall lines
//! (an open-plan hall, a door on both sides) still gives θ₂ and γ̂ ([`LineMeasurement::lines`] is `None`);
//! the fusion then uses the heading alone.
//!
//! Lines are reported as r_y = m r_x + b with r in pixels from the principal point (r_x right, r_y down):
//! the paper's image coordinates times α (divide b by α for metres on the sensor; m is dimensionless).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::Time;
use crate::vision::camera::{CameraModel, ImageLine};
use crate::vision::vanishing::{
    VanishingParams, VanishingPointFinder, VanishingResult, VanishingStatus,
};
use crate::vision::{Frame, GrayImage, VisionError};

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

/// What became of the floor–wall lines in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LineStatus {
    /// Both lines found and every check passed.
    Valid,
    /// The frame's size differs from the camera's.
    WrongSize,
    /// The consensus gave no vanishing point to look for lines at (see the vanishing status).
    NoVanishingPoint,
    /// The vanishing point leaves no rows below it to search.
    NoHorizon,
    /// No left/right pair of candidate lines through the vanishing point.
    NoPair,
    /// A line had too few inliers or too large a residual after refinement, or was a thin line (the
    /// same grey on both sides) rather than a boundary between two surfaces.
    PoorFit,
    /// The refined lines do not meet at the consensus point, or their slopes are implausible.
    Inconsistent,
    /// θ₂ or x̃₂ is beyond its configured limit.
    OutOfRange,
    /// The lines bound a floor of another width than the corridor's (a floor marking or a skirting
    /// board taken for a floor–wall line).
    WrongWidth,
}

/// The floor–wall lines of one frame and the lateral offset they give.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorLines {
    /// Left floor–wall line (m₁ < 0, b₁), pixels from the principal point.
    pub left: ImageLine,
    /// Right floor–wall line (m₂ > 0, b₂), pixels from the principal point.
    pub right: ImageLine,
    /// The left and right lines in the paper's metric sensor coordinates (r = pixels ÷ α, metres):
    /// slope m α_x / α_y, intercept b / α_y.
    pub sensor_lines: [ImageLine; 2],
    /// δ_x = −½ (b₁/m₁ + b₂/m₂), pixels.
    pub delta_x_px: f64,
    /// The corridor width the two lines imply, cos θ₂ (b₁/m₁ − b₂/m₂) / K₂, metres (checked against
    /// the known width).
    pub width_m: f64,
    /// Lateral offset x̃₂ = cos θ₂ (δ_x − K₃ tan θ₂) / K₂ (eq. 21, with the frame's pitch), metres,
    /// positive right of centre.
    pub lateral_offset_m: f64,
    /// Inlier samples on the left and right lines.
    pub inliers: [u32; 2],
    /// RMS residual of the left and right fits, pixels.
    pub rms_px: [f64; 2],
}

/// The posture measurement of one frame: the heading always, the lateral offset when the lines were found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineMeasurement {
    /// Vanishing point (x_v, y_v), pixels from the principal point (r_x right, r_y down): the lines'
    /// intersection when they were found, else the consensus point.
    pub vanishing_point: Vector2<f64>,
    /// The consensus point's standard deviation along its worse axis, pixels.
    pub vanishing_sigma_px: f64,
    /// The camera's pitch γ̂ relative to the corridor axis, from the vanishing point's row, radians
    /// (negative down).
    pub pitch_rad: f64,
    /// Heading θ₂ = atan(x_v / K₁) (eq. 20, K₁ with γ̂), radians, positive toward the right wall.
    pub heading_rad: f64,
    /// The floor–wall lines and x̃₂, when both were found and checked.
    pub lines: Option<FloorLines>,
    /// Quality in (0, 1]: with lines, the smaller inlier fraction of the two times the lines'
    /// agreement with the consensus point (1 on it, 0 at the tolerance); without, 1 − σ / the largest
    /// σ accepted.
    pub quality: f64,
    /// Whether the lines were tracked from the previous frame.
    pub tracked: bool,
}

impl LineMeasurement {
    /// x̃₂, metres, when the lines were found.
    pub fn lateral_offset_m(&self) -> Option<f64> {
        self.lines.map(|l| l.lateral_offset_m)
    }
}

/// The line stage's output for one frame: stamped, and carrying numbers only for what is valid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineEstimate {
    /// Capture time of the frame.
    pub stamp: Time,
    /// Sequence number of the frame.
    pub seq: u64,
    /// The consensus vanishing point's outcome.
    pub vanishing: VanishingStatus,
    /// The floor–wall lines' outcome.
    pub status: LineStatus,
    /// The measurement: `Some` when the heading is valid; its `lines` are `Some` exactly when
    /// `status` is `Valid`.
    pub measurement: Option<LineMeasurement>,
}

impl LineEstimate {
    /// Whether the frame gave the whole posture (heading and lateral offset).
    pub fn valid(&self) -> bool {
        self.measurement.is_some_and(|m| m.lines.is_some())
    }

    /// Whether the frame gave at least the heading.
    pub fn heading_valid(&self) -> bool {
        self.measurement.is_some()
    }
}

/// A line v = m u + c in pixel coordinates (u column, v row).
#[derive(Debug, Clone, Copy, PartialEq)]
struct PixLine {
    m: f64,
    c: f64,
}

impl PixLine {
    fn v_at(&self, u: f64) -> f64 {
        self.m * u + self.c
    }
}

/// A refined line with its fit statistics.
#[derive(Debug, Clone, Copy)]
struct Fit {
    line: PixLine,
    /// Distance from the vanishing point (pixels along the line) where the samples start: the
    /// nearest end of the evidence (a corridor's end wall cuts its floor–wall lines short).
    start: f64,
    sign: f64,
    inliers: u32,
    fraction: f64,
    rms: f64,
}

/// A ray from the consensus point voted for by segments: its angle (radians, atan2 of image v, u) and
/// the segments' total length.
#[derive(Debug, Clone, Copy)]
struct Ray {
    phi: f64,
    support: f64,
    /// The nearest segment end's distance from the point, pixels.
    near: f64,
}

/// Candidate rays refined per side during acquisition.
const CANDIDATES: usize = 5;

/// State carried between frames.
#[derive(Debug, Clone, Copy)]
struct Prior {
    left: Fit,
    right: Fit,
    vp_u: f64,
    since_acquire: u32,
}

/// The consensus point a frame's lines are looked for at.
#[derive(Debug, Clone, Copy)]
struct Seed {
    pixel: Vector2<f64>,
    sigma: f64,
    /// The consensus was valid (not only a candidate) and has enough lines to give the heading on
    /// its own.
    valid: bool,
}

/// The perspective-line detector; keeps the consensus finder, its buffers and the previous frame's lines.
pub struct LineDetector {
    params: LineParams,
    camera: CameraModel,
    finder: VanishingPointFinder,
    /// The last frame's consensus.
    found: VanishingResult,
    /// Largest σ of a valid consensus point, pixels.
    max_sigma_px: f64,
    /// The corridor's known width, metres.
    corridor_width_m: f64,
    /// Pixel-size parameters scaled from 640 px width to this image.
    scale: f64,
    /// The last `collect`'s step ratio.
    step_ratio: f64,
    /// This frame's vanishing-point row (pixels): the search stays below it.
    hz: f64,
    /// This frame's vanishing point and its agreement tolerance, pixels.
    seed: Option<(Seed, f64)>,
    rays: [Vec<Ray>; 2],
    /// Refined candidates, left and right.
    fits: [Vec<Fit>; 2],
    pts: Vec<(f64, f64)>,
    prior: Option<Prior>,
}

impl std::fmt::Debug for LineDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LineDetector")
            .field("params", &self.params)
            .field("camera", &self.camera)
            .finish_non_exhaustive()
    }
}

impl LineDetector {
    /// A detector for frames of `camera` in a corridor `corridor_width_m` wide, finding each frame's
    /// vanishing point by consensus with `vanishing`; fails on parameters out of range.
    pub fn new(
        params: &LineParams,
        vanishing: &VanishingParams,
        camera: &CameraModel,
        corridor_width_m: f64,
    ) -> Result<LineDetector, VisionError> {
        if !(corridor_width_m.is_finite() && corridor_width_m > params.width_tolerance_m) {
            return Err(VisionError::Invalid(format!(
                "corridor width {corridor_width_m} m: must be finite and above the lines' width tolerance ({} m)",
                params.width_tolerance_m
            )));
        }
        let mut c = Checker::default();
        params.check("lines", &mut c);
        if let Some(v) = c.violations.first() {
            return Err(VisionError::Invalid(format!(
                "{} = {}: {}",
                v.key, v.value, v.rule
            )));
        }
        let (w, _) = camera.image_size();
        Ok(LineDetector {
            params: params.clone(),
            camera: camera.clone(),
            finder: VanishingPointFinder::new(vanishing, camera)?,
            found: VanishingResult {
                status: VanishingStatus::FewSegments,
                point: None,
                candidate: None,
                rival: None,
            },
            max_sigma_px: vanishing.max_sigma_px,
            corridor_width_m,
            scale: w as f64 / 640.0,
            step_ratio: 0.0,
            hz: 0.0,
            seed: None,
            rays: [Vec::with_capacity(256), Vec::with_capacity(256)],
            fits: [
                Vec::with_capacity(CANDIDATES),
                Vec::with_capacity(CANDIDATES),
            ],
            pts: Vec::with_capacity(1024),
            prior: None,
        })
    }

    /// The camera model in use.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The consensus finder (its last frame's segments, for drawing).
    pub fn finder(&self) -> &VanishingPointFinder {
        &self.finder
    }

    /// The last frame's consensus vanishing point (its candidate even when refused).
    pub fn consensus(&self) -> &VanishingResult {
        &self.found
    }

    /// Forgets the previous frame (the next frame is acquired from scratch).
    pub fn reset(&mut self) {
        self.prior = None;
        self.finder.reset();
    }

    /// Measures one frame.
    pub fn process(&mut self, frame: &Frame) -> LineEstimate {
        let (vanishing, status, measurement) = self.measure(&frame.image);
        LineEstimate {
            stamp: frame.stamp,
            seq: frame.seq,
            vanishing,
            status,
            measurement,
        }
    }

    /// Measures one image from scratch (no tracking, no prior; the priors are left untouched).
    pub fn measure_once(
        &mut self,
        img: &GrayImage,
    ) -> (VanishingStatus, LineStatus, Option<LineMeasurement>) {
        let saved = self.prior.take();
        self.finder.reset();
        let r = self.measure(img);
        self.prior = saved;
        r
    }

    fn measure(
        &mut self,
        img: &GrayImage,
    ) -> (VanishingStatus, LineStatus, Option<LineMeasurement>) {
        let (w, h) = self.camera.image_size();
        if (img.width(), img.height()) != (w, h) {
            self.prior = None;
            return (VanishingStatus::Failed, LineStatus::WrongSize, None);
        }
        let found = self.finder.find(img);
        self.found = found.clone();
        let seed = match found.status {
            // A point on two lines (unconfirmed) or a loose one (ill-conditioned) still seeds the
            // search: the floor–wall lines through it are verified on their own.
            VanishingStatus::Valid
            | VanishingStatus::Unconfirmed
            | VanishingStatus::IllConditioned => found.candidate.map(|c| Seed {
                pixel: c.pixel,
                sigma: c.sigma_px(),
                valid: found.status == VanishingStatus::Valid,
            }),
            _ => None,
        };
        let Some(seed) = seed else {
            // Nothing agrees on a direction: no lines are looked for (the prior is kept, but it will
            // only be used again where a consensus confirms it).
            self.seed = None;
            return (found.status, LineStatus::NoVanishingPoint, None);
        };
        let f = self.camera.focal_px();
        let tol = (f * self.params.vp_agreement_deg.to_radians().tan()).max(2.5 * seed.sigma);
        self.seed = Some((seed, tol));
        self.hz = seed.pixel.y;
        let lines = if seed.pixel.y < h as f64 - 8.0 {
            self.lines(img, seed)
        } else {
            Err(LineStatus::NoHorizon)
        };
        if let Ok(m) = &lines
            && let Some(l) = m.lines
        {
            tracing::trace!(
                tracked = m.tracked,
                left_m = l.left.m,
                left_b = l.left.b,
                right_m = l.right.m,
                right_b = l.right.b,
                width_m = l.width_m,
                x_m = l.lateral_offset_m,
                pitch_deg = m.pitch_rad.to_degrees(),
                "floor-wall lines"
            );
        }
        match lines {
            Ok(m) => (found.status, LineStatus::Valid, Some(m)),
            Err(status) => {
                tracing::trace!(status = ?status, "floor-wall lines refused");
                if status != LineStatus::NoHorizon {
                    self.prior = None;
                }
                let heading = if seed.valid {
                    self.heading_only(&seed)
                } else {
                    None
                };
                (found.status, status, heading)
            }
        }
    }

    /// The measurement from a valid consensus point alone (no lines): θ₂ and γ̂.
    fn heading_only(&self, seed: &Seed) -> Option<LineMeasurement> {
        let pitch = self.camera.pitch_of_row(seed.pixel.y);
        let cam = self.camera.with_pitch(pitch)?;
        let vp = self.camera.r_from_pixel(seed.pixel.x, seed.pixel.y);
        let heading = cam.heading_from_vanishing_x(vp.x);
        if !(heading.is_finite() && heading.abs() <= self.params.max_heading_deg.to_radians()) {
            return None;
        }
        Some(LineMeasurement {
            vanishing_point: vp,
            vanishing_sigma_px: seed.sigma,
            pitch_rad: pitch,
            heading_rad: heading,
            lines: None,
            quality: (1.0 - seed.sigma / self.max_sigma_px).clamp(1e-6, 1.0),
            tracked: false,
        })
    }

    /// Tracks the previous lines if due, else acquires; either must meet at the seed.
    fn lines(&mut self, img: &GrayImage, seed: Seed) -> Result<LineMeasurement, LineStatus> {
        if let Some(p) = self.prior
            && self.params.track
            && p.since_acquire + 1 < self.params.reacquire_every
        {
            let search = self.params.track_search_px * self.scale;
            if let Ok(m) = self.fit_pair(img, p.left, p.right, search, true) {
                if let Some(pr) = self.prior.as_mut() {
                    pr.since_acquire += 1;
                }
                return Ok(m);
            }
        }
        self.acquire(img, seed)
    }

    /// Votes the segments below the seed into rays from it, per side, merged and sorted by support.
    fn vote_rays(&mut self, seed: Vector2<f64>) {
        let p = &self.params;
        let sin_max = p.ray_angle_deg.to_radians().sin();
        let excl = p.vp_exclusion_px * self.scale;
        let above = 2.0 * self.scale;
        for r in self.rays.iter_mut() {
            r.clear();
        }
        for s in self.finder.segments() {
            let (qa, qb) = (s.a - seed, s.b - seed);
            // Below the point (with a pixel's slack), wholly on one side, not at the point itself.
            if qa.y.min(qb.y) < -above || qa.x * qb.x <= 0.0 {
                continue;
            }
            let far = if qa.norm_squared() > qb.norm_squared() {
                qa
            } else {
                qb
            };
            let len = (s.b - s.a).norm();
            if far.norm() < excl || len < 1e-6 {
                continue;
            }
            // The segment's direction must point at the seed.
            let d = (s.b - s.a) / len;
            let q = far / far.norm();
            if (d.x * q.y - d.y * q.x).abs() > sin_max {
                continue;
            }
            let m = q.y / q.x;
            if !(m.abs() >= p.min_abs_slope && m.abs() <= p.max_abs_slope) {
                continue;
            }
            let side = usize::from(q.x > 0.0);
            if self.rays[side].len() < self.rays[side].capacity() {
                self.rays[side].push(Ray {
                    phi: q.y.atan2(q.x),
                    support: len,
                    near: qa.norm().min(qb.norm()),
                });
            }
        }
        let merge = p.ray_merge_deg.to_radians();
        for rays in self.rays.iter_mut() {
            rays.sort_by(|a, b| a.phi.total_cmp(&b.phi));
            // Greedy merge in angle order: a cluster spans at most `merge` from its first ray; its
            // angle is the support-weighted mean.
            let mut out = 0;
            let mut i = 0;
            while i < rays.len() {
                let first = rays[i].phi;
                let (mut sum, mut wphi, mut near) = (0.0, 0.0, f64::INFINITY);
                while i < rays.len() && rays[i].phi - first <= merge {
                    sum += rays[i].support;
                    wphi += rays[i].support * rays[i].phi;
                    near = near.min(rays[i].near);
                    i += 1;
                }
                rays[out] = Ray {
                    phi: wphi / sum,
                    support: sum,
                    near,
                };
                out += 1;
            }
            rays.truncate(out);
            rays.sort_by(|a, b| b.support.total_cmp(&a.support));
        }
    }

    /// Rays from the seed voted by segments, refinement of the strongest per side, the pair choice.
    fn acquire(&mut self, img: &GrayImage, seed: Seed) -> Result<LineMeasurement, LineStatus> {
        self.vote_rays(seed.pixel);
        let search = self.params.acquire_search_px * self.scale;
        // Samples start a little before the evidence does (the segment detector stops short of a
        // line's blurred end).
        let lead = 2.0 * self.params.vp_exclusion_px * self.scale;
        let unknown = |line, near: f64| Fit {
            line,
            start: (near - lead).max(0.0),
            sign: 0.0,
            inliers: 0,
            fraction: 0.0,
            rms: 0.0,
        };
        for f in self.fits.iter_mut() {
            f.clear();
        }
        for side in 0..2 {
            for i in 0..self.rays[side].len().min(CANDIDATES) {
                let (phi, near) = (self.rays[side][i].phi, self.rays[side][i].near);
                let m = phi.tan();
                let line = PixLine {
                    m,
                    c: seed.pixel.y - m * seed.pixel.x,
                };
                if let Ok(fit) =
                    self.refine(img, unknown(line, near), seed.pixel.x, search, side == 0)
                {
                    self.fits[side].push(fit);
                }
            }
        }
        self.separate(img, seed.pixel.x, search);
        let prior_u = self.prior.map(|p| p.vp_u);
        let cx = self.camera.principal_point().x;
        let mut best: Option<(f64, Fit, Fit)> = None;
        let mut any_pair = false;
        for l in &self.fits[0] {
            for r in &self.fits[1] {
                any_pair = true;
                let Ok(m) = self.derive(l, r, false) else {
                    continue;
                };
                // Edge support, discounted by the distance from the consensus point.
                let (a, b) = (f64::from(l.inliers), f64::from(r.inliers));
                let mut score = (a.min(b) + 0.25 * (a + b)) * m.quality.sqrt();
                if let Some(pu) = prior_u {
                    score -= self.params.prior_weight * (m.vanishing_point.x + cx - pu).abs();
                }
                if best.as_ref().is_none_or(|(s, ..)| score > *s) {
                    best = Some((score, *l, *r));
                }
            }
        }
        let Some((_, l, r)) = best else {
            return Err(if any_pair {
                LineStatus::Inconsistent
            } else if self.fits.iter().all(Vec::is_empty) {
                LineStatus::NoPair
            } else {
                LineStatus::PoorFit
            });
        };
        // Final pass over the pair's own extent (samples limited by their common vanishing point).
        self.fit_pair(img, l, r, search, false)
    }

    /// Refines both lines, checks them and derives the measurement; stores the prior on success.
    fn fit_pair(
        &mut self,
        img: &GrayImage,
        left: Fit,
        right: Fit,
        search: f64,
        tracked: bool,
    ) -> Result<LineMeasurement, LineStatus> {
        let dm = left.line.m - right.line.m;
        if dm.abs() < 1e-9 {
            return Err(LineStatus::Inconsistent);
        }
        let vp_u = (right.line.c - left.line.c) / dm;
        let mut l = self.refine(img, left, vp_u, search, true)?;
        let mut r = self.refine(img, right, vp_u, search, false)?;
        // Once more from the refined lines, with their own vanishing point and the narrow search: samples
        // placed by a stale guess (a tracked line that moved, a coarse Hough line) no longer count. (If
        // that pass fails, as on very short lines, the first fits stand, subject to the same checks.)
        let dm = l.line.m - r.line.m;
        if dm.abs() < 1e-9 {
            return Err(LineStatus::Inconsistent);
        }
        let vp_u = (r.line.c - l.line.c) / dm;
        let narrow = self.params.acquire_search_px * self.scale;
        if let (Ok(l2), Ok(r2)) = (
            self.refine(img, l, vp_u, narrow, true),
            self.refine(img, r, vp_u, narrow, false),
        ) {
            (l, r) = (l2, r2);
        }
        let m = self.derive(&l, &r, tracked)?;
        let vp_u = m.vanishing_point.x + self.camera.principal_point().x;
        let since_acquire = if tracked {
            self.prior.map_or(0, |p| p.since_acquire)
        } else {
            0
        };
        self.prior = Some(Prior {
            left: l,
            right: r,
            vp_u,
            since_acquire,
        });
        Ok(m)
    }

    /// Sub-pixel gradient search across `guess` and a robust least-squares fit. A guess of unknown
    /// polarity (sign 0) is first scanned for the majority polarity, then searched with it.
    fn refine(
        &mut self,
        img: &GrayImage,
        guess: Fit,
        vp_u: f64,
        search: f64,
        is_left: bool,
    ) -> Result<Fit, LineStatus> {
        let sign = if guess.sign == 0.0 {
            let (_, sum) =
                self.collect(img, guess.line, guess.start, 0.0, vp_u, search, is_left)?;
            if sum >= 0.0 { 1.0 } else { -1.0 }
        } else {
            guess.sign
        };
        let (sampled, _) =
            self.collect(img, guess.line, guess.start, sign, vp_u, search, is_left)?;
        let p = &self.params;
        if self.step_ratio < p.min_step_ratio {
            return Err(LineStatus::PoorFit);
        }
        let max_res = p.max_residual_px * self.scale;
        let steep = guess.line.m.abs() > 1.0;
        let (slope, icpt, inliers, rms) =
            robust_fit(&mut self.pts, max_res).ok_or(LineStatus::PoorFit)?;
        let fraction = if sampled > 0 {
            f64::from(inliers) / f64::from(sampled)
        } else {
            0.0
        };
        if inliers < p.min_inliers
            || fraction < p.min_inlier_fraction
            || rms > p.max_rms_px * self.scale
        {
            return Err(LineStatus::PoorFit);
        }
        // Steep lines were fitted as u = slope·v + icpt.
        let line = if steep {
            if slope.abs() < 1e-9 {
                return Err(LineStatus::Inconsistent);
            }
            PixLine {
                m: 1.0 / slope,
                c: -icpt / slope,
            }
        } else {
            PixLine { m: slope, c: icpt }
        };
        Ok(Fit {
            line,
            start: guess.start,
            sign,
            inliers,
            fraction,
            rms,
        })
    }

    /// Collects sub-pixel edge points of polarity `sign` (0: either) across `line` into `self.pts`, as
    /// (u, v) for shallow lines and (v, u) for steep ones, from `start` pixels (along the line) beyond
    /// the vanishing point; returns the samples tried and the sum of the found edges' signs, and leaves
    /// the found edges' step ratio in `self.step_ratio`.
    #[allow(clippy::too_many_arguments)]
    fn collect(
        &mut self,
        img: &GrayImage,
        line: PixLine,
        start: f64,
        sign: f64,
        vp_u: f64,
        search: f64,
        is_left: bool,
    ) -> Result<(u32, f64), LineStatus> {
        let p = &self.params;
        let (w, h) = (img.width(), img.height());
        let hz = self.hz;
        let step = (p.sample_step_px * self.scale).max(1.0);
        let m = line.m;
        let steep = m.abs() > 1.0;
        // The exclusion along the walking axis: |sin φ| of the distance for steep lines, |cos φ|
        // for shallow ones.
        let axis = if steep { m.abs() } else { 1.0 } / (1.0 + m * m).sqrt();
        let excl = (p.vp_exclusion_px * self.scale).max(start * axis);
        let half = search.ceil().max(1.0) as isize;
        self.pts.clear();
        let mut sampled = 0u32;
        let mut sign_sum = 0.0;
        let (mut step_sum, mut grad_sum) = (0.0, 0.0);
        let reach = (p.step_reach_px * self.scale).round().max(2.0) as isize;
        let data = img.data();
        let px = |u: isize, v: isize| -> f64 {
            if u < 0 || v < 0 || u as usize >= w || v as usize >= h {
                return f64::NAN;
            }
            data.get(v as usize * w + u as usize)
                .map_or(f64::NAN, |&x| f64::from(x))
        };
        // Walk along the independent axis; search across on the other one.
        let (t0, t1) = if steep {
            let v_vp = line.v_at(vp_u);
            ((v_vp + excl).max(hz).max(1.0), h as f64 - 2.0)
        } else if is_left {
            (1.0, (vp_u - excl).min(w as f64 - 2.0))
        } else {
            ((vp_u + excl).max(1.0), w as f64 - 2.0)
        };
        let mut g = [0.0f64; 128];
        let n = (2 * half + 1) as usize;
        if n + 2 > g.len() {
            return Err(LineStatus::PoorFit);
        }
        let mut t = t0;
        while t <= t1 {
            let (u0, v0) = if steep {
                ((t - line.c) / m, t)
            } else {
                (t, line.v_at(t))
            };
            t += step;
            if v0 < hz - 1.0 {
                continue;
            }
            let (ui, vi) = (u0.round() as isize, v0.round() as isize);
            // Gradient across the line at offsets −half−1 ..= half+1 (central differences).
            let mut ok = true;
            for (k, gk) in g.iter_mut().enumerate().take(n + 2) {
                let o = k as isize - half - 1;
                let d = if steep {
                    px(ui + o + 1, vi) - px(ui + o - 1, vi)
                } else {
                    px(ui, vi + o + 1) - px(ui, vi + o - 1)
                };
                if d.is_nan() {
                    ok = false;
                    break;
                }
                *gk = d;
            }
            if !ok {
                continue;
            }
            sampled += 1;
            let (mut best_k, mut best) = (0usize, 0.0f64);
            for (k, &gk) in g.iter().enumerate().take(n + 1).skip(1) {
                let val = if sign == 0.0 { gk.abs() } else { sign * gk };
                if val > best {
                    (best_k, best) = (k, val);
                }
            }
            if best < p.min_edge_gradient || best_k == 0 {
                continue;
            }
            let (a, b, c) = (g[best_k - 1], g[best_k], g[best_k + 1]);
            let den = a - 2.0 * b + c;
            let frac = if den.abs() > 1e-9 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let o_best = best_k as isize - half - 1;
            let off = o_best as f64 + frac;
            sign_sum += b.signum();
            // The grey step across the edge, a few pixels out on each side: a step edge keeps it, a
            // thin line (grout, a painted stripe) has the same surface on both sides.
            let step = if steep {
                px(ui + o_best + reach, vi) - px(ui + o_best - reach, vi)
            } else {
                px(ui, vi + o_best + reach) - px(ui, vi + o_best - reach)
            };
            if step.is_finite() {
                step_sum += b.signum() * step;
                grad_sum += b.abs();
            }
            if steep {
                self.pts.push((v0, ui as f64 + off));
            } else {
                self.pts.push((ui as f64, vi as f64 + off));
            }
        }
        self.step_ratio = if grad_sum > 0.0 {
            step_sum / grad_sum
        } else {
            0.0
        };
        Ok((sampled, sign_sum))
    }

    /// Near the vanishing point two fitted lines of one side (a floor–wall line and the top of a
    /// skirting board just above it) come within the gradient search of each other, and samples
    /// there may take either edge. Each line that has a distinct neighbour (more than twice the
    /// merge angle apart) is fitted again from where the two are two searches apart; if that fit
    /// fails the first one stands.
    fn separate(&mut self, img: &GrayImage, vp_u: f64, search: f64) {
        let merge = self.params.ray_merge_deg.to_radians();
        for side in 0..2 {
            for i in 0..self.fits[side].len() {
                let fits = &self.fits[side];
                let fit = fits[i];
                let phi = fit.line.m.atan();
                let gap = fits
                    .iter()
                    .map(|f| (f.line.m.atan() - phi).abs())
                    .filter(|&d| d > 2.0 * merge)
                    .fold(std::f64::consts::FRAC_PI_2, f64::min);
                let apart = 2.0 * search / gap.sin().max(1e-3);
                if apart <= fit.start {
                    continue;
                }
                let guess = Fit {
                    start: apart,
                    ..fit
                };
                if let Ok(f) = self.refine(img, guess, vp_u, search, side == 0) {
                    self.fits[side][i] = f;
                }
            }
        }
    }

    /// Checks the refined pair against the seed and computes the vanishing point, γ̂, δ_x, θ₂ and x̃₂.
    fn derive(&self, l: &Fit, r: &Fit, tracked: bool) -> Result<LineMeasurement, LineStatus> {
        let p = &self.params;
        let Some((seed, tol)) = self.seed else {
            return Err(LineStatus::NoVanishingPoint);
        };
        let pp = self.camera.principal_point();
        let to_r = |pl: PixLine| ImageLine {
            m: pl.m,
            b: pl.m * pp.x + pl.c - pp.y,
        };
        let (left, right) = (to_r(l.line), to_r(r.line));
        let plausible = |m: f64| m.abs() >= p.min_abs_slope && m.abs() <= p.max_abs_slope;
        if !(left.m < 0.0 && right.m > 0.0 && plausible(left.m) && plausible(right.m)) {
            return Err(LineStatus::Inconsistent);
        }
        let vp = left.intersect(&right).ok_or(LineStatus::Inconsistent)?;
        let dev = (self.camera.pixel_from_r(vp) - seed.pixel).norm();
        if dev.is_nan() || dev > tol {
            return Err(LineStatus::Inconsistent);
        }
        let pitch = self.camera.pitch_of_row(vp.y + pp.y);
        let cam = self
            .camera
            .with_pitch(pitch)
            .ok_or(LineStatus::OutOfRange)?;
        let delta_x = -0.5 * (left.b / left.m + right.b / right.m);
        let heading = cam.heading_from_vanishing_x(vp.x);
        let offset = cam.offset_from_delta(delta_x, heading);
        if !(heading.is_finite()
            && offset.is_finite()
            && heading.abs() <= p.max_heading_deg.to_radians()
            && offset.abs() <= p.max_offset_m)
        {
            return Err(LineStatus::OutOfRange);
        }
        // Each line's own lateral position is eq. 21 with its x-intercept in place of δ_x; their
        // difference is the width of the floor between them.
        let width = (heading.cos() * (left.b / left.m - right.b / right.m) / cam.k2()).abs();
        if width.is_nan() || (width - self.corridor_width_m).abs() > p.width_tolerance_m {
            return Err(LineStatus::WrongWidth);
        }
        let quality = (l.fraction.min(r.fraction) * (1.0 - dev / tol)).clamp(1e-6, 1.0);
        let (ax, ay) = (
            self.camera.params().alpha_x_px_per_m,
            self.camera.params().alpha_y_px_per_m,
        );
        let metric = |l: ImageLine| ImageLine {
            m: l.m * ax / ay,
            b: l.b / ay,
        };
        Ok(LineMeasurement {
            vanishing_point: vp,
            vanishing_sigma_px: seed.sigma,
            pitch_rad: pitch,
            heading_rad: heading,
            lines: Some(FloorLines {
                left,
                right,
                sensor_lines: [metric(left), metric(right)],
                delta_x_px: delta_x,
                width_m: width,
                lateral_offset_m: offset,
                inliers: [l.inliers, r.inliers],
                rms_px: [l.rms, r.rms],
            }),
            quality,
            tracked,
        })
    }
}

/// Least-squares line y = a x + b through `pts` with iterative rejection of residuals beyond
/// max(`max_res`, 3 robust sigmas); returns (a, b, inliers, RMS residual). Reorders `pts`.
fn robust_fit(pts: &mut [(f64, f64)], max_res: f64) -> Option<(f64, f64, u32, f64)> {
    let mut n = pts.len();
    if n < 3 {
        return None;
    }
    // Start from a median-based estimate robust to outliers: Theil–Sen on a subsample of pairs.
    let (mut a, mut b) = theil_sen(&pts[..n])?;
    for _ in 0..4 {
        // Keep points within the gate, moved to the front.
        let gate = max_res;
        let mut k = 0;
        for i in 0..n {
            let (x, y) = pts[i];
            if (y - (a * x + b)).abs() <= gate {
                pts.swap(i, k);
                k += 1;
            }
        }
        if k < 3 {
            return None;
        }
        n = k;
        (a, b) = least_squares(&pts[..n])?;
    }
    let mut ss = 0.0;
    let mut k = 0u32;
    for &(x, y) in pts.iter() {
        let r = y - (a * x + b);
        if r.abs() <= max_res {
            ss += r * r;
            k += 1;
        }
    }
    if k < 3 {
        return None;
    }
    Some((a, b, k, (ss / f64::from(k)).sqrt()))
}

fn least_squares(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |(sx, sy), &(x, y)| (sx + x, sy + y));
    let (mx, my) = (mx / n, my / n);
    let (sxx, sxy) = pts.iter().fold((0.0, 0.0), |(a, b), &(x, y)| {
        (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
    });
    if sxx < 1e-9 {
        return None;
    }
    let a = sxy / sxx;
    Some((a, my - a * mx))
}

/// Median of pairwise slopes between points i and i + n/2, then the median intercept.
fn theil_sen(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = pts.len();
    let half = n / 2;
    let mut slopes = [0.0f64; 512];
    let mut k = 0;
    for i in 0..half.min(slopes.len()) {
        let (x1, y1) = pts[i];
        let (x2, y2) = pts[i + half];
        if (x2 - x1).abs() > 1e-9 {
            slopes[k] = (y2 - y1) / (x2 - x1);
            k += 1;
        }
    }
    if k == 0 {
        return None;
    }
    let a = median(&mut slopes[..k]);
    let mut icpt = [0.0f64; 1024];
    let m = n.min(icpt.len());
    for (dst, &(x, y)) in icpt.iter_mut().zip(pts.iter()).take(m) {
        *dst = y - a * x;
    }
    Some((a, median(&mut icpt[..m])))
}

fn median(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robust_fit_ignores_outliers() {
        let mut pts: Vec<(f64, f64)> = (0..60)
            .map(|i| {
                let x = f64::from(i);
                (x, 0.3 * x + 5.0)
            })
            .collect();
        for i in (0..60).step_by(7) {
            pts[i].1 += 20.0;
        }
        let (a, b, k, rms) = robust_fit(&mut pts, 1.0).unwrap();
        assert!((a - 0.3).abs() < 1e-9 && (b - 5.0).abs() < 1e-9, "{a} {b}");
        assert_eq!(k, 60 - 9);
        assert!(rms < 1e-9);
    }

    #[test]
    fn defaults_pass_their_own_check() {
        let mut c = Checker::default();
        LineParams::default().check("vision.lines", &mut c);
        assert!(c.violations.is_empty(), "{:?}", c.violations);
        let bad = LineParams {
            ray_angle_deg: 30.0,
            min_inliers: 1,
            ..LineParams::default()
        };
        bad.check("vision.lines", &mut c);
        let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            ["vision.lines.ray_angle_deg", "vision.lines.min_inliers"]
        );
    }
}
