//! `agvd eval-vp DIR`: the vanishing point of the line stage against a directory of photographs with
//! ground truth (the York Urban development set's `ground-truth.toml` format), per photo and in total.
//!
//! The truth per photo is the forward vanishing point (the vanishing direction with the largest |dz|)
//! in pixels, and whether it lies inside the frame. Totals: on the photos whose forward point is in the
//! frame, how many estimates are valid, how many of those within 10 px, the median and 90th percentile
//! error of the valid ones; on all photos, every valid estimate more than 20 px off (a confident wrong
//! answer); and how well the reported standard deviation separates right from wrong.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::vision::inspect::camera_for;
use crate::vision::vanishing::{VanishingPointFinder, VanishingStatus};
use crate::vision::{GrayImage, VisionError, VisionParams};

/// Within this, a valid estimate is right, pixels.
pub const RIGHT_PX: f64 = 10.0;
/// Beyond this, a valid estimate is wrong, pixels.
pub const WRONG_PX: f64 = 20.0;

#[derive(Debug, Clone, Deserialize)]
struct TruthCamera {
    focal_px: f64,
    cx: f64,
    cy: f64,
}

#[derive(Debug, Clone, Deserialize)]
struct TruthImage {
    file: String,
    forward_vanishing_point: [f64; 2],
    forward_in_frame: bool,
}

#[derive(Debug, Clone, Deserialize)]
struct PhotoTruth {
    camera: TruthCamera,
    image: Vec<TruthImage>,
}

/// One photo's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoResult {
    /// The file name.
    pub file: String,
    /// The true forward vanishing point, pixels.
    pub truth_px: [f64; 2],
    /// Whether it lies inside the frame.
    pub in_frame: bool,
    /// The line stage's status for the vanishing point.
    pub status: VanishingStatus,
    /// The estimate, when valid, pixels.
    pub estimate_px: Option<[f64; 2]>,
    /// Its reported standard deviation (worse axis), pixels.
    pub sigma_px: Option<f64>,
    /// Distance from the truth, pixels (valid estimates only).
    pub error_px: Option<f64>,
    /// The best candidate's distance from the truth, valid or not, pixels (diagnostics).
    pub candidate_error_px: Option<f64>,
    /// The best candidate's σ (pixels), distinct lines through it, support fraction of the frame and
    /// runner-up ratio (diagnostics).
    pub candidate_evidence: Option<(f64, u32, f64, f64)>,
}

/// Totals over a directory.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalTotals {
    /// Photos.
    pub photos: usize,
    /// Photos whose forward vanishing point is in the frame.
    pub in_frame: usize,
    /// Valid estimates on those.
    pub valid_in_frame: usize,
    /// Valid estimates within [`RIGHT_PX`] on those.
    pub right_in_frame: usize,
    /// Median error of the valid estimates on those, pixels.
    pub median_px: Option<f64>,
    /// 90th percentile error of the valid estimates on those, pixels.
    pub p90_px: Option<f64>,
    /// Valid estimates on all photos.
    pub valid: usize,
    /// Valid estimates more than [`WRONG_PX`] off, on all photos: (file, error).
    pub wrong: Vec<(String, f64)>,
    /// Largest reported σ among right estimates and smallest among wrong ones, pixels.
    pub sigma_right_max: Option<f64>,
    /// Smallest reported σ among wrong estimates, pixels.
    pub sigma_wrong_min: Option<f64>,
    /// Over every candidate (valid or refused): the median σ of those within [`RIGHT_PX`] and of
    /// those beyond [`WRONG_PX`], pixels (whether σ ranks right above wrong).
    pub candidate_sigma_median: (Option<f64>, Option<f64>),
    /// Candidates more than 3 σ off (the covariance understating the error), of all with a σ.
    pub candidates_beyond_3_sigma: (usize, usize),
}

