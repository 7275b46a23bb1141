//! An in-process byte pipe between agvd's robot link and the simulated robot, standing in for the
//! serial cable. Both ends are [`Transport`]s whose reads wait on the run's [`Clock`], so under the
//! virtual clock the link and the emulator exchange real P2OS bytes in deterministic lockstep.

use std::collections::VecDeque;
use std::time::Duration;

use crate::clock::Clock;
use crate::p2os::transport::{Transport, TransportError};
use crate::runtime::chan::{Policy, Receiver, RecvError, Sender, channel};
use crate::runtime::stats::Stats;

/// Bytes per chunk on the pipe: a whole P2OS packet (at most 203 bytes) fits in one.
const CHUNK: usize = 256;

/// A fixed-size piece of the byte stream (no allocation per write).
#[derive(Clone, Copy)]
struct Chunk {
    len: u16,
    data: [u8; CHUNK],
}

/// One end of the pipe.
pub struct PipeEnd {
    tx: Option<Sender<Chunk>>,
    rx: Option<Receiver<Chunk>>,
    pending: VecDeque<u8>,
    clock: Clock,
    name: String,
}

/// A connected pair of ends, named `name` in the run's channel report (`<name>.up`, `<name>.down`).
/// `capacity` chunks may be in flight each way; a writer waits when the pipe is full (a lossless line).
pub fn pipe(clock: &Clock, stats: &Stats, name: &str, capacity: usize) -> (PipeEnd, PipeEnd) {
    let (up_tx, up_rx) = channel::<Chunk>(
        clock,
        stats,
        &format!("{name}.up"),
        capacity,
        Policy::Backpressure,
    );
    let (down_tx, down_rx) = channel::<Chunk>(
        clock,
        stats,
        &format!("{name}.down"),
        capacity,
        Policy::Backpressure,
    );
    let end = |tx, rx, n: &str| PipeEnd {
        tx: Some(tx),
        rx: Some(rx),
        pending: VecDeque::with_capacity(2 * CHUNK),
        clock: clock.clone(),
        name: format!("pipe:{name}/{n}"),
    };
    (end(up_tx, down_rx, "client"), end(down_tx, up_rx, "robot"))
}

impl PipeEnd {
    fn closed(&self) -> TransportError {
        TransportError::closed(self.name.as_str())
    }

    /// Moves every chunk already queued into `pending`, without waiting. `Err` when the peer is gone
    /// and nothing is left.
    fn drain(&mut self) -> Result<(), TransportError> {
        let Some(rx) = &self.rx else {
            return Err(self.closed());
        };
        loop {
            match rx.try_recv() {
                Ok(Some(c)) => self.pending.extend(&c.data[..usize::from(c.len)]),
                Ok(None) => return Ok(()),
                Err(_) if !self.pending.is_empty() => return Ok(()),
                Err(_) => return Err(self.closed()),
            }
        }
    }

    fn take(&mut self, buf: &mut [u8]) -> usize {
        let n = buf.len().min(self.pending.len());
        for (dst, src) in buf.iter_mut().zip(self.pending.drain(..n)) {
            *dst = src;
        }
        n
    }
}

impl Transport for PipeEnd {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        if buf.is_empty() {
            return Ok(0);
        }
        self.drain()?;
        if self.pending.is_empty() && !timeout.is_zero() {
            let deadline = self.clock.now() + timeout;
            let Some(rx) = &self.rx else {
                return Err(self.closed());
            };
            match rx.recv_deadline(deadline) {
                Ok(c) => self.pending.extend(&c.data[..usize::from(c.len)]),
                Err(RecvError::Timeout) => return Ok(0),
                Err(RecvError::Disconnected | RecvError::Halted) => return Err(self.closed()),
            }
            self.drain()?;
        }
        Ok(self.take(buf))
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let Some(tx) = &self.tx else {
            return Err(self.closed());
        };
        for piece in bytes.chunks(CHUNK) {
            let mut c = Chunk {
                len: piece.len() as u16,
                data: [0; CHUNK],
            };
            c.data[..piece.len()].copy_from_slice(piece);
            if tx.send(c).is_err() {
                return Err(self.closed());
            }
        }
        Ok(())
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        Err(TransportError::Reopen {
            endpoint: self.name.clone(),
            reason: "an in-process pipe cannot be reopened",
        })
    }

    fn close(&mut self) {
        self.tx = None;
        self.rx = None;
        self.pending.clear();
    }

    fn describe(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Time;

    #[test]
    fn bytes_cross_in_order_and_a_closed_end_is_seen_after_the_last_byte() {
        let clock = Clock::real();
        let stats = Stats::new();
        let (mut a, mut b) = pipe(&clock, &stats, "t", 4);
        let msg: Vec<u8> = (0..600u32).map(|i| (i % 251) as u8).collect();
        a.write_all(&msg).unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 100];
        while got.len() < msg.len() {
            let n = b.read(&mut buf, Duration::from_millis(100)).unwrap();
            assert!(n > 0);
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, msg);
        assert_eq!(b.read(&mut buf, Duration::ZERO).unwrap(), 0);
        a.write_all(&[1, 2, 3]).unwrap();
        a.close();
        assert_eq!(b.read(&mut buf, Duration::ZERO).unwrap(), 3);
        assert!(matches!(
            b.read(&mut buf, Duration::ZERO),
            Err(TransportError::Closed { .. })
        ));
        assert!(b.reopen().is_err());
    }

    #[test]
    fn a_read_waits_on_the_virtual_clock_and_times_out_there() {
        let clock = Clock::virtual_clock();
        let stats = Stats::new();
        let (mut a, mut b) = pipe(&clock, &stats, "v", 4);
        let c2 = clock.clone();
        let reader = clock
            .spawn("reader", 1, move || {
                let mut buf = [0u8; 8];
                let t0 = c2.now();
                let first = b.read(&mut buf, Duration::from_millis(50)).unwrap();
                let waited = c2.now() - t0;
                let second = b.read(&mut buf, Duration::from_millis(500)).unwrap();
                (first, waited, second, buf[0], c2.now())
            })
            .unwrap();
        let c3 = clock.clone();
        let writer = clock
            .spawn("writer", 0, move || {
                c3.sleep(Duration::from_millis(120));
                a.write_all(&[9]).unwrap();
            })
            .unwrap();
        clock.release();
        writer.join().unwrap();
        let (first, waited, second, byte, at) = reader.join().unwrap();
        assert_eq!(first, 0);
        assert_eq!(waited, Duration::from_millis(50));
        assert_eq!((second, byte), (1, 9));
        assert_eq!(at, Time::from_millis(120));
    }
}
