//! agvd's link against the robot emulator over the in-process mock transport, on a virtual timeline
//! (zero read timeout: no test here sleeps). Truth is the emulator's own state and command log, and the
//! simulated world's pose.

use std::time::Duration;

use agvd::clock::Time;
use agvd::p2os::ClientCommand;
use agvd::p2os::emulator::{Emulator, EmulatorParams};
use agvd::p2os::link::{Link, LinkParams, LossReason, P2osEvent};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::{MockControl, MockTransport, Transport, mock_pair};
use agvd::sonar::{SonarParams, estimate};

mod p2os_wire;
use agvd::sim::emulated::EmulatedCorridor;
use p2os_wire as wire;

mod corridor_common;

/// How the robot side reacts when the link closes the mock: a serial robot does not notice (it stays
/// open), a TCP simulator drops the client.
#[derive(Clone, Copy, PartialEq)]
enum Semantics {
    Serial,
    Tcp,
}

struct Rig {
    link: Link,
    emu: Emulator<EmulatedCorridor>,
    robot_end: MockTransport,
    ctl: MockControl,
    t: Time,
    events: Vec<(Time, P2osEvent)>,
    /// While set, bytes in both directions are lost (cable unplugged, robot powered off).
    severed: bool,
    /// While set, the robot's bytes are lost but the link's reach it.
    robot_mute: bool,
    semantics: Semantics,
    out: Vec<u8>,
}

fn params() -> LinkParams {
    LinkParams {
        read_timeout_ms: 0,
        ..LinkParams::default()
    }
}

impl Rig {
    fn new(world: EmulatedCorridor, semantics: Semantics) -> Rig {
        let (link_end, robot_end, ctl) = mock_pair();
        let mut emu = Emulator::new(world, EmulatorParams::default(), Time::ZERO);
        emu.set_logging(true);
        let link = Link::connect(
            Box::new(link_end),
            &RobotConfig::default(),
            &params(),
            Time::ZERO,
        );
        Rig {
            link,
            emu,
            robot_end,
            ctl,
            t: Time::ZERO,
            events: Vec::new(),
            severed: false,
            robot_mute: false,
            semantics,
            out: Vec::new(),
        }
    }

    /// One 10 ms tick: the robot reads and answers, then the link polls.
    fn tick(&mut self) {
        self.t += Duration::from_millis(10);
        let mut buf = [0u8; 2048];
        let n = match self.robot_end.read(&mut buf, Duration::ZERO) {
            Ok(n) => n,
            Err(_) => {
                // The link closed the mock (it reopens it itself). A TCP simulator drops the client; a
                // serial robot notices nothing.
                if self.semantics == Semantics::Tcp {
                    self.emu.disconnect();
                }
                0
            }
        };
        let input = if self.severed { &[][..] } else { &buf[..n] };
        self.out.clear();
        self.emu.handle(self.t, input, &mut self.out);
        if !self.severed && !self.robot_mute && !self.out.is_empty() {
            let _ = self.robot_end.write_all(&self.out);
        }
        let mut ev = Vec::new();
        self.link.poll(self.t, &mut ev);
        self.events.extend(ev.into_iter().map(|e| (self.t, e)));
    }

    fn run_ms(&mut self, ms: u64) {
        for _ in 0..ms / 10 {
            self.tick();
        }
    }

    /// Runs until `pred` holds on a new event, at most `ms`; returns the event's time.
    fn run_until(&mut self, ms: u64, pred: impl Fn(&P2osEvent) -> bool) -> Option<Time> {
        let start = self.events.len();
        for _ in 0..ms / 10 {
            self.tick();
            if let Some((t, _)) = self.events[start..].iter().find(|(_, e)| pred(e)) {
                return Some(*t);
            }
        }
        None
    }

    /// Runs until connected, then until the robot has obeyed the opening commands.
    fn connect(&mut self) -> Time {
        let t = self
            .run_until(2000, |e| matches!(e, P2osEvent::Connected(_)))
            .expect("no Connected within 2 s");
        self.tick();
        t
    }

    fn last_update(&self) -> Option<&agvd::p2os::link::RobotUpdate> {
        self.events.iter().rev().find_map(|(_, e)| match e {
            P2osEvent::Robot(u) => Some(u),
            _ => None,
        })
    }
}

