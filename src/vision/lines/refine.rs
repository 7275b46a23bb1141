//! Refining the floor–wall lines on the image gradient, and turning a pair of lines into heading and
//! lateral offset (eqs. 13–21), with the robust line fits they use.

use super::*;

impl LineDetector {
    /// Sub-pixel gradient search across `guess` and a robust least-squares fit. A guess of unknown
    /// polarity (sign 0) is first scanned for the majority polarity, then searched with it.
    pub(super) fn refine(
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
        self.fit_pts.clear();
        for &(x, y) in &self.pts {
            if (y - (slope * x + icpt)).abs() <= max_res {
                self.fit_pts.push(if steep { (y, x) } else { (x, y) });
            }
        }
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
    pub(super) fn collect(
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
    pub(super) fn separate(&mut self, img: &GrayImage, vp_u: f64, search: f64) {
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
    pub(super) fn derive(
        &self,
        l: &Fit,
        r: &Fit,
        tracked: bool,
    ) -> Result<LineMeasurement, LineStatus> {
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
pub(super) fn robust_fit(pts: &mut [(f64, f64)], max_res: f64) -> Option<(f64, f64, u32, f64)> {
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

pub(super) fn least_squares(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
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
pub(super) fn theil_sen(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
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

pub(super) fn median(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}
