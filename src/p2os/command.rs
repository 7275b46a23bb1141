//! P2OS client commands: every command of the facts sheet with its argument kind, encoding to a
//! [`EncodedPacket`] and parsing a client packet back into a [`ClientCommand`] (for the emulator and the decode tool).
//!
//! Argument encoding: a non-negative int is `3B` then 2 bytes little-endian; a negative int is `1B`
//! then the absolute value; a string is `2B`, a length byte and the characters (plus a NUL, as ARIA
//! sends). SYNC0/1/2 share their numbers and bytes with PULSE/OPEN/CLOSE; [`ClientCommand::from_packet`]
//! returns the PULSE/OPEN/CLOSE names and the receiver decides by its state.
//!
//! Parsing accepts the forms real clients send, as a P2OS robot does: ARIA sends OPEN and CLOSE with an
//! integer argument (`comInt(OPEN, 1)`), the ROS p2os driver sends SETO with a lone argument-type byte,
//! and a CONFIG request may come with or without its argument. A command that takes no argument ignores
//! whatever follows it; CONFIG without an argument reads as `CONFIG 0`, which a robot answers the same.

use super::packet::{EncodedPacket, MAX_DATA, Packet};

/// Argument type byte of a non-negative integer.
pub const ARG_INT: u8 = 0x3B;
/// Argument type byte of a negative integer (absolute value follows).
pub const ARG_NEG_INT: u8 = 0x1B;
/// Argument type byte of a string.
pub const ARG_STRING: u8 = 0x2B;
/// Longest string argument: the packet limit less the type, length byte and trailing NUL.
pub const MAX_STRING: usize = MAX_DATA - 3;

/// ClientCommand numbers of the facts sheet.
pub mod num {
    /// PULSE / SYNC0.
    pub const PULSE: u8 = 0;
    /// OPEN / SYNC1.
    pub const OPEN: u8 = 1;
    /// CLOSE / SYNC2.
    pub const CLOSE: u8 = 2;
    /// POLLING.
    pub const POLLING: u8 = 3;
    /// ENABLE.
    pub const ENABLE: u8 = 4;
    /// SETA.
    pub const SETA: u8 = 5;
    /// SETV.
    pub const SETV: u8 = 6;
    /// SETO.
    pub const SETO: u8 = 7;
    /// MOVE.
    pub const MOVE: u8 = 8;
    /// ROTATE.
    pub const ROTATE: u8 = 9;
    /// SETRV.
    pub const SETRV: u8 = 10;
    /// VEL.
    pub const VEL: u8 = 11;
    /// HEAD.
    pub const HEAD: u8 = 12;
    /// DHEAD.
    pub const DHEAD: u8 = 13;
    /// SAY.
    pub const SAY: u8 = 15;
    /// CONFIG.
    pub const CONFIG: u8 = 18;
    /// ENCODER.
    pub const ENCODER: u8 = 19;
    /// RVEL.
    pub const RVEL: u8 = 21;
    /// DCHEAD.
    pub const DCHEAD: u8 = 22;
    /// SETRA.
    pub const SETRA: u8 = 23;
    /// SONAR.
    pub const SONAR: u8 = 28;
    /// STOP.
    pub const STOP: u8 = 29;
    /// DIGOUT.
    pub const DIGOUT: u8 = 30;
    /// VEL2.
    pub const VEL2: u8 = 32;
    /// IOREQUEST.
    pub const IOREQUEST: u8 = 40;
    /// BUMP_STALL.
    pub const BUMP_STALL: u8 = 44;
    /// HOSTBAUD.
    pub const HOSTBAUD: u8 = 50;
    /// E_STOP.
    pub const E_STOP: u8 = 55;
    /// BATTERYINFO (ARIA sends it on every connect; a P2DX has no battery packet and ignores it).
    pub const BATTERYINFO: u8 = 62;
}

/// A string argument in a fixed buffer (no allocation).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CmdString {
    len: u8,
    bytes: [u8; MAX_STRING],
}

impl CmdString {
    /// A string argument from `bytes`, or `None` when longer than [`MAX_STRING`].
    pub fn new(bytes: &[u8]) -> Option<CmdString> {
        let mut s = CmdString {
            len: 0,
            bytes: [0; MAX_STRING],
        };
        s.bytes.get_mut(..bytes.len())?.copy_from_slice(bytes);
        s.len = bytes.len() as u8;
        Some(s)
    }