#[test]
fn connects_names_the_robot_and_opens_it() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    let t = rig.connect();
    // 250 ms of listening (link.timing.listen_ms), then SYNC0, SYNC1, SYNC2 and their replies, one
    // 10 ms tick of the rig each way.
    assert!(t <= Time::from_millis(300), "handshake took until {t}");
    let id = rig.link.robot_id().unwrap().clone();
    assert_eq!(
        (id.name.as_str(), id.class.as_str(), id.subclass.as_str()),
        ("agvd-sim", "Pioneer", "P2DX")
    );
    let s = rig.emu.status();
    assert!(s.open && s.motors_enabled && s.sonar_on);
    // The exact sequence the robot got: nothing but SYNC0/1/2 before the handshake, then OPEN,
    // ENABLE 1, SONAR 1, zero velocity and a CONFIG request.
    let log: Vec<ClientCommand> = rig.emu.take_log().into_iter().map(|(_, c)| c).collect();
    assert_eq!(
        log,
        [
            ClientCommand::Pulse,
            ClientCommand::Open,
            ClientCommand::Close,
            ClientCommand::Open,
            ClientCommand::Enable(1),
            ClientCommand::Sonar(1),
            ClientCommand::Vel(0),
            ClientCommand::RVel(0),
            ClientCommand::Config(1),
        ]
    );
    assert_eq!(rig.emu.stats().configs_sent, 1);
    // SIPs stream at 10 Hz.
    rig.run_ms(1000);
    let n = rig
        .events
        .iter()
        .filter(|(_, e)| matches!(e, P2osEvent::Robot(_)))
        .count();
    assert!((9..=11).contains(&n), "{n} SIPs in ~1 s");
    assert_eq!(rig.link.stats().decode.dropped(), 0);
}

#[test]
fn drives_with_the_paper_sign_and_reads_the_sonar_posture() {
    // Start 0.2 m right of centre, straight.
    let mut rig = Rig::new(corridor_common::corridor(0.2, 0.0), Semantics::Tcp);
    rig.connect();
    rig.run_ms(600);
    // Standing still: the sonar estimate from the link's table is the world's pose.
    let table = *rig.link.sonar();
    let e = estimate(&table, rig.t, &SonarParams::default()).expect("sonar valid");
    assert!((e.x_tilde_m - 0.2).abs() < 0.002, "{e:?}");
    assert!(e.theta_rad.abs() < 0.005, "{e:?}");
    // Every transducer was read; only the side ones see the walls (the others are beyond 17°).
    for i in 0..16 {
        let s = table.get(i).expect("every transducer reported");
        assert_eq!(
            s.range_mm.is_some(),
            [0, 7, 8, 15].contains(&i),
            "sonar {i}"
        );
    }
    // The paper's ω > 0 turns clockwise, toward the right wall: θ grows, RVEL is negative.
    let m = rig.link.command(0.2, 0.1, rig.t).unwrap();
    assert_eq!((m.vel_mm_s, m.rvel_deg_s), (200, -6));
    rig.run_ms(1500);
    let w = rig.emu.world().truth();
    assert!(w.pose.theta > 0.05, "θ = {}", w.pose.theta);
    let moved = w.pose.y - corridor_common::START_ALONG_M;
    assert!(moved > 0.15, "moved {moved} m");
    let s = rig.emu.status();
    assert_eq!((s.target_v_mm_s, s.target_w_deg_s), (200.0, -6.0));
    // The link's odometry and velocities agree with the robot's.
    let u = rig.last_update().unwrap();
    assert!((u.state.v_mm_s - 200.0).abs() <= 1.0, "{:?}", u.state);
    assert!(
        (u.state.omega_paper_rad_s - 6f64.to_radians()).abs() < 0.01,
        "{:?}",
        u.state
    );
    assert!(
        (u.state.x_mm - s.x_mm).abs() < 25.0,
        "{} {}",
        u.state.x_mm,
        s.x_mm
    );
    // Back on a straight course: stop turning, the sonar sees the heading.
    rig.link.command(0.0, 0.0, rig.t).unwrap();
    rig.run_ms(1500);
    let w = rig.emu.world().truth();
    let e = estimate(rig.link.sonar(), rig.t, &SonarParams::default()).expect("sonar valid");
    assert!(
        (e.theta_rad - w.pose.theta).abs() < 0.01,
        "{e:?} vs {}",
        w.pose.theta
    );
    assert!(
        (e.x_tilde_m - w.lateral_m).abs() < 0.005,
        "{e:?} vs {}",
        w.lateral_m
    );
}

