//! What a connection attempt learns about the far end: the robot's identity from the SYNC2 reply, and,
//! when no robot completes the handshake, what was heard instead, so that the failure can say why.
//!
//! The link ([`super::link`]) feeds [`Heard`] with every byte and packet it reads before the first
//! connection; [`ConnectFailure`] turns it into the one-line diagnosis that `agvd` prints before it
//! exits 1: nothing at all (robot off, cable out, wrong port), bytes that are not P2OS (wrong baud rate,
//! another device), SYNC replies out of sequence (a peer that echoes what it is sent, as AMRISim does,
//! answering something else), SIPs that did not stop on CLOSE, or a sub-model agvd does not know.

use std::fmt;
use std::time::Duration;

use super::packet::DecodeStats;

/// What the SYNC2 reply says about the robot.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RobotId {
    /// Robot name (e.g. `AMRISim`, or the robot's configured name).
    pub name: String,
    /// Class, `Pioneer`.
    pub class: String,
    /// Subclass, `P2DX`, `P2DE`, `p2de`, ...: the sub-model.
    pub subclass: String,
}

impl RobotId {
    /// Parses the SYNC2 reply data: three NUL-terminated strings (missing ones are empty; a string that
    /// runs to the end of the data without a NUL ends there, as ARIA reads it).
    pub fn parse(data: &[u8]) -> RobotId {
        let mut parts = data.split(|&b| b == 0).map(|s| {
            let s = String::from_utf8_lossy(s);
            s.chars().filter(|c| !c.is_control()).collect::<String>()
        });
        RobotId {
            name: parts.next().unwrap_or_default(),
            class: parts.next().unwrap_or_default(),
            subclass: parts.next().unwrap_or_default(),
        }
    }
}

impl fmt::Display for RobotId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:?} (class {:?}, subclass {:?})",
            self.name, self.class, self.subclass
        )
    }
}

/// Everything heard from the far end while no connection was made.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Heard {
    /// Bytes read.
    pub bytes: u64,
    /// Valid P2OS packets among them.
    pub packets: u64,
    /// The decoder's counters over those bytes (garbage, bad checksums, ...).
    pub decode: DecodeStats,
    /// SYNC replies for the step that was waited for.
    pub sync_replies: u64,
    /// SYNC replies (types 0, 1, 2) for another step: late duplicates, or a peer answering out of
    /// sequence.
    pub out_of_sequence: u64,
    /// The last out-of-sequence reply: (type received, step waited for).
    pub last_out_of_sequence: Option<(u8, u8)>,
    /// SIPs (the robot was open).
    pub sips: u64,
    /// Other packets (neither a SYNC reply nor a SIP).
    pub other_packets: u64,
    /// The type of the last such packet.
    pub last_other: Option<u8>,
    /// SYNC packets sent.
    pub syncs_sent: u64,
    /// CLOSEs sent (to a robot left open, or to a silent one).
    pub closes_sent: u64,
    /// Failed attempts to reopen the port or connection between attempts.
    pub reopen_failures: u64,
    /// The last reopen error.
    pub last_reopen_error: Option<String>,
}

