//! Fault injection for simulation: the `[faults]` config section, the run's fault plan (scheduled
//! windows for tests, random ones for the soak, all deterministic from `run.seed`), and the wrappers
//! that inject the faults at the hardware boundary without touching the stage logic: around the sonar
//! ring ([`SonarFaults`]), the camera ([`FaultyCamera`]) and the serial byte stream ([`FaultyTransport`]).
//!
//! Each wrapper counts what it did in the run's counters (`faults.*`), so a test or the soak can match
//! every drop the daemon reports against the faults that caused it.

mod camera;
mod config;
mod link;
mod plan;
mod sonar;
#[cfg(test)]
mod tests;

pub use camera::FaultyCamera;
pub use config::{
    Direction, FaultKind, FaultsConfig, LinkFaultParams, RandomFaults, ScheduledFault,
    SonarFaultParams,
};
pub use link::FaultyTransport;
pub use plan::{FaultPlan, Window};
pub use sonar::SonarFaults;
