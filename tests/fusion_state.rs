//! Stage 1 (sonar + vision → fused posture): a door shifts weight to vision, lost lines leave the sonar
//! alone, both lost age the state and grow its covariance, and the arithmetic equals a covariance-form
//! Kalman filter computed here by hand.

use agvd::fusion::{FusionParams, PostureMeasurement, StateFusion};

fn m(x: f64, theta: f64) -> Option<PostureMeasurement> {
    Some(PostureMeasurement { x: Some(x), theta })
}

/// A filter that has seen `n` ticks of both sensors reading (x, θ) with a small alternating noise.
fn settled(n: usize, x: f64) -> StateFusion {
    let mut f = StateFusion::new(&FusionParams::default()).unwrap();
    for k in 0..n {
        let e = if k % 2 == 0 { 0.003 } else { -0.003 };
        f.step(0.2, 0.0, 0.0, m(x + e, 0.0), m(x - e, 0.0));
    }
    f
}

#[test]
fn a_door_shifts_the_weight_to_vision() {
    let mut f = settled(60, 0.0);
    let before = f.step(0.2, 0.0, 0.0, m(0.0, 0.0), m(0.0, 0.0));
    // Both sensors share the weight (about 0.41 sonar, 0.19 vision, the rest the prediction).
    assert!(before.sonar.weight[0] > 0.1 && before.vision.weight[0] > 0.1);
    // Open door on the right: the sonar's x̃ jumps by −0.5 m for 5 ticks (1 m at 0.2 m/s).
    let mut worst = 0.0f64;
    for _ in 0..5 {
        let o = f.step(0.2, 0.0, 0.0, m(-0.5, 0.0), m(0.0, 0.0));
        assert!(o.sonar.used && o.vision.used);
        assert!(
            o.sonar.weight[0] < 0.01,
            "sonar weight {}",
            o.sonar.weight[0]
        );
        assert!(o.vision.weight[0] > before.vision.weight[0]);
        assert!(o.sonar.variance[0] > 100.0 * before.sonar.variance[0]);
        worst = worst.max(o.state[0].abs());
    }
    eprintln!("door: fused |x̂| at most {worst:.4} m while the sonar read −0.5 m");
    assert!(worst < 0.01);
}

#[test]
fn lost_lines_leave_the_sonar_alone_and_both_lost_age_the_state() {
    let mut f = settled(30, 0.1);
    let both = f.clone().step(0.2, 0.0, 0.0, m(0.12, 0.0), m(0.1, 0.0));
    // Lines lost: the sonar alone drives the estimate, with more weight than when shared.
    let o = f.step(0.2, 0.0, 0.0, m(0.12, 0.0), None);
    assert!(o.sonar.used && !o.vision.used && !o.vision.present);
    assert_eq!(o.vision.weight[0], 0.0);
    assert!(o.sonar.weight[0] > both.sonar.weight[0]);
    assert!(o.state[0] > 0.1);
    // Both lost: prediction only, covariance grows every tick, staleness after max_stale_ticks.
    let mut p = o.covariance[(0, 0)];
    for k in 1..=12u32 {
        let o = f.step(0.2, 0.2, 0.0, None, None);
        assert!(!o.fresh && o.ticks_since_fresh == k);
        assert!(o.covariance[(0, 0)] > p);
        p = o.covariance[(0, 0)];
        assert_eq!(o.stale, k >= 10);
    }
    // A measurement makes it fresh again.
    let o = f.step(0.2, 0.2, 0.0, m(0.1, 0.0), None);
    assert!(o.fresh && !o.stale && o.ticks_since_fresh == 0);
    assert!(o.covariance[(0, 0)] < p);
}

#[test]
fn non_finite_measurements_are_refused_and_counted() {
    let mut f = StateFusion::new(&FusionParams::default()).unwrap();
    let o = f.step(0.2, 0.0, 0.0, m(f64::NAN, 0.0), m(0.05, 0.0));
    assert!(o.sonar.present && o.sonar.rejected && !o.sonar.used);
    assert!(o.vision.used && o.state[0].is_finite());
    assert_eq!(f.rejected_count(), 1);
    // A bad dt skips the prediction and is reported, never a NaN.
    let o = f.step(f64::NAN, 0.0, 0.0, m(0.05, 0.0), None);
    assert!(o.error.is_some() && o.state[0].is_finite());
}

