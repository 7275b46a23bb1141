//! The pair's joint fit: both floor–wall lines through one vanishing point, with the frame's
//! consensus point as a prior on it. Two lines fitted apart always meet somewhere; where a short line
//! meets a long one at a shallow angle, that point slides along the long line with the short line's
//! error, and the short line's slope (hence the lateral offset) with it. The consensus point, from
//! every segment of the frame, holds the apex in place.

use nalgebra::{Matrix4, Vector2, Vector4};

use super::*;

/// One line's evidence: a point on the fitted line (the inliers' centroid projected onto it), its
/// direction (radians) and the variances of its offset there and of its direction.
#[derive(Debug, Clone, Copy)]
struct LineEvidence {
    q: Vector2<f64>,
    phi: f64,
    var_d: f64,
    var_phi: f64,
}

/// The evidence of `line` from its inlier edge points: the offset's variance σ²/n and the direction's
/// σ²/Σt² + σ_m² (σ² from the perpendicular residuals; σ_m the a-priori direction error of a building
/// edge, which no number of samples averages away).
fn evidence(pts: &[(f64, f64)], line: PixLine, sigma_model: f64) -> Option<LineEvidence> {
    let n = pts.len();
    if n < 3 {
        return None;
    }
    let phi = line.m.atan();
    let (s, c) = phi.sin_cos();
    let (dir, nrm) = (Vector2::new(c, s), Vector2::new(-s, c));
    let on = Vector2::new(0.0, line.c);
    let cen = pts
        .iter()
        .fold(Vector2::zeros(), |a, &(u, v)| a + Vector2::new(u, v))
        / n as f64;
    let d0 = nrm.dot(&(cen - on));
    let (mut stt, mut srr) = (0.0, 0.0);
    for &(u, v) in pts {
        let p = Vector2::new(u, v) - cen;
        stt += dir.dot(&p).powi(2);
        srr += (nrm.dot(&p)).powi(2);
    }
    let var = srr / (n - 2) as f64;
    if !(stt > 0.0 && var.is_finite()) {
        return None;
    }
    Some(LineEvidence {
        q: cen - d0 * nrm,
        phi,
        var_d: var / n as f64,
        var_phi: var / stt + sigma_model * sigma_model,
    })
}

impl LineDetector {
    /// Both lines refitted through one point: Gauss–Newton on the two lines' evidence (offset and
    /// direction each) and the consensus point with its σ, from the lines' own intersection. `None`
    /// when the evidence is missing or the fit does not converge; the measurement then rests on the
    /// lines fitted apart.
    pub(super) fn joint_fit(&self, l: &Fit, r: &Fit) -> Option<(Fit, Fit)> {
        let (seed, _) = self.seed?;
        let var_c = seed.sigma * seed.sigma;
        if !(var_c.is_finite() && var_c > 0.0) {
            return None;
        }
        let ev = [
            evidence(&self.pair_pts[0], l.line, self.line_angle_sigma)?,
            evidence(&self.pair_pts[1], r.line, self.line_angle_sigma)?,
        ];
        let dm = l.line.m - r.line.m;
        if dm.abs() < 1e-9 {
            return None;
        }
        let u = (r.line.c - l.line.c) / dm;
        let x = solve(
            &ev,
            Vector4::new(u, l.line.v_at(u), ev[0].phi, ev[1].phi),
            seed.pixel,
            var_c,
        )?;
        let through = |phi: f64| {
            let m = phi.tan();
            PixLine {
                m,
                c: x[1] - m * x[0],
            }
        };
        Some((
            Fit {
                line: through(x[2]),
                ..*l
            },
            Fit {
                line: through(x[3]),
                ..*r
            },
        ))
    }
}

