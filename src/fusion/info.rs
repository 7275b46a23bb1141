//! The information filter in fixed-size form: information pairs, prediction, local measurement
//! contributions and the decentralized combination of local filters (the paper's appendix).
//!
//! Notation follows the appendix and `method.md`: `Y = P⁻¹` is the information matrix, `ŷ = Y x̂` the
//! information vector. Every function validates its inputs (finite, covariances symmetric positive
//! definite) and returns a [`FusionError`] instead of producing a NaN. Nothing here allocates.

use nalgebra::{SMatrix, SVector};

/// Why an information-filter operation was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FusionError {
    /// An input (named) contained NaN or an infinity.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    /// A matrix (named) that must be symmetric positive definite is not, or is numerically singular.
    #[error("{0} is not symmetric positive definite (or is numerically singular)")]
    NotPositiveDefinite(&'static str),
    /// A parameter (named) is outside its documented range.
    #[error("parameter {0} is out of range")]
    BadParameter(&'static str),
}

/// Smallest accepted ratio between the smallest and largest squared Cholesky pivots: below it the
/// matrix is treated as singular (its inverse would carry no correct digits).
const MIN_PIVOT_RATIO: f64 = 1e-14;

/// `(m + mᵀ)/2`.
#[inline]
pub fn symmetrise<const N: usize>(m: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}

#[inline]
fn all_finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// Checks `m` finite and symmetric positive definite (after symmetrisation) and returns the
/// symmetrised matrix and its inverse.
pub fn spd_inverse<const N: usize>(
    m: &SMatrix<f64, N, N>,
    what: &'static str,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, N>), FusionError> {
    if !all_finite(m) {
        return Err(FusionError::NonFinite(what));
    }
    let s = symmetrise(m);
    let chol = s.cholesky().ok_or(FusionError::NotPositiveDefinite(what))?;
    let l = chol.l_dirty();
    let mut lo = f64::INFINITY;
    let mut hi = 0.0_f64;
    for i in 0..N {
        let d = l[(i, i)] * l[(i, i)];
        lo = lo.min(d);
        hi = hi.max(d);
    }
    if !(lo > 0.0 && lo >= MIN_PIVOT_RATIO * hi) {
        return Err(FusionError::NotPositiveDefinite(what));
    }
    let inv = symmetrise(&chol.inverse());
    if !all_finite(&inv) {
        return Err(FusionError::NotPositiveDefinite(what));
    }
    Ok((s, inv))
}

/// Checks that `m` is finite and symmetric positive definite; returns it symmetrised.
pub fn check_spd<const N: usize>(
    m: &SMatrix<f64, N, N>,
    what: &'static str,
) -> Result<SMatrix<f64, N, N>, FusionError> {
    spd_inverse(m, what).map(|(s, _)| s)
}

/// A state estimate in covariance form: `x̂` and `P`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate<const N: usize> {
    /// The state estimate `x̂`.
    pub state: SVector<f64, N>,
    /// Its error covariance `P` (symmetric positive definite).
    pub covariance: SMatrix<f64, N, N>,
}

/// An information pair (`ŷ`, `Y`): the information form of an estimate, or a measurement's
/// contribution (`i`, `I`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Information<const N: usize> {
    /// Information vector `ŷ = Y x̂` (or a contribution `i = Hᵀ R⁻¹ z`).
    pub vector: SVector<f64, N>,
    /// Information matrix `Y = P⁻¹` (or a contribution `I = Hᵀ R⁻¹ H`).
    pub matrix: SMatrix<f64, N, N>,
}

impl<const N: usize> Information<N> {
    /// No information at all (`ŷ = 0`, `Y = 0`): a flat prior.
    pub fn zero() -> Self {
        Information {
            vector: SVector::zeros(),
            matrix: SMatrix::zeros(),
        }
    }

    /// The information form of the estimate (`x̂`, `P`); `P` must be symmetric positive definite.
    pub fn from_estimate(
        state: &SVector<f64, N>,
        covariance: &SMatrix<f64, N, N>,
    ) -> Result<Self, FusionError> {
        if !all_finite(state) {
            return Err(FusionError::NonFinite("state"));
        }
        let (_, y) = spd_inverse(covariance, "covariance")?;
        Ok(Information {
            vector: y * state,
            matrix: y,
        })
    }

    /// The covariance form (`x̂ = Y⁻¹ ŷ`, `P = Y⁻¹`); `Y` must be symmetric positive definite.
    pub fn estimate(&self) -> Result<Estimate<N>, FusionError> {
        if !all_finite(&self.vector) {
            return Err(FusionError::NonFinite("information vector"));
        }
        let (_, p) = spd_inverse(&self.matrix, "information matrix")?;
        let state = p * self.vector;
        if !all_finite(&state) {
            return Err(FusionError::NonFinite("state"));
        }
        Ok(Estimate {
            state,
            covariance: p,
        })
    }

