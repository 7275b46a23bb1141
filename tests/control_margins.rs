//! The posture loop linearised at the centreline and sampled exactly at the 200 ms tick, for both
//! inner loops: the numbers behind `docs/control.md`. `cargo test --release --test control_margins --
//! --nocapture` prints the table.
//!
//! The model, all of it linear:
//! - plant (continuous, exact by the matrix exponential between command changes): ẋ̃ = v θ, θ̇ = ω,
//!   ω̈ + b_p ω̇ + a_p ω = k_p a_p ω_R(t − τ_c), with its own gain, natural frequency and damping;
//! - the command: computed at each tick, held for the tick, applied after the command latency `τ_c`;
//! - the measurements at a tick: the odometric ω and ω̇ of `τ_o` ago (a SIP's age plus its latency),
//!   and the posture brought forward from then by that odometry (θ + ω τ_o, x̃ + v θ τ_o: what the
//!   daemon's trace does with the last SIP held);
//! - the posture law (eq. 30) linearised: ω_d = −K_θ θ − K_x v x̃, ω̇_d = −K_θ ω − K_x v² θ, with
//!   K_θ = K_s1/a₁, K_x = K_s2/a₂;
//! - the inner loop: robust, ω_R = ω_d/(c k); or the paper's, ω_R = (k_pω (ω_d − ω) + k_dω (ω̇_d − ω̇)
//!   + b ω̇ + a ω)/(k a).
//!
//! One tick is then a linear map of the plant state at the measurement instant and the commands in
//! flight; the loop is stable exactly when the map's spectral radius ρ is below 1, and its slowest
//! mode decays with time constant T / (−ln ρ).

use agvd::control::{ControllerParams, InnerMode, RobotDynamics};
use nalgebra::{DMatrix, DVector, Matrix5};

const T: f64 = 0.2;
const V: f64 = 0.2;

#[derive(Debug, Clone, Copy)]
struct Plant {
    k: f64,
    wn: f64,
    zeta: f64,
}

#[derive(Debug, Clone, Copy)]
struct Delays {
    /// From the tick to the drive, s.
    command: f64,
    /// Age of the odometry at the tick, s.
    odometry: f64,
}

/// The daemon's defaults: a command reaches the robot 20 ms after the tick (`[world.plant]`
/// command_latency_ms) plus up to one 10 ms link poll; the odometry at the tick is a SIP 0–100 ms old
/// (50 on average) that took 40 ms to arrive (sip_latency_ms).
const DEFAULT: Delays = Delays {
    command: 0.025,
    odometry: 0.09,
};

struct Design {
    inner: InnerMode,
    model: RobotDynamics,
    c: f64,
    k_theta: f64,
    k_x_v: f64,
    k_p: f64,
    k_d: f64,
}

fn design(inner: InnerMode) -> Design {
    let p = ControllerParams::default();
    Design {
        inner,
        model: p.dynamics,
        c: p.robust.max_gain_ratio,
        k_theta: p.posture.k_s1 / p.posture.a1,
        k_x_v: p.posture.k_s2 / p.posture.a2 * V,
        k_p: p.posture.k_p,
        k_d: p.posture.k_d,
    }
}

/// Past commands the map keeps: enough for `τ_o + τ_c` up to 1.4 s.
const KEPT: usize = 8;

/// The state right after `duration` s from `s` under the input `u` held, by the matrix exponential.
fn hold(plant: Plant, s: [f64; 4], u: f64, duration: f64) -> [f64; 4] {
    if duration <= 0.0 {
        return s;
    }
    let (a_p, b_p) = (plant.wn * plant.wn, 2.0 * plant.zeta * plant.wn);
    let mut m = Matrix5::<f64>::zeros();
    m[(0, 1)] = V;
    m[(1, 2)] = 1.0;
    m[(2, 3)] = 1.0;
    m[(3, 2)] = -a_p;
    m[(3, 3)] = -b_p;
    m[(3, 4)] = plant.k * a_p;
    let e = (m * duration).exp();
    let mut out = [0.0; 4];
    for (r, o) in out.iter_mut().enumerate() {
        *o = (0..4).map(|c| e[(r, c)] * s[c]).sum::<f64>() + e[(r, 4)] * u;
    }
    out
}

