//! The Manhattan frame of [`VanishingPointFinder`]: the vertical from pairs of near-vertical
//! segments, the vote for the two horizontal directions on the horizon circle, the frame that
//! explains the most segment length and its Gauss–Newton refinement.

use nalgebra::{Matrix3, SymmetricEigen, Vector2, Vector3};

use super::point::angle_to;
use super::{BINS, VanishingPointFinder, Voter};

impl VanishingPointFinder {
    /// The strongest peak of the horizontal-direction vote around `up` (angle φ of the horizon
    /// circle, modulo 90°, and its smoothed vote) over the voters not in `skip`; with `avoid`, only
    /// peaks more than `distinct_deg` from that angle count. The previous frame's direction adds to
    /// the vote.
    pub(super) fn horizontal_peak(
        &mut self,
        up: &Vector3<f64>,
        skip: &[bool],
        avoid: Option<f64>,
    ) -> Option<(f64, f64)> {
        let (e1, e2) = horizon_basis(up);
        let quarter = std::f64::consts::FRAC_PI_2;
        self.vote.iter_mut().for_each(|v| *v = 0.0);
        for (vt, &sk) in self.voters.iter().zip(skip) {
            if sk {
                continue;
            }
            let (c, s) = (vt.normal.dot(&e1), vt.normal.dot(&e2));
            let cut = c.hypot(s);
            if cut < 1e-6 {
                continue;
            }
            let phi = (-c).atan2(s).rem_euclid(quarter);
            let bin = ((phi / quarter * BINS as f64) as usize).min(BINS - 1);
            self.vote[bin] += vt.len * cut;
        }
        let p = &self.params;
        smooth_circular(
            &self.vote,
            &mut self.smooth,
            p.vote_kernel_deg / 90.0 * BINS as f64,
        );
        if let (Some(pr), None) = (self.prior, avoid) {
            let peak = self.smooth.iter().copied().fold(0.0, f64::max);
            let phi = horizon_angle(up, &pr);
            let width = (2.0 * p.vote_kernel_deg / 90.0 * BINS as f64).max(1.0);
            for (i, v) in self.smooth.iter_mut().enumerate() {
                let d = circular_bins(i as f64 + 0.5, phi / quarter * BINS as f64);
                *v += p.prior_weight * peak * (-0.5 * (d / width).powi(2)).exp();
            }
        }
        let away = p.distinct_deg / 90.0 * BINS as f64;
        let (best_bin, best) = self
            .smooth
            .iter()
            .copied()
            .enumerate()
            .filter(|(i, _)| {
                avoid.is_none_or(|a| {
                    circular_bins(*i as f64 + 0.5, a / quarter * BINS as f64) > away
                })
            })
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        if best <= 0.0 {
            return None;
        }
        // Sub-bin peak by a parabola through the neighbours.
        let at = |i: isize| self.smooth[i.rem_euclid(BINS as isize) as usize];
        let (l, c0, r) = (at(best_bin as isize - 1), best, at(best_bin as isize + 1));
        let den = l - 2.0 * c0 + r;
        let frac = if den.abs() > 1e-12 {
            (0.5 * (l - r) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some(((best_bin as f64 + 0.5 + frac) / BINS as f64 * quarter, best))
    }

    /// Of `seed` and the intersections of pairs of the longest `frame_hypotheses` voters not in
    /// `skip` whose direction is within `distinct_deg` of `forward`, the one with the most inlier
    /// length.
    pub(super) fn best_intersection(
        &self,
        forward: &Vector3<f64>,
        seed: Vector2<f64>,
        skip: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> Vector2<f64> {
        let cos_near = self.params.distinct_deg.to_radians().cos();
        let score = |v: &Vector2<f64>| {
            let h = Vector3::new(v.x, v.y, 1.0);
            self.voters
                .iter()
                .zip(skip)
                .filter(|(_, sk)| !**sk)
                .filter_map(|(vt, _)| {
                    let a = angle_to(vt, &h, min_dist)?;
                    (a < limit).then(|| vt.len * (1.0 - (a / limit).powi(2)))
                })
                .sum::<f64>()
        };
        let free: Vec<&Voter> = self
            .voters
            .iter()
            .zip(skip)
            .filter(|(_, sk)| !**sk)
            .map(|(vt, _)| vt)
            .take(self.params.point_hypotheses as usize)
            .collect();
        let mut best = (score(&seed), seed);
        let sin_parallel = 2f64.to_radians().sin();
        for (i, a) in free.iter().enumerate() {
            for b in &free[i + 1..] {
                let c = a.line.cross(&b.line);
                if c.z.abs() < sin_parallel {
                    continue;
                }
                let v = Vector2::new(c.x / c.z, c.y / c.z);
                if self.ray(&v).dot(forward).abs() < cos_near {
                    continue;
                }
                let sc = score(&v);
                if sc > best.0 {
                    best = (sc, v);
                }
            }
        }
        best.1
    }

    /// Each voter's axis of `axes` (0 vertical, 1 and 2 horizontal), the one it is nearest within
    /// the inlier angle, with that angle; `excluded` voters may only support the vertical.
    pub(super) fn assign(
        &self,
        axes: &Matrix3<f64>,
        excluded: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> Vec<Option<(usize, f64)>> {
        let hs = [0, 1, 2].map(|k| self.project(&axes.column(k).into_owned()));
        self.voters
            .iter()
            .zip(excluded)
            .map(|(vt, &ex)| {
                let mut best: Option<(usize, f64)> = None;
                for (k, h) in hs.iter().enumerate() {
                    if k > 0 && ex {
                        continue;
                    }
                    if let Some(a) = angle_to(vt, h, min_dist)
                        && a < limit
                        && best.is_none_or(|(_, b)| a < b)
                    {
                        best = Some((k, a));
                    }
                }
                best
            })
            .collect()
    }

    /// The frame's support: Σ length × (1 − (angle/limit)²) over the voters not in `skip`, in total
    /// and per axis.
    pub(super) fn frame_support(
        &self,
        axes: &Matrix3<f64>,
        excluded: &[bool],
        skip: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> (f64, [f64; 3]) {
        let mut per = [0.0; 3];
        for ((vt, a), &sk) in self
            .voters
            .iter()
            .zip(self.assign(axes, excluded, limit, min_dist))
            .zip(skip)
        {
            if let (Some((k, ang)), false) = (a, sk) {
                per[k] += vt.len * (1.0 - (ang / limit).powi(2));
            }
        }
        (per.iter().sum(), per)
    }

    /// Gauss–Newton on the rotation: the orthonormal axes minimising Σ w r² over every voter
    /// assigned to an axis, r = n·d_k / |m̂ × d_k| (≈ the image angle between the segment and the
    /// line from its midpoint to the axis' point), w = length² (a segment's angular precision grows
    /// with its length) with a bisquare taper. The frame decides which segments belong to which
    /// direction; the forward point is then fitted to its own segments ([`Self::refine`]).
    pub(super) fn refine_frame(
        &self,
        mut axes: Matrix3<f64>,
        excluded: &[bool],
        limit: f64,
        min_dist: f64,
    ) -> Option<FrameFit> {
        let mut fit = None;
        for _ in 0..8 {
            let assigned = self.assign(&axes, excluded, limit, min_dist);
            let mut hess = Matrix3::zeros();
            let mut grad = Vector3::zeros();
            let mut n = 0u32;
            let mut support = [0.0; 3];
            for (vt, a) in self.voters.iter().zip(&assigned) {
                let Some((k, ang)) = *a else { continue };
                let d: Vector3<f64> = axes.column(k).into_owned();
                let m = self.ray(&vt.mid);
                let s = m.cross(&d).norm().max(1e-6);
                let r = vt.normal.dot(&d) / s;
                let mut e = Vector3::zeros();
                e[k] = 1.0;
                let jac = e.cross(&(axes.transpose() * vt.normal)) / s;
                let taper = (1.0 - (ang / limit).powi(2)).powi(2);
                let w = vt.len * vt.len * taper;
                hess += w * jac * jac.transpose();
                grad += w * jac * r;
                n += 1;
                support[k] += vt.len * (1.0 - (ang / limit).powi(2));
            }
            if n < 2 {
                return fit;
            }
            // Damping: a rotation the segments do not observe (a corridor whose lines all run to
            // one point says nothing of the roll about it) stays where the vote put it.
            let damping = 1e-6 * (hess.trace() / 3.0).max(1e-12);
            let inv = (hess + Matrix3::identity() * damping).try_inverse()?;
            let delta = -(inv * grad);
            if !delta.iter().all(|x| x.is_finite()) {
                return fit;
            }
            let distinct = [0, 1, 2].map(|k| self.axis_lines(&axes, k, &assigned, limit));
            fit = Some(FrameFit {
                axes,
                assigned,
                distinct,
                support,
            });
            let step = nalgebra::Rotation3::new(delta);
            axes *= step.matrix();
            if delta.norm() < 1e-8 {
                break;
            }
        }
        fit
    }

    /// Distinct lines among the voters assigned to axis `k`: their interpretation planes all contain
    /// the axis, and segments of one line share a plane, so planes are grouped by their angle about
    /// the axis (within `limit`).
    pub(super) fn axis_lines(
        &self,
        axes: &Matrix3<f64>,
        k: usize,
        assigned: &[Option<(usize, f64)>],
        limit: f64,
    ) -> u32 {
        let d: Vector3<f64> = axes.column(k).into_owned();
        let b1: Vector3<f64> = axes.column((k + 1) % 3).into_owned();
        let b2 = d.cross(&b1);
        let mut angles: Vec<f64> = self
            .voters
            .iter()
            .zip(assigned)
            .filter(|(_, a)| a.is_some_and(|(kk, _)| kk == k))
            .map(|(vt, _)| {
                vt.normal
                    .dot(&b2)
                    .atan2(vt.normal.dot(&b1))
                    .rem_euclid(std::f64::consts::PI)
            })
            .collect();
        angles.sort_by(f64::total_cmp);
        let mut groups = 0u32;
        let mut last = f64::NEG_INFINITY;
        let first = angles.first().copied();
        for a in &angles {
            if a - last > limit {
                groups += 1;
            }
            last = *a;
        }
        // The circle of plane angles wraps at π.
        if let (Some(f), true) = (first, groups > 1)
            && f + std::f64::consts::PI - last <= limit
        {
            groups -= 1;
        }
        groups
    }

    /// Inside the image (with the margin) and within the pitch limit of the configured horizon.
    pub(super) fn in_view(&self, v: &Vector2<f64>) -> bool {
        let (w, h) = self.camera.image_size();
        let m = self.params.frame_margin_frac * w as f64;
        if !(v.x.is_finite() && v.y.is_finite()) {
            return false;
        }
        if v.x < -m || v.x > w as f64 + m || v.y < -m || v.y > h as f64 + m {
            return false;
        }
        let (sg, cg) = self.camera.tilt_sin_cos();
        (self.camera.pitch_of_row(v.y) - sg.atan2(cg)).abs()
            <= self.params.max_pitch_deviation_deg.to_radians()
    }

    /// Candidate vertical directions from pairs of the longest near-vertical segments, within
    /// `max_tilt_deg` of the configured up, each refined by least squares on its inliers: the
    /// `frame_candidates` best supported, at least `distinct_deg` apart (empty: too few agree).
    pub(super) fn vertical_candidates(&self, limit: f64, min_dist: f64) -> Vec<Vector3<f64>> {
        let up0 = self.configured_up();
        let cos_tilt = self.params.max_tilt_deg.to_radians().cos();
        let cos_distinct = self.params.distinct_deg.to_radians().cos();
        let cands: Vec<&Voter> = self
            .voters
            .iter()
            .filter(|v| v.near_vertical)
            .take(self.params.vertical_hypotheses as usize)
            .collect();
        let mut scored: Vec<(f64, Vector3<f64>)> = Vec::new();
        for i in 0..cands.len() {
            for j in (i + 1)..cands.len() {
                let d = cands[i].normal.cross(&cands[j].normal);
                let n = d.norm();
                if n < 1e-6 {
                    continue;
                }
                let mut d = d / n;
                if d.dot(&up0) < 0.0 {
                    d = -d;
                }
                if d.dot(&up0) < cos_tilt {
                    continue;
                }
                let s = inlier_length(&self.voters, &self.project(&d), limit, min_dist, true);
                scored.push((s, d));
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut out: Vec<Vector3<f64>> = Vec::new();
        for (_, d0) in scored {
            if out.len() >= self.params.frame_candidates as usize {
                break;
            }
            if out.iter().any(|o| o.dot(&d0) >= cos_distinct) {
                continue;
            }
            if let Some(d) = self.refine_vertical(d0, limit, min_dist)
                && !out.iter().any(|o| o.dot(&d) >= cos_distinct)
            {
                out.push(d);
            }
        }
        out
    }

    /// Least squares on the near-vertical inliers of `d`: the unit d minimising Σ w (n·d)².
    pub(super) fn refine_vertical(
        &self,
        mut d: Vector3<f64>,
        limit: f64,
        min_dist: f64,
    ) -> Option<Vector3<f64>> {
        let up0 = self.configured_up();
        let cos_tilt = self.params.max_tilt_deg.to_radians().cos();
        for _ in 0..3 {
            let h = self.project(&d);
            let mut m = Matrix3::zeros();
            let mut n_in = 0;
            for v in self.voters.iter().filter(|v| v.near_vertical) {
                if angle_to(v, &h, min_dist).is_some_and(|a| a < limit) {
                    m += v.len * v.normal * v.normal.transpose();
                    n_in += 1;
                }
            }
            if n_in < 2 {
                return None;
            }
            let eig = SymmetricEigen::new(m);
            let (k, _) =
                eig.eigenvalues
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::INFINITY),
                        |a, (i, &e)| if e < a.1 { (i, e) } else { a },
                    );
            let mut next: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
            if next.dot(&up0) < 0.0 {
                next = -next;
            }
            if next.dot(&up0) < cos_tilt {
                return None;
            }
            d = next;
        }
        Some(d)
    }
}

/// A refined Manhattan frame.
pub(super) struct FrameFit {
    /// Columns: the vertical, then the two horizontal directions.
    pub(super) axes: Matrix3<f64>,
    /// Each voter's axis and angle.
    pub(super) assigned: Vec<Option<(usize, f64)>>,
    /// Distinct lines per axis.
    pub(super) distinct: [u32; 3],
    /// Support per axis (Σ length × taper).
    pub(super) support: [f64; 3],
}

/// The horizon circle's basis for `up`: e₁ toward the camera's right, e₂ = up × e₁ (forward for a
/// level camera).
pub(super) fn horizon_basis(up: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = Vector3::new(1.0, 0.0, 0.0);
    let e1 = (x - x.dot(up) * up).normalize();
    (e1, up.cross(&e1))
}

/// The angle φ (modulo 90°) of horizontal direction `d` on the horizon circle of `up`.
pub(super) fn horizon_angle(up: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    let (e1, e2) = horizon_basis(up);
    d.dot(&e2)
        .atan2(d.dot(&e1))
        .rem_euclid(std::f64::consts::FRAC_PI_2)
}

/// The frame [up, d(φ), d(φ + 90°)] as matrix columns.
pub(super) fn frame_axes(up: &Vector3<f64>, phi: f64) -> Matrix3<f64> {
    let (e1, e2) = horizon_basis(up);
    let a = phi.cos() * e1 + phi.sin() * e2;
    let b = up.cross(&a);
    Matrix3::from_columns(&[*up, a, b])
}

/// Σ length over the voters (near-vertical ones only with `vertical`) whose angle to `h` is within
/// `limit`, weighted 1 − (angle/limit)².
pub(super) fn inlier_length(
    voters: &[Voter],
    h: &Vector3<f64>,
    limit: f64,
    min_dist: f64,
    vertical: bool,
) -> f64 {
    voters
        .iter()
        .filter(|v| !vertical || v.near_vertical)
        .filter_map(|v| {
            let a = angle_to(v, h, min_dist)?;
            (a < limit).then(|| v.len * (1.0 - (a / limit).powi(2)))
        })
        .sum()
}

/// Distance between two bin positions on the circle of [`BINS`] bins.
pub(super) fn circular_bins(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(BINS as f64);
    d.min(BINS as f64 - d)
}

/// `out` = `vote` convolved with a circular Gaussian of `sigma` bins.
pub(super) fn smooth_circular(vote: &[f64; BINS], out: &mut [f64; BINS], sigma: f64) {
    let sigma = sigma.max(0.5);
    let reach = (3.0 * sigma).ceil() as isize;
    // The kernel's taps once, not per bin.
    let mut taps = [0.0f64; 64];
    let reach = reach.min(31);
    for k in -reach..=reach {
        taps[(k + reach) as usize] = (-0.5 * (k as f64 / sigma).powi(2)).exp();
    }
    // The vote with `reach` bins of the other end on each side, so that the sums need no wrapping
    // index (a division per tap): the same products in the same order.
    let r = reach as usize;
    let mut padded = [0.0f64; BINS + 64];
    padded[..r].copy_from_slice(&vote[BINS - r..]);
    padded[r..r + BINS].copy_from_slice(vote);
    padded[r + BINS..2 * r + BINS].copy_from_slice(&vote[..r]);
    let taps = &taps[..2 * r + 1];
    for (o, window) in out.iter_mut().zip(padded.windows(2 * r + 1)) {
        let mut s = 0.0;
        for (v, t) in window.iter().zip(taps) {
            s += v * t;
        }
        *o = s;
    }
}
