//! `agvd inspect IMAGE [IMAGE2] [--focal PX] [--center CX,CY] [--out annotated.png]`: runs the line stage on
//! one image (and the flow stage from IMAGE to IMAGE2), returns the JSON report and writes an annotated PNG
//! (the chosen lines, the horizon, the vanishing point, the flow windows and track vectors).
//!
//! The camera is the config's `[vision.camera]`, with the image's own size: when the image is not the
//! configured size, the focal length and principal point are scaled with the width and height, unless
//! `focal_px` / `center_px` override them (a photograph from another camera). Camera height and pitch
//! always come from the config. With two images there is no time between them: flows are reported in
//! pixels per frame (the tracker runs with a 1 s interval).

use std::path::Path;
use std::sync::Arc;

use opencv::core::{Mat, Point, Rect, Scalar};
use opencv::imgproc;
use serde::Serialize;

use crate::clock::Time;
use crate::vision::camera::{CameraModel, CameraParams, ImageLine};
use crate::vision::flow::{FlowStatus, FlowTracker};
use crate::vision::image::write_png;
use crate::vision::lines::{LineDetector, LineStatus};
use crate::vision::vanishing::VanishingStatus;
use crate::vision::{Frame, GrayImage, VisionError, VisionParams};

/// A chosen floor–wall line in the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReportLine {
    /// Slope m (r_y = m r_x + b, r in pixels from the principal point, y down).
    pub m: f64,
    /// Intercept b, pixels.
    pub b: f64,
    /// Two points of the line in image pixels (origin top-left): the vanishing point and the image border.
    pub endpoints_px: [[f64; 2]; 2],
    /// Inlier edge samples.
    pub inliers: u32,
    /// RMS residual of the fit, pixels.
    pub rms_px: f64,
}

/// The two chosen lines.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReportLines {
    /// Left floor–wall line (m₁ < 0).
    pub left: ReportLine,
    /// Right floor–wall line (m₂ > 0).
    pub right: ReportLine,
}

/// The camera the report used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReportCamera {
    /// Image width and height, pixels.
    pub size_px: [usize; 2],
    /// Focal length f = α λ, pixels.
    pub focal_px: f64,
    /// Principal point (c_x, c_y), pixels.
    pub center_px: [f64; 2],
    /// Pitch γ, degrees.
    pub gamma_deg: f64,
    /// Camera height h, metres.
    pub mount_height_m: f64,
    /// Horizon row, pixels from the top.
    pub horizon_row_px: f64,
}

/// One flow window in the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReportWindow {
    /// r_x of the window centre, pixels.
    pub r_x_px: f64,
    /// The window (x, y, width, height), pixels.
    pub rect_px: [i32; 4],
    /// Good tracks.
    pub tracks: u32,
    /// Median horizontal flow, pixels per frame (`null` when invalid).
    pub flow_px_per_frame: Option<f64>,
    /// Median absolute deviation of the tracks' flows, pixels per frame.
    pub spread_px_per_frame: f64,
}

/// The flow part of the report (two images).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReportFlow {
    /// Whether both windows had enough tracks.
    pub valid: bool,
    /// The flow stage's status.
    pub status: FlowStatus,
    /// Left and right windows.
    pub windows: [ReportWindow; 2],
    /// ω_f between the two images, radians per frame, positive clockwise from above (`null` when invalid).
    pub omega_f_rad_per_frame: Option<f64>,
    /// Quality in [0, 1].
    pub quality: f64,
}

