//! The writer thread's state and loop: each queued input written to its channel, chunks closed on
//! time or size, the first write failure logged and counted, and the file finished at the end.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_channel::Receiver;
use mcap::Attachment;
use mcap::records::MessageHeader;

use super::super::report::RecordingReport;
use super::super::{Topic, attachment};
use super::{CHUNK_PERIOD, Item, Payload, Sink, encode};
use crate::clock::Time;

pub(super) struct WriterState {
    pub(super) path: PathBuf,
    pub(super) mcap: Option<mcap::Writer<Sink>>,
    pub(super) channels: [u16; Topic::ALL.len()],
    pub(super) sequences: [u32; Topic::ALL.len()],
    pub(super) chunk_start: Option<Time>,
    pub(super) messages: u64,
    pub(super) lost: u64,
    pub(super) failure: Option<String>,
    pub(super) buf: Vec<u8>,
    pub(super) write_errors: Arc<AtomicU64>,
    pub(super) lost_counter: Arc<AtomicU64>,
}

impl WriterState {
    pub(super) fn run(mut self, rx: Receiver<Item>) -> RecordingReport {
        let mut finished = false;
        for item in rx.iter() {
            match item {
                Item::Message {
                    topic,
                    log_time,
                    publish_time,
                    sequence,
                    payload,
                } => self.message(topic, log_time, publish_time, sequence, payload),
                Item::Finish { end, telemetry_csv } => {
                    self.finish(end, telemetry_csv);
                    finished = true;
                    break;
                }
            }
        }
        if !finished && self.failure.is_none() {
            // Every recorder was dropped without a finish: close the file all the same.
            self.finish(Time::ZERO, None);
        }
        let bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        RecordingReport {
            path: self.path,
            messages: self.messages,
            bytes,
            dropped: 0,
            lost: self.lost,
            failure: self.failure,
        }
    }

    fn fail(&mut self, e: &dyn std::error::Error) {
        let message = with_sources(e);
        tracing::error!(
            path = %self.path.display(),
            error = %message,
            recorded = self.messages,
            "recording failed: nothing more is recorded; the run continues"
        );
        self.write_errors.fetch_add(1, Ordering::Relaxed);
        self.failure = Some(message);
        // The writer is abandoned: what is on disk ends at the last complete chunk.
        if let Some(w) = self.mcap.take() {
            drop(w.into_inner());
        }
    }

    fn message(
        &mut self,
        topic: Topic,
        log_time: Time,
        publish_time: Time,
        sequence: Option<u32>,
        payload: Payload,
    ) {
        if self.failure.is_some() {
            self.lost += 1;
            self.lost_counter.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let Some(w) = self.mcap.as_mut() else {
            return;
        };
        if let Some(start) = self.chunk_start
            && log_time.saturating_since(start) >= CHUNK_PERIOD
        {
            self.chunk_start = None;
            if let Err(e) = w.flush() {
                self.lost += 1;
                self.lost_counter.fetch_add(1, Ordering::Relaxed);
                return self.fail(&e);
            }
        }
        self.buf.clear();
        if let Err(e) = encode(&payload, publish_time, &mut self.buf) {
            self.lost += 1;
            self.lost_counter.fetch_add(1, Ordering::Relaxed);
            tracing::error!(topic = topic.name(), error = %e, "a message could not be encoded; not recorded");
            return;
        }
        let i = topic as usize;
        let sequence = sequence.unwrap_or_else(|| {
            self.sequences[i] = self.sequences[i].wrapping_add(1);
            self.sequences[i]
        });
        let header = MessageHeader {
            channel_id: self.channels[i],
            sequence,
            log_time: log_time.as_nanos(),
            publish_time: publish_time.as_nanos(),
        };
        match w.write_to_known_channel(&header, &self.buf) {
            Ok(()) => {
                self.messages += 1;
                self.chunk_start.get_or_insert(log_time);
            }
            Err(e) => {
                self.lost += 1;
                self.lost_counter.fetch_add(1, Ordering::Relaxed);
                self.fail(&e);
            }
        }
    }

    fn finish(&mut self, end: Time, telemetry_csv: Option<Vec<u8>>) {
        let Some(mut w) = self.mcap.take() else {
            return;
        };
        let result = (|| {
            if let Some(csv) = telemetry_csv {
                w.attach(&Attachment {
                    log_time: end.as_nanos(),
                    create_time: end.as_nanos(),
                    name: attachment::TELEMETRY_CSV.to_string(),
                    media_type: "text/csv".to_string(),
                    data: csv.into(),
                })?;
            }
            w.finish()?;
            Ok::<(), mcap::McapError>(())
        })();
        match result {
            Ok(()) => {
                let mut sink = w.into_inner();
                if let Err(e) = sink.flush() {
                    self.fail(&e);
                }
            }
            Err(e) => {
                self.mcap = Some(w);
                self.fail(&e);
            }
        }
    }
}

/// `e` and every error under it, `: `-separated (the MCAP writer's I/O error says only that it is one;
/// its source says which: "No space left on device").
fn with_sources(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(cause) = next {
        let c = cause.to_string();
        if !s.contains(&c) {
            s.push_str(": ");
            s.push_str(&c);
        }
        next = cause.source();
    }
    s
}
