//! agvd: the onboard control daemon of a Pioneer 2-DX that drives along a corridor centreline.
//!
//! It implements "Stable AGV corridor navigation based on data and control signal fusion": a sonar and a
//! vision (Hough perspective lines) estimate of the robot's posture are fused by a decentralized
//! information filter for a posture controller; a Lucas–Kanade optical-flow controller runs beside it;
//! the two controllers' angular-velocity commands are fused by a second information filter and sent to
//! the robot over P2OS, after inverse-dynamics compensation of the robot's identified dynamics.
//!
//! The crate is a library with everything in it; the `agvd` binary is only its command line.
//! See `ARCHITECTURE.md` for the code map and the invariants.

#![warn(missing_docs)]

pub mod check;
pub mod clock;
pub mod config;
pub mod control;
pub mod daemon;
pub mod fusion;
pub mod p2os;
pub mod pipeline;
pub mod runtime;
pub mod sim;
pub mod sonar;
pub mod telemetry;
pub mod vision;
