//! The runtime: stage threads, the channels between them, the control tick, and shutdown.

pub mod chan;
pub mod delay;
pub mod stage;
pub mod stats;
