//! The live view (`--live [ADDR]`): a Foxglove WebSocket server (protocol `foxglove.websocket.v1`)
//! publishing the recording's channels ([`crate::telemetry::recording::Topic`]) while the robot
//! drives, so that Foxglove shows what it sees and decides.
//!
//! Nothing here can slow the control loop. The stages offer each message to a bounded queue
//! ([`QUEUE`]) without waiting; when it is full the message is dropped and counted (`live.dropped`).
//! One fan-out thread encodes what is queued (frames as PNG, decimated to at most one per
//! [`FRAME_INTERVAL`] of log time, `live.frames_decimated`) and hands it to each subscribed viewer's
//! own bounded queue ([`CLIENT_QUEUE`]; full: `live.client_dropped`); each viewer has a thread of its
//! own that writes to its socket, so a slow or stalled viewer only loses its own messages. Viewers
//! come and go freely (`live.clients` counts the connections).
//!
//! The server binds to the address given: loopback (`127.0.0.1:8765`) unless another is named. It
//! has no authentication: whoever can reach the port sees every channel (camera, telemetry, log).

mod client;
pub mod protocol;

use std::collections::HashMap;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::clock::Time;
use crate::runtime::stats::Stats;
use crate::telemetry::recording::Topic;
use crate::telemetry::recording::writer::{Payload, encode};

/// The address `--live` binds to when given none: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages the queue from the stages to the fan-out thread holds.
pub const QUEUE: usize = 256;

/// Messages each viewer's queue holds.
pub const CLIENT_QUEUE: usize = 64;

/// Camera frames are sent at most once per this much log time.
pub const FRAME_INTERVAL: Duration = Duration::from_millis(100);

/// How often the server's threads look at their stop flag.
const POLL: Duration = Duration::from_millis(20);

/// Names of the live view's counters in the run's stats.
pub mod counter {
    /// Messages dropped because the fan-out queue was full.
    pub const DROPPED: &str = "live.dropped";
    /// Messages dropped because a viewer's queue was full (per viewer and message).
    pub const CLIENT_DROPPED: &str = "live.client_dropped";
    /// Camera frames not sent, to keep to [`super::FRAME_INTERVAL`].
    pub const FRAMES_DECIMATED: &str = "live.frames_decimated";
    /// Viewer connections accepted.
    pub const CLIENTS: &str = "live.clients";
    /// Messages sent to viewers.
    pub const SENT: &str = "live.sent";
}

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address is not `HOST:PORT`.
    #[error("--live {addr}: not an address (HOST:PORT, e.g. {DEFAULT_ADDR})")]
    Address {
        /// What was given.
        addr: String,
    },
    /// The port could not be bound.
    #[error("--live {addr}: cannot listen: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A thread could not be started.
    #[error("--live: cannot start a thread: {0}")]
    Thread(std::io::Error),
}

/// One message offered to the live view.
struct Offer {
    topic: Topic,
    log_time: Time,
    publish_time: Time,
    payload: Payload,
}

/// A connected viewer, as the fan-out thread sees it.
struct Viewer {
    id: u64,
    /// Channel id → the viewer's subscription id.
    subscriptions: HashMap<u32, u32>,
    tx: Sender<Vec<u8>>,
}

/// What the server's threads share.
struct ServerShared {
    viewers: Mutex<Vec<Viewer>>,
    stop: AtomicBool,
    client_dropped: Arc<AtomicU64>,
    sent: Arc<AtomicU64>,
    clients: Arc<AtomicU64>,
}

/// The channel id a topic is advertised with.
pub fn channel_id(topic: Topic) -> u32 {
    topic as u32 + 1
}

/// The handle the recorder offers messages through. Cheap to clone; never blocks.
#[derive(Clone)]
pub struct LivePublisher {
    tx: Sender<Offer>,
    dropped: Arc<AtomicU64>,
}

