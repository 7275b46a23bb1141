//! Server information packets: decoding and encoding the standard SIP (all fields, sonar readings,
//! optional trailing fields), classifying other robot packets as skipped, and odometry unwrapping with
//! unit conversion through [`RobotParams`](super::robot::RobotParams).

mod odometry;
mod readings;

use super::packet::{DataReader, EncodedPacket, MAX_DATA, Packet, PacketError};

pub use odometry::{
    HEADING_UNITS, Odometry, POS_JUMP, POS_MASK, RobotState, sonar_range_mm, wrap_pi,
};
pub use readings::{SipTrailing, SonarReading, SonarReadings};

/// SIP type sent while the motors are stopped (and always by AMRISim).
pub const SIP_STOPPED: u8 = 0x32;
/// SIP type sent while the robot moves.
pub const SIP_MOVING: u8 = 0x33;
/// CONFIG packet type (reply to CONFIG 1).
pub const TYPE_CONFIG: u8 = 0x20;
/// ENCODER packet type.
pub const TYPE_ENCODER: u8 = 0x90;
/// IO packet type.
pub const TYPE_IO: u8 = 0xF0;
/// GRIPPER packet type.
pub const TYPE_GRIPPER: u8 = 0xE0;

/// Data bytes of a SIP before the sonar readings (XPOS through SONAR COUNT).
const HEAD_LEN: usize = 19;
/// Data bytes after the readings (gripper, selector, analog, digin, digout).
const TAIL_LEN: usize = 5;
/// Most sonar readings a SIP can carry within the 200-byte limit.
pub const MAX_SONAR_READINGS: usize = (MAX_DATA - HEAD_LEN - TAIL_LEN) / 3;

/// Whether `kind` is a standard SIP type (0x30–0x34, as the ROS driver accepts).
pub fn is_sip_type(kind: u8) -> bool {
    (0x30..=0x34).contains(&kind)
}

/// A decoded standard SIP, raw values in P2OS units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sip {
    /// Packet type (0x32 stopped, 0x33 moving; 0x30–0x34 accepted).
    pub kind: u8,
    /// XPOS: odometry x, 15 valid bits, × DistConvFactor → mm.
    pub x_raw: u16,
    /// YPOS: odometry y, 15 valid bits, × DistConvFactor → mm.
    pub y_raw: u16,
    /// THPOS: heading, × AngleConvFactor → rad, modulo 4096.
    pub th_raw: i16,
    /// Left wheel velocity, × VelConvFactor → mm/s.
    pub left_vel_raw: i16,
    /// Right wheel velocity, × VelConvFactor → mm/s.
    pub right_vel_raw: i16,
    /// Battery, decivolts.
    pub battery_dv: u8,
    /// STALL+BUMPERS: low byte bit0 left stall, bits1–7 rear bumpers; high byte bit0 right stall,
    /// bits1–7 front bumpers.
    pub stall_bumpers: u16,
    /// CONTROL: heading setpoint, angle units.
    pub control_raw: i16,
    /// FLAGS: bit0 motors enabled, bits1–4 sonar arrays enabled.
    pub flags: u16,
    /// Compass, 2-degree units.
    pub compass: u8,
    /// The new sonar readings.
    pub sonar: SonarReadings,
    /// Gripper state and analog-port selector (order disputed; opaque).
    pub gripper_selector: [u8; 2],
    /// Analog input.
    pub analog: u8,
    /// Digital inputs.
    pub digin: u8,
    /// Digital outputs.
    pub digout: u8,
    /// Optional trailing fields.
    pub trailing: SipTrailing,
}

impl Default for Sip {
    fn default() -> Self {
        Sip {
            kind: SIP_STOPPED,
            x_raw: 0,
            y_raw: 0,
            th_raw: 0,
            left_vel_raw: 0,
            right_vel_raw: 0,
            battery_dv: 0,
            stall_bumpers: 0,
            control_raw: 0,
            flags: 0,
            compass: 0,
            sonar: SonarReadings::default(),
            gripper_selector: [0; 2],
            analog: 0,
            digin: 0,
            digout: 0,
            trailing: SipTrailing::default(),
        }
    }
}

/// Why a packet is not a well-formed SIP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SipError {
    /// The type byte is not 0x30–0x34.
    #[error("packet type 0x{0:02X} is not a SIP")]
    NotSip(u8),
    /// The data ends before the standard fields do.
    #[error("SIP of {len} data bytes is shorter than the {need} its fields need")]
    TooShort {
        /// Data bytes received.
        len: usize,
        /// Data bytes needed.
        need: usize,
    },
}

