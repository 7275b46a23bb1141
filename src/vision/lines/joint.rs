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
        // θ = (u₀, v₀, φ_left, φ_right).
        let mut x = Vector4::new(u, l.line.v_at(u), ev[0].phi, ev[1].phi);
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
            // The consensus point.
            h[(0, 0)] += 1.0 / var_c;
            h[(1, 1)] += 1.0 / var_c;
            g[0] += (x[0] - seed.pixel.x) / var_c;
            g[1] += (x[1] - seed.pixel.y) / var_c;
            let step = h.try_inverse()? * g;
            x -= step;
            if !x.iter().all(|v| v.is_finite()) {
                return None;
            }
            if step.norm() < 1e-9 {
                break;
            }
        }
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
