//! A hand-written decoder of client-to-robot P2OS bytes, independent of agvd's own decoder: the truth
//! the safety tests check what reached the robot against. Packet layout (P2OS manual): `FA FB`, a byte
//! count (payload + 2), the command number, an optional argument (type `3B` non-negative, `1B`
//! negative, as a little-endian magnitude), and a big-endian checksum of the payload (16-bit sums of
//! byte pairs, an odd last byte XORed in).
#![allow(dead_code)]

/// P2OS command numbers (P2OS manual, "Client commands").
pub const OPEN: u8 = 1;
/// CLOSE.
pub const CLOSE: u8 = 2;
/// ENABLE (argument 1 or 0).
pub const ENABLE: u8 = 4;
/// VEL, mm/s.
pub const VEL: u8 = 11;
/// RVEL, deg/s.
pub const RVEL: u8 = 21;
/// STOP.
pub const STOP: u8 = 29;

/// One decoded client command: its number and its signed integer argument, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cmd {
    pub num: u8,
    pub arg: Option<i32>,
}

fn checksum(payload: &[u8]) -> u16 {
    let mut c: u32 = 0;
    let mut i = 0;
    while i + 1 < payload.len() {
        c = (c + ((u32::from(payload[i]) << 8) | u32::from(payload[i + 1]))) & 0xffff;
        i += 2;
    }
    if i < payload.len() {
        c ^= u32::from(payload[i]);
    }
    c as u16
}

/// Every well-formed packet in `bytes`, in order (bytes that are not one are skipped).
pub fn decode(bytes: &[u8]) -> Vec<Cmd> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 3 <= bytes.len() {
        if bytes[i] != 0xFA || bytes[i + 1] != 0xFB {
            i += 1;
            continue;
        }
        let count = usize::from(bytes[i + 2]);
        let end = i + 3 + count;
        if count < 3 || end > bytes.len() {
            i += 1;
            continue;
        }
        let payload = &bytes[i + 3..end - 2];
        let sum = u16::from_be_bytes([bytes[end - 2], bytes[end - 1]]);
        if sum != checksum(payload) {
            i += 1;
            continue;
        }
        let arg = match payload {
            [_, 0x3B, lo, hi, ..] => Some(i32::from(u16::from_le_bytes([*lo, *hi]))),
            [_, 0x1B, lo, hi, ..] => Some(-i32::from(u16::from_le_bytes([*lo, *hi]))),
            _ => None,
        };
        out.push(Cmd {
            num: payload[0],
            arg,
        });
        i = end;
    }
    out
}

/// Where in `cmds` the robot was last told to stop and to disable its motors after `from`: the index
/// of a STOP, or of the later of a VEL 0 and an RVEL 0 with no motion command between them and the
/// end, and the index of an ENABLE 0 after it. `None` when either is missing, or when a non-zero VEL
/// or RVEL follows the stop.
pub fn final_stop(cmds: &[Cmd], from: usize) -> Option<(usize, usize)> {
    let tail = cmds.get(from..)?;
    let moving = |c: &Cmd| (c.num == VEL || c.num == RVEL) && c.arg != Some(0);
    // The last motion command after `from`; nothing after it may move the robot again.
    let last_move = tail.iter().rposition(moving);
    let stop = tail
        .iter()
        .enumerate()
        .skip(last_move.map_or(0, |m| m + 1))
        .find_map(|(k, c)| (c.num == STOP).then_some(k))
        .or_else(|| {
            let after = last_move.map_or(0, |m| m + 1);
            let vel0 = tail[after..]
                .iter()
                .position(|c| c.num == VEL && c.arg == Some(0))?;
            let rvel0 = tail[after..]
                .iter()
                .position(|c| c.num == RVEL && c.arg == Some(0))?;
            Some(after + vel0.max(rvel0))
        })?;
    let disable = tail[stop..]
        .iter()
        .position(|c| c.num == ENABLE && c.arg == Some(0))?;
    Some((from + stop, from + stop + disable))
}

/// Whether `cmds` hold a motion command with a non-zero VEL (the robot was driving).
pub fn drove(cmds: &[Cmd]) -> bool {
    cmds.iter()
        .any(|c| c.num == VEL && c.arg.is_some_and(|v| v > 0))
}
