//! Bounded channels between stages, with an explicit overflow policy and counted drops.
//!
//! Every channel between two stages is made here. Each has a capacity and a [`Policy`] that says what
//! happens when it is full, and its counters (sent, dropped, superseded, deepest queue) are registered
//! in the run's [`Stats`] so that every drop is reported at exit. Blocking operations go through the
//! run's [`Clock`], so the same stage code blocks on the operating system under the real clock and
//! yields to the deterministic scheduler under the virtual one.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use crossbeam_channel as cb;

use crate::clock::{Clock, Ready, Time, Wake};
use crate::runtime::stats::{ChannelStats, Stats};

/// What a full channel does with a new message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// The oldest queued message is discarded and counted as *dropped* (frames, estimates: only the
    /// newest matters, and a slow consumer must never slow its producer).
    LatestWins,
    /// The queued message is replaced and counted as *superseded*, not dropped: for commands, where a
    /// newer command makes the older one obsolete. No command is ever lost without a newer one taking
    /// its place.
    Supersede,
    /// The sender waits for room (telemetry: every record is written; the consumer is a local file).
    Backpressure,
}

impl Policy {
    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Policy::LatestWins => "latest-wins",
            Policy::Supersede => "supersede",
            Policy::Backpressure => "backpressure",
        }
    }
}

/// The sending side was closed: every receiver is gone (or the virtual run halted). Holds the message.
#[derive(Debug, PartialEq, Eq)]
pub struct Closed<T>(pub T);

/// Why a receive returned without a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecvError {
    /// Every sender is gone and the queue is empty: the upstream stage has finished.
    Disconnected,
    /// The deadline passed first.
    Timeout,
    /// The virtual run halted (nothing could ever arrive).
    Halted,
}

struct Counts {
    senders: AtomicUsize,
    receivers: AtomicUsize,
}

/// The "has a message, or can never get one" condition of a receiver, for the virtual scheduler.
struct CanRecv<T> {
    rx: cb::Receiver<T>,
    counts: Arc<Counts>,
}

impl<T: Send> Ready for CanRecv<T> {
    fn is_ready(&self) -> bool {
        !self.rx.is_empty() || self.counts.senders.load(Ordering::Acquire) == 0
    }
}

/// The "has room, or nobody will ever read" condition of a sender, for the virtual scheduler.
struct CanSend<T> {
    tx: cb::Sender<T>,
    counts: Arc<Counts>,
}

impl<T: Send> Ready for CanSend<T> {
    fn is_ready(&self) -> bool {
        !self.tx.is_full() || self.counts.receivers.load(Ordering::Acquire) == 0
    }
}

/// Creates a bounded channel named `name` (shown in reports) with `capacity` ≥ 1 slots.
pub fn channel<T: Send + 'static>(
    clock: &Clock,
    stats: &Stats,
    name: &str,
    capacity: usize,
    policy: Policy,
) -> (Sender<T>, Receiver<T>) {
    let capacity = capacity.max(1);
    let (tx, rx) = cb::bounded(capacity);
    let counts = Arc::new(Counts {
        senders: AtomicUsize::new(1),
        receivers: AtomicUsize::new(1),
    });
    let st = stats.register_channel(name, capacity, policy);
    let can_recv: Arc<dyn Ready> = Arc::new(CanRecv {
        rx: rx.clone(),
        counts: counts.clone(),
    });
    let can_send: Arc<dyn Ready> = Arc::new(CanSend {
        tx: tx.clone(),
        counts: counts.clone(),
    });
    let sender = Sender {
        tx,
        evict: rx.clone(),
        counts: counts.clone(),
        stats: st.clone(),
        policy,
        clock: clock.clone(),
        can_send,
    };
    let receiver = Receiver {
        rx,
        counts,
        stats: st,
        clock: clock.clone(),
        can_recv,
    };
    (sender, receiver)
}

/// The sending half of a stage channel.
pub struct Sender<T> {
    tx: cb::Sender<T>,
    evict: cb::Receiver<T>,
    counts: Arc<Counts>,
    stats: Arc<ChannelStats>,
    policy: Policy,
    clock: Clock,
    can_send: Arc<dyn Ready>,
}

impl<T> Clone for Sender<T> {
    fn clone(&self) -> Self {
        self.counts.senders.fetch_add(1, Ordering::AcqRel);
        Sender {
            tx: self.tx.clone(),
            evict: self.evict.clone(),
            counts: self.counts.clone(),
            stats: self.stats.clone(),
            policy: self.policy,
            clock: self.clock.clone(),
            can_send: self.can_send.clone(),
        }
    }
}

impl<T> Drop for Sender<T> {
    fn drop(&mut self) {
        self.counts.senders.fetch_sub(1, Ordering::AcqRel);
    }
}

