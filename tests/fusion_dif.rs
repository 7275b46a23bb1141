//! The decentralized information filter (local filters + the appendix's global combination) equals a
//! centralized covariance-form Kalman filter fed the same measurements, on seeded random problems.

use agvd::fusion::{Information, Observation, combine};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The test problems' generator: xoshiro256++ (`rand_xoshiro`).
struct Rng(Xoshiro256PlusPlus);
impl Rng {
    fn new(seed: u64) -> Rng {
        Rng(Xoshiro256PlusPlus::seed_from_u64(seed))
    }
    fn next_u64(&mut self) -> u64 {
        rand::Rng::next_u64(&mut self.0)
    }
    /// Uniform in [-1, 1).
    fn sym(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn matrix<const R: usize, const C: usize>(&mut self, scale: f64) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| scale * self.sym())
    }
    /// A random symmetric positive definite matrix `lo·I + B Bᵀ (hi − lo)/D`, `B` uniform in [−1, 1]:
    /// its eigenvalues lie in `[lo, lo + (hi − lo)·D]`, so it is well conditioned.
    fn spd<const D: usize>(&mut self, lo: f64, hi: f64) -> SMatrix<f64, D, D> {
        let b: SMatrix<f64, D, D> = self.matrix(1.0);
        let m = b * b.transpose() * ((hi - lo) / D as f64) + SMatrix::<f64, D, D>::identity() * lo;
        (m + m.transpose()) * 0.5
    }
}

/// The plain covariance-form Kalman filter on stacked measurements (dynamic sizes: test code only).
struct Kalman {
    x: DVector<f64>,
    p: DMatrix<f64>,
}
impl Kalman {
    fn predict(&mut self, phi: &DMatrix<f64>, bu: &DVector<f64>, q: &DMatrix<f64>) {
        self.x = phi * &self.x + bu;
        self.p = phi * &self.p * phi.transpose() + q;
    }
    fn update(&mut self, h: &DMatrix<f64>, r: &DMatrix<f64>, z: &DVector<f64>) {
        let s = h * &self.p * h.transpose() + r;
        let k = &self.p * h.transpose() * s.try_inverse().unwrap();
        self.x = &self.x + &k * (z - h * &self.x);
        let n = self.p.nrows();
        let ikh = DMatrix::identity(n, n) - &k * h;
        // Joseph form.
        self.p = &ikh * &self.p * ikh.transpose() + &k * r * k.transpose();
    }
}

fn rel(a: f64, b: f64) -> f64 {
    a / b.max(1e-300)
}

fn to_d<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_fn(R, C, |i, j| m[(i, j)])
}

/// Runs `steps` DIF steps with `n` sources of dimension `M` on an `N`-state problem and checks
/// every step against the centralized KF. Returns the worst relative error seen.
fn check<const N: usize, const M: usize>(seed: u64, n: usize, steps: usize, predict: bool) -> f64 {
    assert!(n <= 5);
    let mut rng = Rng::new(seed);
    let x0: SVector<f64, N> = rng.matrix(1.0);
    let p0: SMatrix<f64, N, N> = rng.spd(0.5, 2.0);
    let mut info = Information::from_estimate(&x0, &p0).unwrap();
    let mut kf = Kalman {
        x: DVector::from_fn(N, |i, _| x0[i]),
        p: to_d(&p0),
    };
    let phi: SMatrix<f64, N, N> = SMatrix::identity() + rng.matrix(0.3);
    let b: SMatrix<f64, N, 2> = rng.matrix(1.0);
    let q: SMatrix<f64, N, N> = rng.spd(0.01, 0.1);
    let hs: [SMatrix<f64, M, N>; 5] = std::array::from_fn(|_| rng.matrix(1.0));
    let rs: [SMatrix<f64, M, M>; 5] = std::array::from_fn(|_| rng.spd(0.1, 2.0));
    let mut worst = 0.0_f64;
    for step in 0..steps {
        let prior = if predict {
            let u = SVector::<f64, 2>::new(rng.sym(), rng.sym());
            let bu = b * u;
            kf.predict(&to_d(&phi), &DVector::from_fn(N, |i, _| bu[i]), &to_d(&q));
            info.predict(&phi, &bu, &q).unwrap()
        } else {
            info
        };
        // Sources: each valid with probability ~0.8, but at least one every other step.
        let mut locals: [Option<Information<N>>; 5] = [None; 5];
        let mut stacked_h = Vec::new();
        let mut stacked_z = Vec::new();
        let mut blocks = Vec::new();
        for i in 0..n {
            let valid = rng.sym() > -0.6 || (i == 0 && step % 2 == 0);
            if !valid {
                continue;
            }
            let z: SVector<f64, M> = rng.matrix(2.0);
            let obs = Observation {
                h: hs[i],
                r: rs[i],
                z,
            };
            locals[i] = Some(obs.local_update(&prior).unwrap());
            stacked_h.push(hs[i]);
            stacked_z.push(z);
            blocks.push(rs[i]);
        }
        let c = combine(&prior, &locals[..n]).unwrap();
        assert_eq!(c.sources, blocks.len());
        if !blocks.is_empty() {
            let k = blocks.len();
            let mut h = DMatrix::zeros(k * M, N);
            let mut r = DMatrix::zeros(k * M, k * M);
            let mut z = DVector::zeros(k * M);
            for j in 0..k {
                h.view_mut((j * M, 0), (M, N)).copy_from(&stacked_h[j]);
                r.view_mut((j * M, j * M), (M, M)).copy_from(&blocks[j]);
                z.rows_mut(j * M, M).copy_from(&stacked_z[j]);
            }
            kf.update(&h, &r, &z);
        }
        info = c.information;
        let est = info.estimate().unwrap();
        let dx = (DVector::from_fn(N, |i, _| est.state[i]) - &kf.x).norm();
        let dp = (to_d(&est.covariance) - &kf.p).norm();
        let ex = rel(dx, kf.x.norm().max(kf.p.norm().sqrt()));
        let ep = rel(dp, kf.p.norm());
        worst = worst.max(ex).max(ep);
        assert!(
            ex < 1e-9 && ep < 1e-9,
            "seed {seed} N={N} M={M} n={n} step {step}: state rel err {ex:e}, covariance rel err {ep:e}"
        );
    }
    worst
}

