//! The robot emulator on its own: handshake bytes, SIP and sonar timing, acceleration limits, E_STOP,
//! the watchdog, SONAR 0, silent drops of bad packets, and the SIP round trip emulator encode → agvd
//! decode over random robot states.

use agvd::clock::Time;
use agvd::p2os::ClientCommand;
use agvd::p2os::emulator::{Emulator, EmulatorParams, Environment};
use agvd::p2os::packet::{Packet, StreamDecoder};
use agvd::p2os::robot::RobotParams;
use agvd::p2os::sip::{Odometry, Sip, wrap_pi};
use proptest::prelude::*;

fn bytes(cmds: &[ClientCommand]) -> Vec<u8> {
    cmds.iter()
        .flat_map(|c| c.encode().as_bytes().to_vec())
        .collect()
}

fn packets(b: &[u8]) -> Vec<Packet> {
    StreamDecoder::default().decode(Time::ZERO, b).collect()
}

fn sips(b: &[u8]) -> Vec<Sip> {
    packets(b)
        .iter()
        .filter_map(|p| Sip::decode(p).ok())
        .collect()
}

/// A world of fixed sonar ranges whose drives move exactly as commanded: the emulator's own behaviour is
/// under test here, not a corridor's (the simulator's corridor drives it in the link tests).
struct FixedRanges;

impl FixedRanges {
    /// Transducer `i`'s range, mm: 500 + 250 i for the even ones, no echo for the odd ones.
    fn range(i: usize) -> Option<f64> {
        i.is_multiple_of(2).then_some(500.0 + 250.0 * i as f64)
    }
}

impl Environment for FixedRanges {
    fn step(&mut self, _v_m_s: f64, _omega_paper_rad_s: f64, _dt_s: f64) {}
    fn sonar_range(&self, i: usize) -> Option<f64> {
        FixedRanges::range(i)
    }
}

/// An emulator opened (and enabled) at t = 0 with the default parameters.
fn opened(params: EmulatorParams) -> Emulator<FixedRanges> {
    let mut e = Emulator::new(FixedRanges, params, Time::ZERO);
    let mut out = Vec::new();
    e.handle(
        Time::ZERO,
        &bytes(&[
            ClientCommand::Sync0,
            ClientCommand::Sync1,
            ClientCommand::Sync2,
            ClientCommand::Open,
            ClientCommand::Enable(1),
        ]),
        &mut out,
    );
    e
}

#[test]
fn handshake_replies_byte_for_byte() {
    let mut e = Emulator::new(FixedRanges, EmulatorParams::default(), Time::ZERO);
    let mut out = Vec::new();
    // SYNC1 before SYNC0 is ignored.
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Sync1]), &mut out);
    assert!(out.is_empty());
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Sync0]), &mut out);
    assert_eq!(out, [0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00]);
    out.clear();
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Sync1]), &mut out);
    assert_eq!(out, [0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01]);
    out.clear();
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Sync2]), &mut out);
    let p = packets(&out);
    assert_eq!(p.len(), 1);
    assert_eq!(p[0].kind(), 2);
    assert_eq!(p[0].data(), b"agvd-sim\0Pioneer\0P2DX\0");
    // Not open yet: no SIPs.
    out.clear();
    e.handle(Time::from_millis(500), &[], &mut out);
    assert!(out.is_empty());
    e.handle(
        Time::from_millis(500),
        &bytes(&[ClientCommand::Open]),
        &mut out,
    );
    assert!(e.status().open && !e.status().motors_enabled);
}

