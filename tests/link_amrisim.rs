//! The link against a third-party robot: the AMRISim byte capture (`fixtures/p2os/amrisim-idle-sips.bin`,
//! described in `/work/shared/data/amrisim/README.md`) replayed behind AMRISim's handshake replies, over
//! the mock transport. It must connect unchanged (SIP type always 0x32, 16 readings per SIP, trailing
//! fields), decode every SIP, and its sonar estimate must match the capture's corridor: the walls that
//! the capture's other transducers (at ±30°, ±50°, ±130°) put around the robot.

use std::time::Duration;

use agvd::clock::Time;
use agvd::p2os::ClientCommand;
use agvd::p2os::link::{Link, LinkParams, P2osEvent};
use agvd::p2os::packet::StreamDecoder;
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::sonar_table::SonarTable;
use agvd::p2os::transport::{Transport, mock_pair};
use agvd::sonar::{Sides, SonarParams, estimate_with_ring};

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
            let c = ClientCommand::from_packet(&p).unwrap();
            received.push(c);
            match (opened_at, p.kind()) {
                // AMRISim's replies, as the README gives them.
                (None, 0) => {
                    let _ = sim.write_all(&[0xFA, 0xFB, 3, 0, 0, 0]);
                }
                (None, 1) if !received[..received.len() - 1].contains(&ClientCommand::Close) => {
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
        P2osEvent::Connected(id) => id.clone(),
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
            ClientCommand::Pulse,
            ClientCommand::Open,
            ClientCommand::Close,
            ClientCommand::Open,
            ClientCommand::Enable(1),
            ClientCommand::Sonar(1),
            ClientCommand::Vel(0),
            ClientCommand::RVel(0)
        ]
    );
    let updates: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            P2osEvent::Robot(u) => Some(*u),
            _ => None,
        })
        .collect();
    assert_eq!(updates.len(), 49);
    let st = link.stats();
    assert_eq!((st.sips, st.decode.dropped(), st.bad_sips), (49, 0, 0));
    let u = &updates[48];
    assert_eq!(u.sip.kind, 0x32);
    assert!((u.state.battery_v - 13.0).abs() < 1e-12);
    assert!(u.state.motors_enabled);
    assert_eq!(
        (u.state.x_mm, u.state.y_mm, u.state.v_mm_s),
        (0.0, 0.0, 0.0)
    );
    // The capture's ground truth. The robot stands still: every SIP has the pose at the origin and both
    // wheels at 0 mm/s, so every SIP sees the same walls. The README describes a 2 m corridor "with walls
    // 1 m to each side", rounded: the ranges put the right wall 20 mm nearer, and not only the side pair
    // the estimate uses. AMRISim casts each beam along its axis (S2 at 30° and S1 at 50° read 1844 and
    // 1150 mm, both 1000 mm from the centreline only along their axes; a specular echo would never reach
    // a 50° transducer), so each of the six diagonal transducers gives a wall's distance from the
    // centreline, |y + r sin φ| (heading 0): the left wall from S1, S2, S14 and the right from S5, S6, S9,
    // independently of S0/S15/S7/S8. The estimate must find those walls within 2 mm, the worst case of
    // the capture's own errors: a range is quantised to 0.268 mm and AMRISim's jitter by up to 4 units
    // (1.07 mm) from SIP to SIP, which is up to 0.82 mm (through sin 50°) on a diagonal wall distance and
    // up to 0.54 + 44 × 1.07 / 226 = 0.75 mm on the estimate's wall (its pair's mean and the x̄ sin θ
    // term), 1.7 mm with the quantisation; 20 mm, the README's rounding, is ten times that. The heading
    // is 0: the pairs' difference is off by at most one jitter over the 226 mm baseline, 4.8 mrad.
    let ring = link.model().sonar;
    let p = SonarParams::default();
    let wall_mm = |t: &SonarTable, i: usize| {
        let s = ring[i];
        let r = t.get(i).and_then(|s| s.range_mm).expect("diagonal reading");
        (s.y_mm + r * s.heading_deg.to_radians().sin()).abs()
    };
    for (k, u) in updates.iter().enumerate() {
        let e = estimate_with_ring(&u.sonar, u.at, &p, &ring).expect("sonar valid");
        assert_eq!(e.sides, Sides::Both, "SIP {k}: {e:?}");
        let width_mm = e.measured_width_m.unwrap() * 1000.0;
        let (left_mm, right_mm) = (
            width_mm / 2.0 + e.x_tilde_m * 1000.0,
            width_mm / 2.0 - e.x_tilde_m * 1000.0,
        );
        let mut sums = [0.0; 2];
        for (side, est, ids) in [(0, left_mm, [1, 2, 14]), (1, right_mm, [5, 6, 9])] {
            for i in ids {
                let w = wall_mm(&u.sonar, i);
                assert!(
                    (w - est).abs() < 2.0,
                    "SIP {k} S{i}: wall {w} mm, estimate {est} mm"
                );
                sums[side] += w / 3.0;
            }
            assert!(
                (sums[side] - est).abs() < 2.0,
                "SIP {k}: walls {sums:?} mm, estimate {left_mm} / {right_mm} mm"
            );
        }
        // The README's corridor, with the right wall where every right-facing transducer puts it.
        assert!(
            (sums[0] - 1000.0).abs() < 2.0 && (sums[1] - 980.0).abs() < 2.0,
            "{sums:?}"
        );
        assert!(e.theta_rad.abs() < 4.8e-3, "SIP {k}: {e:?}");
    }
    // The last SIP, by hand: S0 and S15 read 3224 × 0.268 = 864.032 mm, S7 and S8 3149 × 0.268 =
    // 843.932 mm: walls 1000.032 and 979.932 mm from the centreline (136 mm offsets), θ = 0,
    // x̃ = (1000.032 − 979.932)/2 = 10.05 mm, width 1979.964 mm.
    let e = estimate_with_ring(&updates[48].sonar, updates[48].at, &p, &ring).unwrap();
    assert!((e.x_tilde_m - 0.010_05).abs() < 1e-9, "{e:?}");
    assert!(e.theta_rad.abs() < 1e-12, "{e:?}");
    assert!(
        (e.measured_width_m.unwrap() - 1.979_964).abs() < 1e-9,
        "{e:?}"
    );
    // The stream stopped after 49 SIPs: the link notices within its loss timeout.
    assert!(
        events.iter().any(|e| matches!(e, P2osEvent::Lost { .. })),
        "{:?}",
        events.last()
    );
}