impl LivePublisher {
    /// Offers a message: queued for the viewers, or dropped and counted when the queue is full.
    pub(crate) fn offer(
        &self,
        topic: Topic,
        log_time: Time,
        publish_time: Time,
        payload: &Payload,
    ) {
        let offer = Offer {
            topic,
            log_time,
            publish_time,
            payload: payload.clone(),
        };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(offer)
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The running server.
pub struct LiveServer {
    addr: SocketAddr,
    publisher: LivePublisher,
    shared: Arc<ServerShared>,
    threads: Vec<JoinHandle<()>>,
}

impl LiveServer {
    /// Binds `addr` and starts serving; `stats` receives the counters.
    pub fn start(addr: &str, stats: &Stats) -> Result<LiveServer, LiveError> {
        let parsed: SocketAddr = addr.parse().map_err(|_| LiveError::Address {
            addr: addr.to_string(),
        })?;
        let listener = TcpListener::bind(parsed).map_err(|source| LiveError::Bind {
            addr: parsed,
            source,
        })?;
        let local = listener.local_addr().unwrap_or(parsed);
        listener
            .set_nonblocking(true)
            .map_err(|source| LiveError::Bind {
                addr: parsed,
                source,
            })?;
        let shared = Arc::new(ServerShared {
            viewers: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            client_dropped: stats.counter(counter::CLIENT_DROPPED),
            sent: stats.counter(counter::SENT),
            clients: stats.counter(counter::CLIENTS),
        });
        let (tx, rx) = crossbeam_channel::bounded(QUEUE);
        let decimated = stats.counter(counter::FRAMES_DECIMATED);
        let fan = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("live-fanout".into())
                .spawn(move || fan_out(&rx, &shared, &decimated))
                .map_err(LiveError::Thread)?
        };
        let accept = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("live-accept".into())
                .spawn(move || accept_loop(&listener, &shared))
                .map_err(LiveError::Thread)?
        };
        tracing::info!(
            address = %local,
            "live view: Foxglove WebSocket server (foxglove.websocket.v1) listening"
        );
        Ok(LiveServer {
            addr: local,
            publisher: LivePublisher {
                tx,
                dropped: stats.counter(counter::DROPPED),
            },
            shared,
            threads: vec![fan, accept],
        })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The handle to offer messages through.
    pub fn publisher(&self) -> LivePublisher {
        self.publisher.clone()
    }

    /// Closes every connection and stops the server's threads.
    pub fn stop(self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        drop(self.publisher);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

fn accept_loop(listener: &TcpListener, shared: &Arc<ServerShared>) {
    let mut next_id = 0u64;
    while !shared.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                next_id += 1;
                shared.clients.fetch_add(1, Ordering::Relaxed);
                let shared = shared.clone();
                let id = next_id;
                let spawned = std::thread::Builder::new()
                    .name(format!("live-viewer-{id}"))
                    .spawn(move || client::serve(stream, peer, id, &shared));
                if let Err(e) = spawned {
                    tracing::warn!(error = %e, "live view: cannot serve a viewer");
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL),
            Err(e) => {
                tracing::warn!(error = %e, "live view: accept failed");
                std::thread::sleep(POLL);
            }
        }
    }
}

fn fan_out(rx: &Receiver<Offer>, shared: &ServerShared, decimated: &AtomicU64) {
    let mut last_frame: Option<Time> = None;
    let mut buf = Vec::with_capacity(4096);
    loop {
        let offer = match rx.recv_timeout(POLL) {
            Ok(o) => o,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                if shared.stop.load(Ordering::Relaxed) {
                    return;
                }
                continue;
            }
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => return,
        };
        let channel = channel_id(offer.topic);
        let subscribed = {
            let viewers = shared.viewers.lock().unwrap_or_else(|e| e.into_inner());
            viewers
                .iter()
                .any(|v| v.subscriptions.contains_key(&channel))
        };
        if !subscribed {
            continue;
        }
        if offer.topic == Topic::Camera {
            if last_frame.is_some_and(|t| offer.log_time.saturating_since(t) < FRAME_INTERVAL) {
                decimated.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            last_frame = Some(offer.log_time);
        }
        buf.clear();
        if let Err(e) = encode(&offer.payload, offer.publish_time, &mut buf) {
            tracing::debug!(error = %e, "live view: a message could not be encoded");
            continue;
        }
        let viewers = shared.viewers.lock().unwrap_or_else(|e| e.into_inner());
        for v in viewers.iter() {
            let Some(&sub) = v.subscriptions.get(&channel) else {
                continue;
            };
            let frame = protocol::message_data(sub, offer.log_time.as_nanos(), &buf);
            match v.tx.try_send(frame) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    shared.client_dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
    }
}
