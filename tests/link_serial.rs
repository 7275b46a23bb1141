//! agvd's serial transport end to end through a pseudo-terminal pair (`serialport::TTYPort::pair()`):
//! the emulator on the master side, the link on the slave, in real time. Connect, drive, read sonar;
//! then the robot goes silent (a dead cable): the loss is seen within 1 s; when it talks again it is
//! still open, so the link must CLOSE it, resync, and stop it before any new motion; shutdown last.

mod link_common;

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use agvd::clock::Clock;
use agvd::p2os::ClientCommand;
use agvd::p2os::emulator::{Emulator, EmulatorParams};
use agvd::p2os::link::{Link, LinkParams, LossReason, P2osEvent};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::SerialTransport;
use agvd::sonar::{SonarParams, estimate};
use link_common::{SHUTDOWN, enable_positions, last_robot_update, poll_for, poll_until};
use serialport::SerialPort;

mod corridor_common;

#[test]
fn pty_connect_drive_sonar_silence_resync_shutdown() {
    let (mut master, slave) = serialport::TTYPort::pair().unwrap();
    master.set_timeout(Duration::from_millis(5)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let mute = Arc::new(AtomicBool::new(false));
    let robot = {
        let (stop, mute) = (stop.clone(), mute.clone());
        std::thread::spawn(move || {
            let clock = Clock::real();
            let mut emu = Emulator::new(
                corridor_common::corridor(-0.15, 0.0),
                EmulatorParams::default(),
                clock.now(),
            );
            emu.set_logging(true);
            let mut buf = [0u8; 512];
            let mut out = Vec::new();
            while !stop.load(Ordering::SeqCst) {
                let n = match master.read(&mut buf) {
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
                    Err(_) => {
                        // The slave side is closed for a moment (the link reopening it).
                        std::thread::sleep(Duration::from_millis(5));
                        0
                    }
                };
                let muted = mute.load(Ordering::SeqCst);
                out.clear();
                emu.handle(clock.now(), if muted { &[] } else { &buf[..n] }, &mut out);
                if !muted && !out.is_empty() {
                    let _ = master.write_all(&out);
                }
            }
            emu
        })
    };

    let clock = Clock::real();
    let transport = SerialTransport::from_port(Box::new(slave), Duration::from_millis(500));
    assert!(transport_is_pty(&transport));
    let mut link = Link::connect(
        Box::new(transport),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let mut all = Vec::new();
    let t0 = clock.now();
    let c = poll_until(&mut link, &clock, Duration::from_secs(5), &mut all, |e| {
        matches!(e, P2osEvent::Connected(_))
    })
    .expect("no connection over the pty");
    println!("pty: connected in {:?}", c.saturating_since(t0));

    // Drive: 0.15 m/s turning gently left (the paper's ω < 0 is counter-clockwise).
    let m = link.command(0.15, -0.05, clock.now()).unwrap();
    assert_eq!((m.vel_mm_s, m.rvel_deg_s), (150, 3));
    poll_for(&mut link, &clock, Duration::from_millis(1200), &mut all);
    let last = last_robot_update(&all).unwrap();
    assert!((last.state.v_mm_s - 150.0).abs() <= 1.0, "{:?}", last.state);
    assert!(last.state.omega_ccw_rad_s > 0.04, "{:?}", last.state);
    // Sonar: every side transducer read, and the posture estimate near the world's.
    link.command(0.0, 0.0, clock.now()).unwrap();
    poll_for(&mut link, &clock, Duration::from_millis(1000), &mut all);
    let e = estimate(link.sonar(), clock.now(), &SonarParams::default()).expect("sonar valid");
    assert!((e.x_tilde_m + 0.15).abs() < 0.02, "{e:?}");
    assert!(e.theta_rad < -0.01, "{e:?}"); // turned left: heading toward the left wall

    // The robot goes silent: the loss within 1 s.
    link.command(0.2, 0.0, clock.now()).unwrap();
    poll_for(&mut link, &clock, Duration::from_millis(300), &mut all);
    mute.store(true, Ordering::SeqCst);
    let muted = clock.now();
    let lost = poll_until(&mut link, &clock, Duration::from_secs(2), &mut all, |e| {
        matches!(
            e,
            P2osEvent::Lost {
                reason: LossReason::Silence,
                ..
            }
        )
    })
    .expect("silence not detected");
    let detect = lost.saturating_since(muted);
    println!("pty: silence detected after {detect:?}");
    assert!(detect < Duration::from_secs(1), "{detect:?}");
    // It talks again, still open and streaming: CLOSE, resync, stop first.
    std::thread::sleep(Duration::from_millis(200));
    mute.store(false, Ordering::SeqCst);
    let back = poll_until(&mut link, &clock, Duration::from_secs(8), &mut all, |e| {
        matches!(e, P2osEvent::Reconnected(_))
    })
    .expect("no reconnect over the pty");
    println!(
        "pty: reconnected {:?} after the loss",
        back.saturating_since(lost)
    );
    assert!(link.stats().closes_during_sync >= 1, "{:?}", link.stats());
    link.shutdown(clock.now()).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    stop.store(true, Ordering::SeqCst);
    let mut emu = robot.join().unwrap();
    let log: Vec<ClientCommand> = emu.take_log().into_iter().map(|(_, c)| c).collect();
    let enables = enable_positions(&log);
    assert_eq!(enables.len(), 2, "{log:?}");
    let after = &log[enables[1]..];
    assert!(
        !after.contains(&ClientCommand::Vel(200)),
        "stale command replayed: {after:?}"
    );
    assert_eq!(&log[log.len() - SHUTDOWN.len()..], &SHUTDOWN);
    assert!(!emu.status().open);
}

fn transport_is_pty(t: &SerialTransport) -> bool {
    use agvd::p2os::transport::Transport;
    t.describe().starts_with("serial:/dev/pts/")
}

#[test]
fn serve_pty_serves_a_link_that_opens_the_path() {
    use agvd::p2os::emulator::serve_pty;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            serve_pty(
                EmulatorParams::default(),
                corridor_common::corridor(0.0, 0.0),
                stop,
                |path| {
                    let _ = tx.send(path.to_string());
                },
            )
        })
    };
    let path = rx.recv_timeout(Duration::from_secs(5)).unwrap();
    assert!(path.starts_with("/dev/pts/"), "{path}");
    let transport = SerialTransport::open(&path, 9600, Duration::from_millis(500)).unwrap();
    let clock = Clock::real();
    let mut link = Link::connect(
        Box::new(transport),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let mut all = Vec::new();
    poll_until(&mut link, &clock, Duration::from_secs(5), &mut all, |e| {
        matches!(e, P2osEvent::Robot(_))
    })
    .expect("no SIP over serve_pty");
    assert_eq!(link.robot_id().unwrap().name, "agvd-sim");
    link.shutdown(clock.now()).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::SeqCst);
    let stats = server.join().unwrap().unwrap();
    assert_eq!(stats.opens, 1);
    assert!(stats.sips >= 1);
}
