//! The telemetry CSV file, written with the `csv` crate: a header row, then one line per tick,
//! flushed at the end of the run.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::pipeline::row::COLUMNS;
use crate::pipeline::{SinkError, TelemetryRow, TelemetrySink};

/// Why the telemetry CSV could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// The file could not be created.
    #[error("cannot create telemetry file {}: {source}", path.display())]
    Create {
        /// The telemetry file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A row (or the header) could not be written.
    #[error("cannot write telemetry to {}: {source}", path.display())]
    Write {
        /// The telemetry file.
        path: PathBuf,
        /// The CSV writer's error.
        #[source]
        source: ::csv::Error,
    },
    /// The rows written could not be flushed to the file.
    #[error("cannot write telemetry to {}: {source}", path.display())]
    Flush {
        /// The telemetry file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// Writes telemetry rows to a CSV file (or any writer).
pub struct CsvWriter {
    out: ::csv::Writer<Box<dyn Write + Send>>,
    record: ::csv::StringRecord,
    rows: u64,
    path: PathBuf,
}

impl CsvWriter {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path) -> Result<CsvWriter, TelemetryError> {
        let file = File::create(path).map_err(|source| TelemetryError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        CsvWriter::new(Box::new(BufWriter::new(file)), path)
    }

    /// Wraps any writer (`name` is used in error messages) and writes the header.
    pub fn new(out: Box<dyn Write + Send>, name: &Path) -> Result<CsvWriter, TelemetryError> {
        let out = ::csv::WriterBuilder::new()
            .terminator(::csv::Terminator::Any(b'\n'))
            .from_writer(out);
        let mut w = CsvWriter {
            out,
            record: ::csv::StringRecord::with_capacity(512, COLUMNS.len()),
            rows: 0,
            path: name.to_path_buf(),
        };
        w.out
            .write_record(COLUMNS)
            .map_err(|source| TelemetryError::Write {
                path: name.to_path_buf(),
                source,
            })?;
        Ok(w)
    }

    /// Appends one row.
    pub fn write(&mut self, row: &TelemetryRow) -> Result<(), TelemetryError> {
        row.to_record(&mut self.record);
        self.out
            .write_record(&self.record)
            .map_err(|source| TelemetryError::Write {
                path: self.path.clone(),
                source,
            })?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes everything to the file.
    pub fn flush(&mut self) -> Result<(), TelemetryError> {
        self.out.flush().map_err(|source| TelemetryError::Flush {
            path: self.path.clone(),
            source,
        })
    }
}

impl From<TelemetryError> for SinkError {
    fn from(e: TelemetryError) -> SinkError {
        SinkError::new(e)
    }
}

impl TelemetrySink for CsvWriter {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError> {
        Ok(CsvWriter::write(self, row)?)
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(CsvWriter::flush(self)?)
    }
}
