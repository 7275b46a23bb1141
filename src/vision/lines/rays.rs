//! Finding the floor–wall lines of a frame through its vanishing point: the rays from the point voted
//! by the frame's segments, the first acquisition and the pair that fits the corridor.

use nalgebra::Vector2;

use super::*;

impl LineDetector {
    /// Tracks the previous lines if due, else acquires; either must meet at the seed.
    pub(super) fn lines(
        &mut self,
        img: &GrayImage,
        seed: Seed,
    ) -> Result<LineMeasurement, LineStatus> {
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
    pub(super) fn vote_rays(&mut self, seed: Vector2<f64>) {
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
    pub(super) fn acquire(
        &mut self,
        img: &GrayImage,
        seed: Seed,
    ) -> Result<LineMeasurement, LineStatus> {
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
    pub(super) fn fit_pair(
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
        std::mem::swap(&mut self.pair_pts[0], &mut self.fit_pts);
        let mut r = self.refine(img, right, vp_u, search, false)?;
        std::mem::swap(&mut self.pair_pts[1], &mut self.fit_pts);
        // Once more from the refined lines, with their own vanishing point and the narrow search: samples
        // placed by a stale guess (a tracked line that moved, a coarse Hough line) no longer count. (If
        // that pass fails, as on very short lines, the first fits stand, subject to the same checks.)
        let dm = l.line.m - r.line.m;
        if dm.abs() < 1e-9 {
            return Err(LineStatus::Inconsistent);
        }
        let vp_u = (r.line.c - l.line.c) / dm;
        let narrow = self.params.acquire_search_px * self.scale;
        if let Ok(l2) = self.refine(img, l, vp_u, narrow, true) {
            // The left pass's points wait in `spare` until the right pass succeeds too.
            std::mem::swap(&mut self.spare_pts, &mut self.fit_pts);
            if let Ok(r2) = self.refine(img, r, vp_u, narrow, false) {
                (l, r) = (l2, r2);
                std::mem::swap(&mut self.pair_pts[0], &mut self.spare_pts);
                std::mem::swap(&mut self.pair_pts[1], &mut self.fit_pts);
            }
        }
        // The independent fits must pass every check; the measurement is the joint fit's.
        self.derive(&l, &r, tracked)?;
        let (l, r) = self.joint_fit(&l, &r).unwrap_or((l, r));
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
}