#[test]
fn equals_a_hand_computed_kalman_filter() {
    // v = 0 makes the model linear (Φ = I, Q = diag(q_x, q_θ)·dt), and with diagonal R and a diagonal
    // prior the two components decouple: each is a scalar Kalman filter. The recursive variances are
    // computed here from their definition (λ = 0.1, m(0) = 0) and the sensor floors added.
    let p = FusionParams::default();
    let mut f = StateFusion::new(&p).unwrap();
    let zs = [
        (0.10, 0.02, 0.12, 0.01),
        (0.08, 0.03, 0.09, 0.015),
        (0.11, -0.01, 0.10, 0.0),
        (0.05, 0.00, 0.07, 0.005),
    ];
    let dt = 0.2;
    // (mean, variance) of the four signals: sonar x, sonar θ, vision x, vision θ.
    let mut mv = [(0.0f64, 0.0f64); 4];
    let mut x = [0.0f64, 0.0];
    let mut var = [p.initial_std_x.powi(2), p.initial_std_theta.powi(2)];
    let q = [p.process_noise_x * dt, p.process_noise_theta * dt];
    let floors = [
        p.sonar_floor_x,
        p.sonar_floor_theta,
        p.vision_floor_x,
        p.vision_floor_theta,
    ];
    for (sx, st, vx, vt) in zs {
        let z = [sx, st, vx, vt];
        let mut r = [0.0; 4];
        for i in 0..4 {
            let (m0, s0) = mv[i];
            let m1 = m0 + 0.1 * (z[i] - m0);
            let s1 = s0 + 0.1 * ((z[i] - m1).powi(2) - s0);
            mv[i] = (m1, s1);
            r[i] = s1 + floors[i];
        }
        for c in 0..2 {
            let pp = var[c] + q[c];
            // Two measurements of the same scalar: sequential Kalman updates.
            let (mut xc, mut pc) = (x[c], pp);
            for (zi, ri) in [(z[c], r[c]), (z[2 + c], r[2 + c])] {
                let k = pc / (pc + ri);
                xc += k * (zi - xc);
                pc *= 1.0 - k;
            }
            x[c] = xc;
            var[c] = pc;
        }
        let o = f.step(dt, 0.0, 0.0, m(sx, st), m(vx, vt));
        for c in 0..2 {
            assert!(
                (o.state[c] - x[c]).abs() < 1e-12,
                "state {c}: {} vs {}",
                o.state[c],
                x[c]
            );
            assert!((o.covariance[(c, c)] / var[c] - 1.0).abs() < 1e-9);
        }
        assert!(o.covariance[(0, 1)].abs() < 1e-15);
    }
}

/// A vision heading without a lateral offset (a vanishing point but no floor–wall lines) is fused as a
/// scalar observation of θ (H = [0 1]): θ̂ moves as the one-dimensional information filter says, x̂
/// and its variance do not move, and the vision's lateral weight is 0.
#[test]
fn a_heading_alone_updates_the_heading_only() {
    let p = FusionParams::default();
    let mut f = StateFusion::new(&p).unwrap();
    let z = 0.05;
    // dt = 0: no prediction noise, so the prior is the initial diag(σx², σθ²) at 0.
    let o = f.step(
        0.0,
        0.0,
        0.0,
        None,
        Some(PostureMeasurement { x: None, theta: z }),
    );
    assert!(o.vision.used && o.vision.heading_only && !o.vision.rejected);
    let r = o.vision.variance[1] + p.vision_floor_theta;
    let p0 = p.initial_std_theta.powi(2);
    let want = (z / r) / (1.0 / p0 + 1.0 / r);
    assert!(
        (o.state[1] - want).abs() < 1e-12,
        "{} vs {want}",
        o.state[1]
    );
    assert!((o.covariance[(1, 1)] - 1.0 / (1.0 / p0 + 1.0 / r)).abs() < 1e-12);
    assert_eq!(o.state[0], 0.0);
    assert!((o.covariance[(0, 0)] - p.initial_std_x.powi(2)).abs() < 1e-12);
    assert_eq!(o.vision.weight[0], 0.0);
    assert!(o.vision.weight[1] > 0.0);
    // A non-finite heading alone is refused like any non-finite measurement.
    let o = f.step(
        0.2,
        0.0,
        0.0,
        None,
        Some(PostureMeasurement {
            x: None,
            theta: f64::NAN,
        }),
    );
    assert!(o.vision.rejected && !o.vision.used);
}