/// Evaluates every photo listed in `dir/ground-truth.toml` with `params` (the camera's intrinsics from
/// `focal_px` and `center_px`, or else from the truth file's `[camera]`).
pub fn evaluate(
    dir: &Path,
    params: &VisionParams,
    focal_px: Option<f64>,
    center_px: Option<[f64; 2]>,
    annotate: Option<&Path>,
) -> Result<Vec<PhotoResult>, VisionError> {
    let truth_path = dir.join("ground-truth.toml");
    let text = std::fs::read_to_string(&truth_path).map_err(|source| VisionError::Io {
        path: truth_path.clone(),
        source,
    })?;
    let truth: PhotoTruth = toml::from_str(&text).map_err(|e| VisionError::Codec {
        path: truth_path.clone(),
        what: e.to_string(),
    })?;
    let focal = focal_px.unwrap_or(truth.camera.focal_px);
    let center = center_px.unwrap_or([truth.camera.cx, truth.camera.cy]);
    let mut out = Vec::with_capacity(truth.image.len());
    for t in &truth.image {
        let path: PathBuf = dir.join(&t.file);
        let img = GrayImage::load(&path)?;
        let cam = camera_for(
            &params.camera,
            img.width(),
            img.height(),
            Some(focal),
            Some(center),
        )?;
        let mut finder = VanishingPointFinder::new(&params.vanishing, &cam)?;
        let r = finder.find(&img);
        let estimate_px = r.point.map(|p| [p.pixel.x, p.pixel.y]);
        let error_px = estimate_px.map(|[x, y]| {
            (x - t.forward_vanishing_point[0]).hypot(y - t.forward_vanishing_point[1])
        });
        if let Some(out) = annotate {
            draw(&img, &finder, &r, t.forward_vanishing_point, out, &t.file)?;
        }
        let dist = |x: f64, y: f64| {
            (x - t.forward_vanishing_point[0]).hypot(y - t.forward_vanishing_point[1])
        };
        out.push(PhotoResult {
            candidate_error_px: r.candidate.map(|c| dist(c.pixel.x, c.pixel.y)),
            candidate_evidence: r.candidate.map(|c| {
                (
                    c.sigma_px(),
                    c.forward_lines,
                    c.support_fraction,
                    c.runner_up_ratio,
                )
            }),
            file: t.file.clone(),
            truth_px: t.forward_vanishing_point,
            in_frame: t.forward_in_frame,
            status: r.status,
            estimate_px,
            sigma_px: r.point.map(|p| p.sigma_px()),
            error_px,
        });
    }
    Ok(out)
}

/// Draws every segment (orange), the best candidate's inliers (green), the candidate (red: refused,
/// yellow: valid) and the truth (blue) into `out/<file>.png`.
fn draw(
    img: &GrayImage,
    finder: &VanishingPointFinder,
    r: &crate::vision::vanishing::VanishingResult,
    truth: [f64; 2],
    out: &Path,
    file: &str,
) -> Result<(), VisionError> {
    use opencv::core::{Mat, Point, Scalar};
    use opencv::imgproc;
    let cv = |source| VisionError::OpenCv {
        context: "eval-vp: drawing",
        source,
    };
    std::fs::create_dir_all(out).map_err(|source| VisionError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut bgr = Mat::default();
    imgproc::cvt_color(&img.as_mat()?, &mut bgr, imgproc::COLOR_GRAY2BGR, 0).map_err(cv)?;
    let pt = |x: f64, y: f64| Point::new(x.round() as i32, y.round() as i32);
    let aa = imgproc::LINE_AA;
    for s in finder.segments() {
        imgproc::line(
            &mut bgr,
            pt(s.a.x, s.a.y),
            pt(s.b.x, s.b.y),
            Scalar::new(0.0, 140.0, 255.0, 0.0),
            1,
            aa,
            0,
        )
        .map_err(cv)?;
    }
    if let Some(c) = r.candidate {
        for s in finder.forward_inliers() {
            imgproc::line(
                &mut bgr,
                pt(s.a.x, s.a.y),
                pt(s.b.x, s.b.y),
                Scalar::new(0.0, 220.0, 0.0, 0.0),
                2,
                aa,
                0,
            )
            .map_err(cv)?;
        }
        let colour = if r.point.is_some() {
            Scalar::new(0.0, 255.0, 255.0, 0.0)
        } else {
            Scalar::new(0.0, 0.0, 255.0, 0.0)
        };
        imgproc::circle(&mut bgr, pt(c.pixel.x, c.pixel.y), 7, colour, 2, aa, 0).map_err(cv)?;
    }
    if let Some(rv) = r.rival {
        let own = r
            .candidate
            .map(|c| finder.inliers(&c.pixel))
            .unwrap_or_default();
        for s in finder.inliers(&rv).iter().filter(|s| !own.contains(s)) {
            imgproc::line(
                &mut bgr,
                pt(s.a.x, s.a.y),
                pt(s.b.x, s.b.y),
                Scalar::new(255.0, 0.0, 255.0, 0.0),
                2,
                aa,
                0,
            )
            .map_err(cv)?;
        }
        imgproc::circle(
            &mut bgr,
            pt(rv.x, rv.y),
            7,
            Scalar::new(255.0, 0.0, 255.0, 0.0),
            2,
            aa,
            0,
        )
        .map_err(cv)?;
    }
    imgproc::circle(
        &mut bgr,
        pt(truth[0], truth[1]),
        4,
        Scalar::new(255.0, 0.0, 0.0, 0.0),
        -1,
        aa,
        0,
    )
    .map_err(cv)?;
    crate::vision::image::write_png(&out.join(format!("{file}.png")), &bgr)
}

fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted.get(i).copied()
}

