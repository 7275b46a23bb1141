//! Recovering a cut recording (`agvd recording recover IN OUT`): a run killed while recording (SIGKILL,
//! a power cut, a full disk) leaves a file that ends in a torn chunk and has no summary or footer.
//! Every record before the damage (each chunk checked whole, CRC included) is copied into a new,
//! complete MCAP file that any MCAP reader opens and `agvd replay` accepts when it has the channels
//! replay needs.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use mcap::{Attachment, Compression, WriteOptions};

use super::reader::walk;

/// Why a recording could not be recovered.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The input could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The input.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The input is not MCAP at all.
    #[error("{path}: not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The input.
        path: PathBuf,
    },
    /// The input's records contradict each other before the damage.
    #[error("{path}: {reason}")]
    Inconsistent {
        /// The input.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The output could not be written.
    #[error("{path}: {reason}")]
    Write {
        /// The output.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// What a recovery kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// Messages copied.
    pub messages: u64,
    /// Complete chunks read from the input.
    pub chunks: u64,
    /// Bytes of the input kept (up to the end of the last good record).
    pub kept_bytes: u64,
    /// The input's size.
    pub input_bytes: u64,
    /// Where and why the input broke off (`None` when it was complete).
    pub cut: Option<(u64, String)>,
}

/// Copies every intact record of the recording `input` into a new complete MCAP file `output`.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecoverError> {
    let data = std::fs::read(input).map_err(|source| RecoverError::Read {
        path: input.to_path_buf(),
        source,
    })?;
    let werr = |e: &dyn std::fmt::Display| RecoverError::Write {
        path: output.to_path_buf(),
        reason: e.to_string(),
    };
    let file = File::create(output).map_err(|e| werr(&e))?;
    let mut w = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .profile("")
        .library(format!("agvd {} (recovered)", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(|e| werr(&e))?;
    let inconsistent = |reason: String| RecoverError::Inconsistent {
        path: input.to_path_buf(),
        reason,
    };
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut messages = 0u64;
    let walked = walk(&data, |_, record| {
        match record {
            Record::Schema { header, data } => {
                let id = w
                    .add_schema(&header.name, &header.encoding, &data)
                    .map_err(|e| werr(&e))?;
                schemas.insert(header.id, id);
            }
            Record::Channel(c) => {
                let schema = match c.schema_id {
                    0 => 0,
                    s => *schemas.get(&s).ok_or_else(|| {
                        inconsistent(format!(
                            "channel `{}` names schema {s}, which no schema record declares",
                            c.topic
                        ))
                    })?,
                };
                let id = w
                    .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(|e| werr(&e))?;
                channels.insert(c.id, id);
            }
            Record::Message { header, data } => {
                let channel_id = *channels.get(&header.channel_id).ok_or_else(|| {
                    inconsistent(format!(
                        "a message is on channel {}, which no channel record declares",
                        header.channel_id
                    ))
                })?;
                w.write_to_known_channel(
                    &MessageHeader {
                        channel_id,
                        ..header
                    },
                    &data,
                )
                .map_err(|e| werr(&e))?;
                messages += 1;
            }
            Record::Attachment { header, data, .. } => {
                w.attach(&Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(|e| werr(&e))?;
            }
            Record::Metadata(m) => w.write_metadata(&m).map_err(|e| werr(&e))?,
            _ => {}
        }
        Ok(())
    })?;
    if walked.records == 0 && walked.cut.as_ref().is_some_and(|(at, _)| *at == 0) {
        return Err(RecoverError::NotMcap {
            path: input.to_path_buf(),
        });
    }
    w.finish().map_err(|e| werr(&e))?;
    w.into_inner().flush().map_err(|e| werr(&e))?;
    Ok(Recovered {
        messages,
        chunks: walked.chunks,
        kept_bytes: walked.good_end,
        input_bytes: walked.len,
        cut: walked.cut,
    })
}
