//! The `agvd decode` tool: a raw (or hex-dumped) P2OS byte capture as one readable line per packet.
//!
//! The direction of a capture is unknown, so each packet is shown as what it can be: a client command
//! (when it parses as one) and/or a robot packet (SIP, SYNC reply, CONFIG, ...). Drops and garbage get
//! their own lines, and a summary of the decoder's counters ends the output.

use std::fmt::Write as _;
use std::io::Write;

use crate::clock::Time;

use super::command::ClientCommand;
use super::config_packet::ConfigPacket;
use super::packet::{DecodeEvent, DecodeStats, DropKind, Packet, StreamDecoder};
use super::robot::RobotParams;
use super::sip::{RobotPacket, SkipKind, sonar_range_mm};

/// Errors of the decode tool.
#[derive(Debug, thiserror::Error)]
pub enum DumpError {
    /// The hex text has a character that is not a hex digit or a separator.
    #[error("hex input line {line}, column {column}: unexpected character {found:?}")]
    BadHex {
        /// 1-based line.
        line: usize,
        /// 1-based column (in characters).
        column: usize,
        /// The character.
        found: char,
    },
    /// The hex text ends in the middle of a byte.
    #[error("hex input ends with an odd number of hex digits")]
    OddDigits,
    /// Writing the output failed.
    #[error("writing the decoded output: {0}")]
    Write(#[from] std::io::Error),
}

/// Parses a hex dump: pairs of hex digits; whitespace, `,`, `:` and `-` separate; `0x` prefixes are
/// allowed; `#` starts a comment to the end of the line.
pub fn parse_hex(text: &str) -> Result<Vec<u8>, DumpError> {
    let mut out = Vec::with_capacity(text.len() / 3);
    let mut high: Option<u8> = None;
    for (li, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("");
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            if c == '0' && high.is_none() && matches!(chars.get(i + 1), Some('x' | 'X')) {
                i += 2;
                continue;
            }
            if let Some(d) = c.to_digit(16) {
                let d = d as u8;
                match high.take() {
                    Some(h) => out.push(h << 4 | d),
                    None => high = Some(d),
                }
            } else if c.is_whitespace() || matches!(c, ',' | ':' | '-') {
                if high.is_some() {
                    return Err(DumpError::OddDigits);
                }
            } else {
                return Err(DumpError::BadHex {
                    line: li + 1,
                    column: i + 1,
                    found: c,
                });
            }
            i += 1;
        }
        if high.is_some() {
            return Err(DumpError::OddDigits);
        }
    }
    Ok(out)
}

fn hex_bytes(s: &mut String, b: &[u8]) {
    for (i, x) in b.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{x:02X}");
    }
}