/// The report printed by `agvd inspect` (one JSON object).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InspectReport {
    /// The image analysed.
    pub image: String,
    /// Whether the line stage gave the whole posture (heading and lateral offset).
    pub valid: bool,
    /// Whether it gave at least the heading (a valid vanishing point).
    pub heading_valid: bool,
    /// The floor–wall lines' status.
    pub status: LineStatus,
    /// The consensus vanishing point's status.
    pub vanishing_status: VanishingStatus,
    /// Vanishing point [x, y], pixels, origin top-left, x right, y down (`null` unless the heading is
    /// valid): the lines' intersection when they were found, else the consensus point.
    pub vanishing_point_px: Option<[f64; 2]>,
    /// The camera's pitch γ̂ from the vanishing point's row, degrees, negative down (`null` unless the
    /// heading is valid).
    pub pitch_deg: Option<f64>,
    /// θ₂, radians, positive toward the right wall (`null` unless valid).
    pub heading_rad: Option<f64>,
    /// x̃₂, metres, positive right of the centreline, with the config's camera height and the frame's
    /// pitch (`null` without lines).
    pub lateral_offset_m: Option<f64>,
    /// δ_x, pixels.
    pub delta_x_px: Option<f64>,
    /// Quality of the line measurement in (0, 1].
    pub quality: Option<f64>,
    /// The two chosen lines (`null` when invalid).
    pub lines: Option<ReportLines>,
    /// The consensus vanishing point of the whole frame (`src/vision/vanishing/`) that the lines were
    /// looked for at.
    pub consensus: ReportConsensus,
    /// The camera used.
    pub camera: ReportCamera,
    /// Flow from IMAGE to IMAGE2 (absent with one image).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flow: Option<ReportFlow>,
    /// The annotated PNG written, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub annotated: Option<String>,
}

/// The consensus vanishing point in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportConsensus {
    /// Its outcome (`valid`, or why not).
    pub status: VanishingStatus,
    /// The point [x, y], pixels, origin top-left (`null` unless valid).
    pub point_px: Option<[f64; 2]>,
    /// Its standard deviation along the worse axis, pixels (`null` unless valid).
    pub sigma_px: Option<f64>,
    /// The camera pitch its row gives, degrees, negative down (`null` unless valid).
    pub pitch_deg: Option<f64>,
    /// Distinct lines through it (`null` unless valid).
    pub lines: Option<u32>,
}

/// The camera for an image of `w`×`h`: the config's, scaled to the image, with the overrides applied.
pub(crate) fn camera_for(
    params: &CameraParams,
    w: usize,
    h: usize,
    focal_px: Option<f64>,
    center_px: Option<[f64; 2]>,
) -> Result<CameraModel, VisionError> {
    let sx = w as f64 / f64::from(params.image_width_px);
    let sy = h as f64 / f64::from(params.image_height_px);
    let mut c = CameraParams {
        alpha_x_px_per_m: params.alpha_x_px_per_m * sx,
        alpha_y_px_per_m: params.alpha_y_px_per_m * sy,
        image_width_px: u32::try_from(w)
            .map_err(|_| VisionError::Invalid("image too wide".into()))?,
        image_height_px: u32::try_from(h)
            .map_err(|_| VisionError::Invalid("image too tall".into()))?,
        principal_x_px: params.principal_x_px * sx,
        principal_y_px: params.principal_y_px * sy,
        ..params.clone()
    };
    if let Some(f) = focal_px {
        if !(f.is_finite() && f > 0.0) {
            return Err(VisionError::Invalid(format!("--focal {f}: must be > 0")));
        }
        c.alpha_x_px_per_m = f / c.lambda_m;
        c.alpha_y_px_per_m = f / c.lambda_m;
    }
    if let Some([cx, cy]) = center_px {
        c.principal_x_px = cx;
        c.principal_y_px = cy;
    }
    CameraModel::new(&c)
}

