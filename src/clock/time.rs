//! `Time`: a point on the daemon's clock, in nanoseconds since the run started.
//!
//! Every timestamp in agvd is a `Time`, whichever clock produced it, so that logic never touches
//! `std::time::Instant` and behaves the same under the real and the virtual clock.

use std::fmt;
use std::ops::{Add, AddAssign, Sub};
use std::time::Duration;

/// A point in time on the run's clock: nanoseconds since the clock's epoch (the start of the run).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Time(u64);

impl Time {
    /// The clock's epoch.
    pub const ZERO: Time = Time(0);
    /// The largest representable time (about 584 years): "never".
    pub const MAX: Time = Time(u64::MAX);

    /// A time `ns` nanoseconds after the epoch.
    pub const fn from_nanos(ns: u64) -> Time {
        Time(ns)
    }

    /// A time `ms` milliseconds after the epoch.
    pub const fn from_millis(ms: u64) -> Time {
        Time(ms.saturating_mul(1_000_000))
    }

    /// A time `s` seconds after the epoch; negative or non-finite input saturates to the epoch or `MAX`.
    pub fn from_secs_f64(s: f64) -> Time {
        if s.is_nan() || s <= 0.0 {
            Time::ZERO
        } else if s >= u64::MAX as f64 / 1e9 {
            Time::MAX
        } else {
            Time((s * 1e9).round() as u64)
        }
    }

    /// Nanoseconds since the epoch.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// Seconds since the epoch.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// The time elapsed since `earlier`, or zero if `earlier` is later than `self`.
    pub fn saturating_since(self, earlier: Time) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    /// `self − d`, saturating at the epoch.
    pub fn saturating_sub(self, d: Duration) -> Time {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        Time(self.0.saturating_sub(ns))
    }

    /// `self + d`, saturating at `MAX`.
    pub fn saturating_add(self, d: Duration) -> Time {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        Time(self.0.saturating_add(ns))
    }
}

impl Add<Duration> for Time {
    type Output = Time;
    /// Saturating addition (see [`Time::saturating_add`]).
    fn add(self, d: Duration) -> Time {
        self.saturating_add(d)
    }
}

impl AddAssign<Duration> for Time {
    fn add_assign(&mut self, d: Duration) {
        *self = self.saturating_add(d);
    }
}

impl Sub<Time> for Time {
    type Output = Duration;
    /// Saturating difference (see [`Time::saturating_since`]).
    fn sub(self, earlier: Time) -> Duration {
        self.saturating_since(earlier)
    }
}

impl fmt::Display for Time {
    /// Seconds with millisecond resolution, e.g. `12.400s`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{:03}s",
            self.0 / 1_000_000_000,
            (self.0 / 1_000_000) % 1000
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_saturates() {
        let t = Time::from_millis(200);
        assert_eq!(t.as_nanos(), 200_000_000);
        assert_eq!(t + Duration::from_millis(50), Time::from_millis(250));
        assert_eq!(Time::from_millis(100) - t, Duration::ZERO);
        assert_eq!(t - Time::from_millis(50), Duration::from_millis(150));
        assert_eq!(Time::MAX + Duration::from_secs(1), Time::MAX);
        assert_eq!(Time::from_secs_f64(-1.0), Time::ZERO);
        assert_eq!(Time::from_secs_f64(f64::NAN), Time::ZERO);
        assert_eq!(Time::from_secs_f64(0.2), Time::from_millis(200));
        assert_eq!(Time::from_millis(12_400).to_string(), "12.400s");
    }
}
