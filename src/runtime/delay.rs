//! A fixed delay on a byte stream: the latency of a simulated link (the simulated robot's commands and
//! SIPs, `[world.plant]`), kept on the run's clock.

use std::collections::VecDeque;
use std::time::Duration;

use crate::clock::Time;

/// A fixed delay on a byte stream: the latency of a simulated link, in either direction. Bytes pushed
/// at `t` come out at `t + delay`, in order.
#[derive(Debug, Clone)]
pub struct DelayLine {
    delay: Duration,
    queue: VecDeque<(Time, u8)>,
}

impl DelayLine {
    /// A line that delays by `delay` (zero: bytes pass at once).
    pub fn new(delay: Duration) -> DelayLine {
        DelayLine {
            delay,
            queue: VecDeque::with_capacity(1024),
        }
    }

    /// Takes `bytes` at `now`.
    pub fn push(&mut self, now: Time, bytes: &[u8]) {
        let due = now + self.delay;
        self.queue.extend(bytes.iter().map(|&b| (due, b)));
    }

    /// Appends to `out` every byte due at `now`.
    pub fn pop_due(&mut self, now: Time, out: &mut Vec<u8>) {
        while let Some(&(due, b)) = self.queue.front() {
            if due > now {
                break;
            }
            out.push(b);
            self.queue.pop_front();
        }
    }

    /// No byte in flight.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Forgets every byte in flight (the line was cut).
    pub fn clear(&mut self) {
        self.queue.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_delay_line_holds_bytes_for_its_delay_in_order() {
        let mut d = DelayLine::new(Duration::from_millis(40));
        let mut out = Vec::new();
        d.push(Time::from_millis(10), &[1, 2]);
        d.push(Time::from_millis(30), &[3]);
        d.pop_due(Time::from_millis(49), &mut out);
        assert!(out.is_empty());
        d.pop_due(Time::from_millis(50), &mut out);
        assert_eq!(out, [1, 2]);
        d.pop_due(Time::from_millis(80), &mut out);
        assert_eq!(out, [1, 2, 3]);
        let mut none = DelayLine::new(Duration::ZERO);
        none.push(Time::from_millis(5), &[7]);
        out.clear();
        none.pop_due(Time::from_millis(5), &mut out);
        assert_eq!(out, [7]);
    }
}
