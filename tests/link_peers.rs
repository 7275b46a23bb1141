//! agvd against peers it did not write: an AMRISim-like robot and the wrong things a user may point it
//! at (`tests/peers/mod.rs`, written from AMRISim's source and sharing no code with agvd's P2OS). The
//! daemon runs as the real binary on the real clock, the link as a library over real TCP.

mod peers;

use std::process::Command;
use std::time::{Duration, Instant};

use agvd::clock::Clock;
use agvd::p2os::link::{Link, LinkParams, P2osEvent};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::TcpTransport;
use peers::{Peer, PeerServer};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("agvd-link-peers-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Runs agvd sonar-only against `address` for `duration` s; returns (exit code, stdout, stderr, wall
/// time).
fn run_agvd(address: &str, duration: f64, extra: &[&str]) -> (i32, String, String, Duration) {
    let csv = tmp(&format!("{}.csv", address.replace([':', '.'], "-")));
    let start = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--set",
            "link.kind=\"tcp\"",
            "--set",
            &format!("link.tcp_address=\"{address}\""),
            "--set",
            "camera.source=\"none\"",
            "--set",
            "control.mode=\"sonar-posture\"",
            "--duration",
            &duration.to_string(),
            "--log-level",
            "info",
        ])
        .args(extra)
        .arg("--telemetry")
        .arg(&csv)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        start.elapsed(),
    )
}

#[test]
fn agvd_connects_to_an_amrisim_like_robot_within_2_s_and_names_its_sub_model() {
    let peer = PeerServer::start(Peer::amrisim());
    let (code, stdout, stderr, _) = run_agvd(&peer.address(), 4.0, &[]);
    let log = peer.log();
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert_eq!(log.accepted, 1);
    // Connected within 2 s of the TCP accept.
    let begun = log
        .session_begun_after_s
        .first()
        .copied()
        .expect("no session");
    println!("handshake done {begun:.3} s after the TCP accept");
    assert!(begun < 2.0, "handshake done {begun:.3} s after the accept");
    // Nothing but SYNC0, SYNC1, SYNC2 before the SYNC2 reply: AMRISim takes anything else as an
    // out-of-sequence SYNC.
    let handshake: Vec<u8> = log
        .packets
        .iter()
        .filter(|p| p.in_handshake)
        .map(|p| p.kind)
        .collect();
    assert_eq!(handshake, [0, 1, 2]);
    assert!(log.out_of_sequence.is_empty(), "{:?}", log.out_of_sequence);
    assert!(!log.wedged, "a packet was split across writes");
    assert_eq!(log.bad_checksums, 0);
    // Then OPEN and ENABLE 1 (AMRISim's motors are off after an earlier client), and SIPs flowed.
    let after: Vec<u8> = log
        .packets
        .iter()
        .filter(|p| !p.in_handshake)
        .map(|p| p.kind)
        .collect();
    assert_eq!(&after[..2], &[1, 4], "{after:?}");
    assert!(log.sips >= 25, "{} SIPs in 4 s", log.sips);
    // The log names the robot and the sub-model it chose, at the default level.
    assert!(
        stderr.contains("robot connected: sub-model p2de"),
        "{stderr}"
    );
    assert!(stderr.contains("AMRISim"), "{stderr}");
    // Its CONFIG reply (a short packet, 57 of ARIA's 67 fields) is read and logged.
    assert!(
        stderr.contains("robot configuration (CONFIG packet)"),
        "{stderr}"
    );
    assert!(stderr.contains("firmware=S.0"), "{stderr}");
    // The last packet is CLOSE.
    assert_eq!(log.packets.last().map(|p| p.kind), Some(2));
    assert!(
        stdout.contains("robot link:        up the whole run"),
        "{stdout}"
    );
}

/// Polls `link` on the real clock for `d`, appending events.
fn run_link(link: &mut Link, clock: &Clock, d: Duration, events: &mut Vec<P2osEvent>) {
    let end = clock.now() + d;
    while clock.now() < end {
        link.poll(clock.now(), events);
        clock.sleep(Duration::from_millis(5));
    }
}

