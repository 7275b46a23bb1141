//! Perspective lines (paper sections II.D and III.B): the two floor–wall boundary lines below the horizon,
//! their vanishing point, and the posture measurement (θ₂, x̃₂) of eqs. (20)–(21) as restated in method.md.
//!
//! Per frame, [`LineDetector::process`]:
//! 1. **Tracking** (when the previous frame gave valid lines and a re-acquisition is not due): each line is
//!    re-fitted from the previous one by a sub-pixel search of the image gradient across it.
//! 2. **Acquisition** (otherwise, or when tracking fails): Canny edges and a probabilistic Hough transform on
//!    the rows below the horizon; segments are filtered by slope (the left line has m < 0, the right m > 0 in
//!    image coordinates with r_y down; near-vertical door frames and near-horizontal skirting are rejected),
//!    grouped into lines, and the left/right pair is chosen whose intersection lies on the horizon row
//!    within a tolerance, with the most edge support and closest to the previous frame's vanishing point.
//!    Ceiling lines are above the horizon and never enter.
//! 3. **Refinement**: along each chosen line, the gradient extremum of the line's polarity is located to
//!    sub-pixel precision across it; a least-squares line is fitted with iterative rejection of outliers
//!    (door gaps, reflections, texture).
//! 4. **Checks**: both lines with enough inliers and a small residual, plausible slopes, the vanishing
//!    point on the horizon row, |θ₂| and |x̃₂| within their limits; otherwise the estimate is invalid and
//!    carries no numbers.
//!
//! Lines are reported as r_y = m r_x + b with r in pixels from the principal point (r_x right, r_y down):
//! the paper's image coordinates times α (divide b by α for metres on the sensor; m is dimensionless).

use nalgebra::Vector2;
use opencv::core::{Mat, Rect, Vec4i, Vector};
use opencv::imgproc;
use serde::{Deserialize, Serialize};

use crate::clock::Time;
use crate::config::Checker;
use crate::vision::camera::{CameraModel, ImageLine};
use crate::vision::{Frame, GrayImage, VisionError};

/// Parameters of the perspective-line stage (config section `[vision.lines]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LineParams {
    /// Canny low threshold (Sobel 3×3 gradient units), in (0, canny_high].
    pub canny_low: f64,
    /// Canny high threshold (Sobel 3×3 gradient units), in [canny_low, 2000].
    pub canny_high: f64,
    /// Hough angle resolution, degrees, in (0, 5].
    pub hough_theta_deg: f64,
    /// Hough accumulator votes for a segment, in [5, 1000].
    pub hough_votes: u32,
    /// Shortest Hough segment, as a fraction of the image width, in (0, 1).
    pub hough_min_length_frac: f64,
    /// Largest gap bridged inside a Hough segment, as a fraction of the image width, in [0, 0.2].
    pub hough_max_gap_frac: f64,
    /// Rows above the horizon also searched, degrees of elevation, in [0, 20].
    pub roi_margin_deg: f64,
    /// Smallest |slope| of a floor–wall line, in (0, max_abs_slope).
    pub min_abs_slope: f64,
    /// Largest |slope| of a floor–wall line (steeper ones are door frames), in (min_abs_slope, 100].
    pub max_abs_slope: f64,
    /// Largest angular distance of the vanishing point from the horizon row, degrees, in (0, 20].
    pub vp_row_tolerance_deg: f64,
    /// Largest heading |θ₂| reported, degrees, in (0, 60].
    pub max_heading_deg: f64,
    /// Largest lateral offset |x̃₂| reported, metres (> 0).
    pub max_offset_m: f64,
    /// Distance within which two Hough segments belong to one line, pixels at 640 px width, in (0, 20].
    pub merge_distance_px: f64,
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
    /// Fewest inlier samples per line, in [3, 10000].
    pub min_inliers: u32,
    /// Smallest fraction of a line's samples that must be inliers, in (0, 1].
    pub min_inlier_fraction: f64,
    /// Largest RMS residual of a line fit, pixels at 640 px width, in (0, 10].
    pub max_rms_px: f64,
    /// Weight of the previous frame's vanishing point in choosing a pair: score loss per pixel of distance, ≥ 0.
    pub prior_weight: f64,
    /// Run the Hough acquisition at least every this many frames even while tracking, in [1, 1000].
    pub reacquire_every: u32,
}