#[test]
fn dif_equals_centralized_kalman_with_prediction() {
    let mut worst = 0.0_f64;
    for seed in 0..20u64 {
        for &n in &[2usize, 3, 5] {
            worst = worst.max(check::<1, 1>(seed, n, 25, true));
            worst = worst.max(check::<2, 1>(seed + 100, n, 25, true));
            worst = worst.max(check::<2, 2>(seed + 200, n, 25, true));
            worst = worst.max(check::<4, 2>(seed + 300, n, 25, true));
            worst = worst.max(check::<4, 3>(seed + 400, n, 25, true));
        }
    }
    eprintln!("DIF vs centralized KF, with prediction: worst relative error {worst:e}");
    assert!(worst < 1e-9, "worst relative error {worst:e}");
}

#[test]
fn dif_equals_centralized_kalman_without_prediction() {
    // Static fusion: successive measurement batches on the same state, no prediction step.
    let mut worst = 0.0_f64;
    for seed in 0..20u64 {
        for &n in &[2usize, 3, 5] {
            worst = worst.max(check::<1, 1>(seed + 1000, n, 10, false));
            worst = worst.max(check::<2, 2>(seed + 1100, n, 10, false));
            worst = worst.max(check::<4, 1>(seed + 1200, n, 10, false));
            worst = worst.max(check::<4, 4>(seed + 1300, n, 10, false));
        }
    }
    eprintln!("DIF vs centralized KF, without prediction: worst relative error {worst:e}");
    assert!(worst < 1e-9, "worst relative error {worst:e}");
}

#[test]
fn global_combination_is_the_appendix_formula() {
    // One hand-sized case: N = 1, prior x = 0 with P = 1 (ŷ = 0, Y = 1); three sensors z = 1, 2, 4
    // with R = 1, 2, 4. Local filters: (ŷ_i, Y_i) = (1, 2), (1, 1.5), (1, 1.25). Global:
    // ŷ = 3 − 2·0 = 3, Y = 4.75 − 2·1 = 2.75, so x̂ = 3/2.75 and P = 1/2.75.
    let prior = Information::from_estimate(
        &SVector::<f64, 1>::new(0.0),
        &SMatrix::<f64, 1, 1>::new(1.0),
    )
    .unwrap();
    let mk = |z: f64, r: f64| {
        Some(
            Observation::<1, 1> {
                h: SMatrix::<f64, 1, 1>::new(1.0),
                r: SMatrix::<f64, 1, 1>::new(r),
                z: SVector::<f64, 1>::new(z),
            }
            .local_update(&prior)
            .unwrap(),
        )
    };
    let locals = [mk(1.0, 1.0), mk(2.0, 2.0), mk(4.0, 4.0)];
    assert_eq!(locals[1].unwrap().matrix[(0, 0)], 1.5);
    let c = combine(&prior, &locals).unwrap();
    assert!((c.information.vector[0] - 3.0).abs() < 1e-15);
    assert!((c.information.matrix[(0, 0)] - 2.75).abs() < 1e-15);
    let e = c.information.estimate().unwrap();
    assert!((e.state[0] - 3.0 / 2.75).abs() < 1e-15);
    assert!((e.covariance[(0, 0)] - 1.0 / 2.75).abs() < 1e-15);
    // Invalid sources change nothing: the same two valid sources with or without `None`s between.
    let a = combine(&prior, &[locals[0], None, locals[2]]).unwrap();
    let b = combine(&prior, &[locals[0], locals[2]]).unwrap();
    assert_eq!(a, b);
    assert_eq!(combine(&prior, &[None, None]).unwrap().information, prior);
}
