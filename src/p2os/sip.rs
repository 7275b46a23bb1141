//! Server information packets: decoding and encoding the standard SIP (all fields, sonar readings,
//! optional trailing fields), classifying other robot packets as skipped, and odometry unwrapping with
//! unit conversion through [`RobotParams`].

use super::packet::{DataReader, EncodedPacket, MAX_DATA, Packet, PacketError};
use super::robot::RobotParams;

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

/// Units per turn of the heading.
pub const HEADING_UNITS: i32 = 4096;
/// Mask of the 15 valid position bits.
pub const POS_MASK: u16 = 0x7FFF;
/// Jumps larger than this (in position units) are wraps.
pub const POS_JUMP: i32 = 0x1000;

/// The robot's state from one SIP, in SI-style units (mm, rad, s) in the odometry frame: +x forward
/// at the start, +y left, θ counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    /// Unwrapped odometry x, mm.
    pub x_mm: f64,
    /// Unwrapped odometry y, mm.
    pub y_mm: f64,
    /// Heading, rad, counter-clockwise: the heading units wrapped to (−2048, 2048] × AngleConvFactor.
    pub th_rad: f64,
    /// Continuous (unwrapped) heading, rad, counter-clockwise.
    pub th_unwrapped_rad: f64,
    /// Left wheel, mm/s.
    pub left_mm_s: f64,
    /// Right wheel, mm/s.
    pub right_mm_s: f64,
    /// Translational velocity (mean of the wheels), mm/s.
    pub v_mm_s: f64,
    /// Angular velocity from the wheels, rad/s, counter-clockwise.
    pub omega_ccw_rad_s: f64,
    /// The same in the paper's convention (rad/s, positive clockwise).
    pub omega_paper_rad_s: f64,
    /// Rotational velocity from the trailing field, deg/s counter-clockwise, when present.
    pub rot_vel_deg_s: Option<f64>,
    /// Battery, volts (from the 16-bit trailing field when present).
    pub battery_v: f64,
    /// Motors enabled.
    pub motors_enabled: bool,
    /// Sonar-array enable bits (FLAGS bits 1–4).
    pub sonar_arrays: u8,
    /// Left-wheel stall.
    pub left_stall: bool,
    /// Right-wheel stall.
    pub right_stall: bool,
}

/// Unwraps the 15-bit positions and 4096-unit heading of successive SIPs (ARIA's jump correction) and
/// converts to physical units.
#[derive(Debug, Clone, Default)]
pub struct Odometry {
    last: Option<(u16, u16, i32)>,
    x_units: i64,
    y_units: i64,
    th_units: i64,
}

/// Sign-extends a 15-bit position to a signed value (the first SIP's origin).
fn sign15(v: u16) -> i64 {
    let v = i64::from(v & POS_MASK);
    if v >= 0x4000 { v - 0x8000 } else { v }
}