/// One line describing a valid packet (without offset and bytes).
pub fn describe_packet(p: &Packet, robot: &RobotParams) -> String {
    let mut views: Vec<String> = Vec::new();
    let data = p.data();
    // As a client command.
    if let Ok(c) = ClientCommand::from_packet(p) {
        let name = match p.kind() {
            0 => "SYNC0/PULSE".to_string(),
            1 => "SYNC1/OPEN".to_string(),
            2 => "SYNC2/CLOSE".to_string(),
            _ => c.name().to_string(),
        };
        let arg = match c {
            ClientCommand::Polling(s) | ClientCommand::Say(s) => format!(" {:02X?}", s.as_bytes()),
            ClientCommand::Vel2 { left, right } => format!(" left={left} right={right}"),
            _ => int_arg(&c).map(|v| format!(" {v}")).unwrap_or_default(),
        };
        views.push(format!("client {name}{arg}"));
    }
    // As a robot packet.
    match p.kind() {
        0 | 1 if data.is_empty() => views.push(format!("robot SYNC{} echo", p.kind())),
        2 if !data.is_empty() => {
            let id = super::link::RobotId::parse(data);
            views.push(format!(
                "robot SYNC2 reply name={:?} class={:?} subclass={:?}",
                id.name, id.class, id.subclass
            ));
        }
        _ => match RobotPacket::decode(p) {
            Ok(RobotPacket::Sip(s)) => {
                let mut v = format!(
                    "robot SIP 0x{:02X} x={} y={} th={} L={} R={} battery={:.1}V flags=0x{:04X} stall_bumpers=0x{:04X} sonar[{}]",
                    s.kind,
                    s.x_raw,
                    s.y_raw,
                    s.th_raw,
                    s.left_vel_raw,
                    s.right_vel_raw,
                    f64::from(s.battery_dv) / 10.0,
                    s.flags,
                    s.stall_bumpers,
                    s.sonar.len()
                );
                for r in s.sonar.as_slice() {
                    let _ = write!(v, " {}={:.0}mm", r.number, sonar_range_mm(r, robot));
                }
                let t = &s.trailing;
                if t.wire_len() > 0 {
                    let _ = write!(v, " trailing:");
                    if let Some(b) = t.battery_decivolts {
                        let _ = write!(v, " battery10={b}");
                    }
                    if let Some(c) = t.charge_state {
                        let _ = write!(v, " charge={c}");
                    }
                    if let Some(r) = t.rot_vel_raw {
                        let _ = write!(v, " rotvel={:.1}deg/s", f64::from(r) / 10.0);
                    }
                    if let Some(f) = t.fault_flags {
                        let _ = write!(v, " faults=0x{f:04X}");
                    }
                    if !t.extra().is_empty() {
                        let _ = write!(v, " +{} bytes", t.extra().len());
                    }
                }
                views.push(v);
            }
            // A VEL2 command shares type 0x20; a packet that reads as one is not decoded as CONFIG.
            Ok(RobotPacket::Skipped(SkipKind::Config)) if views.is_empty() => {
                match ConfigPacket::decode(p) {
                    Ok(c) => views.push(describe_config(&c, data.len())),
                    Err(e) => views.push(format!("robot malformed CONFIG: {e}")),
                }
            }
            Ok(RobotPacket::Skipped(k)) => {
                let name = match k {
                    SkipKind::Config => "CONFIG".to_string(),
                    SkipKind::Encoder => "ENCODER".to_string(),
                    SkipKind::Io => "IO".to_string(),
                    SkipKind::Gripper => "GRIPPER".to_string(),
                    SkipKind::Unknown(t) => format!("type 0x{t:02X}"),
                };
                // An unknown type that already reads as a command is most likely that command.
                if !matches!(k, SkipKind::Unknown(_)) || views.is_empty() {
                    views.push(format!("robot {name} ({} data bytes)", data.len()));
                }
            }
            Err(e) => views.push(format!("robot malformed SIP: {e}")),
        },
    }
    if views.is_empty() {
        views.push(format!("unknown 0x{:02X}", p.kind()));
    }
    views.join(" | ")
}

/// The CONFIG summary: identity, firmware, cycle times, limits, current values and autobaud.
fn describe_config(c: &ConfigPacket, len: usize) -> String {
    format!(
        "robot CONFIG type={:?} subtype={:?} serial={:?} name={:?} firmware={:?} sip={}ms watchdog={}ms \
         TransVelTop={} RotVelTop={} TransVelMax={} RotVelMax={} TransAccel={} TransDecel={} \
         RotAccel={} RotDecel={} autobaud={} ({len} data bytes)",
        c.robot_type,
        c.subtype,
        c.serial_number,
        c.name,
        c.firmware_version,
        c.sip_cycle_time,
        c.watchdog,
        c.trans_vel_top,
        c.rot_vel_top,
        c.trans_vel_max,
        c.rot_vel_max,
        c.trans_accel,
        c.trans_decel,
        c.rot_accel,
        c.rot_decel,
        c.reset_baud,
    )
}

