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
//!    intersection within `vp_agreement_deg` (or 2.5 σ) of the consensus point.
//! 6. **Joint fit** (`joint.rs`): the pair that passed is refitted through one common point, with the
//!    consensus point as a prior on it, and checked again; the measurement is the joint fit's. The
//!    pitch γ̂ comes from that point's row and replaces the configured γ in K₁, K₂, K₃; |θ₂| and |x̃₂|
//!    within limits.
//!
//! Heading and lateral offset have their own validity: a valid consensus point without floor–wall lines
//! (an open-plan hall, a door on both sides) still gives θ₂ and γ̂ ([`LineMeasurement::lines`] is `None`);
//! the fusion then uses the heading alone.
//!
//! Lines are reported as r_y = m r_x + b with r in pixels from the principal point (r_x right, r_y down):
//! the paper's image coordinates times α (divide b by α for metres on the sensor; m is dimensionless).

mod joint;
mod params;
mod rays;
mod refine;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::Time;
use crate::vision::camera::{CameraModel, ImageLine};
use crate::vision::vanishing::{
    VanishingParams, VanishingPointFinder, VanishingResult, VanishingStatus,
};
use crate::vision::{Frame, GrayImage, VisionError};

pub use params::LineParams;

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
    /// The last successful `refine`'s inlier edge points, (u, v) pixels.
    fit_pts: Vec<(f64, f64)>,
    /// The inlier edge points of the pair being fitted, left and right, (u, v) pixels.
    pair_pts: [Vec<(f64, f64)>; 2],
    /// A third buffer for `fit_pair`'s swaps (no allocation per frame).
    spare_pts: Vec<(f64, f64)>,
    /// The a-priori direction error of a straight building edge, radians
    /// (`vision.vanishing.line_angle_sigma_deg`).
    line_angle_sigma: f64,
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
            fit_pts: Vec::with_capacity(1024),
            pair_pts: [Vec::with_capacity(1024), Vec::with_capacity(1024)],
            spare_pts: Vec::with_capacity(1024),
            line_angle_sigma: vanishing.line_angle_sigma_deg.to_radians(),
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
}

#[cfg(test)]
mod tests {
    use super::refine::robust_fit;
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
