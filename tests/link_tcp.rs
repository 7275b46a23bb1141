//! agvd's link against its own robot emulator served over TCP on loopback (as `agvd robot-sim` does), in
//! real time: connect, drive, read sonar, then the server closes the socket mid-run: the loss must be
//! seen within 1 s, the link must reconnect, and the robot must be stopped before any new motion (the
//! stale command is never replayed).

mod link_common;

use std::time::Duration;

use agvd::clock::Clock;
use agvd::p2os::ClientCommand;
use agvd::p2os::emulator::{Emulator, EmulatorParams, RobotServer};
use agvd::p2os::link::{Link, LinkParams, LossReason, P2osEvent};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::TcpTransport;
use agvd::sonar::{SonarParams, estimate};
use link_common::{SHUTDOWN, enable_positions, last_robot_update, poll_for, poll_until};

mod corridor_common;

#[test]
fn tcp_connect_drive_sonar_socket_close_reconnect() {
    let server = RobotServer::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let addr = server.local_addr();
    let ctl = server.control();
    let robot = std::thread::spawn(move || {
        let clock = Clock::real();
        let mut emu = Emulator::new(
            corridor_common::corridor(0.2, 0.0),
            EmulatorParams::default(),
            clock.now(),
        );
        emu.set_logging(true);
        server.run(&mut emu, &clock).unwrap();
        emu
    });

    let clock = Clock::real();
    let transport = TcpTransport::connect(
        &format!("tcp://{addr}"),
        Duration::from_secs(1),
        Duration::from_secs(1),
    )
    .unwrap();
    let mut link = Link::connect(
        Box::new(transport),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let mut all = Vec::new();
    let t0 = clock.now();
    let connected = poll_until(&mut link, &clock, Duration::from_secs(5), &mut all, |e| {
        matches!(e, P2osEvent::Connected(_))
    })
    .expect("no connection to robot-sim");
    println!("connected in {:?}", connected.saturating_since(t0));
    assert_eq!(link.robot_id().unwrap().subclass, "P2DX");

    // Drive straight at 0.2 m/s for 1.5 s; the sonar sees the 0.2 m offset all along.
    link.command(0.2, 0.0, clock.now()).unwrap();
    poll_for(&mut link, &clock, Duration::from_millis(1500), &mut all);
    let e = estimate(link.sonar(), clock.now(), &SonarParams::default()).expect("sonar valid");
    assert!((e.x_tilde_m - 0.2).abs() < 0.005, "{e:?}");
    assert!(e.theta_rad.abs() < 0.01, "{e:?}");
    let last = last_robot_update(&all).unwrap();
    assert!((last.state.v_mm_s - 200.0).abs() <= 1.0, "{:?}", last.state);
    // 300 mm/s² to 200 mm/s then cruising: at least 150 mm covered (odometry x is forward).
    assert!(last.state.x_mm > 150.0, "{:?}", last.state);

    // The server closes the socket mid-run.
    ctl.kick();
    let kicked = clock.now();
    let lost = poll_until(&mut link, &clock, Duration::from_secs(2), &mut all, |e| {
        matches!(e, P2osEvent::Lost { .. })
    })
    .expect("loss not detected");
    let detect = lost.saturating_since(kicked);
    println!("socket close detected after {detect:?}");
    assert!(detect < Duration::from_secs(1), "{detect:?}");
    assert!(all.iter().any(|(_, e)| matches!(
        e,
        P2osEvent::Lost {
            reason: LossReason::Closed,
            ..
        }
    )));
    assert!(link.command(0.3, 0.0, clock.now()).is_none());
    let back = poll_until(&mut link, &clock, Duration::from_secs(5), &mut all, |e| {
        matches!(e, P2osEvent::Reconnected(_))
    })
    .expect("no reconnect");
    println!(
        "reconnected {:?} after the loss",
        back.saturating_since(lost)
    );
    assert_eq!(link.motion(), None);
    // New motion only when asked.
    poll_for(&mut link, &clock, Duration::from_millis(300), &mut all);
    link.command(0.1, 0.0, clock.now()).unwrap();
    poll_for(&mut link, &clock, Duration::from_millis(500), &mut all);
    link.shutdown(clock.now()).unwrap();
    // Give the server a moment to read the shutdown bytes before stopping it.
    std::thread::sleep(Duration::from_millis(100));
    ctl.stop();
    let mut emu = robot.join().unwrap();
    assert_eq!(ctl.clients(), 2);
    assert_eq!(emu.stats().opens, 2);
    assert_eq!(emu.stats().watchdog_trips, 0);
    let log: Vec<ClientCommand> = emu.take_log().into_iter().map(|(_, c)| c).collect();
    let enables = enable_positions(&log);
    assert_eq!(enables.len(), 2, "{log:?}");
    let after = &log[enables[1]..];
    let first_vel = after.iter().find(|c| matches!(c, ClientCommand::Vel(_)));
    assert_eq!(first_vel, Some(&ClientCommand::Vel(0)), "{after:?}");
    assert!(
        !after.contains(&ClientCommand::Vel(200)),
        "stale command replayed: {after:?}"
    );
    assert!(after.contains(&ClientCommand::Vel(100)));
    assert_eq!(&log[log.len() - SHUTDOWN.len()..], &SHUTDOWN);
    let st = link.stats();
    assert_eq!((st.connects, st.losses), (2, 1));
    assert_eq!(st.decode.dropped(), 0, "{st:?}");
}

#[test]
fn serve_tcp_serves_until_stopped_and_reports_a_busy_port() {
    use agvd::p2os::emulator::{ServerError, serve_tcp};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    // A port in use is an error naming the address.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let r = serve_tcp(
        addr,
        EmulatorParams::default(),
        corridor_common::corridor(0.0, 0.0),
        stop.clone(),
    );
    match r {
        Err(e @ ServerError::Listen { .. }) => assert!(e.to_string().contains(&addr.to_string())),
        other => panic!("{other:?}"),
    }
    drop(busy);
    // Free now: serve it, connect agvd's link, then stop.
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            serve_tcp(
                addr,
                EmulatorParams::default(),
                corridor_common::corridor(0.0, 0.0),
                stop,
            )
        })
    };
    let clock = Clock::real();
    let mut transport = None;
    for _ in 0..100 {
        if let Ok(t) = TcpTransport::connect(
            &addr.to_string(),
            Duration::from_millis(200),
            Duration::from_secs(1),
        ) {
            transport = Some(t);
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut link = Link::connect(
        Box::new(transport.expect("robot-sim not listening")),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let mut all = Vec::new();
    poll_until(&mut link, &clock, Duration::from_secs(5), &mut all, |e| {
        matches!(e, P2osEvent::Robot(_))
    })
    .expect("no SIP from serve_tcp");
    link.shutdown(clock.now()).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::SeqCst);
    let stats = server.join().unwrap().unwrap();
    assert_eq!(stats.opens, 1);
    assert!(stats.sips >= 1);
}

#[test]
fn a_link_started_before_the_simulator_connects_when_it_comes_up() {
    // Pick a free port, then leave it closed for a while.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let transport = TcpTransport::unconnected(
        &format!("tcp://{addr}"),
        Duration::from_millis(200),
        Duration::from_secs(1),
    )
    .unwrap();
    let clock = Clock::real();
    let mut link = Link::connect(
        Box::new(transport),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let mut all = Vec::new();
    assert!(
        poll_until(
            &mut link,
            &clock,
            Duration::from_millis(600),
            &mut all,
            |_| true
        )
        .is_none()
    );
    assert!(link.stats().reopen_failures >= 1, "{:?}", link.stats());
    let server = RobotServer::bind(addr).unwrap();
    let ctl = server.control();
    let robot = std::thread::spawn(move || {
        let clock = Clock::real();
        let mut emu = Emulator::new(
            corridor_common::corridor(0.0, 0.0),
            EmulatorParams::default(),
            clock.now(),
        );
        server.run(&mut emu, &clock).unwrap();
    });
    // The backoff reached at most 1 s by now: connected within a few seconds.
    let c = poll_until(&mut link, &clock, Duration::from_secs(5), &mut all, |e| {
        matches!(e, P2osEvent::Connected(_))
    });
    ctl.stop();
    robot.join().unwrap();
    assert!(c.is_some(), "{:?}", link.stats());
}