#[test]
fn sips_every_100_ms_and_only_new_sonar_readings() {
    let mut e = opened(EmulatorParams::default());
    let mut all = Vec::new();
    let mut out = Vec::new();
    // Feed PULSEs every 400 ms and collect 3.2 s of output in 10 ms steps.
    for k in 1..=320u64 {
        out.clear();
        let input = if k % 40 == 0 {
            bytes(&[ClientCommand::Pulse])
        } else {
            Vec::new()
        };
        e.handle(Time::from_millis(10 * k), &input, &mut out);
        for s in sips(&out) {
            all.push((10 * k, s));
        }
    }
    assert_eq!(all.len(), 32);
    for (i, (t, _)) in all.iter().enumerate() {
        assert_eq!(*t, 100 * (i as u64 + 1));
    }
    // Two arrays each fire one disc per 40 ms: 2.5 per array per SIP, so 2 or 3 from each.
    let mut seen = [0u32; 16];
    for (_, s) in &all {
        let front = s.sonar.as_slice().iter().filter(|r| r.number < 8).count();
        let rear = s.sonar.len() - front;
        assert!((2..=3).contains(&front) && (2..=3).contains(&rear), "{s:?}");
        for r in s.sonar.as_slice() {
            seen[usize::from(r.number)] += 1;
        }
    }
    // Each disc of an 8-disc array is read every 320 ms: 10 times in 3.2 s.
    assert_eq!(seen, [10; 16]);
    // Every reading is the world's range in units of RangeConvFactor (0.268 mm: within half a unit), or
    // the 5000 mm maximum where the world has no echo.
    for r in all.iter().flat_map(|(_, s)| s.sonar.as_slice().to_vec()) {
        let want = FixedRanges::range(usize::from(r.number)).unwrap_or(5000.0);
        let got = f64::from(r.range_raw) * 0.268;
        assert!(
            (got - want).abs() <= 0.134 + 1e-9,
            "S{}: {got} vs {want}",
            r.number
        );
    }
    // Stopped: type 0x32, motors-enabled and sonar flag bits set.
    assert_eq!(all[0].1.kind, 0x32);
    assert_eq!(all[0].1.flags, 0b111);
}

#[test]
fn acceleration_limits_and_e_stop() {
    let mut e = opened(EmulatorParams::default());
    let mut out = Vec::new();
    e.handle(
        Time::ZERO,
        &bytes(&[ClientCommand::Vel(300), ClientCommand::RVel(-50)]),
        &mut out,
    );
    e.handle(Time::from_millis(500), &[], &mut out);
    // 300 mm/s² for 0.5 s; 100 deg/s² for 0.5 s.
    assert!((e.status().v_mm_s - 150.0).abs() < 1e-9, "{:?}", e.status());
    assert!((e.status().w_deg_s + 50.0).abs() < 1e-9, "{:?}", e.status());
    e.handle(Time::from_millis(1000), &[], &mut out);
    assert!((e.status().v_mm_s - 300.0).abs() < 1e-9);
    // Moving: SIP type 0x33; the odometry advanced by the integral of the ramp.
    out.clear();
    e.handle(Time::from_millis(1100), &[], &mut out);
    assert_eq!(sips(&out)[0].kind, 0x33);
    // STOP decelerates at 300 mm/s²: 0.5 s later 150 mm/s.
    e.handle(
        Time::from_millis(1100),
        &bytes(&[ClientCommand::Stop]),
        &mut out,
    );
    e.handle(Time::from_millis(1600), &[], &mut out);
    assert!((e.status().v_mm_s - 150.0).abs() < 1e-9);
    // E_STOP: at once.
    e.handle(
        Time::from_millis(1600),
        &bytes(&[ClientCommand::EStop]),
        &mut out,
    );
    assert_eq!((e.status().v_mm_s, e.status().w_deg_s), (0.0, 0.0));
    // SETA changes the acceleration.
    e.handle(
        Time::from_millis(1600),
        &bytes(&[ClientCommand::SetA(1000), ClientCommand::Vel(500)]),
        &mut out,
    );
    e.handle(Time::from_millis(1800), &[], &mut out);
    assert!((e.status().v_mm_s - 200.0).abs() < 1e-9);
    // Motors disabled: VEL ignored, the robot comes to rest.
    e.handle(
        Time::from_millis(1800),
        &bytes(&[ClientCommand::Enable(0), ClientCommand::Vel(400)]),
        &mut out,
    );
    e.handle(Time::from_millis(3000), &[], &mut out);
    assert_eq!(e.status().v_mm_s, 0.0);
    assert_eq!(e.status().target_v_mm_s, 0.0);
}

#[test]
fn watchdog_stops_the_drives_and_the_next_packet_resumes() {
    let mut e = opened(EmulatorParams::default());
    let mut out = Vec::new();
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Vel(200)]), &mut out);
    e.handle(Time::from_millis(1990), &[], &mut out);
    assert!(!e.status().watchdog_tripped);
    assert!((e.status().v_mm_s - 200.0).abs() < 1e-9);
    e.handle(Time::from_millis(2010), &[], &mut out);
    assert!(e.status().watchdog_tripped);
    e.handle(Time::from_millis(3000), &[], &mut out);
    assert_eq!(e.status().v_mm_s, 0.0);
    assert_eq!(e.stats().watchdog_trips, 1);
    // Any packet resumes the commanded motion.
    e.handle(
        Time::from_millis(3000),
        &bytes(&[ClientCommand::Pulse]),
        &mut out,
    );
    e.handle(Time::from_millis(3300), &[], &mut out);
    assert!(!e.status().watchdog_tripped);
    assert!((e.status().v_mm_s - 90.0).abs() < 1e-9);
}