#[test]
fn keep_alive_feeds_the_watchdog_without_commands() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.connect();
    rig.emu.take_log();
    rig.run_ms(10_000);
    let log = rig.emu.take_log();
    assert_eq!(rig.emu.stats().watchdog_trips, 0);
    let mut last = Time::ZERO;
    let mut worst = Duration::ZERO;
    for (t, c) in &log {
        assert_eq!(*c, ClientCommand::Pulse);
        if last != Time::ZERO {
            worst = worst.max(t.saturating_since(last));
        }
        last = *t;
    }
    assert!(log.len() >= 20, "{} keep-alives in 10 s", log.len());
    assert!(worst <= Duration::from_millis(500), "gap {worst:?}");
    // With a command in force, the keep-alive re-sends it.
    rig.link.command(0.1, 0.0, rig.t);
    rig.emu.take_log();
    rig.run_ms(2000);
    let log = rig.emu.take_log();
    assert!(
        log.iter()
            .all(|(_, c)| matches!(c, ClientCommand::Vel(100) | ClientCommand::RVel(0)))
    );
    assert!(log.len() >= 8);
}

#[test]
fn silence_is_a_loss_within_one_second_and_reconnect_stops_first() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Serial);
    rig.connect();
    rig.link.command(0.3, 0.05, rig.t).unwrap();
    rig.run_ms(1000);
    // The cable is pulled: nothing either way. The robot stays open with its last command.
    rig.severed = true;
    let cut_at = rig.t;
    let lost = rig
        .run_until(3000, |e| matches!(e, P2osEvent::Lost { .. }))
        .expect("loss not detected");
    let delay = lost.saturating_since(cut_at);
    println!("silence detected after {delay:?}");
    assert!(delay <= Duration::from_millis(700), "{delay:?}");
    assert!(matches!(
        rig.events.last().unwrap().1,
        P2osEvent::Lost {
            reason: LossReason::Silence,
            ..
        }
    ));
    // Commands while down are dropped, not queued.
    assert!(rig.link.command(0.5, 0.0, rig.t).is_none());
    assert_eq!(rig.link.motion(), None);
    // The robot's watchdog stops it after 2 s.
    rig.run_ms(2500);
    assert!(rig.emu.status().watchdog_tripped);
    assert!(rig.emu.status().v_mm_s.abs() < 1.0);
    assert_eq!(rig.emu.status().target_v_mm_s, 300.0, "stale target kept");
    // Plugged back in: the robot is still open (it streams SIPs into the sync), so the link must stop
    // it, CLOSE it and sync again. The stale 300 mm/s must never drive the robot.
    rig.emu.take_log();
    rig.severed = false;
    let plugged = rig.t;
    let back = rig
        .run_until(10_000, |e| matches!(e, P2osEvent::Reconnected(_)))
        .expect("no reconnect");
    rig.tick();
    println!(
        "reconnected {:?} after the cable came back",
        back.saturating_since(plugged)
    );
    let log: Vec<ClientCommand> = rig.emu.take_log().into_iter().map(|(_, c)| c).collect();
    // The first packet the robot gets is CLOSE, which stops it: the link listens before every SYNC0,
    // hears the SIPs, and never sends a SYNC0 (a PULSE to an open robot, which resumes its motion).
    assert_eq!(log[0], ClientCommand::Close, "{log:?}");
    assert!(log.contains(&ClientCommand::Close), "{log:?}");
    assert!(rig.link.stats().closes_during_sync >= 1);
    assert!(
        !log.iter()
            .any(|c| matches!(c, ClientCommand::Vel(v) if *v != 0)
                || matches!(c, ClientCommand::RVel(w) if *w != 0)),
        "a non-zero velocity was sent across the reconnect: {log:?}"
    );
    let s = rig.emu.status();
    assert_eq!((s.target_v_mm_s, s.target_w_deg_s), (0.0, 0.0));
    assert!(s.open && s.motors_enabled);
    assert_eq!(rig.link.motion(), None);
    // The robot never moves again until commanded.
    rig.run_ms(500);
    assert!(rig.emu.status().v_mm_s.abs() < 1e-9);
    // New commands drive it again.
    rig.link.command(0.2, 0.0, rig.t).unwrap();
    rig.run_ms(500);
    assert!(rig.emu.status().v_mm_s > 100.0);
    assert_eq!(rig.link.stats().losses, 1);
    assert_eq!(rig.link.stats().connects, 2);
}

