//! The recursive variance estimator of section III.C (λ = 0.1) against hand-computed values, its
//! response to a step (the paper's Fig. 10: a door or a loss of texture raises a source's variance) and
//! its expected value on stationary noise.

use agvd::fusion::RecursiveVariance;

#[test]
fn matches_a_hand_computed_sequence() {
    // λ = 0.1, m(0) = 0, σ²(0) = 0, z = 1, 1, 0, 2, computed by hand:
    // k=1: m = 0.1,    σ² = 0.1·(0.9)²                               = 0.081
    // k=2: m = 0.19,   σ² = 0.081 + 0.1·(0.81² − 0.081)              = 0.13851
    // k=3: m = 0.171,  σ² = 0.13851 + 0.1·(0.171² − 0.13851)         = 0.1275831
    // k=4: m = 0.3539, σ² = 0.1275831 + 0.1·(1.6461² − 0.1275831)    = 0.385789311
    let expected = [
        (0.1, 0.081),
        (0.19, 0.13851),
        (0.171, 0.1275831),
        (0.3539, 0.385789311),
    ];
    let mut v = RecursiveVariance::new(0.1).unwrap();
    for (z, (m, s2)) in [1.0, 1.0, 0.0, 2.0].into_iter().zip(expected) {
        let got = v.update(z).unwrap();
        assert!((v.mean() - m).abs() < 1e-14, "mean {} vs {m}", v.mean());
        assert!((got - s2).abs() < 1e-14, "variance {got} vs {s2}");
        assert_eq!(got, v.variance());
    }
    assert_eq!(v.samples(), 4);
    // A non-finite sample is refused and changes nothing.
    let before = v;
    assert!(v.update(f64::NAN).is_err());
    assert!(v.update(f64::INFINITY).is_err());
    assert_eq!(v, before);
    v.reset();
    assert_eq!((v.mean(), v.variance(), v.samples()), (0.0, 0.0, 0));
    // λ outside (0, 1] is refused.
    assert!(RecursiveVariance::new(0.0).is_err());
    assert!(RecursiveVariance::new(1.5).is_err());
    assert!(RecursiveVariance::new(f64::NAN).is_err());
}

#[test]
fn a_step_raises_the_variance_as_in_fig_10() {
    // After a long constant input c the mean is c and the variance 0. A step of height h then gives
    // deviations z − m(j) = h (1−λ)^j, so with λ = 0.1 the variance follows the closed form
    // σ²(j) = λ h² Σᵢ (1−λ)^{j−i} (1−λ)^{2i} = h² 0.9^{j+1} (1 − 0.9^j): it rises from 0, peaks near
    // j = ln ½ / ln 0.9 ≈ 6.6 at 0.225 h², and decays back as the mean catches up.
    let (c, h) = (0.05, 0.8);
    let mut v = RecursiveVariance::new(0.1).unwrap();
    for _ in 0..600 {
        v.update(c).unwrap();
    }
    assert!((v.mean() - c).abs() < 1e-15);
    assert!(v.variance() < 1e-20);
    let mut peak = (0usize, 0.0f64);
    let mut prev = v.variance();
    for j in 1..=60usize {
        let s2 = v.update(c + h).unwrap();
        let closed = h * h * 0.9f64.powi(j as i32 + 1) * (1.0 - 0.9f64.powi(j as i32));
        assert!(
            (s2 - closed).abs() < 1e-12,
            "j = {j}: {s2} vs closed form {closed}"
        );
        if j <= 6 {
            assert!(
                s2 > prev,
                "the variance must rise right after the step (j = {j})"
            );
        }
        if s2 > peak.1 {
            peak = (j, s2);
        }
        prev = s2;
    }
    assert!(peak.0 == 6 || peak.0 == 7, "peak at j = {}", peak.0);
    assert!(
        (peak.1 - 0.225 * h * h).abs() < 0.005 * h * h,
        "peak {}",
        peak.1
    );
    // 60 samples on, the variance has decayed below 1 % of its peak.
    assert!(prev < 0.01 * peak.1);
}

#[test]
fn stationary_noise_gives_the_expected_variance() {
    // For white noise of variance s², z(k) − m(k−1) has variance s² (1 + λ/(2−λ)) = 2 s²/(2−λ) and
    // z(k) − m(k) = (1−λ)(z(k) − m(k−1)), so E[σ²] = 2 (1−λ)² s² / (2−λ) = 0.852 6 s² at λ = 0.1.
    let s = 0.02;
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
    let mut v = RecursiveVariance::new(0.1).unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for k in 0..200_000 {
        let s2 = v
            .update(s * rng.sample::<f64, _>(rand_distr::StandardNormal))
            .unwrap();
        if k >= 1000 {
            sum += s2;
            n += 1;
        }
    }
    let mean = sum / n as f64;
    let expected = 2.0 * 0.81 / 1.9 * s * s;
    assert!(
        (mean / expected - 1.0).abs() < 0.02,
        "mean σ² {mean:e} vs {expected:e}"
    );
}
