//! The daemon: turns a validated [`crate::config::Config`] into a running stage graph (the robot or
//! the simulator, the camera, the estimators, fusion and control, telemetry), handles signals, and
//! produces the end-of-run summary.

pub mod adapters;
pub mod signals;
pub mod summary;

pub use summary::{Summary, SummarySink, Totals};
