//! The safety envelope (issue 7): commands rate-limited to the robot's acceleration limits, no
//! command older than its age limit reaches the robot, and the forward speed scaled down when the
//! fused covariance is large. The first two are checked at the robot: agvd's link port talks P2OS to
//! the emulator, and the emulator's commanded velocities are read back.

use std::time::Duration;

use agvd::clock::Time;
use agvd::config::SafetyConfig;
use agvd::daemon::robot::{LinkPort, SlewLimiter};
use agvd::p2os::emulator::{Emulator, EmulatorParams};
use agvd::p2os::link::{Link, LinkParams, P2osEvent};
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::{MockTransport, Transport, mock_pair};
use agvd::pipeline::{RobotPort, VelocityCommand};
use agvd::sonar::SonarParams;

mod faults_common;
use agvd::sim::emulated::EmulatedCorridor;

mod corridor_common;

/// agvd's link port connected to the emulator over the mock pair, stepped by hand.
struct Rig {
    port: LinkPort,
    emu: Emulator<EmulatedCorridor>,
    robot_end: MockTransport,
    t: Time,
}

impl Rig {
    fn new() -> Rig {
        let (link_end, mut robot_end, _ctl) = mock_pair();
        let mut emu = Emulator::new(
            corridor_common::corridor(0.0, 0.0),
            EmulatorParams::default(),
            Time::ZERO,
        );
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
        let mut t = Time::ZERO;
        let mut out = Vec::new();
        let mut connected = false;
        for _ in 0..300 {
            t += Duration::from_millis(10);
            let mut buf = [0u8; 2048];
            let n = robot_end.read(&mut buf, Duration::ZERO).unwrap_or(0);
            out.clear();
            emu.handle(t, &buf[..n], &mut out);
            let _ = robot_end.write_all(&out);
            let mut ev = Vec::new();
            link.poll(t, &mut ev);
            if ev.iter().any(|e| matches!(e, P2osEvent::Connected(_))) {
                connected = true;
                break;
            }
        }
        assert!(connected, "no connection within 3 s");
        let port = LinkPort::new(link, &SonarParams::default())
            .with_safety(&SafetyConfig::default(), Duration::from_millis(600));
        let mut rig = Rig {
            port,
            emu,
            robot_end,
            t,
        };
        rig.deliver();
        rig
    }

    /// The robot reads what the port wrote.
    fn deliver(&mut self) {
        let mut buf = [0u8; 2048];
        let n = self.robot_end.read(&mut buf, Duration::ZERO).unwrap_or(0);
        let mut out = Vec::new();
        self.emu.handle(self.t, &buf[..n], &mut out);
    }

    /// Sends `cmd` at `t` (ms after connecting) and returns the robot's commanded (VEL mm/s, RVEL
    /// deg/s counter-clockwise).
    fn send(&mut self, at: Time, cmd: VelocityCommand) -> (f64, f64) {
        self.t = at;
        self.port.command(at, &cmd);
        self.deliver();
        let s = self.emu.status();
        (s.target_v_mm_s, s.target_w_deg_s)
    }
}

fn drive(stamp: Time, v: f64, w: f64) -> VelocityCommand {
    VelocityCommand {
        stamp,
        speed_m_s: v,
        omega_rad_s: w,
    }
}

#[test]
fn commands_reach_the_robot_rate_limited_to_its_accelerations() {
    let mut rig = Rig::new();
    let t0 = rig.t;
    let tick = Duration::from_millis(200);
    // 0.2 m/s and ω = −1 rad/s (57.3 deg/s counter-clockwise) asked at once, every 200 ms.
    // Forward: 300 mm/s² × 0.2 s = 60 mm/s per tick; rotation: 100 deg/s² × 0.2 s = 20 deg/s.
    let want_v = [60.0, 120.0, 180.0, 200.0, 200.0];
    // RVEL is whole deg/s with the rounding error carried: 57.3 goes out as 57, 58, 57 ...
    let want_w = [20.0, 40.0, 57.0, 58.0, 57.0];
    for k in 0..5 {
        let at = t0 + tick * (k as u32 + 1);
        let (v, w) = rig.send(at, drive(at, 0.2, -1.0));
        assert_eq!((v, w), (want_v[k], want_w[k]), "tick {k}");
    }
    // Slowing down is limited by the deceleration: 200 → 140 mm/s.
    let at = t0 + tick * 6;
    assert_eq!(rig.send(at, drive(at, 0.0, -1.0)).0, 140.0);
    // A stop is never delayed.
    let at = t0 + tick * 7;
    assert_eq!(rig.send(at, VelocityCommand::stop(at)), (0.0, 0.0));
    // A command after a long gap moves no further than one max_step_ms step.
    let at = t0 + tick * 20;
    assert_eq!(rig.send(at, drive(at, 0.2, 0.0)).0, 60.0);
}

