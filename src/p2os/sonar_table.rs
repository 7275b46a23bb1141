//! The latest reading of each of the robot's 16 sonar transducers ([`SonarTable`]), in millimetres
//! with the time each arrived: what the link keeps from the SIPs' sonar fields, and what the sonar
//! posture estimate reads.

use crate::clock::Time;

use super::robot::SONAR_COUNT;

/// One sonar reading converted to millimetres, with the time it was received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SonarSample {
    /// Range from the transducer, mm. `None`: no echo (at or beyond the robot's maximum range).
    pub range_mm: Option<f64>,
    /// When the SIP carrying it arrived.
    pub at: Time,
}

/// The latest reading of each of the 16 transducers.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SonarTable {
    /// Indexed by transducer number; `None` until a first reading.
    pub latest: [Option<SonarSample>; SONAR_COUNT],
}

impl SonarTable {
    /// Records a reading of transducer `number` (ignored when out of range: P2OS numbers go to 31).
    /// Ranges at or beyond `no_echo_mm`, or not finite, are stored as "no echo".
    pub fn record(&mut self, number: usize, range_mm: f64, no_echo_mm: f64, at: Time) {
        if let Some(slot) = self.latest.get_mut(number) {
            let range_mm = (range_mm.is_finite() && range_mm < no_echo_mm).then_some(range_mm);
            *slot = Some(SonarSample { range_mm, at });
        }
    }

    /// Forgets every reading (after a reconnect).
    pub fn clear(&mut self) {
        *self = SonarTable::default();
    }

    /// The latest reading of transducer `number`.
    pub fn get(&self, number: usize) -> Option<SonarSample> {
        self.latest.get(number).copied().flatten()
    }
}
