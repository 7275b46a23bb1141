//! Fuzz target: the SIP decoder and the odometry over arbitrary packets. It must never panic; what it
//! accepts re-encodes to a packet that decodes to the same SIP, and odometry stays finite.
//!
//! The target's body, shared by the cargo-fuzz target (`fuzz_targets/sip_decoder.rs`) and the normal
//! suite's replay of the committed corpus (`tests/fuzz_corpus.rs`).

use agvd::p2os::packet::{MAX_DATA, Packet};
use agvd::p2os::robot::RobotParams;
use agvd::p2os::sip::{Odometry, RobotPacket, Sip};

/// Runs the target's checks on one input; panics on a finding.
pub fn run(data: &[u8]) {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    let mut odo = Odometry::new();
    let params = RobotParams::default();
    // The input is a sequence of packets' data, each prefixed by its length.
    let mut at = rest;
    while let Some((&len, tail)) = at.split_first() {
        let n = usize::from(len).min(tail.len()).min(MAX_DATA);
        let (body, next) = tail.split_at(n);
        at = next;
        let Ok(p) = Packet::new(kind, body) else {
            continue;
        };
        let _ = RobotPacket::decode(&p);
        if let Ok(sip) = Sip::decode(&p) {
            let frame = sip.encode().expect("a decoded SIP re-encodes");
            let bytes = frame.as_bytes();
            let again = Packet::new(bytes[3], &bytes[4..bytes.len() - 2]).expect("a valid packet");
            assert_eq!(Sip::decode(&again).expect("it decodes"), sip);
            let state = odo.update(&sip, &params);
            assert!(state.x_mm.is_finite() && state.y_mm.is_finite() && state.th_rad.is_finite());
        }
    }
}