/// The one-tick map of the loop on X_k = [s(kT − τ_o), u_{k−1}, …, u_{k−KEPT}]: the controller acts
/// on the odometry of τ_o ago, and command u_j drives the plant from jT + τ_c to (j + 1)T + τ_c.
fn tick_matrix(d: &Design, plant: Plant, delays: Delays) -> DMatrix<f64> {
    let (tau_o, tau_c) = (delays.odometry, delays.command);
    assert!(
        tau_o + tau_c < (KEPT as f64 - 1.0) * T,
        "delays beyond what the map keeps"
    );
    let n = 4 + KEPT;
    let map = |x: &DVector<f64>| -> DVector<f64> {
        let s = [x[0], x[1], x[2], x[3]];
        let (xm, thm) = (s[0] + V * s[1] * tau_o, s[1] + s[2] * tau_o);
        let (w, wd) = (s[2], s[3]);
        let omega_d = -d.k_theta * thm - d.k_x_v * xm;
        let omega_d_dot = -d.k_theta * w - d.k_x_v * V * thm;
        let m = &d.model;
        let u_k = match d.inner {
            InnerMode::Robust => omega_d / (d.c * m.k),
            InnerMode::Paper => {
                (d.k_p * (omega_d - w) + d.k_d * (omega_d_dot - wd) + m.b * wd + m.a * w)
                    / (m.k * m.a)
            }
        };
        // u(i) for i = 0 (u_k), −1 (u_{k−1}), …
        let u = |i: i64| -> f64 {
            if i == 0 {
                u_k
            } else {
                x[4 + (-i - 1) as usize]
            }
        };
        // From t0 = kT − τ_o (in ticks of the time axis with k = 0) to t0 + T, switching at jT + τ_c.
        let t0 = -tau_o;
        let mut t = t0;
        let mut state = s;
        while t < t0 + T - 1e-12 {
            let j = ((t - tau_c) / T + 1e-9).floor() as i64;
            let next = ((j + 1) as f64 * T + tau_c).min(t0 + T);
            state = hold(plant, state, u(j), next - t);
            t = next;
        }
        let mut out = DVector::<f64>::zeros(n);
        for r in 0..4 {
            out[r] = state[r];
        }
        out[4] = u_k;
        for i in 1..KEPT {
            out[4 + i] = x[4 + i - 1];
        }
        out
    };
    let mut mat = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        let mut basis = DVector::<f64>::zeros(n);
        basis[j] = 1.0;
        mat.set_column(j, &map(&basis));
    }
    mat
}