/// Gauss–Newton for θ = (u₀, v₀, φ_left, φ_right) from `start`: each line's evidence (its point's
/// distance from the model line through (u₀, v₀) at angle φ, and φ itself) and the `prior` point with
/// variance `var_c` per axis. `None` when the normal equations are singular or the iterate is not finite.
fn solve(
    ev: &[LineEvidence; 2],
    start: Vector4<f64>,
    prior: Vector2<f64>,
    var_c: f64,
) -> Option<Vector4<f64>> {
    let mut x = start;
    for _ in 0..10 {
        let p0 = Vector2::new(x[0], x[1]);
        let mut h = Matrix4::zeros();
        let mut g = Vector4::zeros();
        for (k, e) in ev.iter().enumerate() {
            let phi = x[2 + k];
            let (s, c) = phi.sin_cos();
            let (dir, nrm) = (Vector2::new(c, s), Vector2::new(-s, c));
            // Offset: the evidence point's distance from the model line.
            let rd = nrm.dot(&(e.q - p0));
            let mut jd = Vector4::zeros();
            jd[0] = -nrm.x;
            jd[1] = -nrm.y;
            jd[2 + k] = -dir.dot(&(e.q - p0));
            h += jd * jd.transpose() / e.var_d;
            g += jd * rd / e.var_d;
            // Direction.
            let mut ja = Vector4::zeros();
            ja[2 + k] = 1.0;
            h += ja * ja.transpose() / e.var_phi;
            g += ja * (phi - e.phi) / e.var_phi;
        }
        // The prior point.
        h[(0, 0)] += 1.0 / var_c;
        h[(1, 1)] += 1.0 / var_c;
        g[0] += (x[0] - prior.x) / var_c;
        g[1] += (x[1] - prior.y) / var_c;
        let step = h.try_inverse()? * g;
        x -= step;
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        if step.norm() < 1e-9 {
            break;
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Edge points on the line through `p` with slope `m` at columns `us`, ±0.1 px alternately across
    /// it (zero mean: the line's own least-squares fit is the line).
    fn points(p: Vector2<f64>, m: f64, us: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
        us.enumerate()
            .map(|(k, u)| {
                let off = if k % 2 == 0 { 0.1 } else { -0.1 };
                (u, p.y + m * (u - p.x) + off)
            })
            .collect()
    }

    fn pix(p: Vector2<f64>, m: f64) -> PixLine {
        PixLine {
            m,
            c: p.y - m * p.x,
        }
    }

    /// A short left line (slope −0.25, 120 px of points) and a long right one (0.4, 380 px) through
    /// (200, 100), as the two floor–wall lines of a frame turned toward the left wall.
    fn pair() -> (Vector2<f64>, [LineEvidence; 2]) {
        let p = Vector2::new(200.0, 100.0);
        let sigma_m = 0.25f64.to_radians();
        let left = points(p, -0.25, (0..13).map(|k| 40.0 + 10.0 * f64::from(k)));
        let right = points(p, 0.4, (0..39).map(|k| 220.0 + 10.0 * f64::from(k)));
        let ev = [
            evidence(&left, pix(p, -0.25), sigma_m).unwrap(),
            evidence(&right, pix(p, 0.4), sigma_m).unwrap(),
        ];
        (p, ev)
    }

    #[test]
    fn the_evidence_of_a_line_is_on_it_with_its_direction() {
        let (p, ev) = pair();
        for (e, m) in ev.iter().zip([-0.25f64, 0.4]) {
            assert!((e.phi - m.atan()).abs() < 1e-15);
            // The evidence point lies on the line: its v is the line's at its u.
            assert!((e.q.y - (p.y + m * (e.q.x - p.x))).abs() < 1e-9);
            // σ² = 0.01 px² (the ±0.1 px pattern, n − 2 degrees of freedom): σ²/n for the offset.
            assert!(e.var_d > 0.0 && e.var_d < 0.01 / 10.0);
            assert!(e.var_phi >= 0.25f64.to_radians().powi(2));
        }
    }

    #[test]
    fn with_the_prior_on_the_intersection_it_stays_there() {
        let (p, ev) = pair();
        let start = Vector4::new(p.x + 3.0, p.y - 2.0, ev[0].phi + 0.01, ev[1].phi - 0.01);
        let x = solve(&ev, start, p, 1.0).unwrap();
        assert!(
            (x[0] - p.x).abs() < 1e-6 && (x[1] - p.y).abs() < 1e-6,
            "{x}"
        );
        assert!((x[2] - (-0.25f64).atan()).abs() < 1e-9);
        assert!((x[3] - 0.4f64.atan()).abs() < 1e-9);
    }

    #[test]
    fn the_prior_s_weight_moves_the_point_between_the_lines_and_the_prior() {
        let (p, ev) = pair();
        // A prior 4 px away along the long line: where a short line's error slides the intersection.
        let along = Vector2::new(1.0, 0.4).normalize();
        let prior = p + 4.0 * along;
        let start = Vector4::new(p.x, p.y, ev[0].phi, ev[1].phi);
        // A vague prior: the lines' own intersection.
        let x = solve(&ev, start, prior, 1e12).unwrap();
        assert!((Vector2::new(x[0], x[1]) - p).norm() < 1e-3, "{x}");
        // A sure prior: the point is the prior's, and both lines pivot through it.
        let x = solve(&ev, start, prior, 1e-12).unwrap();
        assert!((Vector2::new(x[0], x[1]) - prior).norm() < 1e-3, "{x}");
        // In between (σ = 1 px), it lies between the two along the long line, and no farther from
        // the intersection than the prior is.
        let x = solve(&ev, start, prior, 1.0).unwrap();
        let d = Vector2::new(x[0], x[1]) - p;
        let t = d.dot(&along);
        assert!(t > 0.0 && t < 4.0, "{t}");
        assert!(d.norm() < 4.0, "{d}");
    }
}
