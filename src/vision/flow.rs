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
//! Units: flows in pixels per second (`*_px_s`) and in sensor metres per second (`rdot_m_s`, pixels ÷ α_x,
//! the paper's units); ω in rad/s, positive clockwise seen from above (method.md).

use opencv::core::{Mat, Point2f, Rect, Size, TermCriteria, Vector};
use opencv::{imgproc, video};
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::Time;
use crate::vision::camera::CameraModel;
use crate::vision::{Frame, GrayImage, VisionError};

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
    /// Lucas–Kanade iterations per level, in [1, 100].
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
            lk_iterations: 20,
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
    /// Current features, crop coordinates.
    pts: Vector<Point2f>,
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

    /// Forgets the previous frame and every feature.
    pub fn reset(&mut self) {
        self.prev = None;
        for w in &mut self.windows {
            w.pts.clear();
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
                        w.pts.clear();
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
                    w.pts.clear();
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

    /// Builds each window's crop pyramid of `img` (with derivatives, copied: no reference to `img` kept).
    fn build_pyramids(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let mat = img.as_mat()?;
        for w in &mut self.windows {
            let crop = Mat::roi(&mat, w.crop).map_err(VisionError::cv("flow: crop"))?;
            video::build_optical_flow_pyramid(
                &crop,
                &mut w.cur_pyr,
                self.win,
                self.params.lk_levels as i32,
                true,
                opencv::core::BORDER_REFLECT_101,
                opencv::core::BORDER_CONSTANT,
                false,
            )
            .map_err(VisionError::cv("flow: pyramid"))?;
        }
        Ok(())
    }

    /// LK from the previous to the current pyramids in both windows; fills the windows' results.
    fn track(&mut self, dt: f64, est: &mut FlowEstimate) -> Result<FlowStatus, VisionError> {
        let p = &self.params;
        let fb = p.max_fb_error_px * self.scale;
        let mut all_ok = true;
        for (w, out) in self.windows.iter_mut().zip(est.windows.iter_mut()) {
            w.flows.clear();
            if !w.pts.is_empty() {
                // Start both searches from the last interval's flow (fast turns move tens of pixels).
                let shift = (w.predicted_px_s * dt) as f32;
                w.next.clear();
                for q in w.pts.iter() {
                    w.next.push(Point2f::new(q.x + shift, q.y));
                }
                video::calc_optical_flow_pyr_lk(
                    &w.prev_pyr,
                    &w.cur_pyr,
                    &w.pts,
                    &mut w.next,
                    &mut w.status,
                    &mut w.err,
                    self.win,
                    p.lk_levels as i32,
                    self.criteria,
                    video::OPTFLOW_USE_INITIAL_FLOW,
                    1e-4,
                )
                .map_err(VisionError::cv("flow: LK forward"))?;
                // The backward check starts from the forward tracks' median displacement, so a shallow
                // pyramid suffices for it.
                w.flows.clear();
                for i in 0..w.pts.len() {
                    if let (Ok(1), Ok(a), Ok(b)) = (w.status.get(i), w.pts.get(i), w.next.get(i)) {
                        w.flows.push(f64::from(b.x - a.x));
                    }
                }
                let back_shift = if w.flows.is_empty() {
                    shift
                } else {
                    median(&mut w.flows) as f32
                };
                w.flows.clear();
                w.back.clear();
                for q in w.next.iter() {
                    w.back.push(Point2f::new(q.x - back_shift, q.y));
                }
                video::calc_optical_flow_pyr_lk(
                    &w.cur_pyr,
                    &w.prev_pyr,
                    &w.next,
                    &mut w.back,
                    &mut w.back_status,
                    &mut w.err,
                    self.win,
                    p.lk_back_levels.min(p.lk_levels) as i32,
                    self.criteria,
                    video::OPTFLOW_USE_INITIAL_FLOW,
                    1e-4,
                )
                .map_err(VisionError::cv("flow: LK backward"))?;
                let (ox, oy) = (w.crop.x as f32, w.crop.y as f32);
                let (rx0, ry0) = ((w.rect.x - w.crop.x) as f32, (w.rect.y - w.crop.y) as f32);
                let (rx1, ry1) = (rx0 + w.rect.width as f32, ry0 + w.rect.height as f32);
                let mut kept = 0usize;
                for i in 0..w.pts.len() {
                    let (Ok(p0), Ok(p1), Ok(pb), Ok(s1), Ok(s2)) = (
                        w.pts.get(i),
                        w.next.get(i),
                        w.back.get(i),
                        w.status.get(i),
                        w.back_status.get(i),
                    ) else {
                        continue;
                    };
                    let fb_err = f64::from((pb.x - p0.x).hypot(pb.y - p0.y));
                    if s1 == 0 || s2 == 0 || fb_err.is_nan() || fb_err > fb {
                        continue;
                    }
                    w.flows.push(f64::from(p1.x - p0.x) / dt);
                    w.tracks.push(Track {
                        from: [p0.x + ox, p0.y + oy],
                        to: [p1.x + ox, p1.y + oy],
                    });
                    // Keep features still inside the window for the next frame.
                    if p1.x >= rx0 && p1.x < rx1 && p1.y >= ry0 && p1.y < ry1 {
                        let _ = w.pts.set(kept, p1);
                        kept += 1;
                    }
                }
                while w.pts.len() > kept {
                    let _ = w.pts.remove(w.pts.len() - 1);
                }
            }
            out.tracks = w.flows.len() as u32;
            if w.flows.len() >= 3 {
                w.predicted_px_s = median(&mut w.flows);
            } else {
                w.predicted_px_s = 0.0;
            }
            if w.flows.len() >= p.min_tracks as usize {
                let med = median(&mut w.flows);
                for v in w.flows.iter_mut() {
                    *v = (*v - med).abs();
                }
                out.flow_px_s = Some(med);
                out.spread_px_s = median(&mut w.flows);
            } else {
                all_ok = false;
            }
        }
        Ok(if all_ok {
            FlowStatus::Valid
        } else {
            FlowStatus::TooFewTracks
        })
    }

    /// Tops each window up with textured Shi–Tomasi corners (all anew in the baseline mode).
    fn detect(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let p = &self.params;
        let mat = img.as_mat()?;
        let max = p.max_features as usize;
        let min_d = p.min_feature_distance_px * self.scale;
        for w in &mut self.windows {
            if p.redetect_every_frame {
                w.pts.clear();
            }
            if w.pts.len() as f64 >= p.redetect_fraction * max as f64 {
                continue;
            }
            let roi = Mat::roi(&mat, w.rect).map_err(VisionError::cv("flow: window"))?;
            imgproc::good_features_to_track(
                &roi,
                &mut w.corners,
                max as i32,
                p.corner_quality,
                min_d,
                &opencv::core::no_array(),
                3,
                false,
                0.04,
            )
            .map_err(VisionError::cv("flow: corners"))?;
            let (dx, dy) = ((w.rect.x - w.crop.x) as f32, (w.rect.y - w.crop.y) as f32);
            for c in w.corners.iter() {
                if w.pts.len() >= max {
                    break;
                }
                let (u, v) = (c.x + w.rect.x as f32, c.y + w.rect.y as f32);
                if patch_std(img, u, v) < p.min_patch_contrast {
                    continue;
                }
                let q = Point2f::new(c.x + dx, c.y + dy);
                let far = w
                    .pts
                    .iter()
                    .all(|o| f64::from((o.x - q.x).hypot(o.y - q.y)) >= min_d);
                if far {
                    w.pts.push(q);
                    self.detected += 1;
                }
            }
        }
        Ok(())
    }
}

/// Standard deviation of the 7×7 patch around (u, v); 0 outside the image.
fn patch_std(img: &GrayImage, u: f32, v: f32) -> f64 {
    let (uc, vc) = (u.round() as isize, v.round() as isize);
    let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
    for dv in -3..=3 {
        for du in -3..=3 {
            let (x, y) = (uc + du, vc + dv);
            if x < 0 || y < 0 {
                continue;
            }
            if let Some(g) = img.get(x as usize, y as usize) {
                let g = f64::from(g);
                s += g;
                s2 += g * g;
                n += 1.0;
            }
        }
    }
    if n < 2.0 {
        return 0.0;
    }
    let mean = s / n;
    (s2 / n - mean * mean).max(0.0).sqrt()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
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

    #[test]
    fn patch_contrast_separates_texture_from_flat() {
        let flat = GrayImage::filled(20, 20, 100);
        assert_eq!(patch_std(&flat, 10.0, 10.0), 0.0);
        let checker = GrayImage::new(
            20,
            20,
            (0..400)
                .map(|i| if (i % 20 + i / 20) % 2 == 0 { 0 } else { 200 })
                .collect(),
        )
        .unwrap();
        assert!((patch_std(&checker, 10.0, 10.0) - 100.0).abs() < 2.1);
    }
}