/// The change from `last` to `now` of a 15-bit counter, corrected for a wrap.
fn pos_delta(last: u16, now: u16) -> i64 {
    let mut d = i32::from(now & POS_MASK) - i32::from(last & POS_MASK);
    if d > POS_JUMP {
        d -= 0x8000;
    } else if d < -POS_JUMP {
        d += 0x8000;
    }
    i64::from(d)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

impl Odometry {
    /// A tracker with no SIP seen yet.
    pub fn new() -> Odometry {
        Odometry::default()
    }

    /// Forgets the history (after a reconnect): the next SIP starts afresh.
    pub fn reset(&mut self) {
        *self = Odometry::default();
    }

    /// Folds in one SIP and returns the converted state.
    pub fn update(&mut self, sip: &Sip, p: &RobotParams) -> RobotState {
        let th = i32::from(sip.th_raw).rem_euclid(HEADING_UNITS);
        match self.last {
            None => {
                self.x_units = sign15(sip.x_raw);
                self.y_units = sign15(sip.y_raw);
                self.th_units = i64::from(th);
            }
            Some((lx, ly, lth)) => {
                self.x_units += pos_delta(lx, sip.x_raw);
                self.y_units += pos_delta(ly, sip.y_raw);
                let mut d = th - lth;
                if d > HEADING_UNITS / 2 {
                    d -= HEADING_UNITS;
                } else if d < -HEADING_UNITS / 2 {
                    d += HEADING_UNITS;
                }
                self.th_units += i64::from(d);
            }
        }
        self.last = Some((sip.x_raw, sip.y_raw, th));
        let left = f64::from(sip.left_vel_raw) * p.vel_conv_factor;
        let right = f64::from(sip.right_vel_raw) * p.vel_conv_factor;
        let omega = (right - left) / 2.0 * p.diff_conv_factor;
        RobotState {
            x_mm: self.x_units as f64 * p.dist_conv_factor,
            y_mm: self.y_units as f64 * p.dist_conv_factor,
            th_rad: f64::from(if th > HEADING_UNITS / 2 {
                th - HEADING_UNITS
            } else {
                th
            }) * p.angle_conv_factor,
            th_unwrapped_rad: self.th_units as f64 * p.angle_conv_factor,
            left_mm_s: left,
            right_mm_s: right,
            v_mm_s: (left + right) / 2.0,
            omega_ccw_rad_s: omega,
            omega_paper_rad_s: super::robot::paper_omega_from_ccw_rad_s(omega),
            rot_vel_deg_s: sip.trailing.rot_vel_raw.map(|r| f64::from(r) / 10.0),
            battery_v: match sip.trailing.battery_decivolts {
                Some(dv) => f64::from(dv) / 10.0,
                None => f64::from(sip.battery_dv) / 10.0,
            },
            motors_enabled: sip.motors_enabled(),
            sonar_arrays: sip.sonar_arrays_enabled(),
            left_stall: sip.left_stall(),
            right_stall: sip.right_stall(),
        }
    }
}

/// A sonar range in millimetres from a raw reading.
pub fn sonar_range_mm(r: &SonarReading, p: &RobotParams) -> f64 {
    f64::from(r.range_raw) * p.range_conv_factor
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sip_at(x: u16, y: u16, th: i16) -> Sip {
        Sip {
            x_raw: x,
            y_raw: y,
            th_raw: th,
            ..Sip::default()
        }
    }

    #[test]
    fn position_wraps_forward_and_backward() {
        let p = RobotParams {
            dist_conv_factor: 1.0,
            ..RobotParams::default()
        };
        let mut o = Odometry::new();
        assert_eq!(o.update(&sip_at(0x7FF0, 10, 0), &p).x_mm, -16.0); // sign-extended origin
        // 0x7FF0 → 0x0010 is +0x20 across the wrap.
        assert_eq!(o.update(&sip_at(0x0010, 10, 0), &p).x_mm, 16.0);
        // The high bit is ignored (AMRISim sends signed 16-bit values).
        assert_eq!(o.update(&sip_at(0x8010 | 0x0005, 10, 0), &p).x_mm, 21.0);
        // Backward across zero: 0x0015 → 0x7FFB is −0x1A.
        assert_eq!(o.update(&sip_at(0x7FFB, 10, 0), &p).x_mm, -5.0);
        assert_eq!(o.update(&sip_at(0x7FFB, 10, 0), &p).y_mm, 10.0);
    }

    #[test]
    fn heading_modulo_4096_and_unwrapped() {
        let p = RobotParams::default();
        let mut o = Odometry::new();
        let s = o.update(&sip_at(0, 0, 4090), &p);
        assert!((s.th_rad - (-6.0 * 0.001534)).abs() < 1e-12);
        let s = o.update(&sip_at(0, 0, 4), &p); // +10 units across the wrap
        assert!((s.th_rad - 4.0 * 0.001534).abs() < 1e-12);
        assert!((s.th_unwrapped_rad - 4100.0 * 0.001534).abs() < 1e-9);
        let s = o.update(&sip_at(0, 0, -2044), &p); // same as 2052
        assert!((s.th_unwrapped_rad - (4096.0 + 2052.0) * 0.001534).abs() < 1e-9);
    }

    #[test]
    fn wheel_speeds_to_v_and_omega() {
        let p = RobotParams::default();
        let s = Sip {
            left_vel_raw: 100,
            right_vel_raw: 120,
            ..Sip::default()
        };
        let st = Odometry::new().update(&s, &p);
        assert_eq!(st.v_mm_s, 110.0);
        // (120 − 100)/2 × 0.0056 = 0.056 rad/s counter-clockwise; the paper's ω is −0.056.
        assert!((st.omega_ccw_rad_s - 0.056).abs() < 1e-12);
        assert!((st.omega_paper_rad_s + 0.056).abs() < 1e-12);
    }
}
