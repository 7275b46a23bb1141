//! The control laws on their own: inverse dynamics against the analytic error dynamics, the posture
//! law's identities (Lyapunov derivative, bound, ω̇_d, the closed-form V), and the odometry rate
//! estimator on ramps, dropped SIPs, repeated and out-of-order samples.

use agvd::clock::Time;
use agvd::control::{
    AngularRates, DesiredRotation, PostureGains, RateError, RateEstimator, RateParams,
    RobotDynamics, inverse_dynamics, sinc, sinc_derivative,
};
use agvd::sim::plant::{Plant, PlantState};
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The worst |ω̃(t) − analytic| over 2 s with the controller at period `h` (exact ω, ω̇).
fn inverse_dynamics_deviation(h: f64) -> f64 {
    let model = RobotDynamics::default();
    let gains = PostureGains::default().loop_gains();
    let mut plant = Plant::new(model, h / 10.0, PlantState::default()).unwrap();
    let d = DesiredRotation {
        omega: 0.1,
        ..DesiredRotation::default()
    };
    let mut worst = 0.0f64;
    let n = (2.0 / h).round() as usize;
    for k in 1..=n {
        let s = plant.state();
        let r = AngularRates {
            omega: s.omega,
            omega_dot: s.omega_dot,
        };
        plant
            .step(0.0, inverse_dynamics(&model, gains, &d, &r), h)
            .unwrap();
        let t = k as f64 * h;
        let expected = (-3.0 * t).exp() * (0.1 * t.cos() + 0.3 * t.sin());
        worst = worst.max((0.1 - plant.state().omega - expected).abs());
    }
    worst
}

#[test]
fn inverse_dynamics_gives_the_designed_error_dynamics() {
    // ω_d = 0.1 constant from rest: with a perfect model and continuous control ω̃ = ω_d − ω obeys
    // ω̃̈ + 6 ω̃̇ + 10 ω̃ = 0, ω̃(0) = 0.1, ω̃̇(0) = 0, so ω̃(t) = e^{−3t} (0.1 cos t + 0.3 sin t). A held
    // (zero-order) command deviates from it in proportion to the control period.
    let coarse = inverse_dynamics_deviation(1e-3);
    let fine = inverse_dynamics_deviation(2.5e-4);
    eprintln!("inverse dynamics: deviation {coarse:.2e} at 1 ms, {fine:.2e} at 0.25 ms");
    assert!(coarse < 5e-4, "{coarse:e}");
    let ratio = coarse / fine;
    assert!(
        (3.0..5.0).contains(&ratio),
        "first-order convergence: ratio {ratio}"
    );
}