impl Heard {
    /// The diagnosis: what was heard, most telling first.
    pub fn diagnosis(&self) -> String {
        let sent = format!(
            "{} SYNC packet{} and {} CLOSE sent",
            self.syncs_sent,
            plural(self.syncs_sent),
            self.closes_sent
        );
        if self.bytes == 0 {
            if let Some(e) = &self.last_reopen_error {
                return format!(
                    "heard nothing at all ({sent}), and {} reopen{} failed (the last: {e})",
                    self.reopen_failures,
                    plural(self.reopen_failures)
                );
            }
            return format!(
                "heard nothing at all ({sent}): is the robot on, the cable in, the port or address right?"
            );
        }
        if self.packets == 0 {
            return format!(
                "heard {} byte{} that are not P2OS ({} outside any FA FB frame, {} in frames with a bad \
                 checksum or count; {sent}): a wrong baud rate, or not a P2OS robot",
                self.bytes,
                plural(self.bytes),
                self.decode.garbage_bytes,
                self.decode.bad_checksum + self.decode.bad_count + self.decode.truncated
            );
        }
        if self.sips > 0 {
            return format!(
                "heard {} SIP{}: the robot is open from an earlier client and did not close on CLOSE ({sent})",
                self.sips,
                plural(self.sips)
            );
        }
        if let Some((got, want)) = self.last_out_of_sequence {
            return format!(
                "heard {} SYNC repl{} out of sequence (the last: type {got} while waiting for SYNC{want}; \
                 {} in sequence; {sent})",
                self.out_of_sequence,
                if self.out_of_sequence == 1 {
                    "y"
                } else {
                    "ies"
                },
                self.sync_replies
            );
        }
        if let Some(kind) = self.last_other {
            return format!(
                "heard {} P2OS packet{} but no SYNC reply (the last of type 0x{kind:02X}; {sent})",
                self.packets,
                plural(self.packets)
            );
        }
        format!(
            "heard {} SYNC repl{} but the handshake never completed ({sent})",
            self.sync_replies,
            if self.sync_replies == 1 { "y" } else { "ies" }
        )
    }
}

fn plural(n: u64) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// Why the link gave up connecting.
#[derive(Debug, Clone, PartialEq)]
pub enum ConnectFailure {
    /// No robot completed the handshake within the connect timeout.
    Timeout {
        /// The port or address.
        endpoint: String,
        /// The timeout.
        after: Duration,
        /// What was heard.
        heard: Heard,
    },
    /// The robot names a sub-model agvd has no parameters for (and `robot.model` is `auto`).
    UnknownModel {
        /// The port or address.
        endpoint: String,
        /// Who answered.
        id: RobotId,
        /// The models agvd knows.
        known: String,
    },
}

impl fmt::Display for ConnectFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConnectFailure::Timeout {
                endpoint,
                after,
                heard,
            } => write!(
                f,
                "no robot completed the P2OS handshake on {endpoint} within {:.1} s (link.connect_timeout_s): {}",
                after.as_secs_f64(),
                heard.diagnosis()
            ),
            ConnectFailure::UnknownModel {
                endpoint,
                id,
                known,
            } => write!(
                f,
                "the robot on {endpoint}, {id}, is a sub-model agvd has no parameters for; set robot.model \
                 to the nearest of {known} and give its conversion factors under [robot]"
            ),
        }
    }
}

impl std::error::Error for ConnectFailure {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_id_from_sync2() {
        let id = RobotId::parse(b"AMRISim\0Pioneer\0p2de\0");
        assert_eq!(
            (id.name.as_str(), id.class.as_str(), id.subclass.as_str()),
            ("AMRISim", "Pioneer", "p2de")
        );
        assert_eq!(RobotId::parse(b"x").class, "");
        // A last string without its NUL ends with the data.
        assert_eq!(RobotId::parse(b"a\0b\0P2DX").subclass, "P2DX");
    }

    #[test]
    fn the_diagnosis_names_what_was_heard() {
        let mut h = Heard {
            syncs_sent: 7,
            ..Heard::default()
        };
        assert!(
            h.diagnosis()
                .starts_with("heard nothing at all (7 SYNC packets")
        );
        h.bytes = 40;
        h.decode.garbage_bytes = 40;
        assert!(
            h.diagnosis()
                .starts_with("heard 40 bytes that are not P2OS (40 outside"),
            "{}",
            h.diagnosis()
        );
        h.packets = 3;
        h.out_of_sequence = 3;
        h.last_out_of_sequence = Some((1, 0));
        assert!(
            h.diagnosis().starts_with(
                "heard 3 SYNC replies out of sequence (the last: type 1 while waiting for SYNC0"
            ),
            "{}",
            h.diagnosis()
        );
        h.sips = 2;
        assert!(h.diagnosis().starts_with("heard 2 SIPs: the robot is open"));
    }
}
