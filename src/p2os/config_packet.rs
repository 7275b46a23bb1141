//! The robot's CONFIG packet (type 0x20, the reply to CONFIG 1): all 67 fields, decoding and encoding.
//!
//! Owns the field list, its wire order and types, and ARIA's rules for short packets. Sources:
//! - reader: `reedhedges/AriaCoda` `src/ArRobotConfigPacketReader.cpp`,
//!   `ArRobotConfigPacketReader::packetHandler` (commits `14d1469c559a519f1c2f14df9aee89e8c1fe1481` and
//!   `44dbf74cb6d5f91ec7837f19fde6d9f32247f854`, identical parsing), with `ArBasePacket::bufToStr`;
//! - writer: `reedhedges/AMRISim` `EmulatePioneer.cc`, `EmulatePioneer::handleCommand`,
//!   `case ArCommands::CONFIG` (commit `08bc3a43da6f5d689479675cc47e9302717821f6`), which stops after
//!   field 57 (PowerbotChargeThreshold).
//!
//! Integers are little-endian; strings are NUL-terminated. Decoding follows ARIA: a field that does not
//! fit in the remaining data reads as 0 (or `""`) without consuming anything, a string running to the
//! end of the data without a NUL ends there, and HighTemperatureShutdown reads −128 when absent.

use super::packet::{DataReader, EncodedPacket, MAX_DATA, Packet};
use super::sip::TYPE_CONFIG;

/// Number of fields ARIA's reader knows.
pub const FIELD_COUNT: usize = 67;
/// The last field AMRISim sends (PowerbotChargeThreshold).
pub const AMRISIM_LAST_FIELD: usize = 57;
/// TransVelTop reported by [`ConfigPacket::p2dx`], mm/s: ARIA's `params/p2dx.p` `MaxVelocity`.
pub const P2DX_TRANS_VEL_TOP: u16 = 2200;
/// RotVelTop reported by [`ConfigPacket::p2dx`], deg/s: ARIA's `params/p2dx.p` `MaxRVelocity`.
pub const P2DX_ROT_VEL_TOP: u16 = 500;
/// PwmMax reported by [`ConfigPacket::p2dx`]: the emulator's own value (the research notes give no
/// documented P2DX figure; AMRISim sends 400).
pub const P2DX_PWM_MAX: u16 = 1000;

/// Why a CONFIG packet cannot be decoded or encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigPacketError {
    /// The packet's type byte is not 0x20.
    #[error("packet type 0x{0:02X} is not a CONFIG packet (0x20)")]
    WrongType(u8),
    /// The encoded data would not fit in one P2OS packet.
    #[error("CONFIG data of {len} bytes exceeds the maximum of {MAX_DATA}")]
    TooLong {
        /// Data bytes the fields need.
        len: usize,
    },
    /// A string field holds a NUL byte, which would end it early on the wire.
    #[error("CONFIG field {field} ({name}) contains a NUL byte")]
    NulInString {
        /// ARIA field number (1-based).
        field: usize,
        /// Field name.
        name: &'static str,
    },
    /// The last field asked for is not an ARIA field number.
    #[error("last field {0} is not a CONFIG field number (1..={FIELD_COUNT})")]
    NoSuchField(usize),
}

/// Collects the data part; counts bytes past the packet limit so that the error can report them.
struct Writer {
    buf: [u8; MAX_DATA],
    len: usize,
}

impl Writer {
    fn put(&mut self, bytes: &[u8]) {
        if let Some(dst) = self.buf.get_mut(self.len..self.len + bytes.len()) {
            dst.copy_from_slice(bytes);
        }
        self.len += bytes.len();
    }
}

/// A wire field type.
trait Wire: Sized {
    /// Reads the field; `None` when it does not fit in the remaining data.
    fn get(r: &mut DataReader<'_>) -> Option<Self>;
    /// Writes the field; `false` when the value has no wire form (a string with a NUL).
    fn put(&self, w: &mut Writer) -> bool;
}

macro_rules! wire_int {
    ($($t:ty),*) => {$(
        impl Wire for $t {
            fn get(r: &mut DataReader<'_>) -> Option<$t> {
                r.bytes().map(<$t>::from_le_bytes)
            }
            fn put(&self, w: &mut Writer) -> bool {
                w.put(&self.to_le_bytes());
                true
            }
        }
    )*};
}
wire_int!(u8, i8, u16, i16, u32);

impl Wire for String {
    /// Like `ArBasePacket::bufToStr`: up to a NUL (consumed) or the end of the data; lossy UTF-8.
    fn get(r: &mut DataReader<'_>) -> Option<String> {
        let rest = r.data.get(r.pos..).filter(|rest| !rest.is_empty())?;
        let (text, used) = match rest.iter().position(|&b| b == 0) {
            Some(nul) => (rest.get(..nul).unwrap_or(&[]), nul + 1),
            None => (rest, rest.len()),
        };
        r.pos += used;
        Some(String::from_utf8_lossy(text).into_owned())
    }

