//! Lateral optical flow (paper section IV.A): two symmetric image windows at r_x1 = −r, r_x2 = +r (window 1
//! on the left, window 2 on the right; ω_f is symmetric in the two), pyramidal Lucas–Kanade between
//! consecutive frames, and the flow-based rotation estimate of method.md,
//! ω_f = −(ṙ_x1 + ṙ_x2) / (2 (λ + r²/λ)).
//!
//! Features are tracked from frame to frame; a window is topped up with new Shi–Tomasi corners only when
//! tracks are lost (features leave the window as the robot moves, or fail the forward–backward check).
//! Corners must have real texture around them (a patch contrast threshold), so a plain wall gives no
//! features and the window reports itself invalid. Each window's flow is the median of its good tracks'
//! horizontal displacements over the frame interval, with their median absolute deviation as spread.
//!
//! A tracked feature's search starts from its own last displacement (constant velocity), so a shallow
//! pyramid (`lk_tracked_levels`) finds it; a new feature starts from the window's last median flow and
//! searches the whole pyramid (`lk_levels`). When most of a window's tracked features fail from their
//! predictions (the motion changed at once), the window is tracked again with the whole pyramid
//! ([`FlowTracker::windows_retracked`] counts it).
//!
//! Units: flows in pixels per second (`*_px_s`) and in sensor metres per second (`rdot_m_s`, pixels ÷ α_x,
//! the paper's units); ω in rad/s, positive clockwise seen from above (method.md).

mod params;
mod track;

use opencv::core::{Mat, Point2f, Rect, Size, TermCriteria, Vector};
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::Time;
use crate::vision::camera::CameraModel;
use crate::vision::{Frame, VisionError};

pub use params::{FlowParams, MIN_WINDOW_PX};

/// Outcome of the flow stage for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowStatus {
    /// Both windows have enough good tracks.
    Valid,
    /// The first frame (or the first after a reset): nothing to compare with yet.
    FirstFrame,
    /// The interval since the previous frame is not positive or too long (tracks restarted).
    BadInterval,
    /// The frame's size differs from the camera's.
    WrongSize,
    /// A window has too few good tracks (a textureless wall, or everything lost).
    TooFewTracks,
    /// OpenCV failed on this frame (logged).
    Failed,
}

/// One window's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowFlow {
    /// r_x of the window's centre, pixels (−r for window 1, +r for window 2).
    pub r_x_px: f64,
    /// Good tracks this frame (passed LK and the forward–backward check).
    pub tracks: u32,
    /// Median horizontal flow, pixels per second; `None` with too few tracks.
    pub flow_px_s: Option<f64>,
    /// Median absolute deviation of the tracks' flows, pixels per second (0 when invalid).
    pub spread_px_s: f64,
}

/// The flow stage's output for one frame: stamped; the rates are `Some` only when valid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlowEstimate {
    /// Capture time of the frame.
    #[serde(skip)]
    pub stamp: Time,
    /// Sequence number of the frame.
    pub seq: u64,
    /// Interval since the previous frame, seconds (0 on the first frame).
    pub dt_s: f64,
    /// Outcome.
    pub status: FlowStatus,
    /// TrackWindow 1 (left, r_x1 = −r) and window 2 (right, r_x2 = +r).
    pub windows: [WindowFlow; 2],
    /// (ṙ_x1, ṙ_x2) in sensor metres per second (pixels ÷ α_x); `Some` exactly when `status` is `Valid`.
    pub rdot_m_s: Option<[f64; 2]>,
    /// ω_f = −(ṙ_x1 + ṙ_x2) / (2 (λ + r²/λ)), rad/s; `Some` exactly when `status` is `Valid`.
    pub omega_f_rad_s: Option<f64>,
    /// Quality in [0, 1]: the smaller window's good-track count over `max_features`, times
    /// 1 / (1 + spread / (|flow| + 1 px/s)) of the noisier window; 0 when invalid.
    pub quality: f64,
}

impl FlowEstimate {
    /// Whether the frame gave a valid flow measurement.
    pub fn valid(&self) -> bool {
        self.omega_f_rad_s.is_some()
    }
}

/// One tracked feature's last displacement, full-image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Track {
    /// Position in the previous frame (u, v).
    pub from: [f32; 2],
    /// Position in this frame (u, v).
    pub to: [f32; 2],
}