    /// The characters (without the trailing NUL).
    pub fn as_bytes(&self) -> &[u8] {
        self.bytes.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

impl std::fmt::Debug for CmdString {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", String::from_utf8_lossy(self.as_bytes()))
    }
}

/// The kind of argument a command carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArgKind {
    /// No argument.
    None,
    /// A signed 16-bit integer.
    Int,
    /// A string.
    Str,
}

/// A P2OS client command with its argument, in P2OS units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientCommand {
    /// SYNC0 (0): first handshake packet; same bytes as PULSE.
    Sync0,
    /// SYNC1 (1): second handshake packet; same bytes as OPEN.
    Sync1,
    /// SYNC2 (2): third handshake packet; same bytes as CLOSE.
    Sync2,
    /// PULSE (0): resets the watchdog.
    Pulse,
    /// OPEN (1): starts the servers and the SIP stream.
    Open,
    /// CLOSE (2): closes the servers and the connection.
    Close,
    /// POLLING (3): sonar polling sequence, sonar numbers 1–32.
    Polling(CmdString),
    /// ENABLE (4): motors on (1) or off (0).
    Enable(i16),
    /// SETA (5): translational acceleration (+) or deceleration (−), mm/s².
    SetA(i16),
    /// SETV (6): maximum translational velocity, mm/s.
    SetV(i16),
    /// SETO (7): resets odometry to (0, 0, 0).
    SetO,
    /// MOVE (8): relative distance, ±mm.
    Move(i16),
    /// ROTATE (9): rotate at deg/s (ARIA only).
    Rotate(i16),
    /// SETRV (10): maximum rotational velocity, deg/s.
    SetRv(i16),
    /// VEL (11): translational velocity, ±mm/s, + forward.
    Vel(i16),
    /// HEAD (12): absolute heading, deg, + counter-clockwise.
    Head(i16),
    /// DHEAD (13): relative heading, ±deg.
    DHead(i16),
    /// SAY (15): sound string.
    Say(CmdString),
    /// CONFIG (18): 1 requests a CONFIG packet.
    Config(i16),
    /// ENCODER (19): 1 once, ≥ 2 continuous, 0 stop.
    Encoder(i16),
    /// RVEL (21): rotational velocity, ±deg/s, + counter-clockwise.
    RVel(i16),
    /// DCHEAD (22): heading setpoint change, ±deg.
    DcHead(i16),
    /// SETRA (23): rotational acceleration (+) or deceleration (−), deg/s².
    SetRa(i16),
    /// SONAR (28): sonar arrays on (1) or off (0).
    Sonar(i16),
    /// STOP (29): stop (with deceleration).
    Stop,
    /// DIGOUT (30): digital outputs.
    DigOut(i16),
    /// VEL2 (32): independent wheel velocities, each signed 8-bit × Vel2Divisor mm/s; sent as `3B` and
    /// the raw 16-bit value (low byte right, high byte left).
    Vel2 {
        /// Left wheel (high byte).
        left: i8,
        /// Right wheel (low byte).
        right: i8,
    },
    /// IOREQUEST (40).
    IoRequest(i16),
    /// BUMP_STALL (44).
    BumpStall(i16),
    /// HOSTBAUD (50): 0=9600, 1=19200, 2=38400, 3=57600, 4=115200.
    HostBaud(i16),
    /// E_STOP (55): emergency stop, ignoring deceleration.
    EStop,
    /// BATTERYINFO (62): battery packets, 0 stop, 1 once, 2 continuous (ARIA; newer firmware only).
    BatteryInfo(i16),
}

/// Why a packet is not a valid client command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// No command has this number.
    #[error("unknown command number {0}")]
    Unknown(u8),
    /// The command needs an argument and none came.
    #[error("command {cmd} is missing its argument")]
    MissingArgument {
        /// ClientCommand number.
        cmd: u8,
    },
    /// The argument type byte does not suit the command.
    #[error("command {cmd}: unexpected argument type 0x{found:02X}")]
    BadArgumentType {
        /// ClientCommand number.
        cmd: u8,
        /// The type byte received.
        found: u8,
    },
    /// The integer is outside the signed 16-bit range.
    #[error("command {cmd}: integer argument out of range")]
    IntOutOfRange {
        /// ClientCommand number.
        cmd: u8,
    },
    /// A string argument's length byte exceeds the data.
    #[error("command {cmd}: string length {len} exceeds the packet")]
    BadStringLength {
        /// ClientCommand number.
        cmd: u8,
        /// Length byte received.
        len: u8,
    },
    /// Bytes remain after the argument.
    #[error("command {cmd}: {extra} unexpected trailing bytes")]
    TrailingBytes {
        /// ClientCommand number.
        cmd: u8,
        /// How many.
        extra: usize,
    },
}

