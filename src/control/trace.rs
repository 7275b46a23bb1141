//! The recent odometry as a trace in time: what the robot turned and drove between two instants, so that
//! a measurement taken at one time can be brought to another (a late camera frame, sonar readings that
//! are a few hundred ms old) and the rotation at a frame's capture time is known.
//!
//! A fixed ring of the last [`CAPACITY`] samples (6.4 s at the P2DX's 10 Hz SIPs); no allocation after
//! construction. Between samples ω and v are taken as linear in time; before the first sample or after
//! the last one, as constant (at most [`MAX_EXTRAPOLATION`] beyond).

use std::time::Duration;

use crate::clock::Time;

/// Samples kept.
pub const CAPACITY: usize = 64;

/// How far beyond the newest sample the trace extrapolates (its last value held).
pub const MAX_EXTRAPOLATION: Duration = Duration::from_millis(300);

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Sample {
    t: Time,
    omega: f64,
    v: f64,
}

/// The trace of odometric ω (rad/s, paper convention) and forward speed v (m/s).
#[derive(Debug, Clone)]
pub struct OdometryTrace {
    ring: [Sample; CAPACITY],
    len: usize,
    head: usize,
}

impl Default for OdometryTrace {
    fn default() -> Self {
        OdometryTrace {
            ring: [Sample::default(); CAPACITY],
            len: 0,
            head: 0,
        }
    }
}