/// Per-window tracking state and reused buffers.
struct TrackWindow {
    /// The window itself, full-image pixels.
    rect: Rect,
    /// The window plus the search margin: the crop LK runs on.
    crop: Rect,
    r_x: f64,
    /// Current features, crop coordinates: the ones tracked over the last interval first (as many as
    /// `velocity` holds), then the ones detected since.
    pts: Vector<Point2f>,
    /// The tracked features' displacements over the last interval, crop pixels per second (their
    /// forward search starts from them).
    velocity: Vec<[f32; 2]>,
    /// The next frame's `velocity`, built while tracking.
    next_velocity: Vec<[f32; 2]>,
    /// Which of `pts` passed this interval's checks.
    good: Vec<bool>,
    /// One group of features for a pass of its own, with its results.
    sub_pts: Vector<Point2f>,
    sub_next: Vector<Point2f>,
    sub_status: Vector<u8>,
    next: Vector<Point2f>,
    back: Vector<Point2f>,
    status: Vector<u8>,
    back_status: Vector<u8>,
    err: Vector<f32>,
    corners: Vector<Point2f>,
    flows: Vec<f64>,
    tracks: Vec<Track>,
    /// Pyramids (with derivatives) of the crop in the previous and the current frame.
    prev_pyr: Vector<Mat>,
    cur_pyr: Vector<Mat>,
    /// Horizontal flow of the last interval, pixels per second (the search starts from it), 0 if unknown.
    predicted_px_s: f64,
}

impl TrackWindow {
    /// Forgets every feature (tracked or new).
    fn clear_features(&mut self) {
        self.pts.clear();
        self.velocity.clear();
    }

    /// How many of `pts` (the first) were tracked over the last interval.
    fn tracked(&self) -> usize {
        self.velocity.len().min(self.pts.len())
    }
}

/// The lateral-flow tracker; keeps the previous frame, the features and its buffers.
pub struct FlowTracker {
    params: FlowParams,
    camera: CameraModel,
    windows: [TrackWindow; 2],
    prev: Option<Frame>,
    win: Size,
    criteria: TermCriteria,
    scale: f64,
    detected: u64,
    retracked: u64,
}

impl std::fmt::Debug for FlowTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlowTracker")
            .field("params", &self.params)
            .field("camera", &self.camera)
            .finish_non_exhaustive()
    }
}

impl FlowTracker {
    /// A tracker for frames of `camera`; fails on parameters out of range, or windows outside the
    /// image or under [`MIN_WINDOW_PX`] a side once scaled to it.
    pub fn new(params: &FlowParams, camera: &CameraModel) -> Result<FlowTracker, VisionError> {
        let mut c = Checker::default();
        params.check("flow", &mut c);
        if let Some(v) = c.violations.first() {
            return Err(VisionError::Invalid(format!(
                "{} = {}: {}",
                v.key, v.value, v.rule
            )));
        }
        let (w, h) = camera.image_size();
        let s = w as f64 / 640.0;
        let pp = camera.principal_point();
        let make = |sign: f64| -> Result<TrackWindow, VisionError> {
            let r_x = sign * params.window_offset_px * s;
            let (ww, wh) = (params.window_width_px * s, params.window_height_px * s);
            let (u0, v0) = (
                pp.x + r_x - ww / 2.0,
                pp.y + params.window_center_y_px * s - wh / 2.0,
            );
            let clip = |a: f64, b: f64, lo: f64, hi: f64| (a.max(lo), b.min(hi));
            let (ua, ub) = clip(u0, u0 + ww, 0.0, w as f64);
            let (va, vb) = clip(v0, v0 + wh, 0.0, h as f64);
            if ww < MIN_WINDOW_PX || wh < MIN_WINDOW_PX {
                return Err(VisionError::Invalid(format!(
                    "flow window at r_x = {r_x:.0} px is {ww:.1}×{wh:.1} px in the {w}×{h} image \
                     (sized for 640 px and scaled): under {MIN_WINDOW_PX} px a side"
                )));
            }
            if ub - ua < MIN_WINDOW_PX || vb - va < MIN_WINDOW_PX {
                return Err(VisionError::Invalid(format!(
                    "flow window at r_x = {r_x:.0} px is outside the {w}×{h} image"
                )));
            }
            let rect = Rect::new(ua as i32, va as i32, (ub - ua) as i32, (vb - va) as i32);
            // The crop holds the motion searched for plus an LK window on each side.
            let lk = f64::from(params.lk_window_px);
            let (mx, my) = (
                params.max_motion_px * s + lk,
                params.max_vertical_motion_px * s + lk,
            );
            let (ca, cb) = clip(ua - mx, ub + mx, 0.0, w as f64);
            let (cc, cd) = clip(va - my, vb + my, 0.0, h as f64);
            let crop = Rect::new(ca as i32, cc as i32, (cb - ca) as i32, (cd - cc) as i32);
            let n = params.max_features as usize;
            Ok(TrackWindow {
                rect,
                crop,
                r_x,
                pts: Vector::with_capacity(n),
                velocity: Vec::with_capacity(n),
                next_velocity: Vec::with_capacity(n),
                good: Vec::with_capacity(n),
                sub_pts: Vector::with_capacity(n),
                sub_next: Vector::with_capacity(n),
                sub_status: Vector::with_capacity(n),
                next: Vector::with_capacity(n),
                back: Vector::with_capacity(n),
                status: Vector::with_capacity(n),
                back_status: Vector::with_capacity(n),
                err: Vector::with_capacity(n),
                corners: Vector::with_capacity(n),
                flows: Vec::with_capacity(n),
                tracks: Vec::with_capacity(n),
                predicted_px_s: 0.0,
                prev_pyr: Vector::new(),
                cur_pyr: Vector::new(),
            })
        };
        let lk = params.lk_window_px as i32;
        Ok(FlowTracker {
            params: params.clone(),
            camera: camera.clone(),
            windows: [make(-1.0)?, make(1.0)?],
            prev: None,
            win: Size::new(lk, lk),
            criteria: TermCriteria::new(
                opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
                params.lk_iterations as i32,
                params.lk_epsilon_px,
            )
            .map_err(VisionError::cv("flow: LK termination criteria"))?,
            scale: s,
            detected: 0,
            retracked: 0,
        })
    }

