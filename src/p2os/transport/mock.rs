//! The in-process mock transport pair for tests, with a control handle that cuts the line and
//! refuses or counts reopens.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use super::{Transport, TransportError};

#[derive(Debug, Default)]
struct MockState {
    /// Bytes travelling toward end 0 and end 1.
    to: [VecDeque<u8>; 2],
    connected: bool,
    refuse_reopen: bool,
    reopens: u64,
}

#[derive(Debug, Default)]
struct MockShared {
    state: Mutex<MockState>,
    cond: Condvar,
}

impl MockShared {
    fn lock(&self) -> MutexGuard<'_, MockState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// One end of an in-process byte pipe (see [`mock_pair`]). A read with a zero timeout never waits, so
/// tests that drive both ends in one thread run without sleeping.
#[derive(Debug)]
pub struct MockTransport {
    shared: Arc<MockShared>,
    end: usize,
}

/// Test control over a mock pair: cut the connection, refuse reopening.
#[derive(Debug, Clone)]
pub struct MockControl {
    shared: Arc<MockShared>,
}

/// A connected pair of mock transports (write on one, read on the other) and their control.
pub fn mock_pair() -> (MockTransport, MockTransport, MockControl) {
    let shared = Arc::new(MockShared::default());
    shared.lock().connected = true;
    (
        MockTransport {
            shared: shared.clone(),
            end: 0,
        },
        MockTransport {
            shared: shared.clone(),
            end: 1,
        },
        MockControl { shared },
    )
}

impl MockControl {
    /// Cuts the connection abruptly: both ends see [`TransportError::Closed`]; bytes in flight are lost.
    pub fn cut(&self) {
        let mut s = self.shared.lock();
        s.connected = false;
        s.to.iter_mut().for_each(VecDeque::clear);
        self.shared.cond.notify_all();
    }

    /// Whether the pair is connected.
    pub fn is_connected(&self) -> bool {
        self.shared.lock().connected
    }

    /// Makes [`Transport::reopen`] fail (`true`) or succeed (`false`).
    pub fn refuse_reopen(&self, refuse: bool) {
        self.shared.lock().refuse_reopen = refuse;
    }

    /// How many times either end reopened successfully.
    pub fn reopens(&self) -> u64 {
        self.shared.lock().reopens
    }
}

impl Transport for MockTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let mut s = self.shared.lock();
        if s.connected && s.to[self.end].is_empty() && !timeout.is_zero() {
            s = self
                .shared
                .cond
                .wait_timeout_while(s, timeout, |s| s.connected && s.to[self.end].is_empty())
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        // Bytes written before a graceful close are still delivered, then the close is seen.
        if !s.connected && s.to[self.end].is_empty() {
            return Err(TransportError::closed("mock"));
        }
        let q = &mut s.to[self.end];
        let n = buf.len().min(q.len());
        for (dst, src) in buf.iter_mut().zip(q.drain(..n)) {
            *dst = src;
        }
        Ok(n)
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut s = self.shared.lock();
        if !s.connected {
            return Err(TransportError::closed("mock"));
        }
        s.to[1 - self.end].extend(bytes);
        self.shared.cond.notify_all();
        Ok(())
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        let mut s = self.shared.lock();
        if s.refuse_reopen {
            return Err(TransportError::Reopen {
                endpoint: "mock".to_string(),
                reason: "refused by the test",
            });
        }
        s.to.iter_mut().for_each(VecDeque::clear);
        s.connected = true;
        s.reopens += 1;
        Ok(())
    }

    fn close(&mut self) {
        // Graceful: what this end wrote is still delivered to the other end; what it had not read is
        // discarded.
        let mut s = self.shared.lock();
        s.connected = false;
        s.to[self.end].clear();
        self.shared.cond.notify_all();
    }

    fn describe(&self) -> &str {
        "mock"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mock_pipes_both_ways_cuts_and_reopens() {
        let (mut a, mut b, ctl) = mock_pair();
        let mut buf = [0u8; 8];
        assert_eq!(a.read(&mut buf, Duration::ZERO).unwrap(), 0);
        a.write_all(&[1, 2, 3]).unwrap();
        b.write_all(&[9]).unwrap();
        assert_eq!(b.read(&mut buf, Duration::ZERO).unwrap(), 3);
        assert_eq!(&buf[..3], &[1, 2, 3]);
        assert_eq!(a.read(&mut buf, Duration::from_millis(1)).unwrap(), 1);
        a.write_all(&[4]).unwrap();
        ctl.cut();
        assert!(matches!(
            b.read(&mut buf, Duration::ZERO),
            Err(TransportError::Closed { .. })
        ));
        assert!(a.write_all(&[1]).is_err());
        ctl.refuse_reopen(true);
        assert!(a.reopen().is_err());
        ctl.refuse_reopen(false);
        a.reopen().unwrap();
        // Nothing from before the cut survives.
        assert_eq!(b.read(&mut buf, Duration::ZERO).unwrap(), 0);
        assert_eq!(ctl.reopens(), 1);
    }
}