enum Arg {
    None,
    Int(i16),
    Raw(u16),
    Str(CmdString),
}

impl ClientCommand {
    /// The command number on the wire.
    pub fn number(&self) -> u8 {
        use ClientCommand::*;
        match self {
            Sync0 | Pulse => num::PULSE,
            Sync1 | Open => num::OPEN,
            Sync2 | Close => num::CLOSE,
            Polling(_) => num::POLLING,
            Enable(_) => num::ENABLE,
            SetA(_) => num::SETA,
            SetV(_) => num::SETV,
            SetO => num::SETO,
            Move(_) => num::MOVE,
            Rotate(_) => num::ROTATE,
            SetRv(_) => num::SETRV,
            Vel(_) => num::VEL,
            Head(_) => num::HEAD,
            DHead(_) => num::DHEAD,
            Say(_) => num::SAY,
            Config(_) => num::CONFIG,
            Encoder(_) => num::ENCODER,
            RVel(_) => num::RVEL,
            DcHead(_) => num::DCHEAD,
            SetRa(_) => num::SETRA,
            Sonar(_) => num::SONAR,
            Stop => num::STOP,
            DigOut(_) => num::DIGOUT,
            Vel2 { .. } => num::VEL2,
            IoRequest(_) => num::IOREQUEST,
            BumpStall(_) => num::BUMP_STALL,
            HostBaud(_) => num::HOSTBAUD,
            EStop => num::E_STOP,
            BatteryInfo(_) => num::BATTERYINFO,
        }
    }

    /// The argument kind a command number takes, or `None` for an unknown number.
    pub fn arg_kind(number: u8) -> Option<ArgKind> {
        use num::*;
        Some(match number {
            PULSE | OPEN | CLOSE | SETO | STOP | E_STOP => ArgKind::None,
            POLLING | SAY => ArgKind::Str,
            ENABLE | SETA | SETV | MOVE | ROTATE | SETRV | VEL | HEAD | DHEAD | CONFIG
            | ENCODER | RVEL | DCHEAD | SETRA | SONAR | DIGOUT | VEL2 | IOREQUEST | BUMP_STALL
            | HOSTBAUD | BATTERYINFO => ArgKind::Int,
            _ => return None,
        })
    }

