//! The facts sheet's byte vectors, its example SIP, the AMRISim capture, and SIP encode/decode round
//! trips over random field values.

use agvd::clock::Time;
use agvd::p2os::command::{ClientCommand, CmdString};
use agvd::p2os::packet::{EncodedPacket, Packet, StreamDecoder};
use agvd::p2os::robot::RobotParams;
use agvd::p2os::sip::{Odometry, RobotPacket, Sip, SipTrailing, SonarReading, sonar_range_mm};
use proptest::prelude::*;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|t| u8::from_str_radix(t, 16).unwrap())
        .collect()
}

#[test]
fn facts_sheet_command_vectors() {
    let cases: [(ClientCommand, &str); 12] = [
        (ClientCommand::Sync0, "FA FB 03 00 00 00"),
        (ClientCommand::Sync1, "FA FB 03 01 00 01"),
        (ClientCommand::Sync2, "FA FB 03 02 00 02"),
        (ClientCommand::Open, "FA FB 03 01 00 01"),
        (ClientCommand::Enable(1), "FA FB 06 04 3B 01 00 05 3B"),
        (ClientCommand::Sonar(1), "FA FB 06 1C 3B 01 00 1D 3B"),
        (ClientCommand::Vel(200), "FA FB 06 0B 3B C8 00 D3 3B"),
        (ClientCommand::Vel(-200), "FA FB 06 0B 1B C8 00 D3 1B"),
        (ClientCommand::RVel(-30), "FA FB 06 15 1B 1E 00 33 1B"),
        (ClientCommand::Stop, "FA FB 03 1D 00 1D"),
        (ClientCommand::EStop, "FA FB 03 37 00 37"),
        (ClientCommand::Pulse, "FA FB 03 00 00 00"),
    ];
    for (cmd, bytes) in cases {
        let want = hex(bytes);
        assert_eq!(cmd.encode().as_bytes(), &want[..], "{cmd:?}");
        // And back: the decoder accepts it and the parser recovers the command (SYNCn → its alias).
        let mut d = StreamDecoder::default();
        let pkts: Vec<Packet> = d.decode(Time::ZERO, &want).collect();
        assert_eq!(pkts.len(), 1);
        let parsed = ClientCommand::from_packet(&pkts[0]).unwrap();
        let expect = match cmd {
            ClientCommand::Sync0 => ClientCommand::Pulse,
            ClientCommand::Sync1 => ClientCommand::Open,
            ClientCommand::Sync2 => ClientCommand::Close,
            c => c,
        };
        assert_eq!(parsed, expect);
    }
}

#[test]
fn every_command_round_trips() {
    let s = CmdString::new(b"\x01\x02\x09").unwrap();
    let all = [
        ClientCommand::Pulse,
        ClientCommand::Open,
        ClientCommand::Close,
        ClientCommand::Polling(s),
        ClientCommand::Enable(0),
        ClientCommand::SetA(-300),
        ClientCommand::SetV(400),
        ClientCommand::SetO,
        ClientCommand::Move(-1000),
        ClientCommand::Rotate(20),
        ClientCommand::SetRv(90),
        ClientCommand::Vel(32767),
        ClientCommand::Head(359),
        ClientCommand::DHead(-45),
        ClientCommand::Say(s),
        ClientCommand::Config(1),
        ClientCommand::Encoder(2),
        ClientCommand::RVel(-500),
        ClientCommand::DcHead(10),
        ClientCommand::SetRa(-100),
        ClientCommand::Sonar(0),
        ClientCommand::Stop,
        ClientCommand::DigOut(0x0101),
        ClientCommand::Vel2 { left: -7, right: 9 },
        ClientCommand::IoRequest(1),
        ClientCommand::BumpStall(3),
        ClientCommand::HostBaud(2),
        ClientCommand::EStop,
    ];
    for c in all {
        let f = c.encode();
        let b = f.as_bytes();
        assert_eq!(usize::from(b[2]), b.len() - 3, "count byte of {c:?}");
        let p = StreamDecoder::default()
            .decode(Time::ZERO, b)
            .next()
            .unwrap();
        assert_eq!(ClientCommand::from_packet(&p).unwrap(), c);
    }
}

