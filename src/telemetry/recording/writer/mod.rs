//! Writing a recording: one MCAP file per run, written by a thread of its own so that no stage ever
//! waits on the disk.
//!
//! The stages hand their inputs to a [`Recorder`] (cheap to clone), which queues them, bounded, for the
//! writer thread. Under the real clock a full queue drops the message and counts it
//! (`faults.record.dropped`): control and the link never wait for the disk. Under the virtual clock the
//! stage waits for room instead (virtual time stands still meanwhile), so a simulated recording is
//! complete and, as every message is queued by one stage at a time, in an order that is a function of
//! config and seed alone: two recordings of the same run are byte-identical.
//!
//! The file's opening (header, the `agvd` metadata, the resolved config as an attachment, every schema
//! and channel in a first chunk of its own) is written and flushed before the run starts, so a path
//! that cannot be written is an error before anything moves. A write that fails later (a full disk)
//! stops the recording: the writer logs the error once, counts it (`faults.record.write_errors`) and
//! every message after it (`faults.record.lost`), and the run goes on unrecorded; the end-of-run summary
//! says so and the exit status is 3. What was written before (every complete chunk) stays readable
//! (`agvd recording recover`).
//!
//! Chunks are zstd-compressed, in memory until complete (the writer never seeks, so a file cut by a
//! crash ends in at most one torn chunk), and closed every [`CHUNK_PERIOD`] of log time or
//! [`CHUNK_SIZE`] bytes, whichever comes first: a crash loses at most about a second of inputs.

mod encode;
mod thread;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Sender, TrySendError};
use mcap::records::Metadata;
use mcap::write::NoSeek;
use mcap::{Attachment, Compression, WriteOptions};

use super::report::{RecordError, RecordingReport, counter};
use super::schema;
use super::{FORMAT_VERSION, METADATA_NAME, Topic, attachment};
use crate::clock::{Clock, Time};
use crate::pipeline::TelemetryRow;
use crate::pipeline::TruthSample;
use crate::runtime::stats::Stats;
use crate::telemetry::live::LivePublisher;
use crate::vision::GrayImage;

pub use encode::EncodeError;
pub(crate) use encode::encode;

use thread::WriterState;

/// A chunk is closed once it spans this much log time.
pub const CHUNK_PERIOD: Duration = Duration::from_secs(1);

/// A chunk is closed once it holds this many (uncompressed) bytes.
pub const CHUNK_SIZE: u64 = 1024 * 1024;

/// The writer thread's name.
pub const THREAD_NAME: &str = "recording";

/// Messages the queue to the writer thread holds.
pub const QUEUE: usize = 512;

/// What one queued message carries; encoded by the writer thread (and the live view's).
#[derive(Clone)]
pub(crate) enum Payload {
    Robot(Vec<u8>),
    Frame(Arc<GrayImage>),
    Truth(TruthSample),
    Telemetry(Box<TelemetryRow>),
    /// A message encoded by the sender (small ones).
    Encoded(Vec<u8>),
}

enum Item {
    Message {
        topic: Topic,
        log_time: Time,
        publish_time: Time,
        /// The frame's sequence number (camera); the writer numbers the other channels itself.
        sequence: Option<u32>,
        payload: Payload,
    },
    Finish {
        end: Time,
        telemetry_csv: Option<Vec<u8>>,
    },
}

/// The handle the stages record through. Cheap to clone; every clone feeds the same file and the
/// same live view (`--live`): either may be absent.
#[derive(Clone)]
pub struct Recorder {
    tx: Option<Sender<Item>>,
    clock: Clock,
    dropped: Arc<AtomicU64>,
    live: Option<LivePublisher>,
}

/// The writer thread, to be finished once the run is over.
pub struct RecorderThread {
    handle: JoinHandle<RecordingReport>,
    tx: Sender<Item>,
    clock: Clock,
    dropped: Arc<AtomicU64>,
}