    fn put(&self, w: &mut Writer) -> bool {
        if self.as_bytes().contains(&0) {
            return false;
        }
        w.put(self.as_bytes());
        w.put(&[0]);
        true
    }
}

/// The value of an absent field: the type's zero unless the field names another.
macro_rules! absent {
    () => {
        Default::default()
    };
    ($e:expr) => {
        $e
    };
}

/// Defines [`ConfigPacket`] and its field codec from one ordered list, so that the struct, the
/// decoder and the encoder cannot disagree on the order.
macro_rules! config_packet {
    ($( $(#[doc = $doc:literal])* $num:literal $name:ident : $ty:ty $(= $absent:expr)? ;)*) => {
        /// The robot's CONFIG packet (type 0x20), fields in ARIA's order (ArRobotConfigPacketReader).
        ///
        /// Values are raw, in the wire's types and units (mm, mm/s, mm/s², deg/s, deg/s², ms).
        #[derive(Debug, Clone, PartialEq, Default)]
        pub struct ConfigPacket {
            $( $(#[doc = $doc])* pub $name: $ty, )*
        }

        /// ARIA field number and Rust name of every field, in wire order.
        pub const FIELDS: [(usize, &str); FIELD_COUNT] = [$( ($num, stringify!($name)), )*];

        impl ConfigPacket {
            fn read_fields(r: &mut DataReader<'_>) -> ConfigPacket {
                // Struct-literal fields are evaluated in the order written: the wire order.
                ConfigPacket {
                    $( $name: Wire::get(r).unwrap_or_else(|| absent!($($absent)?)), )*
                }
            }

            fn write_fields(&self, w: &mut Writer, last_field: usize) -> Result<(), ConfigPacketError> {
                $(
                    if $num <= last_field && !self.$name.put(w) {
                        return Err(ConfigPacketError::NulInString {
                            field: $num,
                            name: stringify!($name),
                        });
                    }
                )*
                Ok(())
            }
        }
    };
}

config_packet! {
    /// 1. Robot class (ARIA `Type`), e.g. "Pioneer".
    1 robot_type: String;
    /// 2. Robot subclass (`SubType`), e.g. "p2dx", "p2de".
    2 subtype: String;
    /// 3. Serial number.
    3 serial_number: String;
    /// 4. Unnamed byte ARIA skips (AMRISim: "used to indicate that robot is an AT with P2OS").
    4 at_flag: u8;
    /// 5. Largest settable rotational velocity, deg/s.
    5 rot_vel_top: u16;
    /// 6. Largest settable translational velocity, mm/s.
    6 trans_vel_top: u16;
    /// 7. Largest settable rotational acceleration, deg/s².
    7 rot_accel_top: u16;
    /// 8. Largest settable translational acceleration, mm/s².
    8 trans_accel_top: u16;
    /// 9. Largest motor PWM value.
    9 pwm_max: u16;
    /// 10. Robot name.
    10 name: String;
    /// 11. SIP cycle time, ms.
    11 sip_cycle_time: u8;
    /// 12. Host serial baud code (0 = 9600, 1 = 19200, 2 = 38400, 3 = 57600, 4 = 115200).
    12 host_baud: u8;
    /// 13. AUX1 serial baud code.
    13 aux1_baud: u8;
    /// 14. Gripper present (nonzero), 16 bits.
    14 has_gripper: u16;
    /// 15. Front sonar present (nonzero), 16 bits.
    15 front_sonar: u16;
    /// 16. Rear sonar present (nonzero); one byte, unlike the front.
    16 rear_sonar: u8;
    /// 17. Low-battery alarm, decivolts.
    17 low_battery: u16;
    /// 18. Encoder counts per revolution.
    18 rev_count: u16;
    /// 19. Watchdog time, ms.
    19 watchdog: u16;
    /// 20. Normal motor packets (`NormalMPacs`) flag.
    20 normal_mpacs: u8;
    /// 21. Stall PWM limit.
    21 stall_val: u16;
    /// 22. Stall recovery count.
    22 stall_count: u16;
    /// 23. Joystick translational velocity, mm/s.
    23 joy_vel: u16;
    /// 24. Joystick rotational velocity, deg/s.
    24 joy_rot_vel: u16;
    /// 25. Current rotational velocity maximum, deg/s.
    25 rot_vel_max: u16;
    /// 26. Current translational velocity maximum, mm/s.
    26 trans_vel_max: u16;
    /// 27. Current rotational acceleration, deg/s².
    27 rot_accel: u16;
    /// 28. Current rotational deceleration, deg/s².
    28 rot_decel: u16;
    /// 29. Rotational PID proportional gain.
    29 rot_kp: u16;
    /// 30. Rotational PID derivative gain.
    30 rot_kv: u16;
    /// 31. Rotational PID integral gain.
    31 rot_ki: u16;
    /// 32. Current translational acceleration, mm/s².
    32 trans_accel: u16;
    /// 33. Current translational deceleration, mm/s².
    33 trans_decel: u16;
    /// 34. Translational PID proportional gain.
    34 trans_kp: u16;
    /// 35. Translational PID derivative gain.
    35 trans_kv: u16;
    /// 36. Translational PID integral gain.
    36 trans_ki: u16;
    /// 37. Number of front bumpers.
    37 front_bumps: u8;
    /// 38. Number of rear bumpers.
    38 rear_bumps: u8;
    /// 39. Charger type.
    39 has_charger: u8;
    /// 40. Sonar cycle time, ms.
    40 sonar_cycle: u8;
    /// 41. Autobaud: 2 means the robot accepts HOSTBAUD (ARIA's `ResetBaud` is true iff 2).
    41 reset_baud: u8;
    /// 42. Gyro type (ARIA's `HasGyro` is true iff 1).
    42 gyro_type: u8;
    /// 43. Odometry drift factor (signed).
    43 drift_factor: i16;
    /// 44. AUX2 serial baud code.
    44 aux2_baud: u8;
    /// 45. AUX3 serial baud code.
    45 aux3_baud: u8;
    /// 46. Encoder ticks per mm.
    46 ticks_mm: u16;
    /// 47. Shutdown voltage, decivolts.
    47 shutdown_voltage: u16;
    /// 48. Firmware version.
    48 firmware_version: String;
    /// 49. Gyro clockwise correction.
    49 gyro_cw: u16;
    /// 50. Gyro counter-clockwise correction.
    50 gyro_ccw: u16;
    /// 51. Kinematics delay, ms.
    51 kinematics_delay: u8;
    /// 52. Largest settable lateral velocity, mm/s.
    52 lat_vel_top: u16;
    /// 53. Largest settable lateral acceleration, mm/s².
    53 lat_accel_top: u16;
    /// 54. Current lateral velocity maximum, mm/s.
    54 lat_vel_max: u16;
    /// 55. Current lateral acceleration, mm/s².
    55 lat_accel: u16;
    /// 56. Current lateral deceleration, mm/s².
    56 lat_decel: u16;
    /// 57. Powerbot charge threshold (the last field AMRISim sends).
    57 powerbot_charge_threshold: u16;
    /// 58. PDB port setting.
    58 pdb_port: u8;
    /// 59. Gyro rate limit.
    59 gyro_rate_limit: u16;
    /// 60. High-temperature shutdown (signed); −128 when the packet ends before it, as in ARIA.
    60 high_temperature_shutdown: i8 = -128;
    /// 61. Power bits.
    61 power_bits: u16;
    /// 62. Battery type.
    62 battery_type: u8;
    /// 63. Low state of charge, %.
    63 state_of_charge_low: u16;
    /// 64. Shutdown state of charge, %.
    64 state_of_charge_shutdown: u16;
    /// 65. Firmware bootloader version (ARIA's `FirmwareBootloaderVersion`).
    65 bootloader_version: String;
    /// 66. Configuration flags (32 bits).
    66 config_flags: u32;
    /// 67. Gyro firmware version (signed).
    67 gyro_fw_version: i16;
}

impl ConfigPacket {
    /// Decodes a CONFIG packet. Like ARIA, a short packet (older firmware, AMRISim) is accepted: fields
    /// past the end read as 0 / `""`, except HighTemperatureShutdown, which reads −128. A packet of
    /// another type is an error. Never panics on any input.
    pub fn decode(p: &Packet) -> Result<ConfigPacket, ConfigPacketError> {
        if p.kind() != TYPE_CONFIG {
            return Err(ConfigPacketError::WrongType(p.kind()));
        }
        Ok(ConfigPacket::read_fields(&mut DataReader {
            data: p.data(),
            pos: 0,
        }))
    }

    /// Encodes the packet up to and including field `last_field` (1-based ARIA field number, e.g.
    /// [`AMRISIM_LAST_FIELD`] or [`FIELD_COUNT`]), so that both the full and the short forms can be
    /// produced. Errors if it would not fit in one P2OS packet, if a string holds a NUL, or if
    /// `last_field` is not in `1..=FIELD_COUNT`.
    pub fn encode(&self, last_field: usize) -> Result<EncodedPacket, ConfigPacketError> {
        if !(1..=FIELD_COUNT).contains(&last_field) {
            return Err(ConfigPacketError::NoSuchField(last_field));
        }
        let mut w = Writer {
            buf: [0; MAX_DATA],
            len: 0,
        };
        self.write_fields(&mut w, last_field)?;
        let data = w
            .buf
            .get(..w.len)
            .ok_or(ConfigPacketError::TooLong { len: w.len })?;
        EncodedPacket::encode(TYPE_CONFIG, data)
            .map_err(|_| ConfigPacketError::TooLong { len: w.len })
    }

    /// The values a P2OS Pioneer 2-DX reports (for the emulator).
    ///
    /// Class "Pioneer" with the given subtype, name and serial; TransVelTop [`P2DX_TRANS_VEL_TOP`]
    /// and RotVelTop [`P2DX_ROT_VEL_TOP`] (ARIA's p2dx.p); TransAccelTop and RotAccelTop are the
    /// larger of the given acceleration and deceleration (the emulator's own limits, not a documented
    /// robot value); PwmMax [`P2DX_PWM_MAX`] (the emulator's); front and rear sonar present; the given
    /// watchdog (ms), SIP cycle (ms), velocity maxima (mm/s, deg/s) and accelerations (mm/s², deg/s²);
    /// host baud 0 (9600) and autobaud 0 (a P2OS-era P2DX at 9600 does not switch baud); firmware
    /// "agvd-emulator"; everything else 0.
    #[allow(clippy::too_many_arguments)] // One argument per reported value, as the emulator has them.
    pub fn p2dx(
        name: &str,
        subtype: &str,
        serial: &str,
        watchdog_ms: u16,
        sip_cycle_ms: u8,
        trans_accel: u16,
        trans_decel: u16,
        rot_accel: u16,
        rot_decel: u16,
        trans_vel_max: u16,
        rot_vel_max: u16,
    ) -> ConfigPacket {
        ConfigPacket {
            robot_type: "Pioneer".to_string(),
            subtype: subtype.to_string(),
            serial_number: serial.to_string(),
            rot_vel_top: P2DX_ROT_VEL_TOP,
            trans_vel_top: P2DX_TRANS_VEL_TOP,
            rot_accel_top: rot_accel.max(rot_decel),
            trans_accel_top: trans_accel.max(trans_decel),
            pwm_max: P2DX_PWM_MAX,
            name: name.to_string(),
            sip_cycle_time: sip_cycle_ms,
            host_baud: 0,
            front_sonar: 1,
            rear_sonar: 1,
            watchdog: watchdog_ms,
            rot_vel_max,
            trans_vel_max,
            rot_accel,
            rot_decel,
            trans_accel,
            trans_decel,
            reset_baud: 0,
            firmware_version: "agvd-emulator".to_string(),
            ..ConfigPacket::default()
        }
    }

    /// ARIA's `ResetBaud`: whether the robot accepts HOSTBAUD (autobaud byte == 2).
    pub fn autobaud(&self) -> bool {
        self.reset_baud == 2
    }

    /// ARIA's `HasGyro`: gyro type == 1.
    pub fn has_gyro(&self) -> bool {
        self.gyro_type == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_table_is_numbered_in_order() {
        for (i, (num, _)) in FIELDS.iter().enumerate() {
            assert_eq!(*num, i + 1);
        }
    }

    #[test]
    fn short_numeric_field_consumes_nothing() {
        // ARIA's bufToUByte2 with one byte left returns 0 and leaves the byte for the next read.
        let mut r = DataReader { data: &[7], pos: 0 };
        assert_eq!(u16::get(&mut r), None);
        assert_eq!(u8::get(&mut r), Some(7));
        assert_eq!(String::get(&mut r), None);
    }

    #[test]
    fn string_without_nul_ends_at_data_end() {
        let mut r = DataReader {
            data: b"ab\0cd",
            pos: 0,
        };
        assert_eq!(String::get(&mut r).as_deref(), Some("ab"));
        assert_eq!(String::get(&mut r).as_deref(), Some("cd"));
        assert_eq!(r.pos, 5);
        let mut r = DataReader {
            data: &[0xFF, b'x', 0],
            pos: 0,
        };
        assert_eq!(String::get(&mut r).as_deref(), Some("\u{FFFD}x"));
    }
}
