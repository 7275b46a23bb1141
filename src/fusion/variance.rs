//! The recursive (exponentially weighted) mean and variance of one signal, paper section III.C.

use super::info::FusionError;

/// Running mean and variance of a signal, updated once per sample:
/// `m(k) = m(k−1) + λ (z(k) − m(k−1))`, `σ²(k) = σ²(k−1) + λ ((z(k) − m(k))² − σ²(k−1))`,
/// with `m(0) = 0`, `σ²(0) = 0`. A jump in `z` raises `σ²` (a door seen by the sonar).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecursiveVariance {
    damping: f64,
    mean: f64,
    variance: f64,
    samples: u64,
}

impl RecursiveVariance {
    /// A new estimator with damping factor `λ` (the paper's 0.1); `λ` must be in (0, 1].
    pub fn new(damping: f64) -> Result<Self, FusionError> {
        if !(damping > 0.0 && damping <= 1.0) {
            return Err(FusionError::BadParameter("variance damping"));
        }
        Ok(RecursiveVariance {
            damping,
            mean: 0.0,
            variance: 0.0,
            samples: 0,
        })
    }

    /// Adds one sample and returns the new variance; a non-finite sample is refused and leaves the
    /// estimator unchanged.
    pub fn update(&mut self, z: f64) -> Result<f64, FusionError> {
        if !z.is_finite() {
            return Err(FusionError::NonFinite("variance sample"));
        }
        let mean = self.mean + self.damping * (z - self.mean);
        let dev = z - mean;
        let variance = self.variance + self.damping * (dev * dev - self.variance);
        if !(mean.is_finite() && variance.is_finite()) {
            return Err(FusionError::NonFinite("variance sample"));
        }
        self.mean = mean;
        self.variance = variance;
        self.samples += 1;
        Ok(variance)
    }

    /// The running mean `m(k)`.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// The running variance `σ²(k)` (≥ 0).
    pub fn variance(&self) -> f64 {
        self.variance
    }

    /// Number of samples accepted so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The damping factor `λ`.
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// Back to `m = 0`, `σ² = 0`, no samples.
    pub fn reset(&mut self) {
        self.mean = 0.0;
        self.variance = 0.0;
        self.samples = 0;
    }
}