#[test]
fn posture_law_identities() {
    let g = PostureGains::default();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    for _ in 0..1000 {
        let x = (rng.random::<f64>() - 0.5) * 1.6;
        let th = (rng.random::<f64>() - 0.5) * 1.2;
        let v = rng.random::<f64>() * 0.5;
        let d = g.desired(x, th, v, 0.0);
        // V̇ = θ ω_d + K_x x̃ v sin θ = −K_θ θ² along the kinematics with ω = ω_d.
        let vdot = th * d.omega + g.k_x(x) * x * v * th.sin();
        assert!((vdot + g.k_theta(th) * th * th).abs() < 1e-14);
        // Saturating gains bound the command.
        assert!(d.omega.abs() < g.k_s1 + g.k_s2 * v + 1e-15);
        // ω̇_d is the derivative of ω_d along ẋ̃ = v sin θ, θ̇ = ω.
        let w = (rng.random::<f64>() - 0.5) * 0.4;
        let h = 1e-6;
        let dd = g.desired(x, th, v, w).omega_dot;
        let fwd = g.desired(x + h * v * th.sin(), th + h * w, v, w).omega;
        let bwd = g.desired(x - h * v * th.sin(), th - h * w, v, w).omega;
        if x.abs() > 1e-3 && th.abs() > 1e-3 {
            assert!(
                (dd - (fwd - bwd) / (2.0 * h)).abs() < 1e-6,
                "ω̇_d at ({x}, {th})"
            );
        }
    }
    // The closed-form V against a numerical integral of K_x(s) s.
    for x in [-0.7, -0.2, 0.05, 0.3, 0.4] {
        let n = 10_000;
        let hx = x / n as f64;
        let f = |s: f64| g.k_x(s) * s;
        let mut integral = f(0.0) + f(x);
        for i in 1..n {
            integral += f(i as f64 * hx) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        integral *= hx / 3.0;
        assert!((g.lyapunov(x, 0.2) - (0.02 + integral)).abs() < 1e-12);
    }
    // sin θ/θ and its derivative are smooth across their series switch-overs.
    for t in [1e-4, 1e-3] {
        assert!((sinc(t * (1.0 - 1e-9)) - sinc(t * (1.0 + 1e-9))).abs() < 1e-12);
        assert!(
            (sinc_derivative(t * (1.0 - 1e-9)) - sinc_derivative(t * (1.0 + 1e-9))).abs() < 1e-12
        );
    }
    assert_eq!(sinc(0.0), 1.0);
    assert_eq!(sinc_derivative(0.0), 0.0);
    assert!(g.desired(0.3, 0.0, 0.2, 0.0).omega.is_finite());
}

fn ms(t: u64) -> Time {
    Time::from_millis(t)
}

#[test]
fn rate_estimator_tracks_a_ramp_through_dropped_sips() {
    // ω = 0.5 t: ω̇ = 0.5 rad/s². SIPs every 100 ms, but every fourth one dropped and one duplicated.
    let mut e = RateEstimator::new(&RateParams::default()).unwrap();
    let mut t = 0u64;
    let mut k = 0;
    while t <= 5000 {
        if k % 4 != 3 {
            e.push(ms(t), 0.5 * t as f64 * 1e-3).unwrap();
            if k == 10 {
                // The same SIP twice (same time, same value): refines, never divides by zero.
                e.push(ms(t), 0.5 * t as f64 * 1e-3).unwrap();
            }
        }
        t += 100;
        k += 1;
    }
    let last = e.last_sample().unwrap();
    let r = e.estimate_at(last).unwrap();
    assert!((r.omega_dot - 0.5).abs() < 1e-3, "ω̇ = {}", r.omega_dot);
    assert!((r.omega - 0.5 * last.as_secs_f64()).abs() < 1e-4);
    // Extrapolated to a tick 50 ms later.
    let r = e.estimate_at(ms(last.as_nanos() / 1_000_000 + 50)).unwrap();
    assert!((r.omega - 0.5 * (last.as_secs_f64() + 0.05)).abs() < 1e-4);
    // Extrapolation is capped at max_extrapolation (0.1 s); beyond max_age (0.5 s) nothing.
    let base = last.as_nanos() / 1_000_000;
    let capped = e.estimate_at(ms(base + 300)).unwrap();
    assert!((capped.omega - 0.5 * (last.as_secs_f64() + 0.1)).abs() < 1e-4);
    assert!(e.estimate_at(ms(base + 600)).is_none());
}

#[test]
fn rate_estimator_refuses_bad_samples_and_restarts_after_a_gap() {
    let mut e = RateEstimator::new(&RateParams::default()).unwrap();
    assert!(e.estimate_at(ms(0)).is_none());
    e.push(ms(100), 0.1).unwrap();
    assert_eq!(e.push(ms(50), 0.1), Err(RateError::OutOfOrder));
    assert_eq!(e.push(ms(200), f64::NAN), Err(RateError::NonFinite));
    assert_eq!(e.rejected_count(), 2);
    // A gap beyond max_age restarts at the new sample: no ω̇ from the stale difference.
    e.push(ms(2000), 0.3).unwrap();
    let r = e.estimate_at(ms(2000)).unwrap();
    assert_eq!((r.omega, r.omega_dot), (0.3, 0.0));
    assert!(
        RateEstimator::new(&RateParams {
            measurement_std: 0.0,
            ..RateParams::default()
        })
        .is_err()
    );
}

/// RMS errors (ω̇ filtered, ω̇ by raw differences, ω filtered) against the plant's truth, from 300 ms
/// on, through the plant's response to a 0.2 rad/s command step sampled at 100 ms with 3 mrad/s noise.
fn rate_errors(params: &RateParams) -> (f64, f64, f64) {
    let model = RobotDynamics::default();
    let mut plant = Plant::new(model, 1e-3, PlantState::default()).unwrap();
    let mut e = RateEstimator::new(params).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    let (mut se_kf, mut se_fd, mut se_w, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    let mut prev: Option<f64> = None;
    for k in 0..60u64 {
        let s = plant.state();
        let z = s.omega + 0.003 * rng.sample::<f64, _>(StandardNormal);
        e.push(ms(100 * k), z).unwrap();
        let r = e.estimate_at(ms(100 * k)).unwrap();
        if let Some(p) = prev
            && k >= 3
        {
            se_kf += (r.omega_dot - s.omega_dot).powi(2);
            se_fd += ((z - p) / 0.1 - s.omega_dot).powi(2);
            se_w += (r.omega - s.omega).powi(2);
            n += 1;
        }
        prev = Some(z);
        plant.step(0.0, 0.2, 0.1).unwrap();
    }
    let rms = |x: f64| (x / n as f64).sqrt();
    (rms(se_kf), rms(se_fd), rms(se_w))
}

#[test]
fn rate_estimator_on_the_plant() {
    // At 10 SIPs/s there is little to gain on ω̇ over raw differences, but the default tuning must not
    // lose to them, and it must beat the earlier q = 20 (which trusted every sample and differenced it).
    let (kf, fd, w) = rate_errors(&RateParams::default());
    let (kf20, _, _) = rate_errors(&RateParams {
        jerk_density: 20.0,
        ..RateParams::default()
    });
    eprintln!(
        "rate estimator on the plant: RMS ω̇ error {kf:.4} (raw differences {fd:.4}, q = 20: {kf20:.4}), \
         RMS ω error {w:.4}"
    );
    assert!(kf < fd, "filtered {kf} vs raw {fd}");
    assert!(kf < 0.85 * kf20, "q = 0.2 {kf} vs q = 20 {kf20}");
    assert!(w < 0.004, "{w}");
}
