//! Telemetry: where the per-tick record ([`crate::pipeline::TelemetryRow`]) goes. Its CSV file
//! ([`CsvWriter`]), the paper-style figures drawn from that file ([`plot()`]), the MCAP recording and its
//! replay ([`recording`]), and the live Foxglove view ([`live`]). These are the telemetry sink and the
//! replay sources of the stage graph: they implement its ports, so they sit above `pipeline`.

mod csv;
pub mod live;
pub mod plot;
pub mod recording;

pub use csv::{CsvWriter, TelemetryError};
pub use plot::{PlotError, PlotParams, plot};