/// The totals of `results`.
pub fn summarise(results: &[PhotoResult]) -> EvalTotals {
    let in_frame: Vec<&PhotoResult> = results.iter().filter(|r| r.in_frame).collect();
    let mut errs: Vec<f64> = in_frame.iter().filter_map(|r| r.error_px).collect();
    errs.sort_by(f64::total_cmp);
    let wrong: Vec<(String, f64)> = results
        .iter()
        .filter_map(|r| {
            r.error_px
                .filter(|e| *e > WRONG_PX)
                .map(|e| (r.file.clone(), e))
        })
        .collect();
    let sig = |right: bool| {
        results
            .iter()
            .filter_map(|r| Some((r.error_px?, r.sigma_px?)))
            .filter(|(e, _)| if right { *e <= RIGHT_PX } else { *e > WRONG_PX })
            .map(|(_, s)| s)
            .collect::<Vec<f64>>()
    };
    let cands: Vec<(f64, f64)> = results
        .iter()
        .filter_map(|r| Some((r.candidate_error_px?, r.candidate_evidence?.0)))
        .filter(|(_, s)| s.is_finite())
        .collect();
    let cand_sigma = |right: bool| {
        let mut v: Vec<f64> = cands
            .iter()
            .filter(|(e, _)| if right { *e <= RIGHT_PX } else { *e > WRONG_PX })
            .map(|(_, s)| *s)
            .collect();
        v.sort_by(f64::total_cmp);
        quantile(&v, 0.5)
    };
    EvalTotals {
        photos: results.len(),
        in_frame: in_frame.len(),
        valid_in_frame: errs.len(),
        right_in_frame: errs.iter().filter(|e| **e <= RIGHT_PX).count(),
        median_px: quantile(&errs, 0.5),
        p90_px: quantile(&errs, 0.9),
        valid: results.iter().filter(|r| r.error_px.is_some()).count(),
        wrong,
        sigma_right_max: sig(true).into_iter().reduce(f64::max),
        sigma_wrong_min: sig(false).into_iter().reduce(f64::min),
        candidate_sigma_median: (cand_sigma(true), cand_sigma(false)),
        candidates_beyond_3_sigma: (
            cands.iter().filter(|(e, s)| *e > 3.0 * s).count(),
            cands.len(),
        ),
    }
}

/// The per-photo table and the totals, as Markdown.
pub fn report(results: &[PhotoResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| photo | forward VP in frame | truth (px) | status | estimate (px) | σ (px) | error (px) | best candidate: error (px), σ (px), lines through it, frame support, runner-up |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    let px = |p: [f64; 2]| format!("{:.1}, {:.1}", p[0], p[1]);
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            r.file,
            if r.in_frame { "yes" } else { "no" },
            px(r.truth_px),
            r.status.as_str(),
            r.estimate_px.map_or("–".to_string(), px),
            r.sigma_px.map_or("–".to_string(), |v| format!("{v:.2}")),
            r.error_px.map_or("–".to_string(), |v| format!("{v:.1}")),
            match (r.candidate_error_px, r.candidate_evidence) {
                (Some(e), Some((sd, n, sup, ru))) => {
                    format!("{e:.1}, {sd:.1}, {n}, {sup:.2}, {ru:.2}")
                }
                _ => "–".to_string(),
            },
        );
    }
    let t = summarise(results);
    let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1}"));
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "forward vanishing point in frame: {} photos; valid {}, within {RIGHT_PX} px {}; median error {} px, p90 {} px",
        t.in_frame,
        t.valid_in_frame,
        t.right_in_frame,
        opt(t.median_px),
        opt(t.p90_px)
    );
    let _ = writeln!(
        s,
        "all {} photos: valid {}, more than {WRONG_PX} px off {}{}",
        t.photos,
        t.valid,
        t.wrong.len(),
        if t.wrong.is_empty() {
            String::new()
        } else {
            format!(
                " ({})",
                t.wrong
                    .iter()
                    .map(|(f, e)| format!("{f} {e:.0} px"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    );
    let _ = writeln!(
        s,
        "reported σ: right estimates at most {} px, wrong ones at least {} px",
        opt(t.sigma_right_max),
        opt(t.sigma_wrong_min)
    );
    let _ = writeln!(
        s,
        "all candidates (valid or refused): median σ {} px within {RIGHT_PX} px, {} px beyond {WRONG_PX} px; {} of {} more than 3 σ off",
        opt(t.candidate_sigma_median.0),
        opt(t.candidate_sigma_median.1),
        t.candidates_beyond_3_sigma.0,
        t.candidates_beyond_3_sigma.1
    );
    s
}