    /// The command's name as in the P2OS manual.
    pub fn name(&self) -> &'static str {
        use ClientCommand::*;
        match self {
            Sync0 => "SYNC0",
            Sync1 => "SYNC1",
            Sync2 => "SYNC2",
            Pulse => "PULSE",
            Open => "OPEN",
            Close => "CLOSE",
            Polling(_) => "POLLING",
            Enable(_) => "ENABLE",
            SetA(_) => "SETA",
            SetV(_) => "SETV",
            SetO => "SETO",
            Move(_) => "MOVE",
            Rotate(_) => "ROTATE",
            SetRv(_) => "SETRV",
            Vel(_) => "VEL",
            Head(_) => "HEAD",
            DHead(_) => "DHEAD",
            Say(_) => "SAY",
            Config(_) => "CONFIG",
            Encoder(_) => "ENCODER",
            RVel(_) => "RVEL",
            DcHead(_) => "DCHEAD",
            SetRa(_) => "SETRA",
            Sonar(_) => "SONAR",
            Stop => "STOP",
            DigOut(_) => "DIGOUT",
            Vel2 { .. } => "VEL2",
            IoRequest(_) => "IOREQUEST",
            BumpStall(_) => "BUMP_STALL",
            HostBaud(_) => "HOSTBAUD",
            EStop => "E_STOP",
            BatteryInfo(_) => "BATTERYINFO",
        }
    }

    fn arg(&self) -> Arg {
        use ClientCommand::*;
        match *self {
            Sync0 | Sync1 | Sync2 | Pulse | Open | Close | SetO | Stop | EStop => Arg::None,
            Polling(s) | Say(s) => Arg::Str(s),
            Enable(v) | SetA(v) | SetV(v) | Move(v) | Rotate(v) | SetRv(v) | Vel(v) | Head(v)
            | DHead(v) | Config(v) | Encoder(v) | RVel(v) | DcHead(v) | SetRa(v) | Sonar(v)
            | DigOut(v) | IoRequest(v) | BumpStall(v) | HostBaud(v) | BatteryInfo(v) => Arg::Int(v),
            // The two wheel bytes travel as one raw 16-bit value: low byte right, high byte left.
            Vel2 { left, right } => Arg::Raw(u16::from_le_bytes([right as u8, left as u8])),
        }
    }

    /// The packet for this command.
    pub fn packet(&self) -> Packet {
        let mut data = [0u8; MAX_DATA];
        let len = self.write_arg(&mut data);
        Packet::new(self.number(), data.get(..len).unwrap_or(&[]))
            .unwrap_or_else(|_| packet_fallback(self.number()))
    }

    /// The bytes on the wire for this command.
    pub fn encode(&self) -> EncodedPacket {
        self.packet().frame()
    }

    fn write_arg(&self, out: &mut [u8; MAX_DATA]) -> usize {
        match self.arg() {
            Arg::None => 0,
            Arg::Int(_) | Arg::Raw(_) => {
                let (tag, mag) = match self.arg() {
                    Arg::Int(v) if v < 0 => (ARG_NEG_INT, v.unsigned_abs()),
                    Arg::Int(v) => (ARG_INT, v as u16),
                    Arg::Raw(raw) => (ARG_INT, raw),
                    _ => (ARG_INT, 0),
                };
                let [lo, hi] = mag.to_le_bytes();
                out[0] = tag;
                out[1] = lo;
                out[2] = hi;
                3
            }
            Arg::Str(s) => {
                let b = s.as_bytes();
                out[0] = ARG_STRING;
                out[1] = b.len() as u8;
                if let Some(dst) = out.get_mut(2..2 + b.len()) {
                    dst.copy_from_slice(b);
                }
                // ARIA's trailing NUL.
                if let Some(nul) = out.get_mut(2 + b.len()) {
                    *nul = 0;
                }
                3 + b.len()
            }
        }
    }

    /// Parses a client packet into a command. Numbers 0, 1, 2 give PULSE, OPEN, CLOSE.
    pub fn from_packet(p: &Packet) -> Result<ClientCommand, CommandError> {
        use ClientCommand::*;
        let cmd = p.kind();
        let kind = ClientCommand::arg_kind(cmd).ok_or(CommandError::Unknown(cmd))?;
        let data = p.data();
        match kind {
            // Whatever follows a command without argument is ignored (ARIA's OPEN 1 and CLOSE 1, the
            // ROS driver's SETO with a lone type byte).
            ArgKind::None => Ok(match cmd {
                num::PULSE => Pulse,
                num::OPEN => Open,
                num::CLOSE => Close,
                num::SETO => SetO,
                num::STOP => Stop,
                _ => EStop,
            }),
            ArgKind::Int if cmd == num::CONFIG && data.is_empty() => Ok(Config(0)),
            ArgKind::Int => {
                let (v, raw) = parse_int(cmd, data)?;
                Ok(match cmd {
                    num::ENABLE => Enable(v),
                    num::SETA => SetA(v),
                    num::SETV => SetV(v),
                    num::MOVE => Move(v),
                    num::ROTATE => Rotate(v),
                    num::SETRV => SetRv(v),
                    num::VEL => Vel(v),
                    num::HEAD => Head(v),
                    num::DHEAD => DHead(v),
                    num::CONFIG => Config(v),
                    num::ENCODER => Encoder(v),
                    num::RVEL => RVel(v),
                    num::DCHEAD => DcHead(v),
                    num::SETRA => SetRa(v),
                    num::SONAR => Sonar(v),
                    num::DIGOUT => DigOut(v),
                    num::VEL2 => {
                        let [lo, hi] = raw.to_le_bytes();
                        Vel2 {
                            left: hi as i8,
                            right: lo as i8,
                        }
                    }
                    num::IOREQUEST => IoRequest(v),
                    num::BUMP_STALL => BumpStall(v),
                    num::BATTERYINFO => BatteryInfo(v),
                    _ => HostBaud(v),
                })
            }
            ArgKind::Str => {
                let s = parse_string(cmd, data)?;
                Ok(if cmd == num::POLLING {
                    Polling(s)
                } else {
                    Say(s)
                })
            }
        }
    }
}

fn packet_fallback(number: u8) -> Packet {
    // Unreachable in practice: every argument fits. Keeps `packet()` total without panicking.
    Packet::new(number, &[]).unwrap_or_else(|_| packet_fallback(0))
}