/// Runs the line stage on `image` for a corridor `corridor_width_m` wide (and the flow stage from
/// `image` to `image2`), writes the annotated PNG to `out` when given, and returns the report. Errors: unreadable, truncated, corrupt or oversized
/// images (over `params.max_image_pixels`; see [`GrayImage::decode`]), images of different sizes,
/// parameters out of range, an unwritable output.
pub fn inspect(
    image: &Path,
    image2: Option<&Path>,
    params: &VisionParams,
    corridor_width_m: f64,
    focal_px: Option<f64>,
    center_px: Option<[f64; 2]>,
    out: Option<&Path>,
) -> Result<InspectReport, VisionError> {
    let img = Arc::new(GrayImage::load_limited(image, params.max_image_pixels)?);
    let (w, h) = (img.width(), img.height());
    let cam = camera_for(&params.camera, w, h, focal_px, center_px)?;
    let mut det = LineDetector::new(&params.lines, &params.vanishing, &cam, corridor_width_m)?;
    let frame = Frame {
        seq: 0,
        stamp: Time::ZERO,
        image: img.clone(),
    };
    let est = det.process(&frame);
    let found = det.consensus().clone();
    let consensus = ReportConsensus {
        status: found.status,
        point_px: found.point.map(|p| [p.pixel.x, p.pixel.y]),
        sigma_px: found.point.map(|p| p.sigma_px()),
        pitch_deg: found
            .point
            .map(|p| cam.pitch_of_row(p.pixel.y).to_degrees()),
        lines: found.point.map(|p| p.forward_lines),
    };
    let pp = cam.principal_point();
    let line = |l: ImageLine, vp: [f64; 2], left: bool, inliers: u32, rms_px: f64| {
        // From the vanishing point to the image border on the line's side.
        let u_end = if left { 0.0 } else { w as f64 - 1.0 };
        let v_end = l.y_at(u_end - pp.x) + pp.y;
        ReportLine {
            m: l.m,
            b: l.b,
            endpoints_px: [vp, [u_end, v_end]],
            inliers,
            rms_px,
        }
    };
    let m = est.measurement;
    let vp = m.map(|m| [m.vanishing_point.x + pp.x, m.vanishing_point.y + pp.y]);
    let lines = m.and_then(|m| m.lines).zip(vp).map(|(l, vp)| ReportLines {
        left: line(l.left, vp, true, l.inliers[0], l.rms_px[0]),
        right: line(l.right, vp, false, l.inliers[1], l.rms_px[1]),
    });
    let mut tracker = None;
    let flow = match image2 {
        None => None,
        Some(p2) => {
            let img2 = GrayImage::load_limited(p2, params.max_image_pixels)?;
            if (img2.width(), img2.height()) != (w, h) {
                return Err(VisionError::SizeMismatch {
                    got_w: img2.width(),
                    got_h: img2.height(),
                    want_w: w,
                    want_h: h,
                });
            }
            let mut t = FlowTracker::new(&params.flow, &cam)?;
            t.process(&frame);
            let e = t.process(&Frame {
                seq: 1,
                stamp: Time::from_millis(1000),
                image: Arc::new(img2),
            });
            let rects = t.window_rects();
            let win = |i: usize| ReportWindow {
                r_x_px: e.windows[i].r_x_px,
                rect_px: rects[i],
                tracks: e.windows[i].tracks,
                flow_px_per_frame: e.windows[i].flow_px_s,
                spread_px_per_frame: e.windows[i].spread_px_s,
            };
            let r = ReportFlow {
                valid: e.valid(),
                status: e.status,
                windows: [win(0), win(1)],
                omega_f_rad_per_frame: e.omega_f_rad_s,
                quality: e.quality,
            };
            tracker = Some(t);
            Some(r)
        }
    };
    let report = InspectReport {
        image: image.display().to_string(),
        valid: est.valid(),
        heading_valid: est.heading_valid(),
        status: est.status,
        vanishing_status: est.vanishing,
        vanishing_point_px: vp,
        pitch_deg: m.map(|m| m.pitch_rad.to_degrees()),
        heading_rad: m.map(|m| m.heading_rad),
        lateral_offset_m: m.and_then(|m| m.lateral_offset_m()),
        delta_x_px: m.and_then(|m| m.lines).map(|l| l.delta_x_px),
        quality: m.map(|m| m.quality),
        lines,
        consensus,
        camera: ReportCamera {
            size_px: [w, h],
            focal_px: cam.focal_px(),
            center_px: [pp.x, pp.y],
            gamma_deg: cam.params().gamma_deg,
            mount_height_m: cam.params().mount_height_m,
            horizon_row_px: pp.y + cam.horizon_ry_px(),
        },
        flow,
        annotated: out.map(|p| p.display().to_string()),
    };
    if let Some(out) = out {
        annotate(&img, &report, tracker.as_ref(), out)?;
    }
    Ok(report)
}

