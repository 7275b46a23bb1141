//! The fit of eq. (2) to the recorded step response: the model simulated from the commands, and
//! Levenberg–Marquardt on (k, ω_n, ζ, τ) with 95 % confidence intervals.

use crate::clock::Time;
use crate::control::RobotDynamics;
use crate::sim::plant::{Plant, PlantState};

use super::{FittedParameter, Identification, IdentifyError};

/// The model's ω at the sample times for parameters `p = (k, ω_n, ζ, τ)`: the commands (piecewise
/// constant from their tick times) ramped at `accel` rad/s², delayed by τ, through eq. (2).
fn simulate(p: [f64; 4], commands: &[(f64, f64)], times: &[f64], accel: f64) -> Vec<f64> {
    let [k, wn, zeta, tau] = p;
    let model = RobotDynamics {
        k,
        a: wn * wn,
        b: 2.0 * zeta * wn,
    };
    let mut out = Vec::with_capacity(times.len());
    let Ok(mut plant) = Plant::new(model, 1e-3, PlantState::default()) else {
        return vec![f64::NAN; times.len()];
    };
    let h: f64 = 0.002;
    let mut t = 0.0;
    let mut ramped = 0.0;
    // The command in force at the drive from commands[ci].0 + τ on; None before the first.
    let mut ci: Option<usize> = None;
    for &ts in times {
        while t < ts {
            // Steps end at the next switching instant, so the response is smooth in τ.
            let next_switch = commands
                .get(ci.map_or(0, |i| i + 1))
                .map_or(f64::INFINITY, |c| c.0 + tau);
            let dt = h.min(ts - t).min((next_switch - t).max(0.0));
            if dt <= 0.0 {
                ci = Some(ci.map_or(0, |i| i + 1));
                continue;
            }
            let target = ci.map_or(0.0, |i| commands[i].1);
            let step = accel * dt;
            ramped += (target - ramped).clamp(-step, step);
            if plant.step(0.0, ramped, dt).is_err() {
                return vec![f64::NAN; times.len()];
            }
            t += dt;
        }
        out.push(plant.state().omega);
    }
    out
}