impl RecorderThread {
    /// Attaches the telemetry CSV (`telemetry_csv`'s bytes, when given), finishes the file (summary
    /// and footer) and returns how the recording went.
    pub fn finish(self, telemetry_csv: Option<Vec<u8>>) -> RecordingReport {
        let end = self.clock.now();
        let sent = self.tx.send(Item::Finish { end, telemetry_csv });
        drop(self.tx);
        let mut report = match self.handle.join() {
            Ok(r) => r,
            Err(_) => RecordingReport {
                path: PathBuf::new(),
                messages: 0,
                bytes: 0,
                dropped: 0,
                lost: 0,
                failure: Some("the recording's writer thread panicked".to_string()),
            },
        };
        if sent.is_err() && report.failure.is_none() {
            report.failure = Some("the recording's writer thread ended early".to_string());
        }
        report.dropped = self.dropped.load(Ordering::Relaxed);
        report
    }
}

/// What the MCAP writer writes into.
type Sink = NoSeek<BufWriter<File>>;

/// The options of every recording: zstd chunks, compressed in the writer thread, no seeking.
fn write_options() -> WriteOptions {
    WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(CHUNK_SIZE))
        .disable_seeking(true)
        .profile("")
        .library(format!("agvd {}", env!("CARGO_PKG_VERSION")))
}

impl Recorder {
    /// Creates the recording at `path`, writes its opening (the `agvd` metadata, `config_toml` as the
    /// `config.toml` attachment, every channel) and starts the writer thread. `clock` stamps what is
    /// recorded; `stats` receives the recorder's counters.
    pub fn create(
        path: &Path,
        config_toml: &str,
        clock: &Clock,
        stats: &Stats,
    ) -> Result<(Recorder, RecorderThread), RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let werr = |source| RecordError::Write {
            path: path.to_path_buf(),
            source,
        };
        let mut w = write_options()
            .create(NoSeek::new(BufWriter::new(file)))
            .map_err(werr)?;
        let now = clock.now().as_nanos();
        w.write_metadata(&Metadata {
            name: METADATA_NAME.to_string(),
            metadata: BTreeMap::from([
                ("format".to_string(), FORMAT_VERSION.to_string()),
                ("agvd".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                (
                    "clock".to_string(),
                    if clock.is_virtual() {
                        "virtual"
                    } else {
                        "real"
                    }
                    .to_string(),
                ),
            ]),
        })
        .map_err(werr)?;
        w.write_metadata(&Metadata {
            name: super::CONFIG_METADATA_NAME.to_string(),
            metadata: super::config_metadata(config_toml),
        })
        .map_err(werr)?;
        w.attach(&Attachment {
            log_time: now,
            create_time: now,
            name: attachment::CONFIG.to_string(),
            media_type: "application/toml".to_string(),
            data: config_toml.as_bytes().into(),
        })
        .map_err(werr)?;
        let mut channels = [0u16; Topic::ALL.len()];
        for topic in Topic::ALL {
            let s = topic.schema();
            let schema_id = w
                .add_schema(s.name, schema::ENCODING, &s.data)
                .map_err(werr)?;
            channels[topic as usize] = w
                .add_channel(schema_id, topic.name(), schema::ENCODING, &BTreeMap::new())
                .map_err(werr)?;
        }
        // The channels in a chunk of their own, on disk before the run starts.
        w.flush().map_err(werr)?;
        let (tx, rx) = crossbeam_channel::bounded(QUEUE);
        let state = WriterState {
            path: path.to_path_buf(),
            mcap: Some(w),
            channels,
            sequences: [0; Topic::ALL.len()],
            chunk_start: None,
            messages: 0,
            lost: 0,
            failure: None,
            buf: Vec::with_capacity(4096),
            write_errors: stats.counter(counter::WRITE_ERRORS),
            lost_counter: stats.counter(counter::LOST),
        };
        let handle = std::thread::Builder::new()
            .name(THREAD_NAME.to_string())
            .spawn(move || state.run(rx))
            .map_err(RecordError::Thread)?;
        let dropped = stats.counter(counter::DROPPED);
        Ok((
            Recorder {
                tx: Some(tx.clone()),
                clock: clock.clone(),
                dropped: dropped.clone(),
                live: None,
            },
            RecorderThread {
                handle,
                tx,
                clock: clock.clone(),
                dropped,
            },
        ))
    }

