//! Angular velocity and acceleration from odometry samples at irregular times: a two-state Kalman
//! filter (`ω`, `ω̇`) driven by white `ω̈`, whose gains follow the actual sample spacing, so dropped SIPs,
//! jittered periods and repeated timestamps are handled by the same equations.
//!
//! Model between samples `dt` apart: `Φ = [[1, dt], [0, 1]]`,
//! `Q = q [[dt³/3, dt²/2], [dt²/2, dt]]`, measurement `z = ω + v`, `v ~ N(0, σ²)`. Two samples with the same
//! timestamp give `dt = 0`, `Q = 0`: the second simply refines the first (never a division by `dt`).
//! A gap longer than `max_age` restarts the filter at the new sample.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use super::dynamics::AngularRates;
use crate::check::Checker;
use crate::clock::Time;
use crate::fusion::FusionError;

/// Standard deviation of the initial `ω̇` (rad/s²) when the filter (re)starts: uninformative, so the
/// second sample sets `ω̇` by differencing.
const INITIAL_RATE_STD: f64 = 10.0;

/// Parameters of the odometry rate estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RateParams {
    /// Standard deviation of one `ω` sample, rad/s; > 0. Default 0.005: the P2DX wheel-speed
    /// quantisation (1 mm/s per wheel → 0.0028 rad/s of `ω`) plus velocity-loop jitter.
    pub measurement_std: f64,
    /// Spectral density `q` of the white `ω̈` that drives the model, rad²/s⁵; > 0. Default 0.2, chosen
    /// on the plant at 100 ms SIPs with 3 mrad/s of noise: among 0.01 … 20 it gives the lowest ω̇ error
    /// through a 0.2 rad/s command step and a lower closed-loop lateral error than a loose filter
    /// (`tests/control_closed_loop.rs` measures both).
    pub jerk_density: f64,
    /// Longest extrapolation from the last sample to the query time, s; ≥ 0. Default 0.1 (one SIP).
    pub max_extrapolation: f64,
    /// Rates whose last sample is older than this are stale: no estimate; > 0. Default 0.5 s (five
    /// missed SIPs).
    pub max_age: f64,
}

impl Default for RateParams {
    fn default() -> Self {
        RateParams {
            measurement_std: 0.005,
            jerk_density: 0.2,
            max_extrapolation: 0.1,
            max_age: 0.5,
        }
    }
}

impl RateParams {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.positive(&format!("{prefix}.measurement_std"), self.measurement_std);
        c.positive(&format!("{prefix}.jerk_density"), self.jerk_density);
        c.non_negative(
            &format!("{prefix}.max_extrapolation"),
            self.max_extrapolation,
        );
        c.positive(&format!("{prefix}.max_age"), self.max_age);
        c.check(
            self.max_extrapolation.is_nan() || self.max_extrapolation <= self.max_age,
            &format!("{prefix}.max_extrapolation"),
            self.max_extrapolation,
            &format!("must be <= {prefix}.max_age = {}", self.max_age),
        );
    }
}

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RateError {
    /// The sample was NaN or infinite.
    #[error("non-finite angular-velocity sample")]
    NonFinite,
    /// The sample is older than the last accepted one.
    #[error("angular-velocity sample out of order")]
    OutOfOrder,
}

/// The odometry rate estimator. Feed every SIP's `ω` with [`RateEstimator::push`]; read the rates at
/// the tick with [`RateEstimator::estimate_at`].
#[derive(Debug, Clone)]
pub struct RateEstimator {
    params: RateParams,
    x: Vector2<f64>,
    p: Matrix2<f64>,
    last: Option<Time>,
    rejected: u64,
}

impl RateEstimator {
    /// A new estimator with no samples; fails on out-of-range parameters.
    pub fn new(params: &RateParams) -> Result<Self, FusionError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(params.measurement_std) {
            return Err(FusionError::BadParameter("measurement_std"));
        }
        if !ok(params.jerk_density) {
            return Err(FusionError::BadParameter("jerk_density"));
        }
        if !(params.max_extrapolation.is_finite() && params.max_extrapolation >= 0.0) {
            return Err(FusionError::BadParameter("max_extrapolation"));
        }
        if !ok(params.max_age) {
            return Err(FusionError::BadParameter("max_age"));
        }
        Ok(RateEstimator {
            params: params.clone(),
            x: Vector2::zeros(),
            p: Matrix2::zeros(),
            last: None,
            rejected: 0,
        })
    }

    /// Forgets all samples.
    pub fn reset(&mut self) {
        self.last = None;
        self.x = Vector2::zeros();
        self.p = Matrix2::zeros();
    }

    /// Samples refused so far.
    pub fn rejected_count(&self) -> u64 {
        self.rejected
    }

    /// Time of the last accepted sample.
    pub fn last_sample(&self) -> Option<Time> {
        self.last
    }

    fn restart(&mut self, t: Time, omega: f64) {
        let r = self.params.measurement_std * self.params.measurement_std;
        self.x = Vector2::new(omega, 0.0);
        self.p = Matrix2::new(r, 0.0, 0.0, INITIAL_RATE_STD * INITIAL_RATE_STD);
        self.last = Some(t);
    }

    /// Adds one measured `ω` (rad/s, clockwise positive) taken at `t`.
    pub fn push(&mut self, t: Time, omega: f64) -> Result<(), RateError> {
        if !omega.is_finite() {
            self.rejected += 1;
            return Err(RateError::NonFinite);
        }
        let Some(last) = self.last else {
            self.restart(t, omega);
            return Ok(());
        };
        if t < last {
            self.rejected += 1;
            return Err(RateError::OutOfOrder);
        }
        let dt = (t - last).as_secs_f64();
        if dt > self.params.max_age {
            self.restart(t, omega);
            return Ok(());
        }
        let q = self.params.jerk_density;
        let phi = Matrix2::new(1.0, dt, 0.0, 1.0);
        let qm = Matrix2::new(
            q * dt * dt * dt / 3.0,
            q * dt * dt / 2.0,
            q * dt * dt / 2.0,
            q * dt,
        );
        let xp = phi * self.x;
        let pp = phi * self.p * phi.transpose() + qm;
        let r = self.params.measurement_std * self.params.measurement_std;
        // Scalar measurement of ω: S = P₀₀ + r > 0 always (r > 0).
        let s = pp[(0, 0)] + r;
        let k = Vector2::new(pp[(0, 0)] / s, pp[(1, 0)] / s);
        let innov = omega - xp[0];
        let x = xp + k * innov;
        // Joseph form with H = [1, 0] keeps P symmetric positive definite.
        let ikh = Matrix2::new(1.0 - k[0], 0.0, -k[1], 1.0);
        let p = ikh * pp * ikh.transpose() + k * k.transpose() * r;
        let p = (p + p.transpose()) * 0.5;
        if x.iter().chain(p.iter()).all(|v| v.is_finite()) {
            self.x = x;
            self.p = p;
            self.last = Some(t);
        } else {
            self.restart(t, omega);
        }
        Ok(())
    }

    /// The rates at `now`: the filtered state extrapolated from the last sample by at most
    /// `max_extrapolation`; `None` with no sample yet or when the last one is older than `max_age`.
    pub fn estimate_at(&self, now: Time) -> Option<AngularRates> {
        let last = self.last?;
        let age = now.saturating_since(last).as_secs_f64();
        if age > self.params.max_age {
            return None;
        }
        let h = age.min(self.params.max_extrapolation);
        Some(AngularRates {
            omega: self.x[0] + self.x[1] * h,
            omega_dot: self.x[1],
        })
    }
}