#[test]
fn a_robot_left_open_is_closed_and_resynced() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Serial);
    rig.connect();
    // A new agvd process takes over the same port: the robot is open and streaming.
    let (link_end, robot_end, ctl) = mock_pair();
    rig.robot_end = robot_end;
    rig.ctl = ctl;
    rig.link = Link::connect(
        Box::new(link_end),
        &RobotConfig::default(),
        &params(),
        rig.t,
    );
    rig.events.clear();
    let t0 = rig.t;
    let t = rig
        .run_until(5000, |e| matches!(e, P2osEvent::Connected(_)))
        .expect("no connect to a robot left open");
    assert!(rig.link.stats().closes_during_sync >= 1);
    assert!(t.saturating_since(t0) < Duration::from_secs(2));
    assert!(rig.ctl.is_connected());
}

#[test]
fn a_silent_robot_fails_sync_and_is_retried_with_backoff() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.robot_mute = true;
    rig.run_ms(20_000);
    let s = rig.link.stats();
    assert!(
        !rig.events
            .iter()
            .any(|(_, e)| matches!(e, P2osEvent::Connected(_)))
    );
    // Each attempt: listen 0.25 s, SYNC0, 1 s timeout; listen, SYNC0, timeout; CLOSE, settle 0.3 s,
    // listen, SYNC0, timeout: it fails 3 × 0.25 + 3 × 1 + 0.3 = 4.05 s after it started. Then a backoff
    // of 250, 500, 1000, 2000 ms: attempts start at 0, 4.3, 8.85, 13.9 and 19.95 s and fail at 4.05,
    // 8.35, 12.9 and 17.95 s; the fifth is still listening at 20 s.
    assert_eq!(s.sync_failures, 4, "{s:?}");
    assert_eq!(s.sync_timeouts, 4 * 3, "{s:?}");
    assert_eq!(s.closes_on_silence, 4, "{s:?}");
    assert!(rig.link.command(0.1, 0.0, rig.t).is_none());
    // Once the robot answers, the link connects at the next attempt.
    rig.robot_mute = false;
    rig.run_until(10_000, |e| matches!(e, P2osEvent::Connected(_)))
        .expect("no connect");
}

#[test]
fn socket_close_is_a_loss_at_once_and_the_link_reconnects() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.connect();
    rig.link.command(0.2, 0.0, rig.t).unwrap();
    rig.run_ms(500);
    rig.ctl.cut();
    rig.emu.disconnect();
    let cut_at = rig.t;
    let lost = rig
        .run_until(2000, |e| matches!(e, P2osEvent::Lost { .. }))
        .unwrap();
    assert!(lost.saturating_since(cut_at) <= Duration::from_millis(20));
    let back = rig
        .run_until(5000, |e| matches!(e, P2osEvent::Reconnected(_)))
        .expect("no reconnect");
    // First retry after the 250 ms backoff, 250 ms of listening, then a 4-packet handshake.
    assert!(
        back.saturating_since(lost) <= Duration::from_millis(550),
        "{back} {lost}"
    );
    assert_eq!(rig.emu.status().target_v_mm_s, 0.0);
}

#[test]
fn shutdown_stops_disables_and_closes() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Serial);
    rig.connect();
    rig.link.command(0.2, -0.1, rig.t).unwrap();
    rig.run_ms(300);
    rig.emu.take_log();
    rig.link.shutdown(rig.t).unwrap();
    // The bytes written before the close still reach the robot.
    rig.tick();
    let log: Vec<ClientCommand> = rig.emu.take_log().into_iter().map(|(_, c)| c).collect();
    assert_eq!(
        log,
        [
            ClientCommand::Vel(0),
            ClientCommand::RVel(0),
            ClientCommand::Enable(0),
            ClientCommand::Close
        ]
    );
    let s = rig.emu.status();
    assert!(!s.open && !s.motors_enabled);
    // Idempotent and inert afterwards.
    rig.link.shutdown(rig.t).unwrap();
    assert!(rig.link.command(0.1, 0.0, rig.t).is_none());
    rig.run_ms(2000);
    assert!(
        rig.events
            .iter()
            .all(|(_, e)| !matches!(e, P2osEvent::Reconnected(_)))
    );
}