fn int_arg(c: &ClientCommand) -> Option<i16> {
    use ClientCommand::*;
    match *c {
        Enable(v) | SetA(v) | SetV(v) | Move(v) | Rotate(v) | SetRv(v) | Vel(v) | Head(v)
        | DHead(v) | Config(v) | Encoder(v) | RVel(v) | DcHead(v) | SetRa(v) | Sonar(v)
        | DigOut(v) | IoRequest(v) | BumpStall(v) | HostBaud(v) => Some(v),
        _ => None,
    }
}

/// Decodes a capture (raw bytes, or hex text when `hex`) to `out`: one line per packet with its
/// offset, bytes and checksum status, one per drop and garbage run, and a summary. Returns the
/// decoder's counters.
pub fn decode_dump(
    input: &[u8],
    hex: bool,
    robot: &RobotParams,
    out: &mut dyn Write,
) -> Result<DecodeStats, DumpError> {
    let parsed;
    let bytes: &[u8] = if hex {
        parsed = parse_hex(&String::from_utf8_lossy(input))?;
        &parsed
    } else {
        input
    };
    let mut d = StreamDecoder::default();
    let mut line = String::new();
    // Adjacent garbage runs are merged into one line.
    let mut garbage: Option<(u64, u64)> = None;
    let mut emit = |ev: Option<DecodeEvent>, out: &mut dyn Write| -> Result<(), DumpError> {
        if let Some(DecodeEvent::Garbage { offset, len }) = ev {
            match garbage {
                Some((o, l)) if o + l == offset => garbage = Some((o, l + len)),
                Some((o, l)) => {
                    writeln!(out, "@{o:06} garbage {l} bytes")?;
                    garbage = Some((offset, len));
                }
                None => garbage = Some((offset, len)),
            }
            return Ok(());
        }
        if let Some((o, l)) = garbage.take() {
            writeln!(out, "@{o:06} garbage {l} bytes")?;
        }
        let Some(ev) = ev else {
            return Ok(());
        };
        line.clear();
        match ev {
            DecodeEvent::Packet { offset, packet } => {
                let f = packet.frame();
                let _ = write!(line, "@{offset:06} ok      ");
                hex_bytes(&mut line, f.as_bytes());
                let _ = write!(line, "\n        {}", describe_packet(&packet, robot));
            }
            DecodeEvent::Dropped {
                offset,
                kind_byte,
                kind,
            } => {
                let _ = write!(line, "@{offset:06} DROPPED ");
                match kind {
                    DropKind::BadChecksum { computed, received } => {
                        let _ = write!(
                            line,
                            "bad checksum: computed 0x{computed:04X}, received 0x{received:04X}"
                        );
                    }
                    DropKind::Truncated => line.push_str("truncated"),
                    DropKind::BadCount { count } => {
                        let _ = write!(line, "count {count} out of 3..=200");
                    }
                }
                if let Some(k) = kind_byte {
                    let _ = write!(line, " (type/command 0x{k:02X})");
                }
            }
            DecodeEvent::Garbage { .. } => {}
        }
        writeln!(out, "{line}")?;
        Ok(())
    };
    // Feed in slices so that the output streams for large captures.
    for chunk in bytes.chunks(4096) {
        for ev in d.events(Time::ZERO, chunk) {
            emit(Some(ev), out)?;
        }
    }
    for ev in d.finish() {
        emit(Some(ev), out)?;
    }
    emit(None, out)?;
    let s = d.stats();
    writeln!(
        out,
        "summary: {} bytes, {} packets ok, {} dropped (bad checksum {}, truncated {}, bad count {}), {} garbage bytes",
        bytes.len(),
        s.packets,
        s.dropped(),
        s.bad_checksum,
        s.truncated,
        s.bad_count,
        s.garbage_bytes
    )?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_forms() {
        assert_eq!(
            parse_hex("FA FB 03 00 00 00").unwrap(),
            [0xFA, 0xFB, 3, 0, 0, 0]
        );
        assert_eq!(
            parse_hex("0xfa,0xfb\n03:00-00 # comment zz\n00").unwrap(),
            [0xFA, 0xFB, 3, 0, 0, 0]
        );
        assert_eq!(parse_hex("fafb0300").unwrap(), [0xFA, 0xFB, 3, 0]);
        assert!(matches!(
            parse_hex("FA\nFB zz"),
            Err(DumpError::BadHex {
                line: 2,
                column: 4,
                found: 'z'
            })
        ));
        assert!(matches!(parse_hex("FA F"), Err(DumpError::OddDigits)));
        assert!(matches!(parse_hex("F A"), Err(DumpError::OddDigits)));
    }

    #[test]
    fn lines_for_vectors_drops_and_garbage() {
        let text =
            "FA FB 06 0B 3B C8 00 D3 3B  00 11  FA FB 06 15 1B 1E 00 33 1C  FA FB 03 1D 00 1D";
        let mut out = Vec::new();
        let s = decode_dump(text.as_bytes(), true, &RobotParams::default(), &mut out).unwrap();
        let out = String::from_utf8(out).unwrap();
        assert_eq!(s.packets, 2);
        assert_eq!(s.bad_checksum, 1);
        assert_eq!(s.garbage_bytes, 2 + 7);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines[0], "@000000 ok      FA FB 06 0B 3B C8 00 D3 3B");
        assert_eq!(lines[1], "        client VEL 200");
        assert_eq!(lines[2], "@000009 garbage 2 bytes");
        assert_eq!(
            lines[3],
            "@000011 DROPPED bad checksum: computed 0x331B, received 0x331C (type/command 0x15)"
        );
        assert!(out.contains("client STOP"), "{out}");
        assert!(
            out.ends_with(
                "summary: 26 bytes, 2 packets ok, 1 dropped (bad checksum 1, truncated 0, bad count 0), 9 garbage bytes\n"
            ),
            "{out}"
        );
    }

    #[test]
    fn config_packet_summary_and_vel2() {
        let c = ConfigPacket::p2dx(
            "agvd-sim", "P2DX", "E1", 2000, 100, 300, 300, 100, 100, 750, 120,
        );
        let text: String = c
            .encode(crate::p2os::config_packet::FIELD_COUNT)
            .unwrap()
            .as_bytes()
            .iter()
            .map(|b| format!("{b:02X} "))
            .collect();
        let mut out = Vec::new();
        decode_dump(text.as_bytes(), true, &RobotParams::default(), &mut out).unwrap();
        let out = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(
            lines[1],
            "        robot CONFIG type=\"Pioneer\" subtype=\"P2DX\" serial=\"E1\" name=\"agvd-sim\" \
             firmware=\"agvd-emulator\" sip=100ms watchdog=2000ms TransVelTop=2200 RotVelTop=500 \
             TransVelMax=750 RotVelMax=120 TransAccel=300 TransDecel=300 RotAccel=100 RotDecel=100 \
             autobaud=0 (146 data bytes)"
        );
        // VEL2 shares the number 0x20: a packet that reads as VEL2 is not summarised as CONFIG.
        let mut out = Vec::new();
        decode_dump(
            b"FA FB 06 20 3B 05 FE 26 39",
            true,
            &RobotParams::default(),
            &mut out,
        )
        .unwrap();
        let out = String::from_utf8(out).unwrap();
        assert!(
            out.contains("client VEL2 left=-2 right=5 | robot CONFIG (3 data bytes)"),
            "{out}"
        );
    }

    #[test]
    fn sync_echo_reads_both_ways() {
        let mut out = Vec::new();
        decode_dump(
            b"FA FB 03 00 00 00",
            true,
            &RobotParams::default(),
            &mut out,
        )
        .unwrap();
        let out = String::from_utf8(out).unwrap();
        assert!(
            out.contains("client SYNC0/PULSE | robot SYNC0 echo"),
            "{out}"
        );
    }
}