#[test]
fn sonar_off_sends_no_readings_and_close_stops_the_stream() {
    let mut e = opened(EmulatorParams::default());
    let mut out = Vec::new();
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Sonar(0)]), &mut out);
    out.clear();
    e.handle(
        Time::from_millis(1000),
        &bytes(&[ClientCommand::Pulse]),
        &mut out,
    );
    let s = sips(&out);
    assert_eq!(s.len(), 10);
    assert!(s.iter().all(|s| s.sonar.is_empty() && s.flags == 1));
    e.handle(
        Time::from_millis(1000),
        &bytes(&[ClientCommand::Close]),
        &mut out,
    );
    out.clear();
    e.handle(Time::from_millis(2000), &[], &mut out);
    assert!(out.is_empty());
    assert_eq!(e.status().sync_state, 0);
}

#[test]
fn bad_packets_are_dropped_silently_and_counted() {
    let mut e = opened(EmulatorParams::default());
    let mut out = Vec::new();
    let mut vel = ClientCommand::Vel(300).encode().as_bytes().to_vec();
    vel[5] ^= 0x01; // 301 but the checksum says 300
    e.handle(Time::ZERO, &vel, &mut out);
    // A well-formed packet that is not a valid command: VEL with a string argument.
    let bad = agvd::p2os::EncodedPacket::encode(11, &[0x2B, 1, b'x']).unwrap();
    e.handle(Time::ZERO, bad.as_bytes(), &mut out);
    e.handle(Time::ZERO, &[0x00, 0x13, 0xFA, 0x00], &mut out);
    assert!(out.is_empty());
    assert_eq!(e.status().target_v_mm_s, 0.0);
    let st = e.stats();
    assert_eq!(st.decode.bad_checksum, 1);
    assert_eq!(st.bad_commands, 1);
    // And it still obeys the next good one.
    e.handle(Time::ZERO, &bytes(&[ClientCommand::Vel(300)]), &mut out);
    assert_eq!(e.status().target_v_mm_s, 300.0);
}

#[test]
fn trailing_fields_when_asked() {
    let mut e = opened(EmulatorParams {
        trailing_fields: true,
        ..EmulatorParams::default()
    });
    let mut out = Vec::new();
    e.handle(Time::ZERO, &bytes(&[ClientCommand::RVel(20)]), &mut out);
    out.clear();
    e.handle(Time::from_millis(1000), &[], &mut out);
    let s = sips(&out);
    let last = s.last().unwrap();
    assert_eq!(last.trailing.battery_decivolts, Some(125));
    assert_eq!(last.trailing.rot_vel_raw, Some(200));
}