    /// A recorder that feeds only the live view `live` (`--live` without `--record`).
    pub fn live_only(clock: &Clock, live: LivePublisher) -> Recorder {
        Recorder {
            tx: None,
            clock: clock.clone(),
            dropped: Arc::new(AtomicU64::new(0)),
            live: Some(live),
        }
    }

    /// Feeds the live view `live` too.
    pub fn with_live(mut self, live: LivePublisher) -> Recorder {
        self.live = Some(live);
        self
    }

    fn send(&self, item: Item) {
        if let (
            Some(live),
            Item::Message {
                topic,
                log_time,
                publish_time,
                payload,
                ..
            },
        ) = (&self.live, &item)
        {
            // Never waits: a full live queue drops and counts (the view is best-effort).
            live.offer(*topic, *log_time, *publish_time, payload);
        }
        let Some(tx) = &self.tx else {
            return;
        };
        let sent = if self.clock.is_virtual() {
            // Deterministic: wait for room (the writer thread needs no clock to drain the queue).
            tx.send(item).map_err(|_| ())
        } else {
            match tx.try_send(item) {
                Ok(()) => Ok(()),
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => Err(()),
            }
        };
        if sent.is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records the bytes one read of the robot link returned at `at`.
    pub fn robot_rx(&self, at: Time, bytes: &[u8]) {
        self.send(Item::Message {
            topic: Topic::RobotRx,
            log_time: at,
            publish_time: at,
            sequence: None,
            payload: Payload::Robot(bytes.to_vec()),
        });
    }

    /// Records the bytes written to the robot link at `at`.
    pub fn robot_tx(&self, at: Time, bytes: &[u8]) {
        self.send(Item::Message {
            topic: Topic::RobotTx,
            log_time: at,
            publish_time: at,
            sequence: None,
            payload: Payload::Robot(bytes.to_vec()),
        });
    }

    /// Records a camera frame delivered at `now` (its own stamp is the capture time).
    pub fn frame(&self, now: Time, seq: u64, stamp: Time, image: &Arc<GrayImage>) {
        self.send(Item::Message {
            topic: Topic::Camera,
            log_time: now,
            publish_time: stamp,
            // MCAP's sequence is 32 bits: the reader unwraps it (frames are in order).
            sequence: Some(seq as u32),
            payload: Payload::Frame(image.clone()),
        });
    }

    /// Records a ground-truth sample (simulation), at its stamp.
    pub fn truth(&self, t: &TruthSample) {
        self.send(Item::Message {
            topic: Topic::Truth,
            log_time: t.stamp,
            publish_time: t.stamp,
            sequence: None,
            payload: Payload::Truth(*t),
        });
    }

    /// Records a telemetry row written at `now`.
    pub fn telemetry(&self, now: Time, row: &TelemetryRow) {
        self.send(Item::Message {
            topic: Topic::Telemetry,
            log_time: now,
            publish_time: now,
            sequence: None,
            payload: Payload::Telemetry(Box::new(*row)),
        });
    }

    /// Records `msg`, a message of `topic`'s schema, at `log_time` (capture or sample time
    /// `publish_time`). For the small messages: it is encoded here, by the caller.
    pub fn publish(
        &self,
        topic: Topic,
        log_time: Time,
        publish_time: Time,
        msg: &impl prost::Message,
    ) {
        self.send(Item::Message {
            topic,
            log_time,
            publish_time,
            sequence: None,
            payload: Payload::Encoded(msg.encode_to_vec()),
        });
    }

    /// The run's clock.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }
}
