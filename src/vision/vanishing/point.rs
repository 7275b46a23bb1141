//! The forward point of [`VanishingPointFinder`]: the weighted least-squares fit on its own
//! segments with its covariance, the segments at the working width that vote, and the angle
//! between a segment and a point.

use nalgebra::{Matrix2, Vector2, Vector3};
use opencv::core::Mat;

use super::{Segment, VanishingPoint, VanishingPointFinder, Voter};
use crate::vision::{GrayImage, VisionError};

impl VanishingPointFinder {
    /// Weighted least squares on the angular residuals of the inliers of the point (the voters not in
    /// `skip` within the inlier angle), from `v0`.
    ///
    /// Each segment's angle has the variance σ_m² + σ_s²: a line-direction error of the structure
    /// itself (`line_angle_sigma_deg`), and the segment's own direction error σ_s, the standard error
    /// of its line fit from its edge positions' scatter
    /// ([`SegmentDetector::angle_sigmas`](crate::vision::segments::SegmentDetector::angle_sigmas): a long,
    /// sharp edge knows its direction better than a short or ragged one of the same length). Segments
    /// of one line through the point share its error, so the
    /// covariance counts each distinct line once (its best segment), and is scaled by the residuals'
    /// variance factor when they are larger than that model, never below it.
    pub(super) fn refine(
        &self,
        v0: Vector2<f64>,
        limit: f64,
        min_dist: f64,
        skip: &[bool],
        total: f64,
    ) -> Option<VanishingPoint> {
        let sigma_m = self.params.line_angle_sigma_deg.to_radians();
        let weight = |vt: &Voter| 1.0 / (sigma_m * sigma_m + vt.angle_sigma.powi(2));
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
                let w = weight(vt);
                let g = Vector2::new(vt.line.x, vt.line.y) / d;
                a += w * g * g.transpose();
                b -= w * g * (vt.line.z / d);
                support += vt.len;
                // The image line through the point the segment lies on: its direction modulo π, so
                // that two pieces of one edge on either side of the point are one line, not two.
                let dir = (vt.mid.y - v.y)
                    .atan2(vt.mid.x - v.x)
                    .rem_euclid(std::f64::consts::PI);
                inl.push((dir, w, ang, g));
            }
            if inl.len() < 2 {
                return result;
            }
            let next = a.try_inverse()? * b;
            if !(next.x.is_finite() && next.y.is_finite()) {
                return result;
            }
            // Distinct lines: inliers grouped by the image line through the point they lie on
            // (direction modulo π, sorted; a gap over twice the inlier angle starts a new line, and the
            // last line joins the first across 0 = π); each line's best segment stands for it.
            inl.sort_by(|x, y| x.0.total_cmp(&y.0));
            let wraps = inl.len() > 1
                && inl[0].0 + std::f64::consts::PI - inl[inl.len() - 1].0 <= 2.0 * limit;
            let mut hg = Matrix2::zeros();
            let (mut groups, mut chi2) = (0u32, 0.0);
            let mut best: Option<(f64, f64, Vector2<f64>)> = None;
            let mut first: Option<(f64, f64, Vector2<f64>)> = None;
            let mut start = f64::NEG_INFINITY;
            for &(dir, w, ang, g) in &inl {
                if dir - start > 2.0 * limit {
                    if let Some(b) = best.take() {
                        if groups == 1 && wraps {
                            first = Some(b);
                        } else {
                            let (bw, ba, bg) = b;
                            hg += bw * bg * bg.transpose();
                            chi2 += bw * ba * ba;
                        }
                    }
                    groups += 1;
                    start = dir;
                }
                if best.is_none_or(|(bw, _, _)| w > bw) {
                    best = Some((w, ang, g));
                }
            }
            // The last line, merged with the first when they meet across 0 = π.
            let last = match (best, first) {
                (Some(b), Some(f)) => {
                    groups -= 1;
                    Some(if f.0 > b.0 { f } else { b })
                }
                (b, f) => b.or(f),
            };
            if let Some((bw, ba, bg)) = last {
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
    pub(super) fn detect_segments(&mut self, img: &GrayImage) -> Result<(), VisionError> {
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
        self.sized.clear();
        let sigmas = self.detector.angle_sigmas();
        for (k, s) in self.raw.iter().enumerate() {
            let seg = Segment {
                a: Vector2::new(to_full(s[0]), to_full(s[1])),
                b: Vector2::new(to_full(s[2]), to_full(s[3])),
            };
            if seg.length() >= min_len && self.sized.len() < self.sized.capacity() {
                let sigma = sigmas.get(k).map_or(0.0, |&x| f64::from(x));
                self.sized.push((seg.length(), seg, sigma));
            }
        }
        self.sized.sort_by(|a, b| b.0.total_cmp(&a.0));
        self.segments.extend(self.sized.iter().map(|x| x.1));
        let sin_vertical = p.vertical_segment_deg.to_radians().sin();
        let max = p.max_segments as usize;
        self.voters.clear();
        for (_, s, angle_sigma) in self.sized.iter().take(max) {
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
                angle_sigma: *angle_sigma,
                near_vertical: d.x.abs() <= sin_vertical * d.norm(),
            });
        }
        Ok(())
    }
}

/// (t₀.₉₇₅(dof) / z₀.₉₇₅)²: how much wider a 95 % interval is when the variance is estimated
/// from `dof` degrees of freedom (Student's t) than when it is known.
pub(super) fn t_inflation(dof: f64) -> f64 {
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

/// The angle (radians, in [0, π/2]) between voter `vt` and the image line from its midpoint to the
/// homogeneous point `h` (at infinity when h.z = 0); `None` when a finite `h` is within `min_dist` of
/// the midpoint or on the segment itself.
pub(super) fn angle_to(vt: &Voter, h: &Vector3<f64>, min_dist: f64) -> Option<f64> {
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
