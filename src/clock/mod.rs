//! Time for the whole daemon: the [`Time`] type and the clocks that produce it.
//!
//! Logic never reads the operating system's clock directly: it asks a clock, so that simulation and
//! replay can run under a virtual clock, faster than real time and deterministically.

mod time;

pub use time::Time;
