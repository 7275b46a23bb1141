//! A second SIGINT exits at once, but first the robot is stopped and its motors disabled.
//!
//! The graph runs on the real clock with the real P2OS link over the in-process mock transport to the
//! P2OS robot emulator (a thread of its own). The control stage hangs in a tick while the robot drives,
//! so the first signal's safe stop cannot finish (the link would give control a 1 s grace). The second
//! signal, 50 ms later, must have the robot stopped before the process "exits": the injected exit
//! takes a snapshot of what the robot has received at that moment, decoded by the hand-written
//! decoder of `p2os_wire`, and of the emulator's state. This is the only test in its binary, because
//! signal handlers are process-wide.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agvd::clock::{Clock, Time};
use agvd::daemon::robot::LinkPort;
use agvd::daemon::signals::{self, LAST_STOP_WAIT};
use agvd::p2os::emulator::{Emulator, EmulatorParams, EmulatorStatus};
use agvd::p2os::link::{Link, LinkParams};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::{MockTransport, Transport, mock_pair};
use agvd::pipeline::{Controller, Parts, RobotSample, Settings, TickInputs, VelocityCommand, run};
use agvd::pipeline::{SinkError, TelemetryRow};
use agvd::runtime::stage::{Ctx, StopReason};
use agvd::sonar::SonarParams;

mod p2os_wire;
use agvd::sim::emulated::EmulatedCorridor;
use p2os_wire as wire;

mod corridor_common;

/// The robot's side of the mock line: the emulator and every byte it read.
struct RobotSide {
    end: MockTransport,
    emu: Emulator<EmulatedCorridor>,
    rx: Vec<u8>,
    out: Vec<u8>,
}

impl RobotSide {
    /// Reads what the link sent and answers it.
    fn step(&mut self, now: Time) {
        let mut buf = [0u8; 2048];
        let n = self.end.read(&mut buf, Duration::ZERO).unwrap_or(0);
        self.rx.extend_from_slice(&buf[..n]);
        self.out.clear();
        self.emu.handle(now, &buf[..n], &mut self.out);
        if !self.out.is_empty() {
            let _ = self.end.write_all(&self.out);
        }
    }
}

/// Drives at 0.2 m/s once the robot reports; after `hang_after` ticks with the robot driving, it hangs
/// in `tick` until `release` (a control stage stuck in its maths).
struct HangingControl {
    driving_ticks: u32,
    hang_after: u32,
    hung: Arc<AtomicBool>,
    release: Arc<AtomicBool>,
}

