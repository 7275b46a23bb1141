//! Fusion: the information filter (prediction, local filters, the decentralized global combination of
//! the paper's appendix), the recursive variance estimator of section III.C, and stage 1 of the paper's
//! fusion (sonar + vision posture → fused posture). Pure, allocation-free maths on fixed-size nalgebra
//! types; no I/O.

mod info;
mod state;
mod variance;

pub use info::{
    Combined, Estimate, FusionError, Information, Observation, check_spd, combine, spd_inverse,
    symmetrise,
};
pub use state::{FusionParams, PostureMeasurement, SourceReport, StateFusion, StateFusionOutput};
pub use variance::RecursiveVariance;