#[test]
fn a_command_older_than_its_age_limit_never_reaches_the_robot() {
    let mut rig = Rig::new();
    let t0 = rig.t;
    let at = t0 + Duration::from_millis(200);
    assert_eq!(rig.send(at, drive(at, 0.1, 0.0)).0, 60.0);
    // Handed over 2 s after its tick (a stalled control stage): refused, the robot is stopped.
    let late = at + Duration::from_secs(2);
    assert_eq!(rig.send(late, drive(at, 0.2, 0.0)), (0.0, 0.0));
    assert_eq!(rig.port.stale_refused(), 1);
    // Exactly at the limit it still goes (from rest again: one step).
    let at2 = late + Duration::from_millis(200);
    let v = rig
        .send(at2 + Duration::from_millis(600), drive(at2, 0.2, 0.0))
        .0;
    assert_eq!(v, 60.0);
    assert_eq!(rig.port.stale_refused(), 1);
}

#[test]
fn the_slew_limiter_starts_from_rest_and_passes_stops() {
    let mut s = SlewLimiter::new(&SafetyConfig::default());
    let t = Time::from_millis;
    let (v, w) = s.limit(t(0), 1.0, 1.0);
    assert!((v - 0.06).abs() < 1e-12 && (w - 20f64.to_radians()).abs() < 1e-12);
    let (v, _) = s.limit(t(100), 1.0, 1.0);
    assert!((v - 0.09).abs() < 1e-12, "{v}");
    assert_eq!(s.limit(t(200), 0.0, 0.0), (0.0, 0.0));
    assert_eq!(s.limited(), 2);
}

#[test]
fn forward_speed_is_scaled_down_with_the_fused_covariance() {
    // Sonar-only posture control with a sonar the filter is told to distrust (variance floor σ = 0.5 m)
    // and a fast-wandering state model: the fused lateral standard deviation settles near 0.2 m.
    let cfg = faults_common::config(
        "speed-scaling",
        30.0,
        "",
        &[
            "control.mode=\"sonar-posture\"",
            "fusion.sonar_floor_x=0.25",
            "fusion.process_noise_x=0.05",
        ],
    );
    let r = faults_common::run(cfg);
    r.assert_clean_end();
    let var = r.col("fused_lateral_var_m2");
    let speed = r.col("speed_cmd_m_s");
    let stop = r.flag("stop");
    let p = &r.cfg.controllers.speed;
    let nominal = r.cfg.control.forward_speed_m_s;
    // Hand form of the rule: full speed up to σ = 0.1 m, linearly down to 25 % at σ = 0.5 m.
    assert_eq!(
        (p.full_speed_std_x, p.min_speed_std_x, p.min_speed_fraction),
        (0.1, 0.5, 0.25)
    );
    let factor = |sd: f64| {
        if sd <= 0.1 {
            1.0
        } else if sd >= 0.5 {
            0.25
        } else {
            1.0 - 0.75 * (sd - 0.1) / 0.4
        }
    };
    let mut scaled = 0;
    let mut checked = 0;
    for i in 0..var.len() {
        let (Some(v), Some(s)) = (var[i], speed[i]) else {
            continue;
        };
        if stop[i] {
            continue;
        }
        let want = nominal * factor(v.sqrt());
        assert!(
            (s - want).abs() < 1e-9,
            "row {i}: speed {s}, want {want} (σ {})",
            v.sqrt()
        );
        checked += 1;
        scaled += usize::from(want < 0.9 * nominal);
    }
    let stops = stop.iter().filter(|&&s| s).count();
    assert!(
        checked > 100,
        "{checked} checked, {stops} stops of {}",
        var.len()
    );
    assert!(
        scaled > checked / 4,
        "only {scaled} of {checked} rows slowed down"
    );
}
