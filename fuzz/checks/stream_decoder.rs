//! Fuzz target: the P2OS streaming decoder over arbitrary bytes, in arbitrary chunks and at arbitrary
//! times (the inter-byte timeout on), checked against its own invariants:
//! - no panic, and every decoded packet re-encodes to bytes that decode to the same packet;
//! - the decoder never holds more than one maximal packet;
//! - every input byte is accounted for exactly once: in a packet, as garbage, or in a dropped
//!   candidate's header (2 bytes each), once the input is finished;
//! - chunking does not matter without the timeout: the same bytes fed whole give the same packets and
//!   counters;
//! - each decoded packet that is a SIP, and each that is a command, parses without panicking.
//!
//! The target's body, shared by the cargo-fuzz target (`fuzz_targets/stream_decoder.rs`) and the normal
//! suite's replay of the committed corpus (`tests/fuzz_corpus.rs`).

use agvd::clock::Time;
use agvd::p2os::ClientCommand;
use agvd::p2os::packet::{DecodeEvent, MAX_FRAME, StreamDecoder};
use agvd::p2os::sip::RobotPacket;
use std::time::Duration;

/// Runs the target's checks on one input; panics on a finding.
pub fn run(data: &[u8]) {
    // The first two bytes choose the chunking and the clock step; the rest is the stream.
    let (ctl, bytes) = match data {
        [a, b, rest @ ..] => ((*a, *b), rest),
        _ => return,
    };
    let chunk = usize::from(ctl.0 % 64) + 1;
    let step_ms = u64::from(ctl.1 % 8) * 10;

    let mut timed = StreamDecoder::new(Duration::from_millis(35));
    let mut t = Time::ZERO;
    let mut pkt_bytes = 0u64;
    let mut events = Vec::new();
    for c in bytes.chunks(chunk) {
        t += Duration::from_millis(step_ms);
        events.extend(timed.events(t, c));
        assert!(timed.buffered() <= MAX_FRAME);
    }
    events.extend(timed.finish());
    assert_eq!(timed.buffered(), 0);
    for ev in &events {
        if let DecodeEvent::Packet { packet, .. } = ev {
            let frame = packet.frame();
            pkt_bytes += frame.as_bytes().len() as u64;
            let mut d = StreamDecoder::default();
            let again: Vec<_> = d.decode(Time::ZERO, frame.as_bytes()).collect();
            assert_eq!(again.as_slice(), std::slice::from_ref(packet));
            let _ = RobotPacket::decode(packet);
            let _ = ClientCommand::from_packet(packet);
        }
    }
    let s = timed.stats();
    assert_eq!(
        pkt_bytes + s.garbage_bytes + 2 * s.dropped(),
        bytes.len() as u64,
        "{s:?}"
    );

    // Without the timeout the chunking is irrelevant.
    let mut chunked = StreamDecoder::default();
    let mut a = Vec::new();
    for c in bytes.chunks(chunk) {
        a.extend(chunked.decode(Time::ZERO, c));
    }
    a.extend(chunked.finish().filter_map(|e| match e {
        DecodeEvent::Packet { packet, .. } => Some(packet),
        _ => None,
    }));
    let mut whole = StreamDecoder::default();
    let mut b: Vec<_> = whole.decode(Time::ZERO, bytes).collect();
    b.extend(whole.finish().filter_map(|e| match e {
        DecodeEvent::Packet { packet, .. } => Some(packet),
        _ => None,
    }));
    assert_eq!(a, b);
    assert_eq!(chunked.stats(), whole.stats());
}