    /// The window rectangles (x, y, width, height), full-image pixels: left, right.
    pub fn window_rects(&self) -> [[i32; 4]; 2] {
        self.windows
            .each_ref()
            .map(|w| [w.rect.x, w.rect.y, w.rect.width, w.rect.height])
    }

    /// The good tracks of the last frame in window `i` (0 left, 1 right).
    pub fn last_tracks(&self, i: usize) -> &[Track] {
        self.windows.get(i).map_or(&[], |w| w.tracks.as_slice())
    }

    /// Features detected since the tracker was made (tracking re-detects only what is lost).
    pub fn features_detected(&self) -> u64 {
        self.detected
    }

    /// Windows tracked again with the whole pyramid since the tracker was made: their tracked
    /// features mostly failed from their constant-velocity prediction (a sudden change of motion).
    pub fn windows_retracked(&self) -> u64 {
        self.retracked
    }

    /// Forgets the previous frame and every feature.
    pub fn reset(&mut self) {
        self.prev = None;
        for w in &mut self.windows {
            w.clear_features();
            w.tracks.clear();
            w.predicted_px_s = 0.0;
        }
    }

    /// Measures the flow between the previous frame and `frame`, then keeps `frame` for the next call.
    pub fn process(&mut self, frame: &Frame) -> FlowEstimate {
        let mut est = FlowEstimate {
            stamp: frame.stamp,
            seq: frame.seq,
            dt_s: 0.0,
            status: FlowStatus::FirstFrame,
            windows: self.windows.each_ref().map(|w| WindowFlow {
                r_x_px: w.r_x,
                tracks: 0,
                flow_px_s: None,
                spread_px_s: 0.0,
            }),
            rdot_m_s: None,
            omega_f_rad_s: None,
            quality: 0.0,
        };
        for w in &mut self.windows {
            w.tracks.clear();
        }
        if (frame.image.width(), frame.image.height()) != self.camera.image_size() {
            self.reset();
            est.status = FlowStatus::WrongSize;
            return est;
        }
        let prev = self.prev.replace(frame.clone());
        if let Err(e) = self.build_pyramids(&frame.image) {
            tracing::warn!("flow stage: {e}");
            self.reset();
            est.status = FlowStatus::Failed;
            return est;
        }
        let result = match prev {
            None => Ok(FlowStatus::FirstFrame),
            Some(p) => {
                let dt = frame.stamp.saturating_since(p.stamp).as_secs_f64();
                est.dt_s = dt;
                if frame.stamp <= p.stamp || dt > self.params.max_interval_s {
                    for w in &mut self.windows {
                        w.clear_features();
                        w.predicted_px_s = 0.0;
                    }
                    Ok(FlowStatus::BadInterval)
                } else {
                    self.track(dt, &mut est)
                }
            }
        };
        let status = match result {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("flow stage: {e}");
                for w in &mut self.windows {
                    w.clear_features();
                    w.predicted_px_s = 0.0;
                }
                FlowStatus::Failed
            }
        };
        // Top up the windows on this frame for the next interval.
        if let Err(e) = self.detect(&frame.image) {
            tracing::warn!("flow stage: {e}");
        }
        for w in &mut self.windows {
            std::mem::swap(&mut w.prev_pyr, &mut w.cur_pyr);
        }
        est.status = status;
        if status == FlowStatus::Valid {
            let f = self.camera.focal_px();
            let r = self.params.window_offset_px * self.scale;
            let (a, b) = (
                est.windows[0].flow_px_s.unwrap_or(0.0),
                est.windows[1].flow_px_s.unwrap_or(0.0),
            );
            let alpha = self.camera.params().alpha_x_px_per_m;
            est.rdot_m_s = Some([a / alpha, b / alpha]);
            est.omega_f_rad_s = Some(-(a + b) / (2.0 * (f + r * r / f)));
            let q = |w: &WindowFlow| {
                let n = f64::from(w.tracks) / f64::from(self.params.max_features);
                let flow = w.flow_px_s.unwrap_or(0.0).abs();
                (n.min(1.0), 1.0 / (1.0 + w.spread_px_s / (flow + 1.0)))
            };
            let (q0, q1) = (q(&est.windows[0]), q(&est.windows[1]));
            est.quality = (q0.0.min(q1.0) * q0.1.min(q1.1)).clamp(0.0, 1.0);
        }
        est
    }
}