impl<T: Send + 'static> Sender<T> {
    /// Sends `msg` under the channel's policy. Only [`Policy::Backpressure`] ever waits.
    /// Fails when every receiver is gone.
    pub fn send(&self, msg: T) -> Result<(), Closed<T>> {
        self.clock.end_compute();
        if self.counts.receivers.load(Ordering::Acquire) == 0 {
            return Err(Closed(msg));
        }
        let mut msg = msg;
        loop {
            match self.tx.try_send(msg) {
                Ok(()) => {
                    self.stats.sent.fetch_add(1, Ordering::Relaxed);
                    self.stats.note_depth(self.tx.len());
                    return Ok(());
                }
                Err(cb::TrySendError::Disconnected(m)) => return Err(Closed(m)),
                Err(cb::TrySendError::Full(m)) => {
                    msg = m;
                    match self.policy {
                        Policy::LatestWins | Policy::Supersede => {
                            if self.evict.try_recv().is_ok() {
                                let counter: &AtomicU64 = if self.policy == Policy::LatestWins {
                                    &self.stats.dropped
                                } else {
                                    &self.stats.superseded
                                };
                                counter.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        Policy::Backpressure => {
                            if self.clock.is_virtual() {
                                if self.clock.wait_virtual(&[&self.can_send], None) == Wake::Halted
                                {
                                    return Err(Closed(msg));
                                }
                            } else {
                                match self.tx.send_timeout(msg, Duration::from_millis(100)) {
                                    Ok(()) => {
                                        self.stats.sent.fetch_add(1, Ordering::Relaxed);
                                        return Ok(());
                                    }
                                    Err(cb::SendTimeoutError::Timeout(m)) => {
                                        msg = m;
                                        if self.counts.receivers.load(Ordering::Acquire) == 0 {
                                            return Err(Closed(msg));
                                        }
                                    }
                                    Err(cb::SendTimeoutError::Disconnected(m)) => {
                                        return Err(Closed(m));
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// The channel's name.
    pub fn name(&self) -> &str {
        &self.stats.name
    }
}

/// The receiving half of a stage channel.
pub struct Receiver<T> {
    rx: cb::Receiver<T>,
    counts: Arc<Counts>,
    stats: Arc<ChannelStats>,
    clock: Clock,
    can_recv: Arc<dyn Ready>,
}

impl<T> Drop for Receiver<T> {
    fn drop(&mut self) {
        self.counts.receivers.fetch_sub(1, Ordering::AcqRel);
    }
}

impl<T: Send + 'static> Receiver<T> {
    /// Takes a queued message without waiting; `Ok(None)` when the queue is empty but a sender lives.
    pub fn try_recv(&self) -> Result<Option<T>, RecvError> {
        self.clock.end_compute();
        match self.rx.try_recv() {
            Ok(m) => Ok(Some(m)),
            Err(cb::TryRecvError::Empty) => Ok(None),
            Err(cb::TryRecvError::Disconnected) => Err(RecvError::Disconnected),
        }
    }

    /// Waits for the next message.
    pub fn recv(&self) -> Result<T, RecvError> {
        self.recv_until(None)
    }

    /// Waits for the next message until `deadline`.
    pub fn recv_deadline(&self, deadline: Time) -> Result<T, RecvError> {
        self.recv_until(Some(deadline))
    }

    fn recv_until(&self, deadline: Option<Time>) -> Result<T, RecvError> {
        if !self.clock.is_virtual() {
            return match deadline.and_then(|d| self.clock.instant_of(d)) {
                None => self.rx.recv().map_err(|_| RecvError::Disconnected),
                Some(at) => self.rx.recv_deadline(at).map_err(|e| match e {
                    cb::RecvTimeoutError::Timeout => RecvError::Timeout,
                    cb::RecvTimeoutError::Disconnected => RecvError::Disconnected,
                }),
            };
        }
        loop {
            if let Some(m) = self.try_recv()? {
                return Ok(m);
            }
            match self.clock.wait_virtual(&[&self.can_recv], deadline) {
                Wake::Ready => {}
                Wake::Deadline => return Err(RecvError::Timeout),
                Wake::Halted => return self.try_recv()?.ok_or(RecvError::Halted),
            }
        }
    }

    /// Takes every queued message and returns the newest, with how many older ones it replaced.
    pub fn latest(&self) -> Result<Option<(T, u64)>, RecvError> {
        let mut newest = None;
        let mut skipped = 0u64;
        loop {
            match self.try_recv() {
                Ok(Some(m)) => {
                    if newest.replace(m).is_some() {
                        skipped += 1;
                    }
                }
                Ok(None) => return Ok(newest.map(|m| (m, skipped))),
                Err(e) => return newest.map(|m| Some((m, skipped))).ok_or(e),
            }
        }
    }

    /// The channel's name.
    pub fn name(&self) -> &str {
        &self.stats.name
    }
}

/// Waits until any of `receivers` may have a message (or is disconnected), or `deadline` passes.
/// The caller then polls each with `try_recv`. Under the real clock a spurious `Ready` is possible.
pub fn wait_any(clock: &Clock, receivers: &[&dyn Waitable], deadline: Option<Time>) -> Wake {
    if clock.is_virtual() {
        let Some(first) = receivers.first() else {
            return clock.wait_virtual(&[], deadline);
        };
        let mut conds: [&Arc<dyn Ready>; 8] = [first.ready(); 8];
        let n = receivers.len().min(conds.len());
        for (slot, r) in conds.iter_mut().zip(receivers) {
            *slot = r.ready();
        }
        return clock.wait_virtual(&conds[..n], deadline);
    }
    let mut sel = cb::Select::new();
    for r in receivers {
        r.register(&mut sel);
    }
    let res = match deadline.and_then(|d| clock.instant_of(d)) {
        Some(at) => sel.ready_deadline(at).map(|_| ()),
        None => {
            sel.ready();
            Ok(())
        }
    };
    match res {
        Ok(()) => Wake::Ready,
        Err(_) => Wake::Deadline,
    }
}

/// A receiver that [`wait_any`] can wait on, whatever its message type.
pub trait Waitable {
    /// The virtual scheduler's readiness condition.
    fn ready(&self) -> &Arc<dyn Ready>;
    /// Adds the receiver to a real-clock select.
    fn register<'a>(&'a self, sel: &mut cb::Select<'a>);
}

impl<T: Send + 'static> Waitable for Receiver<T> {
    fn ready(&self) -> &Arc<dyn Ready> {
        &self.can_recv
    }
    fn register<'a>(&'a self, sel: &mut cb::Select<'a>) {
        sel.recv(&self.rx);
    }
}