#[test]
fn the_link_reads_amrisim_odometry_and_sonar_in_p2de_units() {
    let peer = PeerServer::start(Peer::amrisim());
    let clock = Clock::real();
    let t = TcpTransport::connect(
        &peer.address(),
        Duration::from_secs(1),
        Duration::from_millis(500),
    )
    .unwrap();
    let mut link = Link::connect(
        Box::new(t),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let mut events = Vec::new();
    run_link(&mut link, &clock, Duration::from_millis(1500), &mut events);
    assert!(
        matches!(events.first(), Some(P2osEvent::Connected(id)) if id.subclass == "p2de"),
        "{:?}",
        events.first()
    );
    assert_eq!(link.model().name, "p2de");
    // 200 mm/s for 2 s, then stop and wait until the robot stands still.
    link.command(0.2, 0.0, clock.now()).unwrap();
    run_link(&mut link, &clock, Duration::from_secs(2), &mut events);
    link.command(0.0, 0.0, clock.now()).unwrap();
    run_link(&mut link, &clock, Duration::from_millis(1500), &mut events);
    let last = events
        .iter()
        .rev()
        .find_map(|e| match e {
            P2osEvent::Robot(u) => Some(*u),
            _ => None,
        })
        .unwrap();
    let log = peer.log();
    let (x_mm, _, _) = log.last_sip_odometry;
    // About 400 mm driven. The link's odometry is the peer's to within one position unit (0.969 mm)
    // and the truncation to it: with the P2DX's 0.84 it would read 13 % short.
    assert!(x_mm > 300.0, "the robot drove {x_mm} mm");
    assert!(
        (last.state.x_mm - x_mm).abs() <= 2.0 * 0.969,
        "link {} mm, robot {x_mm} mm",
        last.state.x_mm
    );
    // Sonar 0 looks at the left wall: the same range, to one range unit (0.268 mm).
    let s0 = link.sonar().get(0).and_then(|s| s.range_mm).unwrap();
    assert!(
        (s0 - log.last_sonar0_mm).abs() <= 0.268,
        "link {s0} mm, robot {} mm",
        log.last_sonar0_mm
    );
    link.shutdown(clock.now()).unwrap();
}

#[test]
fn a_silent_peer_fails_the_run_naming_the_address_and_what_was_heard() {
    let peer = PeerServer::start(Peer::Silent);
    let (code, stdout, stderr, took) = run_agvd(
        &peer.address(),
        30.0,
        &["--set", "link.connect_timeout_s=2"],
    );
    assert_eq!(code, 1, "{stdout}\n{stderr}");
    // It gives up at the connect timeout, not at the run's 30 s.
    assert!(took < Duration::from_secs(8), "{took:?}");
    let want = format!(
        "no robot completed the P2OS handshake on tcp://{} within 2.0 s (link.connect_timeout_s): heard nothing at all",
        peer.address()
    );
    assert!(stderr.contains(&want), "{stderr}");
    assert!(stdout.contains("NEVER CONNECTED"), "{stdout}");
    // It sent nothing but SYNC0 (and one CLOSE, for a robot left synced) to the silent peer.
    let kinds: Vec<u8> = peer.log().packets.iter().map(|p| p.kind).collect();
    assert!(kinds.iter().all(|k| *k == 0 || *k == 2), "{kinds:?}");
}

#[test]
fn a_peer_that_is_not_p2os_fails_the_run_saying_so() {
    let peer = PeerServer::start(Peer::Http);
    let (code, _, stderr, _) = run_agvd(
        &peer.address(),
        30.0,
        &["--set", "link.connect_timeout_s=2"],
    );
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("that are not P2OS"), "{stderr}");
    assert!(stderr.contains(&peer.address()), "{stderr}");
}

#[test]
fn a_peer_answering_out_of_sequence_fails_the_run_saying_so() {
    let peer = PeerServer::start(Peer::StuckSync1);
    let (code, _, stderr, _) = run_agvd(
        &peer.address(),
        30.0,
        &["--set", "link.connect_timeout_s=2"],
    );
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.contains("SYNC replies out of sequence (the last: type 1 while waiting for SYNC0"),
        "{stderr}"
    );
}

#[test]
fn nothing_listening_fails_the_run_after_the_timeout_with_the_os_error() {
    // A port with nothing behind it: bind one, note it, close it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let address = format!("127.0.0.1:{port}");
    let (code, _, stderr, _) = run_agvd(&address, 30.0, &["--set", "link.connect_timeout_s=1.5"]);
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.contains(&format!("tcp://{address} within 1.5 s")),
        "{stderr}"
    );
    assert!(stderr.contains("refused"), "{stderr}");
}

#[test]
fn a_link_lost_and_restored_is_a_degraded_run_exit_3() {
    let peer = PeerServer::start(Peer::Amrisim {
        rot_gain: 1.0,
        drop_after: Some(Duration::from_millis(2500)),
        stay_down: false,
    });
    let (code, stdout, stderr, _) = run_agvd(&peer.address(), 6.0, &[]);
    assert_eq!(code, 3, "{stdout}\n{stderr}");
    assert!(
        stdout.contains("robot link:        DEGRADED: lost 1 time, down"),
        "{stdout}"
    );
    assert!(stdout.contains("; up at the end"), "{stdout}");
    let log = peer.log();
    assert_eq!(log.accepted, 2);
    assert_eq!(log.session_begun_after_s.len(), 2);
}

#[test]
fn a_link_still_down_at_the_end_fails_the_run_exit_1() {
    let peer = PeerServer::start(Peer::Amrisim {
        rot_gain: 1.0,
        drop_after: Some(Duration::from_millis(2500)),
        stay_down: true,
    });
    let (code, stdout, stderr, _) = run_agvd(&peer.address(), 5.0, &[]);
    assert_eq!(code, 1, "{stdout}\n{stderr}");
    assert!(
        stdout.contains("DOWN AT THE END (the final stop did not reach the robot)"),
        "{stdout}"
    );
}

#[test]
fn identify_reports_the_amrisim_like_robots_unity_gain() {
    // AMRISim tracks RVEL with a static gain of about 1 (its Stage model ramps at 1.74 rad/s² and
    // reports whole deg/s); the peer here does the same. `agvd identify` over TCP must find k ≈ 1.
    let peer = PeerServer::start(Peer::amrisim());
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "identify",
            "--yes",
            "--cycles",
            "1",
            "--rot-accel",
            "99.7",
            "--set",
            "link.kind=\"tcp\"",
            "--set",
            &format!("link.tcp_address=\"{}\"", peer.address()),
            "--set",
            "camera.source=\"none\"",
            "--set",
            "control.mode=\"sonar-posture\"",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    let k: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("k = "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no k in {stdout}"));
    // Whole-degree rotVel in the SIPs: the settled rate reads 20 or 19 °/s of 20 (5 %).
    assert!((k - 1.0).abs() <= 0.05, "k = {k}\n{stdout}");
    // It turned the robot in place only: the peer's robot covered no distance.
    assert!(peer.log().distance_mm < 1.0, "{:?}", peer.log().distance_mm);
}