#[test]
fn facts_sheet_example_sip() {
    let bytes = hex(
        "FA FB 1E 32 E8 03 F4 01 00 04 64 00 78 00 7D 00 00 00 04 01 00 00 01 03 E8 03 00 00 00 FF 00 44 22",
    );
    let mut d = StreamDecoder::default();
    let pkts: Vec<Packet> = d.decode(Time::ZERO, &bytes).collect();
    assert_eq!(pkts.len(), 1, "checksum 44 22 must verify");
    let sip = Sip::decode(&pkts[0]).unwrap();
    assert_eq!((sip.x_raw, sip.y_raw, sip.th_raw), (1000, 500, 1024));
    assert_eq!((sip.left_vel_raw, sip.right_vel_raw), (100, 120));
    assert_eq!(sip.battery_dv, 125);
    assert_eq!(sip.flags, 1);
    assert_eq!(sip.digin, 0xFF);
    assert_eq!(
        sip.sonar.as_slice(),
        &[SonarReading {
            number: 3,
            range_raw: 1000
        }]
    );
    let p = RobotParams::default();
    assert!((sonar_range_mm(&sip.sonar.as_slice()[0], &p) - 268.0).abs() < 1e-9);
    let st = Odometry::new().update(&sip, &p);
    assert!((st.th_rad - 1024.0 * 0.001534).abs() < 1e-12); // 90°
    assert!((st.th_rad.to_degrees() - 90.0).abs() < 0.01);
    assert!((st.battery_v - 12.5).abs() < 1e-12);
    assert!(st.motors_enabled);
    // Re-encoding gives the same bytes.
    assert_eq!(sip.encode().unwrap().as_bytes(), &bytes[..]);
    // One flipped bit anywhere after the header breaks the checksum.
    for i in 3..bytes.len() {
        let mut b = bytes.clone();
        b[i] ^= 0x10;
        let mut d = StreamDecoder::default();
        let n = d.decode(Time::ZERO, &b).count()
            + d.finish()
                .filter(|e| matches!(e, agvd::p2os::packet::DecodeEvent::Packet { .. }))
                .count();
        assert_eq!(n, 0, "flip at byte {i} accepted");
    }
}

#[test]
fn amrisim_capture_decodes() {
    let bytes = std::fs::read("fixtures/p2os/amrisim-idle-sips.bin").unwrap();
    assert_eq!(bytes.len(), 4361);
    let mut d = StreamDecoder::default();
    let mut pkts: Vec<Packet> = d.decode(Time::ZERO, &bytes).collect();
    pkts.extend(d.finish().filter_map(|e| match e {
        agvd::p2os::packet::DecodeEvent::Packet { packet, .. } => Some(packet),
        _ => None,
    }));
    let st = d.stats();
    assert_eq!(st.packets, 49);
    assert_eq!(st.dropped(), 0);
    assert_eq!(st.garbage_bytes, 0);
    let sips: Vec<Sip> = pkts
        .iter()
        .map(|p| match RobotPacket::decode(p).unwrap() {
            RobotPacket::Sip(s) => s,
            other => panic!("not a SIP: {other:?}"),
        })
        .collect();
    assert_eq!(sips.len(), 49);
    assert!(sips.iter().all(|s| s.kind == 0x32 && s.sonar.len() == 16));
    let s = &sips[0];
    assert_eq!((s.x_raw, s.y_raw, s.th_raw), (0, 0, 0));
    assert_eq!((s.left_vel_raw, s.right_vel_raw), (0, 0));
    assert_eq!(s.battery_dv, 0x82);
    assert_eq!(s.flags, 0x001F);
    let r = s.sonar.as_slice();
    assert_eq!(
        r[0],
        SonarReading {
            number: 0,
            range_raw: 3224
        }
    );
    assert_eq!(
        r[7],
        SonarReading {
            number: 7,
            range_raw: 3149
        }
    );
    let p = RobotParams::p2de();
    assert_eq!(sonar_range_mm(&r[0], &p).round(), 864.0);
    assert_eq!(sonar_range_mm(&r[7], &p).round(), 844.0);
    // The optional trailing fields are present and read: battery ×10 = 130, then 4 more fields.
    assert_eq!(s.trailing.battery_decivolts, Some(130));
    assert_eq!(s.trailing.charge_state, Some(0));
    assert_eq!(s.trailing.rot_vel_raw, Some(0));
    assert_eq!(s.trailing.fault_flags, Some(0));
    assert_eq!(s.trailing.extra().len(), 4);
    let st = Odometry::new().update(s, &p);
    assert!((st.battery_v - 13.0).abs() < 1e-12);
    assert_eq!(st.sonar_arrays, 0x0F);
    // Every SIP re-encodes byte for byte (trailing fields included).
    let mut off = 0;
    for s in &sips {
        let f = s.encode().unwrap();
        assert_eq!(f.as_bytes(), &bytes[off..off + 89]);
        off += 89;
    }
}

