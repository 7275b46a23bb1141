//! What a SIP carries besides its fixed fields: the sonar readings (a fixed-capacity list) and the
//! optional trailing fields with any extra bytes.

use super::MAX_SONAR_READINGS;
use crate::p2os::packet::MAX_DATA;

/// One sonar reading as sent: transducer number and range in range units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SonarReading {
    /// Transducer number (0–31).
    pub number: u8,
    /// Range, × RangeConvFactor → mm.
    pub range_raw: u16,
}

/// The sonar readings of one SIP, in a fixed buffer.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SonarReadings {
    len: u8,
    items: [SonarReading; MAX_SONAR_READINGS],
}

impl Default for SonarReadings {
    fn default() -> Self {
        SonarReadings {
            len: 0,
            items: [SonarReading::default(); MAX_SONAR_READINGS],
        }
    }
}

impl SonarReadings {
    /// Adds a reading; `false` when full.
    pub fn push(&mut self, r: SonarReading) -> bool {
        match self.items.get_mut(usize::from(self.len)) {
            Some(slot) => {
                *slot = r;
                self.len += 1;
                true
            }
            None => false,
        }
    }

    /// The readings.
    pub fn as_slice(&self) -> &[SonarReading] {
        self.items.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// Number of readings.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl std::fmt::Debug for SonarReadings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

/// Optional fields that later firmware (and AMRISim) append; each is present only if bytes remained.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SipTrailing {
    /// Battery voltage in decivolts as 16 bits.
    pub battery_decivolts: Option<u16>,
    /// Charge state (0 not charging, 1 bulk, 2 overcharge, 3 float).
    pub charge_state: Option<u8>,
    /// Rotational velocity, 0.1 deg/s, + counter-clockwise.
    pub rot_vel_raw: Option<i16>,
    /// Fault flags.
    pub fault_flags: Option<u16>,
    extra_len: u8,
    extra: [u8; MAX_DATA],
}

impl Default for SipTrailing {
    fn default() -> Self {
        SipTrailing {
            battery_decivolts: None,
            charge_state: None,
            rot_vel_raw: None,
            fault_flags: None,
            extra_len: 0,
            extra: [0; MAX_DATA],
        }
    }
}

impl SipTrailing {
    /// Bytes after the last decoded trailing field (lateral velocity, temperature, ... kept opaque;
    /// also a lone byte too short for the next field). Encoded after the fields present.
    pub fn extra(&self) -> &[u8] {
        self.extra.get(..usize::from(self.extra_len)).unwrap_or(&[])
    }

    /// Sets the opaque extra bytes; `false` if too long.
    pub fn set_extra(&mut self, bytes: &[u8]) -> bool {
        match self.extra.get_mut(..bytes.len()) {
            Some(dst) => {
                dst.copy_from_slice(bytes);
                self.extra_len = bytes.len() as u8;
                true
            }
            None => false,
        }
    }

    /// Number of trailing bytes this carries on the wire.
    pub fn wire_len(&self) -> usize {
        let mut n = 0;
        if self.battery_decivolts.is_some() {
            n += 2;
            if self.charge_state.is_some() {
                n += 1;
                if self.rot_vel_raw.is_some() {
                    n += 2;
                    if self.fault_flags.is_some() {
                        n += 2;
                    }
                }
            }
        }
        n + self.extra().len()
    }
}

impl std::fmt::Debug for SipTrailing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SipTrailing")
            .field("battery_decivolts", &self.battery_decivolts)
            .field("charge_state", &self.charge_state)
            .field("rot_vel_raw", &self.rot_vel_raw)
            .field("fault_flags", &self.fault_flags)
            .field("extra", &self.extra())
            .finish()
    }
}