/// Fits (k, ω_n, ζ, τ) by Levenberg–Marquardt.
pub(super) fn fit(
    commands: &[(Time, f64)],
    odometry: &[(Time, f64)],
    rot_accel_deg_s2: f64,
) -> Result<Identification, IdentifyError> {
    let Some(&(t0, _)) = commands.first() else {
        return Err(IdentifyError::Fit("no command was sent".to_string()));
    };
    let rel = |t: Time| t.saturating_since(t0).as_secs_f64();
    let cmds: Vec<(f64, f64)> = commands.iter().map(|&(t, w)| (rel(t), w)).collect();
    let samples: Vec<(f64, f64)> = odometry
        .iter()
        .filter(|&&(t, _)| t >= t0)
        .map(|&(t, w)| (rel(t), w))
        .collect();
    if samples.len() < 40 {
        return Err(IdentifyError::Fit(format!(
            "only {} odometry samples",
            samples.len()
        )));
    }
    let times: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let meas: Vec<f64> = samples.iter().map(|s| s.1).collect();
    let accel = rot_accel_deg_s2.to_radians();
    let residuals = |p: [f64; 4]| -> Vec<f64> {
        simulate(p, &cmds, &times, accel)
            .iter()
            .zip(&meas)
            .map(|(m, y)| y - m)
            .collect()
    };
    let cost = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    // Initial guess: the steady-state ratio over the second half of every hold, the paper's dynamics.
    let (mut num, mut den) = (0.0, 0.0);
    for (i, &(t, y)) in samples.iter().enumerate() {
        let _ = i;
        let u = cmds
            .iter()
            .rev()
            .find(|c| c.0 <= t - 0.5)
            .map_or(0.0, |c| c.1);
        num += u * y;
        den += u * u;
    }
    let k0 = if den > 0.0 {
        (num / den).clamp(0.05, 10.0)
    } else {
        1.0
    };
    let lower = [1e-3, 0.5, 0.05, 0.0];
    let upper = [20.0, 100.0, 3.0, 1.0];
    let clamp = |p: [f64; 4]| -> [f64; 4] {
        let mut q = p;
        for i in 0..4 {
            q[i] = q[i].clamp(lower[i], upper[i]);
        }
        q
    };
    let n = meas.len();
    let jacobian = |p: [f64; 4], r: &[f64]| -> Vec<[f64; 4]> {
        let mut j = vec![[0.0; 4]; n];
        for k in 0..4 {
            let dp = (p[k].abs() * 1e-4).max(1e-5);
            let mut q = p;
            q[k] += dp;
            let rq = residuals(q);
            for i in 0..n {
                // r = y − model, so ∂r/∂p = −∂model/∂p.
                j[i][k] = (rq[i] - r[i]) / dp;
            }
        }
        j
    };
    let lm = |start: [f64; 4]| -> ([f64; 4], Vec<f64>, f64) {
        let mut p = start;
        let mut r = residuals(p);
        let mut c = cost(&r);
        let mut lambda = 1e-2;
        for _ in 0..60 {
            let j = jacobian(p, &r);
            let mut jtj = nalgebra::Matrix4::<f64>::zeros();
            let mut jtr = nalgebra::Vector4::<f64>::zeros();
            for i in 0..n {
                let row = nalgebra::Vector4::from(j[i]);
                jtj += row * row.transpose();
                jtr += row * r[i];
            }
            let mut improved = false;
            let mut converged = false;
            for _ in 0..10 {
                let mut a = jtj;
                for d in 0..4 {
                    a[(d, d)] *= 1.0 + lambda;
                }
                let Some(step) = a.lu().solve(&(-jtr)) else {
                    lambda *= 10.0;
                    continue;
                };
                let q = clamp([
                    p[0] + step[0],
                    p[1] + step[1],
                    p[2] + step[2],
                    p[3] + step[3],
                ]);
                let rq = residuals(q);
                let cq = cost(&rq);
                if cq.is_finite() && cq < c {
                    converged = (c - cq) / c.max(1e-300) < 1e-10;
                    p = q;
                    r = rq;
                    c = cq;
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved || converged {
                break;
            }
        }
        (p, r, c)
    };
    // The delay is the one parameter whose cost has local minima (a SIP every 100 ms): start from
    // several and keep the best.
    let (p, r, c) = [0.0, 0.05, 0.1, 0.15, 0.25]
        .iter()
        .map(|&tau| lm([k0, 10.0, 0.5, tau]))
        .filter(|(_, _, c)| c.is_finite())
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .ok_or_else(|| IdentifyError::Fit("the model diverged".to_string()))?;
    if !c.is_finite() {
        return Err(IdentifyError::Fit("the model diverged".to_string()));
    }
    // Confidence intervals: cov = σ² (JᵀJ)⁻¹, σ² = RSS / (n − 4).
    let j = jacobian(p, &r);
    let mut jtj = nalgebra::Matrix4::<f64>::zeros();
    for row in &j {
        let row = nalgebra::Vector4::from(*row);
        jtj += row * row.transpose();
    }
    let sigma2 = c / (n as f64 - 4.0);
    let cov = jtj
        .try_inverse()
        .ok_or_else(|| IdentifyError::Fit("the parameters are not identifiable".to_string()))?
        * sigma2;
    let sd = |i: usize| cov[(i, i)].max(0.0).sqrt();
    let z = 1.96;
    let [k, wn, zeta, tau] = p;
    // a = ω_n²: da = 2 ω_n dω_n; b = 2 ζ ω_n: db = 2 (ω_n dζ + ζ dω_n), with their covariance.
    let var_b =
        4.0 * (wn * wn * cov[(2, 2)] + zeta * zeta * cov[(1, 1)] + 2.0 * wn * zeta * cov[(1, 2)]);
    Ok(Identification {
        k: FittedParameter {
            value: k,
            ci95: z * sd(0),
        },
        a: FittedParameter {
            value: wn * wn,
            ci95: z * 2.0 * wn * sd(1),
        },
        b: FittedParameter {
            value: 2.0 * zeta * wn,
            ci95: z * var_b.max(0.0).sqrt(),
        },
        natural_frequency: FittedParameter {
            value: wn,
            ci95: z * sd(1),
        },
        damping: FittedParameter {
            value: zeta,
            ci95: z * sd(2),
        },
        delay: FittedParameter {
            value: tau,
            ci95: z * sd(3),
        },
        residual_rms: (c / n as f64).sqrt(),
        samples: n,
        robot: String::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::identify::IdentifyParams;

    #[test]
    fn the_fit_recovers_a_model_it_is_given_exactly() {
        // Synthetic data from the model itself (no noise): the fit must return it.
        let params = IdentifyParams::default();
        let cmds: Vec<(Time, f64)> = (0..160u64)
            .map(|k| {
                let t = k as f64 * 0.2;
                (Time::from_millis(200 * k), params.command_at(t, 30.0))
            })
            .collect();
        let c: Vec<(f64, f64)> = cmds.iter().map(|&(t, w)| (t.as_secs_f64(), w)).collect();
        let times: Vec<f64> = (1..320).map(|i| i as f64 * 0.1).collect();
        let truth = [0.8, 7.0, 0.6, 0.07];
        let w = simulate(truth, &c, &times, 100f64.to_radians());
        let odo: Vec<(Time, f64)> = times
            .iter()
            .zip(&w)
            .map(|(&t, &w)| (Time::from_secs_f64(t), w))
            .collect();
        let id = fit(&cmds, &odo, 100.0).unwrap();
        assert!((id.k.value - 0.8).abs() < 1e-3, "{id}");
        assert!((id.natural_frequency.value - 7.0).abs() < 1e-2, "{id}");
        assert!((id.damping.value - 0.6).abs() < 1e-3, "{id}");
        assert!((id.delay.value - 0.07).abs() < 1e-3, "{id}");
        assert!(id.residual_rms < 1e-6, "{id}");
    }
}