impl Sip {
    /// Decodes a SIP packet. Trailing optional fields are read only when bytes remain.
    pub fn decode(p: &Packet) -> Result<Sip, SipError> {
        if !is_sip_type(p.kind()) {
            return Err(SipError::NotSip(p.kind()));
        }
        let data = p.data();
        let short = |need| SipError::TooShort {
            len: data.len(),
            need,
        };
        if data.len() < HEAD_LEN + TAIL_LEN {
            return Err(short(HEAD_LEN + TAIL_LEN));
        }
        let mut r = DataReader::new(data);
        let need_head = short(HEAD_LEN + TAIL_LEN);
        let mut s = Sip {
            kind: p.kind(),
            x_raw: r.u16().ok_or(need_head)?,
            y_raw: r.u16().ok_or(need_head)?,
            th_raw: r.i16().ok_or(need_head)?,
            left_vel_raw: r.i16().ok_or(need_head)?,
            right_vel_raw: r.i16().ok_or(need_head)?,
            battery_dv: r.u8().ok_or(need_head)?,
            stall_bumpers: r.u16().ok_or(need_head)?,
            control_raw: r.i16().ok_or(need_head)?,
            flags: r.u16().ok_or(need_head)?,
            compass: r.u8().ok_or(need_head)?,
            ..Sip::default()
        };
        let n = usize::from(r.u8().ok_or(need_head)?);
        let need = HEAD_LEN + 3 * n + TAIL_LEN;
        if data.len() < need {
            return Err(short(need));
        }
        for _ in 0..n {
            let number = r.u8().ok_or(short(need))?;
            let range_raw = r.u16().ok_or(short(need))?;
            s.sonar.push(SonarReading { number, range_raw });
        }
        s.gripper_selector = [r.u8().ok_or(short(need))?, r.u8().ok_or(short(need))?];
        s.analog = r.u8().ok_or(short(need))?;
        s.digin = r.u8().ok_or(short(need))?;
        s.digout = r.u8().ok_or(short(need))?;
        let t = &mut s.trailing;
        if r.remaining() >= 2 {
            t.battery_decivolts = r.u16();
            if r.remaining() >= 1 {
                t.charge_state = r.u8();
                if r.remaining() >= 2 {
                    t.rot_vel_raw = r.i16();
                    if r.remaining() >= 2 {
                        t.fault_flags = r.u16();
                    }
                }
            }
        }
        let rest = data.get(r.pos..).unwrap_or(&[]);
        t.set_extra(rest);
        Ok(s)
    }

    /// Encodes the SIP (used by the emulator). Trailing fields are written in order while present.
    pub fn encode(&self) -> Result<EncodedPacket, PacketError> {
        let mut buf = [0u8; MAX_DATA + 8];
        let mut n = 0usize;
        let mut put = |bytes: &[u8]| {
            if let Some(dst) = buf.get_mut(n..n + bytes.len()) {
                dst.copy_from_slice(bytes);
            }
            n += bytes.len();
        };
        put(&self.x_raw.to_le_bytes());
        put(&self.y_raw.to_le_bytes());
        put(&self.th_raw.to_le_bytes());
        put(&self.left_vel_raw.to_le_bytes());
        put(&self.right_vel_raw.to_le_bytes());
        put(&[self.battery_dv]);
        put(&self.stall_bumpers.to_le_bytes());
        put(&self.control_raw.to_le_bytes());
        put(&self.flags.to_le_bytes());
        put(&[self.compass, self.sonar.len() as u8]);
        for r in self.sonar.as_slice() {
            put(&[r.number]);
            put(&r.range_raw.to_le_bytes());
        }
        put(&self.gripper_selector);
        put(&[self.analog, self.digin, self.digout]);
        let t = &self.trailing;
        if let Some(b) = t.battery_decivolts {
            put(&b.to_le_bytes());
            if let Some(c) = t.charge_state {
                put(&[c]);
                if let Some(rv) = t.rot_vel_raw {
                    put(&rv.to_le_bytes());
                    if let Some(ff) = t.fault_flags {
                        put(&ff.to_le_bytes());
                    }
                }
            }
        }
        // Whatever followed the last field decoded, so that decode → encode is byte-exact.
        put(t.extra());
        if n > MAX_DATA {
            return Err(PacketError::TooLong { len: n });
        }
        EncodedPacket::encode(self.kind, buf.get(..n).unwrap_or(&[]))
    }

    /// Whether the motors are enabled (FLAGS bit 0).
    pub fn motors_enabled(&self) -> bool {
        self.flags & 1 != 0
    }

    /// The sonar-array enable bits (FLAGS bits 1–4, as a 4-bit mask).
    pub fn sonar_arrays_enabled(&self) -> u8 {
        ((self.flags >> 1) & 0x0F) as u8
    }

    /// Left-wheel stall flag.
    pub fn left_stall(&self) -> bool {
        self.stall_bumpers & 0x0001 != 0
    }

    /// Right-wheel stall flag.
    pub fn right_stall(&self) -> bool {
        self.stall_bumpers & 0x0100 != 0
    }
}

/// A robot→client packet, classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(clippy::large_enum_variant)] // Kept inline: no allocation per SIP.
pub enum RobotPacket {
    /// A standard SIP.
    Sip(Sip),
    /// A packet the client does not handle, skipped without error.
    Skipped(SkipKind),
}

/// Which kind of packet was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkipKind {
    /// CONFIG (0x20).
    Config,
    /// ENCODER (0x90).
    Encoder,
    /// IO (0xF0).
    Io,
    /// GRIPPER (0xE0).
    Gripper,
    /// Any other type.
    Unknown(u8),
}

impl RobotPacket {
    /// Classifies a robot packet. Only a SIP-typed packet too short for its fields is an error.
    pub fn decode(p: &Packet) -> Result<RobotPacket, SipError> {
        if is_sip_type(p.kind()) {
            return Sip::decode(p).map(RobotPacket::Sip);
        }
        Ok(RobotPacket::Skipped(match p.kind() {
            TYPE_CONFIG => SkipKind::Config,
            TYPE_ENCODER => SkipKind::Encoder,
            TYPE_IO => SkipKind::Io,
            TYPE_GRIPPER => SkipKind::Gripper,
            k => SkipKind::Unknown(k),
        }))
    }
}
