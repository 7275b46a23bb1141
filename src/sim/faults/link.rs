//! The serial link's faults: a transport wrapper that flips bits, adds garbage, truncates, cuts and
//! silences the byte stream while a link fault is active.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crate::clock::{Clock, Time};
use crate::p2os::transport::{Transport, TransportError};
use crate::runtime::stats::Stats;
use crate::sim::random::SimRng;
use rand::RngExt;

use super::config::FaultKind;
use super::plan::FaultPlan;

/// The serial stream with the plan's link faults injected, around agvd's end of the simulated robot's
/// byte pipe. Counts `faults.link.bits_flipped`, `faults.link.garbage_bytes`,
/// `faults.link.truncated_bytes`, `faults.link.cut_bytes` (bytes lost to a cut or silent line) and
/// `faults.link.reconnects` (fresh connections the robot saw).
pub struct FaultyTransport {
    inner: Box<dyn Transport>,
    plan: Arc<FaultPlan>,
    clock: Clock,
    rng: SimRng,
    epoch: Arc<AtomicU64>,
    cut: bool,
    scratch: Vec<u8>,
    flipped: Arc<AtomicU64>,
    garbage: Arc<AtomicU64>,
    truncated: Arc<AtomicU64>,
    lost: Arc<AtomicU64>,
    reconnects: Arc<AtomicU64>,
}

impl FaultyTransport {
    /// Wraps `inner`; `epoch` is bumped whenever a reopen after a cut succeeds, so that the simulated
    /// robot can drop its connection state (it sees a fresh connection).
    pub fn new(
        inner: Box<dyn Transport>,
        plan: Arc<FaultPlan>,
        clock: &Clock,
        stats: &Stats,
        epoch: Arc<AtomicU64>,
    ) -> FaultyTransport {
        FaultyTransport {
            inner,
            rng: plan.rng(0x4C49_4E4B),
            plan,
            clock: clock.clone(),
            epoch,
            cut: false,
            scratch: Vec::with_capacity(1024),
            flipped: stats.counter("faults.link.bits_flipped"),
            garbage: stats.counter("faults.link.garbage_bytes"),
            truncated: stats.counter("faults.link.truncated_bytes"),
            lost: stats.counter("faults.link.cut_bytes"),
            reconnects: stats.counter("faults.link.reconnects"),
        }
    }

    fn closed(&self) -> TransportError {
        TransportError::closed(format!("{} (injected cut)", self.inner.describe()))
    }

    /// Reads and throws away whatever the robot has sent: on a dead line its bytes go nowhere (and
    /// the simulated robot is never held up by a line nobody reads).
    fn discard(&mut self) {
        let mut sink = [0u8; 512];
        while let Ok(n) = self.inner.read(&mut sink, Duration::ZERO) {
            if n == 0 {
                break;
            }
            self.lost.fetch_add(n as u64, Ordering::Relaxed);
        }
    }

    /// Corrupts `scratch` in place as the active faults say; returns nothing, counts everything.
    fn corrupt(&mut self, now: Time) {
        let l = &self.plan.config.link;
        let (ber, gp, gmax, tp) = (
            l.bit_error_rate,
            l.garbage_probability,
            l.garbage_max_bytes,
            l.truncate_probability,
        );
        if self.plan.active(FaultKind::LinkBitFlips, now) && ber > 0.0 {
            let mut n = 0;
            for b in self.scratch.iter_mut() {
                for bit in 0..8 {
                    if self.rng.random::<f64>() < ber {
                        *b ^= 1 << bit;
                        n += 1;
                    }
                }
            }
            self.flipped.fetch_add(n, Ordering::Relaxed);
        }
        if self.plan.active(FaultKind::LinkTruncate, now)
            && !self.scratch.is_empty()
            && self.rng.random::<f64>() < tp
        {
            let keep = self.rng.random_range(0..self.scratch.len());
            self.truncated
                .fetch_add((self.scratch.len() - keep) as u64, Ordering::Relaxed);
            self.scratch.truncate(keep);
        }
        if self.plan.active(FaultKind::LinkGarbage, now) && self.rng.random::<f64>() < gp {
            let n = self.rng.random_range(1..=gmax.max(1) as usize);
            let at = self.rng.random_range(0..=self.scratch.len());
            for k in 0..n {
                let b: u8 = self.rng.random();
                self.scratch.insert(at + k, b);
            }
            self.garbage.fetch_add(n as u64, Ordering::Relaxed);
        }
    }

    fn line_down(&mut self, now: Time) -> Option<bool> {
        if self.plan.active(FaultKind::LinkCut, now) {
            self.cut = true;
            return Some(true);
        }
        if self.plan.active(FaultKind::LinkSilent, now) {
            return Some(false);
        }
        None
    }
}

impl Transport for FaultyTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let now = self.clock.now();
        match self.line_down(now) {
            Some(true) => {
                self.discard();
                return Err(self.closed());
            }
            Some(false) => {
                // Whatever the robot sent is lost on the silent line.
                let n = self.inner.read(buf, Duration::ZERO)?;
                self.lost.fetch_add(n as u64, Ordering::Relaxed);
                if !timeout.is_zero() {
                    self.clock.sleep(timeout);
                }
                return Ok(0);
            }
            None => {}
        }
        if self.cut {
            self.discard();
            return Err(self.closed());
        }
        let corrupting = self.plan.config.link.direction.toward_agvd()
            && [
                FaultKind::LinkBitFlips,
                FaultKind::LinkGarbage,
                FaultKind::LinkTruncate,
            ]
            .iter()
            .any(|&k| self.plan.active(k, now));
        if !corrupting {
            return self.inner.read(buf, timeout);
        }
        // Leave room for inserted garbage within `buf`.
        let room = buf.len().saturating_sub(usize::from(u8::MAX)).max(1);
        let take = room.min(buf.len());
        let n = self.inner.read(&mut buf[..take], timeout)?;
        self.scratch.clear();
        self.scratch.extend_from_slice(&buf[..n]);
        if n > 0 {
            self.corrupt(now);
        }
        let m = self.scratch.len().min(buf.len());
        buf[..m].copy_from_slice(&self.scratch[..m]);
        Ok(m)
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let now = self.clock.now();
        match self.line_down(now) {
            Some(true) => {
                self.discard();
                return Err(self.closed());
            }
            Some(false) => {
                self.discard();
                self.lost.fetch_add(bytes.len() as u64, Ordering::Relaxed);
                return Ok(());
            }
            None => {}
        }
        if self.cut {
            self.discard();
            return Err(self.closed());
        }
        if !self.plan.config.link.direction.to_robot() {
            return self.inner.write_all(bytes);
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(bytes);
        self.corrupt(now);
        let out = std::mem::take(&mut self.scratch);
        let r = self.inner.write_all(&out);
        self.scratch = out;
        r
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        let now = self.clock.now();
        self.discard();
        if self.plan.active(FaultKind::LinkCut, now) {
            return Err(TransportError::Reopen {
                endpoint: self.inner.describe().to_string(),
                reason: "injected cut: the line is down",
            });
        }
        // A fresh connection: whatever was in flight on the old one is gone (discarded above), and the
        // robot starts over.
        self.cut = false;
        self.epoch.fetch_add(1, Ordering::AcqRel);
        self.reconnects.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn close(&mut self) {
        // The pipe itself stays up (closing it would end the simulated robot): like a serial port
        // closed by the link, it fails until the link reopens it, and the robot then sees a fresh
        // connection.
        self.cut = true;
    }

    fn describe(&self) -> &str {
        self.inner.describe()
    }
}