#[test]
fn a_link_dropped_while_open_stops_disables_and_closes_the_robot() {
    // A link's owner that unwinds (a panic) or forgets the shutdown drops the link: the drop itself
    // stops the robot. Truth: the bytes the robot received, decoded by hand, and the robot's state.
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Serial);
    rig.connect();
    rig.link.command(0.2, -0.1, rig.t).unwrap();
    rig.run_ms(300);
    let s = rig.emu.status();
    assert!(s.motors_enabled && s.target_v_mm_s > 0.0, "{s:?}");
    let Rig {
        link,
        mut emu,
        mut robot_end,
        t,
        ..
    } = rig;
    drop(link);
    let mut buf = [0u8; 2048];
    let n = robot_end.read(&mut buf, Duration::ZERO).unwrap();
    let cmds = wire::decode(&buf[..n]);
    let nums: Vec<(u8, Option<i32>)> = cmds.iter().map(|c| (c.num, c.arg)).collect();
    assert_eq!(
        nums,
        [
            (wire::VEL, Some(0)),
            (wire::RVEL, Some(0)),
            (wire::ENABLE, Some(0)),
            (wire::CLOSE, None)
        ]
    );
    let mut out = Vec::new();
    emu.handle(t + Duration::from_millis(10), &buf[..n], &mut out);
    let s = emu.status();
    assert!(!s.open && !s.motors_enabled && s.target_v_mm_s == 0.0 && s.target_w_deg_s == 0.0);
}

#[test]
fn a_link_dropped_before_it_is_open_sends_nothing() {
    // Only an open robot is stopped: a link still syncing is not a P2OS peer that takes commands.
    let (link_end, mut robot_end, _ctl) = mock_pair();
    let link = Link::connect(
        Box::new(link_end),
        &RobotConfig::default(),
        &params(),
        Time::ZERO,
    );
    drop(link);
    let mut buf = [0u8; 64];
    let n = robot_end.read(&mut buf, Duration::ZERO).unwrap_or(0);
    assert_eq!(n, 0, "{:?}", &buf[..n]);
}

#[test]
fn refused_reopens_back_off_then_reconnect() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.connect();
    rig.ctl.cut();
    rig.ctl.refuse_reopen(true);
    rig.run_until(100, |e| matches!(e, P2osEvent::Lost { .. }))
        .expect("loss");
    let lost_at = rig.t;
    rig.run_ms(8000);
    // Reopen attempts 250, 500, 1000, 2000, 4000 ms apart: at +0.25, +0.75, +1.75, +3.75, +7.75 s.
    assert_eq!(
        rig.link.stats().reopen_failures,
        5,
        "{:?}",
        rig.link.stats()
    );
    rig.ctl.refuse_reopen(false);
    let back = rig
        .run_until(10_000, |e| matches!(e, P2osEvent::Reconnected(_)))
        .expect("no reconnect");
    // The next attempt is 4 s after the fifth, at +11.75 s; it listens 250 ms before its SYNC0.
    let after = back.saturating_since(lost_at);
    assert!(
        after >= Duration::from_millis(12_000) && after <= Duration::from_millis(12_050),
        "{after:?}"
    );
    // A successful connect resets the backoff: the next loss retries after 250 ms again (then 250 ms
    // of listening and the handshake).
    rig.tick();
    rig.ctl.cut();
    let lost = rig
        .run_until(100, |e| matches!(e, P2osEvent::Lost { .. }))
        .unwrap();
    let back = rig
        .run_until(2000, |e| matches!(e, P2osEvent::Reconnected(_)))
        .unwrap();
    assert!(back.saturating_since(lost) <= Duration::from_millis(550));
}

#[test]
fn next_wakeup_follows_the_timers() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    // Listening until 250 ms, then SYNC0.
    assert_eq!(rig.link.next_wakeup(), Some(Time::from_millis(250)));
    rig.connect();
    let w = rig.link.next_wakeup().unwrap();
    // Running: the next keep-alive (400 ms after the last write) comes before the loss deadline.
    assert!(
        w > rig.t && w <= rig.t + Duration::from_millis(400),
        "{w} at {}",
        rig.t
    );
    rig.ctl.cut();
    rig.run_until(100, |e| matches!(e, P2osEvent::Lost { .. }))
        .unwrap();
    // Down: the reopen 250 ms after the loss.
    assert_eq!(
        rig.link.next_wakeup(),
        Some(rig.t + Duration::from_millis(250))
    );
    rig.link.shutdown(rig.t).unwrap();
    assert_eq!(rig.link.next_wakeup(), None);
}