impl Default for LineParams {
    fn default() -> Self {
        LineParams {
            canny_low: 60.0,
            canny_high: 150.0,
            hough_theta_deg: 0.5,
            hough_votes: 30,
            hough_min_length_frac: 0.05,
            hough_max_gap_frac: 0.01,
            roi_margin_deg: 2.0,
            min_abs_slope: 0.04,
            max_abs_slope: 8.0,
            vp_row_tolerance_deg: 5.0,
            max_heading_deg: 30.0,
            max_offset_m: 3.0,
            merge_distance_px: 4.0,
            acquire_search_px: 4.0,
            track_search_px: 8.0,
            sample_step_px: 2.0,
            vp_exclusion_px: 20.0,
            min_edge_gradient: 16.0,
            max_residual_px: 1.5,
            min_inliers: 12,
            min_inlier_fraction: 0.4,
            max_rms_px: 0.8,
            prior_weight: 0.5,
            reacquire_every: 25,
        }
    }
}

impl LineParams {
    /// Pushes a violation for every field out of its range or relation (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.check(
            self.canny_low.is_finite() && self.canny_low > 0.0 && self.canny_low <= self.canny_high,
            &k("canny_low"),
            self.canny_low,
            "must be > 0 and <= canny_high",
        );
        c.within(&k("canny_high"), self.canny_high, 1e-9, 2000.0);
        c.check(
            self.hough_theta_deg > 0.0 && self.hough_theta_deg <= 5.0,
            &k("hough_theta_deg"),
            self.hough_theta_deg,
            "must be within (0, 5]",
        );
        c.within_u64(&k("hough_votes"), u64::from(self.hough_votes), 5, 1000);
        c.check(
            self.hough_min_length_frac > 0.0 && self.hough_min_length_frac < 1.0,
            &k("hough_min_length_frac"),
            self.hough_min_length_frac,
            "must be within (0, 1)",
        );
        c.within(&k("hough_max_gap_frac"), self.hough_max_gap_frac, 0.0, 0.2);
        c.within(&k("roi_margin_deg"), self.roi_margin_deg, 0.0, 20.0);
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
        open(c, "vp_row_tolerance_deg", self.vp_row_tolerance_deg, 20.0);
        open(c, "max_heading_deg", self.max_heading_deg, 60.0);
        c.positive(&k("max_offset_m"), self.max_offset_m);
        open(c, "merge_distance_px", self.merge_distance_px, 20.0);
        c.within(&k("acquire_search_px"), self.acquire_search_px, 1.0, 30.0);
        c.within(&k("track_search_px"), self.track_search_px, 1.0, 60.0);
        c.within(&k("sample_step_px"), self.sample_step_px, 1.0, 20.0);
        c.within(&k("vp_exclusion_px"), self.vp_exclusion_px, 0.0, 200.0);
        open(c, "min_edge_gradient", self.min_edge_gradient, 255.0);
        open(c, "max_residual_px", self.max_residual_px, 10.0);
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

/// Why a frame gave no line measurement (or that it gave one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LineStatus {
    /// Both lines found and every check passed.
    Valid,
    /// The frame's size differs from the camera's.
    WrongSize,
    /// The horizon is not inside the image (no rows below it to search).
    NoHorizon,
    /// No left/right pair of candidate lines meeting on the horizon.
    NoPair,
    /// A line had too few inliers or too large a residual after refinement.
    PoorFit,
    /// The refined lines do not meet on the horizon row, or their slopes are implausible.
    Inconsistent,
    /// θ₂ or x̃₂ is beyond its configured limit.
    OutOfRange,
    /// OpenCV failed on this frame (logged).
    Failed,
}

/// The posture measurement of one frame: valid by construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineMeasurement {
    /// Left floor–wall line (m₁ < 0, b₁), pixels from the principal point.
    pub left: ImageLine,
    /// Right floor–wall line (m₂ > 0, b₂), pixels from the principal point.
    pub right: ImageLine,
    /// Vanishing point (x_v, y_v), pixels from the principal point (r_x right, r_y down).
    pub vanishing_point: Vector2<f64>,
    /// δ_x = −½ (b₁/m₁ + b₂/m₂), pixels.
    pub delta_x_px: f64,
    /// Heading θ₂ = atan(x_v / K₁) (eq. 20), radians, positive toward the right wall.
    pub heading_rad: f64,
    /// Lateral offset x̃₂ = cos θ₂ (δ_x − K₃ tan θ₂) / K₂ (eq. 21), metres, positive right of centre.
    pub lateral_offset_m: f64,
    /// Quality in (0, 1]: the smaller inlier fraction of the two lines times the closeness of the vanishing
    /// point to the horizon row (1 on it, 0 at the tolerance).
    pub quality: f64,
    /// Inlier samples on the left and right lines.
    pub inliers: [u32; 2],
    /// RMS residual of the left and right fits, pixels.
    pub rms_px: [f64; 2],
    /// Whether the lines were tracked from the previous frame (false: acquired by the Hough transform).
    pub tracked: bool,
}

