//! The telemetry CSV file, written with the `csv` crate: a header row, then one line per tick,
//! flushed at the end of the run.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::{COLUMNS, TelemetryRow};

/// Writes telemetry rows to a CSV file (or any writer).
pub struct CsvWriter {
    out: ::csv::Writer<Box<dyn Write + Send>>,
    record: ::csv::StringRecord,
    rows: u64,
    path: PathBuf,
}

impl CsvWriter {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path) -> Result<CsvWriter, String> {
        let file = File::create(path)
            .map_err(|e| format!("cannot create telemetry file {}: {e}", path.display()))?;
        CsvWriter::new(Box::new(BufWriter::new(file)), path)
    }

    /// Wraps any writer (`name` is used in error messages) and writes the header.
    pub fn new(out: Box<dyn Write + Send>, name: &Path) -> Result<CsvWriter, String> {
        let out = ::csv::WriterBuilder::new()
            .terminator(::csv::Terminator::Any(b'\n'))
            .from_writer(out);
        let mut w = CsvWriter {
            out,
            record: ::csv::StringRecord::with_capacity(512, COLUMNS.len()),
            rows: 0,
            path: name.to_path_buf(),
        };
        w.out.write_record(COLUMNS).map_err(|e| w.err(e))?;
        Ok(w)
    }

    fn err(&self, e: impl std::fmt::Display) -> String {
        format!("cannot write telemetry to {}: {e}", self.path.display())
    }

    /// Appends one row.
    pub fn write(&mut self, row: &TelemetryRow) -> Result<(), String> {
        row.to_record(&mut self.record);
        self.out
            .write_record(&self.record)
            .map_err(|e| format!("cannot write telemetry to {}: {e}", self.path.display()))?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes everything to the file.
    pub fn flush(&mut self) -> Result<(), String> {
        self.out.flush().map_err(|e| self.err(e))
    }
}