impl OdometryTrace {
    /// An empty trace.
    pub fn new() -> OdometryTrace {
        OdometryTrace::default()
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// Adds a sample taken at `t`; one older than the newest, or not finite, is ignored (false).
    pub fn push(&mut self, t: Time, omega: f64, v: f64) -> bool {
        if !(omega.is_finite() && v.is_finite()) || self.newest().is_some_and(|s| t < s.t) {
            return false;
        }
        self.ring[self.head] = Sample { t, omega, v };
        self.head = (self.head + 1) % CAPACITY;
        self.len = (self.len + 1).min(CAPACITY);
        true
    }

    fn get(&self, i: usize) -> Sample {
        // i = 0 is the oldest kept.
        self.ring[(self.head + CAPACITY - self.len + i) % CAPACITY]
    }

    fn newest(&self) -> Option<Sample> {
        (self.len > 0).then(|| self.get(self.len - 1))
    }

    /// The time span the trace covers (oldest, newest sample).
    pub fn span(&self) -> Option<(Time, Time)> {
        (self.len > 0).then(|| (self.get(0).t, self.get(self.len - 1).t))
    }

    /// Whether `[from, to]` can be integrated: it starts no earlier than the oldest sample and ends
    /// no later than `MAX_EXTRAPOLATION` after the newest.
    pub fn covers(&self, from: Time, to: Time) -> bool {
        self.span()
            .is_some_and(|(a, b)| from >= a && to <= b + MAX_EXTRAPOLATION && from <= to)
    }

    /// ω and v at `t` (linear between samples, held outside).
    fn at(&self, t: Time) -> Option<(f64, f64)> {
        let n = self.len;
        if n == 0 {
            return None;
        }
        let first = self.get(0);
        if t <= first.t {
            return Some((first.omega, first.v));
        }
        for i in 1..n {
            let (a, b) = (self.get(i - 1), self.get(i));
            if t <= b.t {
                let span = (b.t - a.t).as_secs_f64();
                let f = if span > 0.0 {
                    (t - a.t).as_secs_f64() / span
                } else {
                    1.0
                };
                return Some((a.omega + f * (b.omega - a.omega), a.v + f * (b.v - a.v)));
            }
        }
        let last = self.get(n - 1);
        Some((last.omega, last.v))
    }

    /// ω at `t`, rad/s.
    pub fn omega_at(&self, t: Time) -> Option<f64> {
        self.at(t).map(|(w, _)| w)
    }

    /// What happened between `from` and `to` (`from ≤ to`, covered): the heading change ∫ω dt (rad) and
    /// the lateral displacement ∫ v sin θ dt (m) of a robot whose heading at `from` was `theta0`,
    /// integrated by the trapezoid rule on 10 ms steps. `None` when the interval is not covered.
    pub fn motion(&self, from: Time, to: Time, theta0: f64) -> Option<(f64, f64)> {
        if !self.covers(from, to) || !theta0.is_finite() {
            return None;
        }
        let total = (to - from).as_secs_f64();
        if total == 0.0 {
            return Some((0.0, 0.0));
        }
        let steps = (total / 0.01).ceil().max(1.0) as usize;
        let h = total / steps as f64;
        let (mut dtheta, mut dx) = (0.0, 0.0);
        let (mut w0, mut v0) = self.at(from)?;
        for i in 1..=steps {
            let t = from + Duration::from_secs_f64(h * i as f64);
            let (w1, v1) = self.at(t)?;
            let th0 = theta0 + dtheta;
            let step_theta = 0.5 * (w0 + w1) * h;
            let th1 = th0 + step_theta;
            dx += 0.5 * (v0 * th0.sin() + v1 * th1.sin()) * h;
            dtheta += step_theta;
            (w0, v0) = (w1, v1);
        }
        Some((dtheta, dx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t: u64) -> Time {
        Time::from_millis(t)
    }

    #[test]
    fn constant_motion_integrates_exactly() {
        let mut tr = OdometryTrace::new();
        for i in 0..=20 {
            assert!(tr.push(ms(100 * i), 0.1, 0.2));
        }
        // 0.5 s at 0.1 rad/s: 0.05 rad.
        let (dth, dx) = tr.motion(ms(500), ms(1000), 0.0).unwrap();
        assert!((dth - 0.05).abs() < 1e-12);
        // ∫ v sin(0.1 t) dt over 0.5 s = v (1 − cos 0.05)/0.1.
        let exact = 0.2 * (1.0 - 0.05f64.cos()) / 0.1;
        assert!((dx - exact).abs() < 1e-7, "{dx} vs {exact}");
        // Straight at a heading of 0.2 rad: 0.2 m/s × sin 0.2 × 0.3 s.
        let mut straight = OdometryTrace::new();
        straight.push(ms(0), 0.0, 0.2);
        straight.push(ms(1000), 0.0, 0.2);
        let (dth, dx) = straight.motion(ms(100), ms(400), 0.2).unwrap();
        assert_eq!(dth, 0.0);
        assert!((dx - 0.2 * 0.2f64.sin() * 0.3).abs() < 1e-12);
    }

    #[test]
    fn linear_omega_between_samples() {
        let mut tr = OdometryTrace::new();
        tr.push(ms(0), 0.0, 0.0);
        tr.push(ms(1000), 1.0, 0.0);
        assert!((tr.omega_at(ms(250)).unwrap() - 0.25).abs() < 1e-12);
        // ∫ t dt from 0 to 1 = 0.5 (trapezoid exact for linear ω).
        let (dth, _) = tr.motion(ms(0), ms(1000), 0.0).unwrap();
        assert!((dth - 0.5).abs() < 1e-12);
    }

    #[test]
    fn coverage_order_and_the_ring() {
        let mut tr = OdometryTrace::new();
        assert!(tr.motion(ms(0), ms(10), 0.0).is_none());
        for i in 0..(CAPACITY as u64 + 10) {
            tr.push(ms(100 * i), 0.0, 0.1);
        }
        let (a, b) = tr.span().unwrap();
        assert_eq!((a, b), (ms(1000), ms(100 * (CAPACITY as u64 + 9))));
        // Older than the ring, or too far beyond the newest: not covered.
        assert!(tr.motion(ms(900), ms(2000), 0.0).is_none());
        assert!(tr.motion(b, b + MAX_EXTRAPOLATION, 0.0).is_some());
        assert!(tr.motion(b, b + MAX_EXTRAPOLATION * 2, 0.0).is_none());
        // Out of order and non-finite samples are refused.
        assert!(!tr.push(ms(10), 0.0, 0.0));
        assert!(!tr.push(b + MAX_EXTRAPOLATION, f64::NAN, 0.0));
        tr.clear();
        assert!(tr.span().is_none());
    }
}
