//! The run's counters: every channel's traffic and drops, and every named event counter (packet drops,
//! tick overruns, stale estimates...). Reported at exit in registration order, so reports are stable.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::runtime::chan::Policy;

/// Counters of one channel.
#[derive(Debug)]
pub struct ChannelStats {
    /// The channel's name.
    pub name: String,
    /// Its capacity in messages.
    pub capacity: usize,
    /// Its overflow policy.
    pub policy: Policy,
    /// Messages accepted.
    pub sent: AtomicU64,
    /// Messages discarded by [`Policy::LatestWins`].
    pub dropped: AtomicU64,
    /// Messages replaced by a newer one under [`Policy::Supersede`].
    pub superseded: AtomicU64,
    /// The deepest the queue has been, in messages.
    pub max_depth: AtomicUsize,
}

impl ChannelStats {
    pub(crate) fn note_depth(&self, depth: usize) {
        self.max_depth.fetch_max(depth, Ordering::Relaxed);
    }
}

/// The run's registry of counters. Cheap to clone; clones share the counters.
#[derive(Clone, Default)]
pub struct Stats {
    inner: Arc<Mutex<Registry>>,
}

#[derive(Default)]
struct Registry {
    channels: Vec<Arc<ChannelStats>>,
    counters: Vec<(String, Arc<AtomicU64>)>,
}

/// A snapshot of one channel's counters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSnapshot {
    /// The channel's name.
    pub name: String,
    /// Capacity in messages.
    pub capacity: usize,
    /// Overflow policy.
    pub policy: Policy,
    /// Messages accepted.
    pub sent: u64,
    /// Messages dropped (latest-wins).
    pub dropped: u64,
    /// Messages superseded (supersede).
    pub superseded: u64,
    /// Deepest queue seen.
    pub max_depth: usize,
}

impl Stats {
    /// An empty registry.
    pub fn new() -> Stats {
        Stats::default()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Registry> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn register_channel(
        &self,
        name: &str,
        capacity: usize,
        policy: Policy,
    ) -> Arc<ChannelStats> {
        let st = Arc::new(ChannelStats {
            name: name.to_string(),
            capacity,
            policy,
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            superseded: AtomicU64::new(0),
            max_depth: AtomicUsize::new(0),
        });
        self.lock().channels.push(st.clone());
        st
    }

    /// The counter named `name`, created at zero on first use.
    pub fn counter(&self, name: &str) -> Arc<AtomicU64> {
        let mut inner = self.lock();
        if let Some((_, c)) = inner.counters.iter().find(|(n, _)| n == name) {
            return c.clone();
        }
        let c = Arc::new(AtomicU64::new(0));
        inner.counters.push((name.to_string(), c.clone()));
        c
    }

    /// Adds `n` to the counter named `name`.
    pub fn add(&self, name: &str, n: u64) {
        self.counter(name).fetch_add(n, Ordering::Relaxed);
    }

    /// The current value of counter `name` (0 if it was never used).
    pub fn get(&self, name: &str) -> u64 {
        let inner = self.lock();
        inner
            .counters
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0, |(_, c)| c.load(Ordering::Relaxed))
    }

    /// Every channel's counters, in creation order.
    pub fn channels(&self) -> Vec<ChannelSnapshot> {
        self.lock()
            .channels
            .iter()
            .map(|c| ChannelSnapshot {
                name: c.name.clone(),
                capacity: c.capacity,
                policy: c.policy,
                sent: c.sent.load(Ordering::Relaxed),
                dropped: c.dropped.load(Ordering::Relaxed),
                superseded: c.superseded.load(Ordering::Relaxed),
                max_depth: c.max_depth.load(Ordering::Relaxed),
            })
            .collect()
    }

    /// The snapshot of the channel named `name`.
    pub fn channel(&self, name: &str) -> Option<ChannelSnapshot> {
        self.channels().into_iter().find(|c| c.name == name)
    }

    /// Every named counter and its value, in creation order.
    pub fn counters(&self) -> Vec<(String, u64)> {
        self.lock()
            .counters
            .iter()
            .map(|(n, c)| (n.clone(), c.load(Ordering::Relaxed)))
            .collect()
    }

    /// A human-readable table of every channel and counter.
    pub fn report(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{:<22} {:>4} {:<13} {:>9} {:>8} {:>10} {:>5}",
            "channel", "cap", "policy", "sent", "dropped", "superseded", "depth"
        );
        for c in self.channels() {
            let _ = writeln!(
                out,
                "{:<22} {:>4} {:<13} {:>9} {:>8} {:>10} {:>5}",
                c.name,
                c.capacity,
                c.policy.name(),
                c.sent,
                c.dropped,
                c.superseded,
                c.max_depth
            );
        }
        let counters = self.counters();
        if !counters.is_empty() {
            let _ = writeln!(out, "{:<40} {:>9}", "counter", "value");
            for (n, v) in counters {
                let _ = writeln!(out, "{n:<40} {v:>9}");
            }
        }
        out
    }
}