fn spectral_radius(d: &Design, plant: Plant, delays: Delays) -> f64 {
    tick_matrix(d, plant, delays)
        .complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

fn plant(d: &Design, gain: f64, wn_ratio: f64) -> Plant {
    let m = &d.model;
    Plant {
        k: m.k * gain,
        wn: m.a.sqrt() * wn_ratio,
        zeta: m.b / (2.0 * m.a.sqrt()),
    }
}

/// The largest plant/model gain ratio with ρ < 1, by bisection (the loop is stable at small gains).
fn gain_margin(d: &Design, wn_ratio: f64, delays: Delays) -> f64 {
    let stable = |g: f64| spectral_radius(d, plant(d, g, wn_ratio), delays) < 1.0;
    if !stable(0.05) {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.05, 64.0);
    if stable(hi) {
        return hi;
    }
    for _ in 0..30 {
        let mid = (lo * hi).sqrt();
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// The largest extra command latency with ρ < 1 at gain ratio `gain`, s (0 if unstable without it).
fn delay_margin(d: &Design, gain: f64, wn_ratio: f64) -> f64 {
    let p = plant(d, gain, wn_ratio);
    let with = |extra: f64| Delays {
        command: DEFAULT.command + extra,
        odometry: DEFAULT.odometry,
    };
    let stable = |extra: f64| spectral_radius(d, p, with(extra)) < 1.0;
    if !stable(0.0) {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    if stable(hi) {
        return hi;
    }
    for _ in 0..14 {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

fn time_constant(rho: f64) -> f64 {
    if rho >= 1.0 {
        f64::INFINITY
    } else {
        T / -rho.ln()
    }
}

#[test]
fn the_paper_loop_is_exact_on_its_model_and_the_map_is_right() {
    // With no delay and the paper's loop on its own model, the inner loop gives ω̃̈ + k_dω ω̃̇ + k_pω ω̃
    // = 0 within a tick, but the sampled law holds its command for 200 ms: the loop is stable.
    let d = design(InnerMode::Paper);
    let zero = Delays {
        command: 0.0,
        odometry: 0.0,
    };
    let rho = spectral_radius(&d, plant(&d, 1.0, 1.0), zero);
    assert!(rho < 1.0, "ρ = {rho}");
    // An independent check of the map: with the robust loop, a plant that tracks instantly (ω_n
    // large) and no delay, one tick is θ⁺ = θ + T ω, ω = g ω_d for the held command: the slow
    // eigenvalues are those of the 2×2 Euler map [[1, v T], [−g K_x v T, 1 − g K_θ T]].
    let r = design(InnerMode::Robust);
    let g = 1.0 / r.c;
    let fast = Plant {
        k: r.model.k,
        wn: 400.0,
        zeta: 1.0,
    };
    let rho = spectral_radius(&r, fast, zero);
    let (a, b, c, e) = (1.0, V * T, -g * r.k_x_v * T, 1.0 - g * r.k_theta * T);
    // Eigenvalues of [[a, b], [c, e]] (ẋ̃ uses the mean θ over the tick; the exact map differs from
    // this forward-Euler one by O(T²) terms, 2 % here).
    let tr = a + e;
    let det = a * e - b * c;
    let disc = tr * tr / 4.0 - det;
    let euler = if disc >= 0.0 {
        tr / 2.0 + disc.sqrt()
    } else {
        det.sqrt()
    };
    assert!((rho - euler).abs() < 0.02, "ρ = {rho}, Euler {euler}");
}

#[test]
fn margins_of_both_inner_loops_over_the_envelope() {
    let robust = design(InnerMode::Robust);
    let paper = design(InnerMode::Paper);
    println!(
        "| inner loop | ω_n | ρ at gain ×1 | slowest mode (s) | largest stable gain ratio | with +150 ms | delay margin at ×1 (ms) | at ×2.5 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let extra = Delays {
        command: DEFAULT.command + 0.15,
        odometry: DEFAULT.odometry,
    };
    for (name, d) in [("paper", &paper), ("robust", &robust)] {
        for wn in [0.5, 1.0, 2.0] {
            let rho = spectral_radius(d, plant(d, 1.0, wn), DEFAULT);
            println!(
                "| {name} | ×{wn} | {rho:.3} | {:.1} | ×{:.2} | ×{:.2} | {:.0} | {:.0} |",
                time_constant(rho),
                gain_margin(d, wn, DEFAULT),
                gain_margin(d, wn, extra),
                1000.0 * delay_margin(d, 1.0, wn),
                1000.0 * delay_margin(d, 2.5, wn),
            );
        }
    }
    // The paper's loop does not hold a robot 2.5 times stronger than its model at the 200 ms tick.
    let rho = spectral_radius(&paper, plant(&paper, 2.5, 1.0), DEFAULT);
    assert!(rho > 1.0, "paper loop at gain ×2.5: ρ = {rho}");
    // The robust loop holds the whole envelope: gain ×0.5 to ×2.5, ω_n ×0.5 to ×2, 0 to 150 ms of
    // extra latency. Stable is not enough: its slowest mode must decay within 10 s, so that the 0.3 m
    // start is down to e^−5 of itself (2 mm) after the 50 s the experiment gives it (its first 10 m at
    // 0.2 m/s): ρ ≤ exp(−T / 10 s) = 0.980.
    let mut worst: f64 = 0.0;
    for gain in [0.5, 1.0, 1.5, 2.0, 2.5] {
        for wn in [0.5, 1.0, 2.0] {
            for lat in [0.0, 0.05, 0.1, 0.15] {
                let delays = Delays {
                    command: DEFAULT.command + lat,
                    odometry: DEFAULT.odometry,
                };
                let rho = spectral_radius(&robust, plant(&robust, gain, wn), delays);
                worst = worst.max(rho);
                assert!(
                    rho <= (-T / 10.0f64).exp(),
                    "robust loop, gain ×{gain}, ω_n ×{wn}, +{lat} s: ρ = {rho}"
                );
            }
        }
    }
    println!(
        "robust loop over the envelope: worst ρ {worst:.4} (slowest mode {:.1} s)",
        time_constant(worst)
    );
}