fn pt(p: [f64; 2]) -> Point {
    let c = |v: f64| v.round().clamp(-1e6, 1e6) as i32;
    Point::new(c(p[0]), c(p[1]))
}

/// Draws the report over the image and writes it as a PNG.
fn annotate(
    img: &GrayImage,
    report: &InspectReport,
    tracker: Option<&FlowTracker>,
    out: &Path,
) -> Result<(), VisionError> {
    let cv = |source| VisionError::OpenCv {
        context: "inspect: drawing",
        source,
    };
    let mut bgr = Mat::default();
    imgproc::cvt_color(&img.as_mat()?, &mut bgr, imgproc::COLOR_GRAY2BGR, 0).map_err(cv)?;
    let aa = imgproc::LINE_AA;
    let (w, _) = (img.width() as i32, img.height());
    let hz = report.camera.horizon_row_px.round() as i32;
    let blue = Scalar::new(255.0, 128.0, 0.0, 0.0);
    imgproc::line(
        &mut bgr,
        Point::new(0, hz),
        Point::new(w - 1, hz),
        blue,
        1,
        aa,
        0,
    )
    .map_err(cv)?;
    if let (Some(l), Some(vp)) = (report.lines, report.vanishing_point_px) {
        for (line, colour) in [
            (l.left, Scalar::new(0.0, 0.0, 255.0, 0.0)),
            (l.right, Scalar::new(0.0, 220.0, 0.0, 0.0)),
        ] {
            imgproc::line(
                &mut bgr,
                pt(line.endpoints_px[0]),
                pt(line.endpoints_px[1]),
                colour,
                2,
                aa,
                0,
            )
            .map_err(cv)?;
        }
        imgproc::circle(
            &mut bgr,
            pt(vp),
            6,
            Scalar::new(0.0, 255.0, 255.0, 0.0),
            2,
            aa,
            0,
        )
        .map_err(cv)?;
    }
    if let Some(t) = tracker {
        let cyan = Scalar::new(255.0, 255.0, 0.0, 0.0);
        let magenta = Scalar::new(255.0, 0.0, 255.0, 0.0);
        for (i, r) in t.window_rects().iter().enumerate() {
            imgproc::rectangle(&mut bgr, Rect::new(r[0], r[1], r[2], r[3]), cyan, 1, aa, 0)
                .map_err(cv)?;
            for tr in t.last_tracks(i) {
                let from = [f64::from(tr.from[0]), f64::from(tr.from[1])];
                let to = [f64::from(tr.to[0]), f64::from(tr.to[1])];
                imgproc::arrowed_line(&mut bgr, pt(from), pt(to), magenta, 1, aa, 0, 0.3)
                    .map_err(cv)?;
            }
        }
    }
    let text = match (report.heading_rad, report.lateral_offset_m) {
        (Some(th), Some(x)) => format!("theta2 {:+.2} deg  x2 {:+.3} m", th.to_degrees(), x),
        _ => format!("invalid: {:?}", report.status),
    };
    imgproc::put_text(
        &mut bgr,
        &text,
        Point::new(8, 20),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.55,
        Scalar::new(0.0, 255.0, 255.0, 0.0),
        1,
        aa,
        false,
    )
    .map_err(cv)?;
    write_png(out, &bgr)
}