fn instant() -> EmulatorParams {
    EmulatorParams {
        trans_accel_mm_s2: 1e12,
        trans_decel_mm_s2: 1e12,
        rot_accel_deg_s2: 1e12,
        rot_decel_deg_s2: 1e12,
        ..EmulatorParams::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 1000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0xE3u64),
        ..ProptestConfig::default()
    })]

    /// Emulator encode → agvd decode: the robot state at the SIP's instant, through the P2DX factors.
    #[test]
    fn emulator_sip_decodes_to_the_robot_state(
        x in -13_000.0f64..13_000.0,
        y in -13_000.0f64..13_000.0,
        th in -3.2f64..3.2,
        v in -2200i16..=2200,
        w in -500i16..=500,
        p2de in any::<bool>(),
    ) {
        let robot = if p2de { RobotParams::p2de() } else { RobotParams::default() };
        let mut e = opened(EmulatorParams { robot, ..instant() });
        let mut out = Vec::new();
        e.handle(Time::ZERO, &bytes(&[ClientCommand::Vel(v), ClientCommand::RVel(w)]), &mut out);
        e.set_odometry(x, y, th);
        out.clear();
        // The first SIP is due at 100 ms: the status after this call is the state it encodes.
        e.handle(Time::from_millis(100), &[], &mut out);
        let s = sips(&out);
        prop_assert_eq!(s.len(), 1);
        let st = Odometry::new().update(&s[0], &robot);
        let truth = e.status();
        let half_unit = robot.dist_conv_factor / 2.0 + 1e-9;
        prop_assert!((st.x_mm - truth.x_mm).abs() <= half_unit, "x {} vs {}", st.x_mm, truth.x_mm);
        prop_assert!((st.y_mm - truth.y_mm).abs() <= half_unit, "y {} vs {}", st.y_mm, truth.y_mm);
        let dth = wrap_pi(st.th_rad - wrap_pi(truth.th_rad)).abs();
        prop_assert!(dth <= robot.angle_conv_factor / 2.0 + 1e-9, "th {} vs {}", st.th_rad, truth.th_rad);
        // Wheel speeds are whole mm/s: v within 0.5, ω within 0.5 × DiffConvFactor.
        prop_assert!((st.v_mm_s - f64::from(v)).abs() <= 0.5 + 1e-9, "v {}", st.v_mm_s);
        prop_assert!(
            (st.omega_ccw_rad_s - f64::from(w).to_radians()).abs() <= 0.5 * robot.diff_conv_factor + 1e-9,
            "w {} vs {}", st.omega_ccw_rad_s, f64::from(w).to_radians()
        );
        prop_assert_eq!(s[0].kind, if v != 0 || w != 0 { 0x33 } else { 0x32 });
        // Its sonar readings are the world's ranges in 0.268 mm units.
        for r in s[0].sonar.as_slice() {
            let mm = f64::from(r.range_raw) * robot.range_conv_factor;
            prop_assert!(mm <= robot.sonar_max_range_mm + robot.range_conv_factor);
        }
    }
}

#[test]
fn sip_period_is_settable() {
    let mut e = opened(EmulatorParams {
        sip_period_ms: 50,
        ..EmulatorParams::default()
    });
    let mut out = Vec::new();
    e.handle(
        Time::from_millis(1000),
        &bytes(&[ClientCommand::Pulse]),
        &mut out,
    );
    assert_eq!(sips(&out).len(), 20);
}

/// A world whose drives reach only half of what they are given (a plant with its own dynamics).
struct HalfSpeed {
    last: (f64, f64),
}

impl agvd::p2os::emulator::Environment for HalfSpeed {
    fn step(&mut self, v_m_s: f64, omega_paper_rad_s: f64, _dt_s: f64) {
        self.last = (v_m_s / 2.0, omega_paper_rad_s / 2.0);
    }
    fn sonar_range(&self, _i: usize) -> Option<f64> {
        None
    }
    fn actual_motion(&self) -> Option<(f64, f64)> {
        Some(self.last)
    }
}

#[test]
fn odometry_follows_the_worlds_actual_motion() {
    let mut e = Emulator::new(HalfSpeed { last: (0.0, 0.0) }, instant(), Time::ZERO);
    let mut out = Vec::new();
    e.handle(
        Time::ZERO,
        &bytes(&[
            ClientCommand::Sync0,
            ClientCommand::Sync1,
            ClientCommand::Sync2,
            ClientCommand::Open,
            ClientCommand::Enable(1),
            ClientCommand::Vel(400),
            ClientCommand::RVel(20),
        ]),
        &mut out,
    );
    out.clear();
    e.handle(Time::from_millis(1000), &[], &mut out);
    let s = sips(&out);
    let st = Odometry::new().update(s.last().unwrap(), &RobotParams::default());
    // Half of 400 mm/s and of 20 deg/s (counter-clockwise: the paper's ω is its negative).
    assert!((st.v_mm_s - 200.0).abs() <= 0.5, "{st:?}");
    assert!(
        (st.omega_ccw_rad_s - 10f64.to_radians()).abs() <= 0.5 * 0.0056,
        "{st:?}"
    );
    // 1 s on an arc at 200 mm/s turning 10°/s: R sin θ = 199.0 mm forward, R (1 − cos θ) = 17.4 mm
    // left, less the first 10 ms step at half the mean speed (1 mm).
    assert!((e.status().x_mm - 198.0).abs() < 0.5, "{:?}", e.status());
    assert!((e.status().y_mm - 17.4).abs() < 0.5, "{:?}", e.status());
    // The commanded targets stay what the client asked.
    assert_eq!(e.status().target_v_mm_s, 400.0);
}
