//! How a recording went: the recorder's counters in the run's stats, the errors that stop one from
//! starting, and the report the run summary shows.

use std::path::PathBuf;

/// Names of the recorder's counters in the run's [`crate::runtime::stats::Stats`].
pub mod counter {
    /// Messages dropped because the writer's queue was full (real clock only).
    pub const DROPPED: &str = "faults.record.dropped";
    /// Write errors (the first one ends the recording).
    pub const WRITE_ERRORS: &str = "faults.record.write_errors";
    /// Messages not recorded: after a write error ended the recording, or a frame that could not be
    /// encoded.
    pub const LOST: &str = "faults.record.lost";
}

/// Why a recording could not be started or finished.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create the recording {path}: {source}")]
    Create {
        /// The recording's path.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Writing the file's opening failed.
    #[error("cannot write the recording {path}: {source}")]
    Write {
        /// The recording's path.
        path: PathBuf,
        /// The MCAP writer's error.
        source: mcap::McapError,
    },
    /// The writer thread could not be started.
    #[error("cannot start the recording's writer thread: {0}")]
    Thread(std::io::Error),
}

/// How a recording ended, for the run summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingReport {
    /// The file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// The file's size at the end, bytes.
    pub bytes: u64,
    /// Messages dropped because the writer's queue was full.
    pub dropped: u64,
    /// Messages not recorded after a write error.
    pub lost: u64,
    /// The write error that ended the recording, if one did.
    pub failure: Option<String>,
}

impl RecordingReport {
    /// True when every input of the run was recorded and the file was finished.
    pub fn complete(&self) -> bool {
        self.failure.is_none() && self.dropped == 0 && self.lost == 0
    }
}

impl std::fmt::Display for RecordingReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = self.path.display();
        if self.complete() {
            return write!(f, "{p} ({} messages, {} bytes)", self.messages, self.bytes);
        }
        write!(f, "{p} INCOMPLETE: {} messages recorded", self.messages)?;
        if let Some(e) = &self.failure {
            write!(
                f,
                "; a write failed ({e}) and the recording stopped there, {} messages not recorded \
                 (`agvd recording recover` keeps every complete chunk)",
                self.lost
            )?;
        }
        if self.dropped > 0 {
            write!(
                f,
                "; {} messages dropped (the writer's queue was full)",
                self.dropped
            )?;
        }
        Ok(())
    }
}