/// Parses an int argument: the signed value and its raw 16-bit two's-complement form.
fn parse_int(cmd: u8, data: &[u8]) -> Result<(i16, u16), CommandError> {
    let tag = *data.first().ok_or(CommandError::MissingArgument { cmd })?;
    let (Some(&lo), Some(&hi)) = (data.get(1), data.get(2)) else {
        return Err(CommandError::MissingArgument { cmd });
    };
    if data.len() > 3 {
        return Err(CommandError::TrailingBytes {
            cmd,
            extra: data.len() - 3,
        });
    }
    let mag = u16::from_le_bytes([lo, hi]);
    let value: i32 = match tag {
        ARG_INT => i32::from(mag),
        ARG_NEG_INT => -i32::from(mag),
        other => return Err(CommandError::BadArgumentType { cmd, found: other }),
    };
    if cmd == num::VEL2 {
        // VEL2 carries two raw bytes; accept the whole 16-bit range in either sign form.
        let raw = if tag == ARG_INT {
            mag
        } else {
            (value as i16) as u16
        };
        return Ok((raw as i16, raw));
    }
    let v = i16::try_from(value).map_err(|_| CommandError::IntOutOfRange { cmd })?;
    Ok((v, v as u16))
}

fn parse_string(cmd: u8, data: &[u8]) -> Result<CmdString, CommandError> {
    let tag = *data.first().ok_or(CommandError::MissingArgument { cmd })?;
    if tag != ARG_STRING {
        return Err(CommandError::BadArgumentType { cmd, found: tag });
    }
    let len = *data.get(1).ok_or(CommandError::MissingArgument { cmd })?;
    let body = data
        .get(2..2 + usize::from(len))
        .ok_or(CommandError::BadStringLength { cmd, len })?;
    let rest = data.get(2 + usize::from(len)..).unwrap_or(&[]);
    // An optional trailing NUL (ARIA); anything else is an error.
    if !(rest.is_empty() || rest == [0]) {
        return Err(CommandError::TrailingBytes {
            cmd,
            extra: rest.len(),
        });
    }
    CmdString::new(body).ok_or(CommandError::BadStringLength { cmd, len })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn int_sign_forms_and_limits() {
        assert_eq!(
            ClientCommand::Vel(-32768).encode().as_bytes()[4..7],
            [0x1B, 0x00, 0x80]
        );
        let p = Packet::new(num::VEL, &[0x3B, 0x00, 0x80]).unwrap();
        assert_eq!(
            ClientCommand::from_packet(&p),
            Err(CommandError::IntOutOfRange { cmd: num::VEL })
        );
        let p = Packet::new(num::VEL, &[0x2B, 0x01, 0x00]).unwrap();
        assert_eq!(
            ClientCommand::from_packet(&p),
            Err(CommandError::BadArgumentType {
                cmd: num::VEL,
                found: 0x2B
            })
        );
        let p = Packet::new(num::VEL, &[0x3B, 0x01]).unwrap();
        assert!(matches!(
            ClientCommand::from_packet(&p),
            Err(CommandError::MissingArgument { .. })
        ));
        assert_eq!(
            ClientCommand::from_packet(&Packet::new(99, &[]).unwrap()),
            Err(CommandError::Unknown(99))
        );
    }

    #[test]
    fn vel2_bytes() {
        // left −2 (0xFE) in the high byte, right +5 in the low byte.
        let f = ClientCommand::Vel2 { left: -2, right: 5 }.encode();
        assert_eq!(&f.as_bytes()[3..7], &[0x20, 0x3B, 0x05, 0xFE]);
        let p = Packet::new(num::VEL2, &[0x3B, 0x05, 0xFE]).unwrap();
        assert_eq!(
            ClientCommand::from_packet(&p),
            Ok(ClientCommand::Vel2 { left: -2, right: 5 })
        );
    }

    #[test]
    fn string_with_and_without_nul() {
        let s = CmdString::new(&[1, 2, 1, 2]).unwrap();
        let f = ClientCommand::Polling(s).encode();
        // Hand-computed checksum: 0x032B + 0x0401 + 0x0201 + 0x0200 = 0x0B2D.
        assert_eq!(
            f.as_bytes(),
            &[0xFA, 0xFB, 0x0A, 0x03, 0x2B, 4, 1, 2, 1, 2, 0, 0x0B, 0x2D]
        );
        let p = Packet::new(num::POLLING, &[0x2B, 2, 7, 8]).unwrap();
        let c = ClientCommand::from_packet(&p).unwrap();
        assert_eq!(c, ClientCommand::Polling(CmdString::new(&[7, 8]).unwrap()));
        let p = Packet::new(num::SAY, &[0x2B, 5, 7, 8]).unwrap();
        assert!(ClientCommand::from_packet(&p).is_err());
    }
}
