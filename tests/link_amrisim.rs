//! The link against a third-party robot: the AMRISim byte capture (`fixtures/p2os/amrisim-idle-sips.bin`,
//! described in `/work/shared/data/amrisim/README.md`) replayed behind AMRISim's handshake replies, over
//! the mock transport. It must connect unchanged (SIP type always 0x32, 16 readings per SIP, trailing
//! fields), decode every SIP, and its sonar estimate must match the capture's corridor.

use std::time::Duration;

use agvd::clock::Time;
use agvd::p2os::Command;
use agvd::p2os::link::{Link, LinkEvent, LinkParams};
use agvd::p2os::packet::StreamDecoder;
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::{Transport, mock_pair};
use agvd::sonar::{SonarParams, estimate};

#[test]
fn amrisim_capture_through_the_link() {
    let capture = std::fs::read("fixtures/p2os/amrisim-idle-sips.bin").unwrap();
    let (link_end, mut sim, _ctl) = mock_pair();
    let params = LinkParams {
        read_timeout_ms: 0,
        ..LinkParams::default()
    };
    let mut link = Link::connect(
        Box::new(link_end),
        &RobotConfig::default(),
        &params,
        Time::ZERO,
    );
    let mut dec = StreamDecoder::default();
    let mut events = Vec::new();
    let mut received = Vec::new();
    let mut opened_at = None;
    let mut fed = 0usize;
    let mut t = Time::ZERO;
    for _ in 0..1000 {
        t += Duration::from_millis(10);
        let mut buf = [0u8; 512];
        let n = sim.read(&mut buf, Duration::ZERO).unwrap_or(0);
        for p in dec.decode(t, &buf[..n]) {
            let c = Command::from_packet(&p).unwrap();
            received.push(c);
            match (opened_at, p.kind()) {
                // AMRISim's replies, as the README gives them.
                (None, 0) => {
                    let _ = sim.write_all(&[0xFA, 0xFB, 3, 0, 0, 0]);
                }
                (None, 1) if !received[..received.len() - 1].contains(&Command::Close) => {
                    let _ = sim.write_all(&[0xFA, 0xFB, 3, 1, 0, 1]);
                }
                (None, 2) => {
                    let mut r = vec![0xFA, 0xFB, 0x18, 0x02];
                    r.extend_from_slice(b"AMRISim\0Pioneer\0p2de\0");
                    r.extend_from_slice(&[0xD7, 0xBD]);
                    let _ = sim.write_all(&r);
                }
                (None, 1) => opened_at = Some(t),
                _ => {}
            }
        }
        // After OPEN, one captured SIP (89 bytes) every 100 ms, split unevenly across two writes.
        if let Some(t0) = opened_at {
            let due = (t.saturating_since(t0).as_millis() / 100) as usize;
            while fed < due.min(49) {
                let sip = &capture[fed * 89..(fed + 1) * 89];
                let cut = 1 + (fed * 37) % 88;
                let _ = sim.write_all(&sip[..cut]);
                let _ = sim.write_all(&sip[cut..]);
                fed += 1;
            }
        }
        link.poll(t, &mut events);
    }
    let id = match &events[0] {
        LinkEvent::Connected(id) => id.clone(),
        other => panic!("{other:?}"),
    };
    assert_eq!(
        (id.name.as_str(), id.class.as_str(), id.subclass.as_str()),
        ("AMRISim", "Pioneer", "p2de")
    );
    // The sub-model comes from the SYNC2 subclass: p2de's distance unit (ARIA's params/p2de.p), not the
    // P2DX's 0.84, which reads 13 % short on this robot.
    assert_eq!(link.model().name, "p2de");
    assert_eq!(link.robot().dist_conv_factor, 0.969);
    // Nothing but SYNC0/1/2 before the SYNC2 reply (AMRISim echoes anything else as an out-of-sequence
    // SYNC and never connects), then OPEN, ENABLE 1, SONAR 1 and a zero velocity.
    assert_eq!(
        &received[..8],
        &[
            Command::Pulse,
            Command::Open,
            Command::Close,
            Command::Open,
            Command::Enable(1),
            Command::Sonar(1),
            Command::Vel(0),
            Command::RVel(0)
        ]
    );
    let updates: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            LinkEvent::Robot(u) => Some(*u),
            _ => None,
        })
        .collect();
    assert_eq!(updates.len(), 49);
    let st = link.stats();
    assert_eq!((st.sips, st.decode.dropped(), st.bad_sips), (49, 0, 0));
    let u = updates[48];
    assert_eq!(u.sip.kind, 0x32);
    assert!((u.state.battery_v - 13.0).abs() < 1e-12);
    assert!(u.state.motors_enabled);
    assert_eq!(
        (u.state.x_mm, u.state.y_mm, u.state.v_mm_s),
        (0.0, 0.0, 0.0)
    );
    // Sonar 0/15 read 864 mm, 7/8 read 844 mm: walls 1.000 m left and 0.980 m right of the centreline.
    let e = estimate(&u.sonar, u.at, &SonarParams::default()).expect("sonar valid");
    assert!((e.x_tilde_m - 0.010).abs() < 0.0005, "{e:?}");
    assert!(e.theta_rad.abs() < 1e-3, "{e:?}");
    assert!((e.measured_width_m - 1.98).abs() < 0.001, "{e:?}");
    // The stream stopped after 49 SIPs: the link notices within its loss timeout.
    assert!(
        events.iter().any(|e| matches!(e, LinkEvent::Lost { .. })),
        "{:?}",
        events.last()
    );
}