/// The line stage's output for one frame: stamped, and carrying numbers only when valid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineEstimate {
    /// Capture time of the frame.
    pub stamp: Time,
    /// Sequence number of the frame.
    pub seq: u64,
    /// Outcome.
    pub status: LineStatus,
    /// The measurement; `Some` exactly when `status` is `Valid`.
    pub measurement: Option<LineMeasurement>,
}

impl LineEstimate {
    /// Whether the frame gave a valid measurement.
    pub fn valid(&self) -> bool {
        self.measurement.is_some()
    }
}

/// A line v = m u + c in pixel coordinates (u column, v row), with its edge polarity.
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
    sign: f64,
    inliers: u32,
    fraction: f64,
    rms: f64,
}

/// A group of collinear Hough segments.
#[derive(Debug, Clone, Copy)]
struct Cluster {
    line: PixLine,
    support: f64,
}

/// Hough candidates refined per side during acquisition.
const CANDIDATES: usize = 5;

/// State carried between frames.
#[derive(Debug, Clone, Copy)]
struct Prior {
    left: Fit,
    right: Fit,
    vp_u: f64,
    since_acquire: u32,
}

/// The perspective-line detector; keeps its buffers and the previous frame's lines.
pub struct LineDetector {
    params: LineParams,
    camera: CameraModel,
    /// Pixel-size parameters scaled from 640 px width to this image.
    scale: f64,
    edges: Mat,
    segments: Vector<Vec4i>,
    left: Vec<Cluster>,
    right: Vec<Cluster>,
    left_fits: Vec<Fit>,
    right_fits: Vec<Fit>,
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
    /// A detector for frames of `camera`; fails on parameters out of range.
    pub fn new(params: &LineParams, camera: &CameraModel) -> Result<LineDetector, VisionError> {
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
            scale: w as f64 / 640.0,
            edges: Mat::default(),
            segments: Vector::new(),
            left: Vec::with_capacity(64),
            right: Vec::with_capacity(64),
            left_fits: Vec::with_capacity(CANDIDATES),
            right_fits: Vec::with_capacity(CANDIDATES),
            pts: Vec::with_capacity(1024),
            prior: None,
        })
    }

    /// The camera model in use.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// Forgets the previous frame (the next frame is acquired from scratch).
    pub fn reset(&mut self) {
        self.prior = None;
    }

    /// Measures one frame.
    pub fn process(&mut self, frame: &Frame) -> LineEstimate {
        let (status, measurement) = match self.measure(&frame.image) {
            Ok(m) => (LineStatus::Valid, Some(m)),
            Err(s) => (s, None),
        };
        LineEstimate {
            stamp: frame.stamp,
            seq: frame.seq,
            status,
            measurement,
        }
    }

    /// Measures one image, acquiring from scratch (no tracking, no prior; the prior is left untouched).
    pub fn measure_once(&mut self, img: &GrayImage) -> Result<LineMeasurement, LineStatus> {
        let saved = self.prior.take();
        let r = self.measure(img);
        self.prior = saved;
        r
    }

    fn horizon_v(&self) -> f64 {
        self.camera.principal_point().y + self.camera.horizon_ry_px()
    }

    fn measure(&mut self, img: &GrayImage) -> Result<LineMeasurement, LineStatus> {
        let (w, h) = self.camera.image_size();
        if (img.width(), img.height()) != (w, h) {
            self.prior = None;
            return Err(LineStatus::WrongSize);
        }
        let hz = self.horizon_v();
        if !(hz > -(h as f64) && hz < h as f64 - 8.0) {
            self.prior = None;
            return Err(LineStatus::NoHorizon);
        }
        if let Some(p) = self.prior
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
        let r = self.acquire(img);
        if r.is_err() {
            self.prior = None;
        }
        r
    }

    /// Hough acquisition, pair choice and refinement.
    fn acquire(&mut self, img: &GrayImage) -> Result<LineMeasurement, LineStatus> {
        let h = self.camera.image_size().1;
        let f = self.camera.focal_px();
        let hz = self.horizon_v();
        let margin = f * self.params.roi_margin_deg.to_radians().tan();
        let top = (hz - margin).floor().clamp(0.0, h as f64 - 8.0) as i32;
        if let Err(e) = self.hough(img, top) {
            tracing::warn!("line stage: {e}");
            return Err(LineStatus::Failed);
        }
        self.cluster(hz);
        let search = self.params.acquire_search_px * self.scale;
        let unknown = |line| Fit {
            line,
            sign: 0.0,
            inliers: 0,
            fraction: 0.0,
            rms: 0.0,
        };
        // Refine the strongest candidates of each side on their own; the edge evidence then decides.
        self.left_fits.clear();
        self.right_fits.clear();
        for is_left in [true, false] {
            let n = if is_left {
                self.left.len()
            } else {
                self.right.len()
            };
            for i in 0..n.min(CANDIDATES) {
                let cl = if is_left { self.left[i] } else { self.right[i] };
                let vp_u = (hz - cl.line.c) / cl.line.m;
                if let Ok(fit) = self.refine(img, unknown(cl.line), vp_u, search, is_left) {
                    if is_left {
                        self.left_fits.push(fit);
                    } else {
                        self.right_fits.push(fit);
                    }
                }
            }
        }
        let prior_u = self.prior.map(|p| p.vp_u);
        let cx = self.camera.principal_point().x;
        let mut best: Option<(f64, LineMeasurement, Fit, Fit)> = None;
        for l in &self.left_fits {
            for r in &self.right_fits {
                let Ok(m) = self.derive(l, r, false) else {
                    continue;
                };
                let (a, b) = (f64::from(l.inliers), f64::from(r.inliers));
                let mut score = a.min(b) + 0.25 * (a + b);
                if let Some(pu) = prior_u {
                    score -= self.params.prior_weight * (m.vanishing_point.x + cx - pu).abs();
                }
                if best.as_ref().is_none_or(|(s, ..)| score > *s) {
                    best = Some((score, m, *l, *r));
                }
            }
        }
        let Some((_, m, l, r)) = best else {
            return Err(if self.left_fits.is_empty() || self.right_fits.is_empty() {
                LineStatus::NoPair
            } else {
                LineStatus::Inconsistent
            });
        };
        // Final pass over the pair's own extent (samples limited by their common vanishing point).
        match self.fit_pair(img, l, r, search, false) {
            Ok(m2) => Ok(m2),
            Err(_) => {
                self.prior = Some(Prior {
                    left: l,
                    right: r,
                    vp_u: m.vanishing_point.x + cx,
                    since_acquire: 0,
                });
                Ok(m)
            }
        }
    }

    fn hough(&mut self, img: &GrayImage, top: i32) -> Result<(), VisionError> {
        let (w, h) = self.camera.image_size();
        let mat = img.as_mat()?;
        let roi = Mat::roi(&mat, Rect::new(0, top, w as i32, h as i32 - top))
            .map_err(VisionError::cv("line stage: region below the horizon"))?;
        imgproc::canny(
            &roi,
            &mut self.edges,
            self.params.canny_low,
            self.params.canny_high,
            3,
            false,
        )
        .map_err(VisionError::cv("line stage: Canny"))?;
        imgproc::hough_lines_p(
            &self.edges,
            &mut self.segments,
            1.0,
            self.params.hough_theta_deg.to_radians(),
            self.params.hough_votes as i32,
            self.params.hough_min_length_frac * w as f64,
            self.params.hough_max_gap_frac * w as f64,
        )
        .map_err(VisionError::cv("line stage: HoughLinesP"))?;
        // Back to full-image rows.
        for i in 0..self.segments.len() {
            if let Ok(mut s) = self.segments.get(i) {
                s[1] += top;
                s[3] += top;
                let _ = self.segments.set(i, s);
            }
        }
        Ok(())
    }

    /// Groups the Hough segments by side into collinear clusters sorted by support (total length).
    fn cluster(&mut self, hz: f64) {
        self.left.clear();
        self.right.clear();
        let p = &self.params;
        let merge = p.merge_distance_px * self.scale;
        for s in self.segments.iter() {
            let (u1, v1, u2, v2) = (
                f64::from(s[0]),
                f64::from(s[1]),
                f64::from(s[2]),
                f64::from(s[3]),
            );
            let du = u2 - u1;
            if du.abs() < 1.0 {
                continue;
            }
            let m = (v2 - v1) / du;
            if !(m.abs() >= p.min_abs_slope && m.abs() <= p.max_abs_slope) {
                continue;
            }
            // Both ends below the horizon (ceiling lines and their reflections above it never qualify).
            if v1.min(v2) < hz - merge {
                continue;
            }
            let line = PixLine { m, c: v1 - m * u1 };
            let len = du.hypot(v2 - v1);
            let list = if m < 0.0 {
                &mut self.left
            } else {
                &mut self.right
            };
            let norm = (1.0 + m * m).sqrt();
            let near = |cl: &Cluster| {
                let n = (1.0 + cl.line.m * cl.line.m).sqrt();
                let d1 = (cl.line.v_at(u1) - v1).abs() / n;
                let d2 = (cl.line.v_at(u2) - v2).abs() / n;
                d1.max(d2) <= merge && ((cl.line.m - m) / (n * norm)).abs() < 0.05
            };
            match list.iter_mut().find(|cl| near(cl)) {
                Some(cl) => cl.support += len,
                None => {
                    if list.len() < list.capacity() {
                        list.push(Cluster { line, support: len });
                    }
                }
            }
        }
        let by_support = |a: &Cluster, b: &Cluster| b.support.total_cmp(&a.support);
        self.left.sort_by(by_support);
        self.right.sort_by(by_support);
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
        let l = self.refine(img, left, vp_u, search, true)?;
        let r = self.refine(img, right, vp_u, search, false)?;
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
            let (_, sum) = self.collect(img, guess.line, 0.0, vp_u, search, is_left)?;
            if sum >= 0.0 { 1.0 } else { -1.0 }
        } else {
            guess.sign
        };
        let (sampled, _) = self.collect(img, guess.line, sign, vp_u, search, is_left)?;
        let p = &self.params;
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
            sign,
            inliers,
            fraction,
            rms,
        })
    }

    /// Collects sub-pixel edge points of polarity `sign` (0: either) across `line` into `self.pts`, as
    /// (u, v) for shallow lines and (v, u) for steep ones; returns the samples tried and the sum of the
    /// found edges' signs.
    fn collect(
        &mut self,
        img: &GrayImage,
        line: PixLine,
        sign: f64,
        vp_u: f64,
        search: f64,
        is_left: bool,
    ) -> Result<(u32, f64), LineStatus> {
        let p = &self.params;
        let (w, h) = (img.width(), img.height());
        let hz = self.horizon_v();
        let step = (p.sample_step_px * self.scale).max(1.0);
        let excl = p.vp_exclusion_px * self.scale;
        let half = search.ceil().max(1.0) as isize;
        let m = line.m;
        let steep = m.abs() > 1.0;
        self.pts.clear();
        let mut sampled = 0u32;
        let mut sign_sum = 0.0;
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
            let off = (best_k as isize - half - 1) as f64 + frac;
            sign_sum += b.signum();
            if steep {
                self.pts.push((v0, ui as f64 + off));
            } else {
                self.pts.push((ui as f64, vi as f64 + off));
            }
        }
        Ok((sampled, sign_sum))
    }

    /// Checks the refined pair and computes the vanishing point, δ_x, θ₂ and x̃₂.
    fn derive(&self, l: &Fit, r: &Fit, tracked: bool) -> Result<LineMeasurement, LineStatus> {
        let p = &self.params;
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
        let f = self.camera.focal_px();
        let tol = f * p.vp_row_tolerance_deg.to_radians().tan();
        let dev = (vp.y - self.camera.horizon_ry_px()).abs();
        if dev > tol {
            return Err(LineStatus::Inconsistent);
        }
        let delta_x = -0.5 * (left.b / left.m + right.b / right.m);
        let heading = self.camera.heading_from_vanishing_x(vp.x);
        let offset = self.camera.offset_from_delta(delta_x, heading);
        if !(heading.is_finite()
            && offset.is_finite()
            && heading.abs() <= p.max_heading_deg.to_radians()
            && offset.abs() <= p.max_offset_m)
        {
            return Err(LineStatus::OutOfRange);
        }
        let quality = (l.fraction.min(r.fraction) * (1.0 - dev / tol)).clamp(1e-6, 1.0);
        Ok(LineMeasurement {
            left,
            right,
            vanishing_point: vp,
            delta_x_px: delta_x,
            heading_rad: heading,
            lateral_offset_m: offset,
            quality,
            inliers: [l.inliers, r.inliers],
            rms_px: [l.rms, r.rms],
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
            canny_low: 300.0,
            min_inliers: 1,
            ..LineParams::default()
        };
        bad.check("vision.lines", &mut c);
        let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(keys, ["vision.lines.canny_low", "vision.lines.min_inliers"]);
    }
}