impl Controller for HangingControl {
    fn on_robot(&mut self, _sample: &RobotSample) {}
    fn tick(&mut self, inputs: &TickInputs, _row: &mut TelemetryRow) -> VelocityCommand {
        if inputs.robot.is_some() {
            self.driving_ticks += 1;
        }
        if self.driving_ticks > self.hang_after {
            self.hung.store(true, Ordering::Release);
            while !self.release.load(Ordering::Acquire) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        VelocityCommand {
            stamp: inputs.now,
            speed_m_s: if inputs.robot.is_some() { 0.2 } else { 0.0 },
            omega_rad_s: 0.0,
        }
    }
}

/// What the robot had received when the process would have exited.
struct AtExit {
    code: i32,
    at: Instant,
    cmds: Vec<wire::Cmd>,
    status: EmulatorStatus,
}

#[test]
fn a_second_signal_stops_the_robot_before_it_exits() {
    let clock = Clock::real();
    let ctx = Ctx::new(clock.clone());
    let (link_end, robot_end, _ctl) = mock_pair();
    let link = Link::connect(
        Box::new(link_end),
        &RobotConfig::default(),
        &LinkParams::default(),
        clock.now(),
    );
    let port = LinkPort::new(link, &SonarParams::default());
    let side = Arc::new(Mutex::new(RobotSide {
        end: robot_end,
        emu: Emulator::new(
            corridor_common::corridor(0.0, 0.0),
            EmulatorParams::default(),
            clock.now(),
        ),
        rx: Vec::new(),
        out: Vec::new(),
    }));
    let robot_done = Arc::new(AtomicBool::new(false));
    let robot = {
        let side = side.clone();
        let done = robot_done.clone();
        let clock = clock.clone();
        std::thread::spawn(move || {
            while !done.load(Ordering::Acquire) {
                side.lock().unwrap().step(clock.now());
                std::thread::sleep(Duration::from_millis(5));
            }
        })
    };

    // The process exit, injected: a snapshot of the robot at that instant.
    let at_exit: Arc<Mutex<Option<AtExit>>> = Arc::default();
    let guard = {
        let side = side.clone();
        let at_exit = at_exit.clone();
        let clock = clock.clone();
        signals::install_with(ctx.stop.clone(), move |code| {
            let at = Instant::now();
            let mut s = side.lock().unwrap();
            // The bytes already written by the link reach the robot.
            s.step(clock.now());
            *at_exit.lock().unwrap() = Some(AtExit {
                code,
                at,
                cmds: wire::decode(&s.rx),
                status: s.emu.status(),
            });
        })
        .unwrap()
    };

    let hung = Arc::new(AtomicBool::new(false));
    let release = Arc::new(AtomicBool::new(false));
    let parts = Parts {
        camera: None,
        flow: Box::new(NoFrames),
        lines: Box::new(NoFrames),
        robot: Box::new(port),
        controller: Box::new(HangingControl {
            driving_ticks: 0,
            hang_after: 5,
            hung: hung.clone(),
            release: release.clone(),
        }),
        telemetry: Box::new(NoSink),
        truth: None,
        extra: Vec::new(),
    };
    let settings = Settings {
        duration: Some(Duration::from_secs(30)),
        ..Settings::default()
    };
    let graph = std::thread::spawn(move || run(ctx, &settings, parts));

    let waited = Instant::now();
    while !hung.load(Ordering::Acquire) {
        assert!(
            waited.elapsed() < Duration::from_secs(10),
            "control never hung"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let driving = wire::decode(&side.lock().unwrap().rx);
    assert!(wire::drove(&driving), "not driving: {driving:?}");
    assert!(side.lock().unwrap().emu.status().motors_enabled);

    // SAFETY: raise only sends a signal to this thread; the handlers are signal-hook's.
    unsafe { libc::raise(libc::SIGINT) };
    std::thread::sleep(Duration::from_millis(50));
    let second = Instant::now();
    // SAFETY: as above.
    unsafe { libc::raise(libc::SIGINT) };
    let waited = Instant::now();
    while at_exit.lock().unwrap().is_none() {
        assert!(
            waited.elapsed() < Duration::from_secs(5),
            "the second signal did not exit"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let exit = at_exit.lock().unwrap().take().unwrap();

    // Let the graph finish before asserting, so a failure does not leave threads behind.
    release.store(true, Ordering::Release);
    let report = graph.join().unwrap().unwrap();
    robot_done.store(true, Ordering::Release);
    robot.join().unwrap();
    drop(guard);

    assert_eq!(exit.code, 128 + libc::SIGINT);
    // At once: well before the link's 1 s grace for control would have stopped the robot anyway,
    // and about LAST_STOP_WAIT at most (a loaded machine gets some slack).
    let took = exit.at.duration_since(second);
    assert!(
        took < LAST_STOP_WAIT + Duration::from_millis(400),
        "exit {took:?} after the second signal"
    );
    let open = exit
        .cmds
        .iter()
        .rposition(|c| c.num == wire::OPEN)
        .expect("the robot was opened");
    let (stop, disable) = wire::final_stop(&exit.cmds, open).unwrap_or_else(|| {
        panic!(
            "no stop and ENABLE 0 before the exit; the robot received {:?}",
            &exit.cmds[open..]
        )
    });
    assert!(stop < disable);
    assert!(
        !exit.status.motors_enabled && exit.status.target_v_mm_s == 0.0,
        "{:?}",
        exit.status
    );
    assert_eq!(report.reason, Some(StopReason::Signal(libc::SIGINT)));
}

struct NoFrames;

impl<T> agvd::pipeline::FrameEstimator<T> for NoFrames
where
    T: Send,
{
    fn process(&mut self, _frame: &agvd::vision::Frame) -> T {
        unreachable!("no camera in this run")
    }
}

struct NoSink;

impl agvd::pipeline::TelemetrySink for NoSink {
    fn write(&mut self, _row: &TelemetryRow) -> Result<(), SinkError> {
        Ok(())
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}