/// A robot that sends anything: random bytes, random valid frames of every type (SIP-typed ones of
/// random length and content), sync replies at random. The link must not panic, must keep counting,
/// and must still connect to a real robot afterwards.
#[test]
fn hostile_robot_bytes_never_break_the_link() {
    let mut rng = 0x5EED_u64;
    let mut next = move || {
        rng = rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let (link_end, mut robot_end, ctl) = mock_pair();
    let mut link = Link::connect(
        Box::new(link_end),
        &RobotConfig::default(),
        &params(),
        Time::ZERO,
    );
    let mut t = Time::ZERO;
    let mut events = Vec::new();
    let mut buf = [0u8; 4096];
    for i in 0..20_000u64 {
        t += Duration::from_millis(10);
        let _ = robot_end.read(&mut buf, Duration::ZERO);
        let mut out = Vec::new();
        match next() % 6 {
            0 => out.extend((0..next() % 300).map(|_| next() as u8)),
            1 | 2 => {
                let kind = match next() % 4 {
                    0 => 0x30 + (next() % 5) as u8,
                    1 => (next() % 3) as u8,
                    _ => next() as u8,
                };
                let data: Vec<u8> = (0..next() % 198).map(|_| next() as u8).collect();
                out.extend_from_slice(
                    agvd::p2os::EncodedPacket::encode(kind, &data)
                        .unwrap()
                        .as_bytes(),
                );
            }
            3 => {
                // A SIP-typed frame with a plausible reading count and random fields.
                let n = next() % 20;
                let mut data: Vec<u8> = (0..24 + 3 * n).map(|_| next() as u8).collect();
                data[18] = n as u8;
                out.extend_from_slice(
                    agvd::p2os::EncodedPacket::encode(0x32, &data)
                        .unwrap()
                        .as_bytes(),
                );
            }
            _ => {}
        }
        if !out.is_empty() {
            let _ = robot_end.write_all(&out);
        }
        if i % 1000 == 999 && !ctl.is_connected() {
            let _ = robot_end.reopen();
        }
        events.clear();
        link.poll(t, &mut events);
        if next() % 50 == 0 {
            let v = f64::from_bits(next());
            link.command(v, -v, t);
        }
    }
    let s = link.stats();
    assert!(s.decode.packets > 5_000, "{s:?}");
    assert!(s.decode.dropped() + s.decode.garbage_bytes > 0, "{s:?}");
    // Random SIP-typed frames reached a running link: counted as SIPs or as bad SIPs.
    println!("{s:?}");
    // A real robot on a fresh pair: connects.
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.link = link;
    rig.ctl = ctl.clone();
    rig.robot_end = robot_end;
    rig.ctl.cut();
    rig.run_until(20_000, |e| {
        matches!(e, P2osEvent::Connected(_) | P2osEvent::Reconnected(_))
    })
    .expect("no connection after the hostile stream");
}

#[test]
fn a_robot_of_an_unknown_sub_model_fails_the_connection_and_the_link_shuts() {
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.emu = Emulator::new(
        corridor_common::corridor(0.0, 0.0),
        EmulatorParams {
            subclass: "P9ZZ".to_string(),
            ..EmulatorParams::default()
        },
        Time::ZERO,
    );
    let failed = rig.run_until(2000, |e| matches!(e, P2osEvent::Failed(_)));
    assert!(failed.is_some(), "{:?}", rig.events);
    let msg = match &rig.events.last().unwrap().1 {
        P2osEvent::Failed(f) => f.to_string(),
        other => panic!("{other:?}"),
    };
    assert!(msg.contains("subclass \"P9ZZ\""), "{msg}");
    assert!(msg.contains("set robot.model"), "{msg}");
    assert!(msg.contains("p2dx, p2de"), "{msg}");
    // The robot was synced but never opened, and the link does nothing more.
    assert!(!rig.emu.status().open);
    assert_eq!(rig.link.next_wakeup(), None);
    assert!(rig.link.command(0.2, 0.0, rig.t).is_none());
}

#[test]
fn the_config_can_force_a_sub_model_over_the_robots_own() {
    let (link_end, robot_end, ctl) = mock_pair();
    let mut rig = Rig::new(corridor_common::corridor(0.0, 0.0), Semantics::Tcp);
    rig.robot_end = robot_end;
    rig.ctl = ctl;
    rig.link = Link::connect(
        Box::new(link_end),
        &RobotConfig {
            model: "p2de".to_string(),
            ..RobotConfig::default()
        },
        &params(),
        Time::ZERO,
    );
    rig.connect();
    assert_eq!(rig.link.robot_id().unwrap().subclass, "P2DX");
    assert_eq!(rig.link.model().name, "p2de");
    assert_eq!(rig.link.robot().dist_conv_factor, 0.969);
}