#[test]
fn sync2_reply_from_readme() {
    let data = b"AMRISim\0Pioneer\0p2de\0";
    let f = EncodedPacket::encode(2, data).unwrap();
    let b = f.as_bytes();
    assert_eq!(&b[..4], &[0xFA, 0xFB, 0x18, 0x02]);
    assert_eq!(&b[b.len() - 2..], &[0xD7, 0xBD]);
}

fn arb_sip() -> impl Strategy<Value = Sip> {
    (
        (
            any::<u16>(),
            any::<u16>(),
            any::<i16>(),
            any::<i16>(),
            any::<i16>(),
        ),
        (
            any::<u8>(),
            any::<u16>(),
            any::<i16>(),
            any::<u16>(),
            any::<u8>(),
        ),
        prop::collection::vec((0u8..32, any::<u16>()), 0..=32),
        (
            any::<[u8; 2]>(),
            any::<u8>(),
            any::<u8>(),
            any::<u8>(),
            any::<bool>(),
        ),
        (
            0usize..=4,
            any::<u16>(),
            any::<u8>(),
            any::<i16>(),
            any::<u16>(),
        ),
        prop::collection::vec(any::<u8>(), 0..6),
    )
        .prop_map(|(a, b, sonar, c, t, extra)| {
            let mut s = Sip {
                kind: if c.4 { 0x33 } else { 0x32 },
                x_raw: a.0,
                y_raw: a.1,
                th_raw: a.2,
                left_vel_raw: a.3,
                right_vel_raw: a.4,
                battery_dv: b.0,
                stall_bumpers: b.1,
                control_raw: b.2,
                flags: b.3,
                compass: b.4,
                gripper_selector: c.0,
                analog: c.1,
                digin: c.2,
                digout: c.3,
                ..Sip::default()
            };
            for (number, range_raw) in sonar {
                s.sonar.push(SonarReading { number, range_raw });
            }
            let mut tr = SipTrailing::default();
            if t.0 >= 1 {
                tr.battery_decivolts = Some(t.1);
            }
            if t.0 >= 2 {
                tr.charge_state = Some(t.2);
            }
            if t.0 >= 3 {
                tr.rot_vel_raw = Some(t.3);
            }
            if t.0 >= 4 {
                tr.fault_flags = Some(t.4);
                tr.set_extra(&extra);
            }
            s.trailing = tr;
            s
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5149), ..ProptestConfig::default() })]
    #[test]
    fn sip_round_trip(s in arb_sip()) {
        let f = s.encode().unwrap();
        let b = f.as_bytes();
        // The count is 27 + 3 per reading + the trailing bytes.
        prop_assert_eq!(usize::from(b[2]), 27 + 3 * s.sonar.len() + s.trailing.wire_len());
        let mut d = StreamDecoder::default();
        let pkts: Vec<Packet> = d.decode(Time::ZERO, b).collect();
        prop_assert_eq!(pkts.len(), 1);
        let back = Sip::decode(&pkts[0]).unwrap();
        prop_assert_eq!(back, s);
    }
}