    /// Prediction in information form with the linear model `x(k) = Φ x(k−1) + B u + w`, `w ~ N(0, Q)`:
    /// `Y(k|k−1) = [Φ Y⁻¹ Φᵀ + Q]⁻¹`, `ŷ(k|k−1) = Y(k|k−1) (Φ x̂ + B u)`.
    /// `bu` is the input term `B u` (zeros for none). `Y` and `Q` must be symmetric positive definite.
    pub fn predict(
        &self,
        phi: &SMatrix<f64, N, N>,
        bu: &SVector<f64, N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<Self, FusionError> {
        if !all_finite(phi) {
            return Err(FusionError::NonFinite("transition matrix"));
        }
        if !all_finite(bu) {
            return Err(FusionError::NonFinite("input term"));
        }
        let prior = self.estimate()?;
        self.propagate(&(phi * prior.state + bu), &prior.covariance, phi, q)
    }

    /// Prediction for a linearised (extended) model: the predicted state `x_pred = f(x̂, u)` is given,
    /// `Φ = ∂f/∂x` at `x̂` propagates the covariance: `Y(k|k−1) = [Φ Y⁻¹ Φᵀ + Q]⁻¹`,
    /// `ŷ(k|k−1) = Y(k|k−1) x_pred`.
    pub fn predict_to(
        &self,
        x_pred: &SVector<f64, N>,
        phi: &SMatrix<f64, N, N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<Self, FusionError> {
        if !all_finite(phi) {
            return Err(FusionError::NonFinite("transition matrix"));
        }
        if !all_finite(x_pred) {
            return Err(FusionError::NonFinite("predicted state"));
        }
        let prior = self.estimate()?;
        self.propagate(x_pred, &prior.covariance, phi, q)
    }

    fn propagate(
        &self,
        x_pred: &SVector<f64, N>,
        p: &SMatrix<f64, N, N>,
        phi: &SMatrix<f64, N, N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<Self, FusionError> {
        check_spd(q, "process noise Q")?;
        let p_pred = phi * p * phi.transpose() + symmetrise(q);
        let (_, y_pred) = spd_inverse(&p_pred, "predicted covariance")?;
        let vector = y_pred * x_pred;
        if !all_finite(&vector) {
            return Err(FusionError::NonFinite("predicted information vector"));
        }
        Ok(Information {
            vector,
            matrix: y_pred,
        })
    }

    /// The local filter's estimation step: `ŷ_i = ŷ(k|k−1) + i_i`, `Y_i = Y(k|k−1) + I_i`.
    pub fn add(&self, contribution: &Information<N>) -> Result<Self, FusionError> {
        let out = Information {
            vector: self.vector + contribution.vector,
            matrix: symmetrise(&(self.matrix + contribution.matrix)),
        };
        if !all_finite(&out.vector) || !all_finite(&out.matrix) {
            return Err(FusionError::NonFinite("local information"));
        }
        Ok(out)
    }
}

/// One linear observation `z = H x + v`, `v ~ N(0, R)`, with measurement dimension `M`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation<const N: usize, const M: usize> {
    /// Observation matrix `H` (M × N).
    pub h: SMatrix<f64, M, N>,
    /// Measurement noise covariance `R` (M × M, symmetric positive definite).
    pub r: SMatrix<f64, M, M>,
    /// The measurement `z`.
    pub z: SVector<f64, M>,
}

impl<const N: usize, const M: usize> Observation<N, M> {
    /// The observation's information contribution: `i = Hᵀ R⁻¹ z`, `I = Hᵀ R⁻¹ H`.
    /// Rejects non-finite `H` or `z` and an `R` that is not symmetric positive definite.
    pub fn contribution(&self) -> Result<Information<N>, FusionError> {
        if !all_finite(&self.h) {
            return Err(FusionError::NonFinite("observation matrix H"));
        }
        if !all_finite(&self.z) {
            return Err(FusionError::NonFinite("measurement z"));
        }
        let (_, r_inv) = spd_inverse(&self.r, "measurement noise R")?;
        let ht_rinv = self.h.transpose() * r_inv;
        let out = Information {
            vector: ht_rinv * self.z,
            matrix: symmetrise(&(ht_rinv * self.h)),
        };
        if !all_finite(&out.vector) || !all_finite(&out.matrix) {
            return Err(FusionError::NonFinite("measurement information"));
        }
        Ok(out)
    }

    /// The local filter for this observation: `prior + contribution()`.
    pub fn local_update(&self, prior: &Information<N>) -> Result<Information<N>, FusionError> {
        prior.add(&self.contribution()?)
    }
}

/// The global filter's result: the fused information and how many local filters went into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Combined<const N: usize> {
    /// The fused information `(ŷ(k), Y(k))`.
    pub information: Information<N>,
    /// Number of valid local filters `n` that were combined.
    pub sources: usize,
}

/// The decentralized information filter's global combination, exactly as the appendix writes it:
/// `ŷ(k) = Σ ŷ_i(k) − (n−1) ŷ(k|k−1)`, `Y(k) = Σ Y_i(k) − (n−1) Y(k|k−1)`, over the `n` local filters that
/// are `Some` (an invalid source, `None`, adds no information). With `n = 0` the result is the prior.
/// The fused `Y` is symmetrised and must be positive definite (checked by Cholesky) unless `n = 0`.
pub fn combine<const N: usize>(
    prior: &Information<N>,
    locals: &[Option<Information<N>>],
) -> Result<Combined<N>, FusionError> {
    if !all_finite(&prior.vector) || !all_finite(&prior.matrix) {
        return Err(FusionError::NonFinite("prior information"));
    }
    let mut vector = SVector::<f64, N>::zeros();
    let mut matrix = SMatrix::<f64, N, N>::zeros();
    let mut n = 0usize;
    for local in locals.iter().flatten() {
        if !all_finite(&local.vector) || !all_finite(&local.matrix) {
            return Err(FusionError::NonFinite("local information"));
        }
        vector += local.vector;
        matrix += local.matrix;
        n += 1;
    }
    if n == 0 {
        return Ok(Combined {
            information: *prior,
            sources: 0,
        });
    }
    let extra = (n - 1) as f64;
    vector -= prior.vector * extra;
    matrix -= prior.matrix * extra;
    let matrix = check_spd(&matrix, "fused information matrix")?;
    Ok(Combined {
        information: Information { vector, matrix },
        sources: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix2, Vector1, Vector2};

    #[test]
    fn scalar_fusion_is_inverse_variance_weighting() {
        // Two scalar sensors z1 = 1 (var 1), z2 = 3 (var 3), flat prior: x̂ = (1/1 + 3/3)/(1/1 + 1/3) = 1.5.
        let prior = Information::<1>::zero();
        let l1 = Observation::<1, 1> {
            h: Matrix1::new(1.0),
            r: Matrix1::new(1.0),
            z: Vector1::new(1.0),
        }
        .local_update(&prior)
        .unwrap();
        let l2 = Observation::<1, 1> {
            h: Matrix1::new(1.0),
            r: Matrix1::new(3.0),
            z: Vector1::new(3.0),
        }
        .local_update(&prior)
        .unwrap();
        let c = combine(&prior, &[Some(l1), None, Some(l2)]).unwrap();
        assert_eq!(c.sources, 2);
        let e = c.information.estimate().unwrap();
        assert!((e.state[0] - 1.5).abs() < 1e-15);
        assert!((e.covariance[(0, 0)] - 0.75).abs() < 1e-15);
    }

    #[test]
    fn bad_inputs_are_errors_not_nans() {
        let obs = Observation::<2, 1> {
            h: SMatrix::<f64, 1, 2>::new(1.0, 0.0),
            r: Matrix1::new(1.0),
            z: Vector1::new(f64::NAN),
        };
        assert_eq!(
            obs.contribution(),
            Err(FusionError::NonFinite("measurement z"))
        );
        let obs = Observation::<2, 1> {
            r: Matrix1::new(-1.0),
            z: Vector1::new(0.0),
            ..obs
        };
        assert_eq!(
            obs.contribution(),
            Err(FusionError::NotPositiveDefinite("measurement noise R"))
        );
        // Zero information cannot be turned into an estimate, nor predicted.
        let z = Information::<2>::zero();
        assert!(matches!(
            z.estimate(),
            Err(FusionError::NotPositiveDefinite(_))
        ));
        assert!(
            z.predict(
                &Matrix2::identity(),
                &Vector2::zeros(),
                &Matrix2::identity()
            )
            .is_err()
        );
        // A singular (rank-1) covariance is refused.
        let p = Matrix2::new(1.0, 1.0, 1.0, 1.0);
        assert!(Information::from_estimate(&Vector2::zeros(), &p).is_err());
        // Q that is not positive definite is refused.
        let i = Information::from_estimate(&Vector2::zeros(), &Matrix2::identity()).unwrap();
        assert!(
            i.predict(&Matrix2::identity(), &Vector2::zeros(), &Matrix2::zeros())
                .is_err()
        );
    }
}
