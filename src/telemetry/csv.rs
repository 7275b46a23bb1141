//! The telemetry CSV file: a header row, then one line per tick, flushed at the end of the run.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::TelemetryRow;

/// Writes telemetry rows to a CSV file (or any writer).
pub struct CsvWriter {
    out: Box<dyn Write + Send>,
    line: String,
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
        let mut w = CsvWriter {
            out,
            line: String::with_capacity(512),
            rows: 0,
            path: name.to_path_buf(),
        };
        let header = TelemetryRow::header();
        writeln!(w.out, "{header}").map_err(|e| w.err(e))?;
        Ok(w)
    }

    fn err(&self, e: std::io::Error) -> String {
        format!("cannot write telemetry to {}: {e}", self.path.display())
    }

    /// Appends one row.
    pub fn write(&mut self, row: &TelemetryRow) -> Result<(), String> {
        self.line.clear();
        row.write_cells(&mut self.line);
        self.line.push('\n');
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|e| self.err(e))?;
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
