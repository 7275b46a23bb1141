//! The robot emulator (`agvd robot-sim`) against the byte sequences the real clients send, taken from
//! their sources (facts, not code) and written here as raw bytes, not built with agvd's encoder:
//! - ARIA (reedhedges/AriaCoda, `ArRobot::asyncConnectHandler`, `ArRobot::disconnect`, the state
//!   reflector, `ArRobotBatteryPacketReader`): "WMS2\r" before SYNC0 on serial, SYNC0/1/2, OPEN with an
//!   integer argument (`comInt(OPEN, 1)`), CONFIG 1 until a CONFIG packet arrives, BATTERYINFO 1
//!   (command 62), SETV/SETA/SETRV/SETRA from the CONFIG values, PULSE every 600 ms when idle, then
//!   ENABLE 0 and CLOSE 1; a robot left open is sent CLOSE 1 when its SIP answers the SYNC0;
//! - the ROS p2os driver (allenh1/p2os, `P2OSNode::Setup` and `Shutdown`): SYNC0/1/2, a bare OPEN, PULSE,
//!   SONAR 0, the PTZ camera's GETAUX and TTY2 packets, SETO with a lone argument-type byte, then STOP
//!   and a bare CLOSE.
//!
//! What a P2DX must do with them is the truth: echo each SYNC, answer SYNC2 with its name, class and
//! subclass, open on OPEN in either form, answer CONFIG with a CONFIG packet (decoded here by ARIA's field
//! list), ignore what it does not know without a reply, stream SIPs every 100 ms, start every connection
//! at odometry (0, 0, 0), and never echo a PULSE that comes between SYNC2 and OPEN.

use std::time::Duration;

use agvd::clock::Time;
use agvd::p2os::config_packet::ConfigPacket;
use agvd::p2os::emulator::{Emulator, EmulatorParams};
use agvd::p2os::packet::{Packet, StreamDecoder};
use agvd::p2os::sip::Sip;
use agvd::sim::emulated::EmulatedCorridor;

mod corridor_common;

const SYNC0: &[u8] = &[0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00];
const SYNC1: &[u8] = &[0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01];
const SYNC2: &[u8] = &[0xFA, 0xFB, 0x03, 0x02, 0x00, 0x02];
const PULSE: &[u8] = SYNC0;
/// ARIA's `comInt(OPEN, 1)` and `comInt(CLOSE, 1)`.
const ARIA_OPEN: &[u8] = &[0xFA, 0xFB, 0x06, 0x01, 0x3B, 0x01, 0x00, 0x02, 0x3B];
const ARIA_CLOSE: &[u8] = &[0xFA, 0xFB, 0x06, 0x02, 0x3B, 0x01, 0x00, 0x03, 0x3B];
const ARIA_CONFIG: &[u8] = &[0xFA, 0xFB, 0x06, 0x12, 0x3B, 0x01, 0x00, 0x13, 0x3B];
const ARIA_BATTERYINFO: &[u8] = &[0xFA, 0xFB, 0x06, 0x3E, 0x3B, 0x01, 0x00, 0x3F, 0x3B];
const SETV_2200: &[u8] = &[0xFA, 0xFB, 0x06, 0x06, 0x3B, 0x98, 0x08, 0x9E, 0x43];
const SETA_300: &[u8] = &[0xFA, 0xFB, 0x06, 0x05, 0x3B, 0x2C, 0x01, 0x31, 0x3C];
const SETA_M300: &[u8] = &[0xFA, 0xFB, 0x06, 0x05, 0x1B, 0x2C, 0x01, 0x31, 0x1C];
const SETRA_100: &[u8] = &[0xFA, 0xFB, 0x06, 0x17, 0x3B, 0x64, 0x00, 0x7B, 0x3B];
const ENABLE_1: &[u8] = &[0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B];
const ENABLE_0: &[u8] = &[0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x00, 0x00, 0x04, 0x3B];
const VEL_200: &[u8] = &[0xFA, 0xFB, 0x06, 0x0B, 0x3B, 0xC8, 0x00, 0xD3, 0x3B];
const VEL_0: &[u8] = &[0xFA, 0xFB, 0x06, 0x0B, 0x3B, 0x00, 0x00, 0x0B, 0x3B];
const RVEL_M30: &[u8] = &[0xFA, 0xFB, 0x06, 0x15, 0x1B, 0x1E, 0x00, 0x33, 0x1B];
/// The ROS driver's forms.
const SONAR_0: &[u8] = &[0xFA, 0xFB, 0x06, 0x1C, 0x3B, 0x00, 0x00, 0x1C, 0x3B];
const GETAUX_0: &[u8] = &[0xFA, 0xFB, 0x06, 0x2B, 0x3B, 0x00, 0x00, 0x2B, 0x3B];
const TTY2_PTZ_POWER_ON: &[u8] = &[
    0xFA, 0xFB, 0x0C, 0x2A, 0x2B, 0x07, 0xFF, 0x30, 0x30, 0x00, 0xA0, 0x31, 0xEF, 0x94, 0xE9,
];
const ROS_SETO: &[u8] = &[0xFA, 0xFB, 0x04, 0x07, 0x3B, 0x07, 0x3B];
const STOP: &[u8] = &[0xFA, 0xFB, 0x03, 0x1D, 0x00, 0x1D];

/// The emulator and its clock, fed with raw client bytes.
struct Robot {
    emu: Emulator<EmulatedCorridor>,
    t: Time,
}

impl Robot {
    fn new() -> Robot {
        Robot {
            emu: Emulator::new(
                corridor_common::corridor(0.0, 0.0),
                EmulatorParams::default(),
                Time::ZERO,
            ),
            t: Time::ZERO,
        }
    }

    /// Sends `bytes` now; returns what the robot answered at once.
    fn send(&mut self, bytes: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        self.emu.handle(self.t, bytes, &mut out);
        out
    }

    /// Lets `ms` pass in 10 ms steps; returns everything the robot sent meanwhile.
    fn wait(&mut self, ms: u64) -> Vec<u8> {
        let mut out = Vec::new();
        for _ in 0..ms / 10 {
            self.t += Duration::from_millis(10);
            self.emu.handle(self.t, &[], &mut out);
        }
        out
    }
}

fn packets(b: &[u8]) -> Vec<Packet> {
    let mut d = StreamDecoder::default();
    let p: Vec<Packet> = d.decode(Time::ZERO, b).collect();
    assert_eq!(d.stats().dropped(), 0, "the robot sent a bad packet");
    p
}

fn sips(b: &[u8]) -> Vec<Sip> {
    packets(b)
        .iter()
        .filter(|p| p.kind() == 0x32 || p.kind() == 0x33)
        .map(|p| Sip::decode(p).unwrap())
        .collect()
}

fn handshake(r: &mut Robot) {
    assert_eq!(r.send(SYNC0), SYNC0);
    assert_eq!(r.send(SYNC1), SYNC1);
    let reply = packets(&r.send(SYNC2));
    assert_eq!(reply.len(), 1);
    assert_eq!(reply[0].kind(), 2);
    assert_eq!(reply[0].data(), b"agvd-sim\0Pioneer\0P2DX\0");
}

#[test]
fn aria_connects_configures_drives_disconnects_and_reconnects() {
    let mut r = Robot::new();
    // Serial: ARIA's "WMS2\r" for an old radio modem comes first; the robot skips it, silently.
    assert!(r.send(b"WMS2\r").is_empty());
    handshake(&mut r);
    // ARIA sleeps one cycle, then OPEN with its integer argument.
    assert!(r.wait(100).is_empty());
    assert!(r.send(ARIA_OPEN).is_empty());
    assert!(r.emu.status().open);
    // CONFIG 1: a CONFIG packet (type 0x20) with the P2DX's values, read by ARIA's field list.
    let reply = packets(&r.send(ARIA_CONFIG));
    assert_eq!(reply.len(), 1);
    let c = ConfigPacket::decode(&reply[0]).unwrap();
    assert_eq!(
        (c.robot_type.as_str(), c.subtype.as_str()),
        ("Pioneer", "P2DX")
    );
    assert_eq!((c.sip_cycle_time, c.watchdog), (100, 2000));
    // Non-zero maxima, so that ARIA does not fall back ("setAbsoluteMaxLatVel: given a value <= 0").
    assert_eq!((c.trans_vel_top, c.rot_vel_top), (2200, 500));
    assert_eq!(
        (c.trans_accel, c.trans_decel, c.rot_accel, c.rot_decel),
        (300, 300, 100, 100)
    );
    assert!(
        !c.autobaud(),
        "a P2OS-era P2DX at 9600 baud does not switch"
    );
    // BATTERYINFO 1 (62): no battery packet on a P2DX, and no echo.
    assert!(r.send(ARIA_BATTERYINFO).is_empty());
    // The first cycle's SETV, SETA ±, SETRA from the CONFIG values: accepted, nothing answered.
    for p in [SETV_2200, SETA_300, SETA_M300, SETRA_100] {
        assert!(r.send(p).is_empty());
    }
    assert_eq!(r.emu.stats().bad_commands, 0, "{:?}", r.emu.stats());
    // A SIP every 100 ms, so that ARIA's reader never times out (it waits 200 ms).
    let s = sips(&r.wait(1000));
    assert!((9..=11).contains(&s.len()), "{} SIPs in 1 s", s.len());
    // 16 of 16 sonars reported within 4 SIPs (each array reads one disc per 40 ms).
    let mut seen = [false; 16];
    for sip in &s[..4] {
        for rd in sip.sonar.as_slice() {
            seen[usize::from(rd.number)] = true;
        }
    }
    assert!(seen.iter().all(|x| *x), "{seen:?}");
    // ENABLE 1, VEL 200: 200 mm/s on both wheels once the 300 mm/s² ramp is done (0.67 s).
    r.send(ENABLE_1);
    r.send(VEL_200);
    // Idle keep-alive: a PULSE while open is no SYNC, nothing is echoed.
    r.wait(500);
    assert!(packets(&r.send(PULSE)).is_empty());
    let s = sips(&r.wait(1000));
    let last = s.last().unwrap();
    assert_eq!((last.left_vel_raw, last.right_vel_raw), (200, 200));
    assert!(last.motors_enabled());
    // ARIA's disconnect: ENABLE 0, 100 ms, CLOSE 1, 1 s: the robot closes, the SIPs stop.
    r.send(ENABLE_0);
    r.wait(100);
    r.send(ARIA_CLOSE);
    assert!(!r.emu.status().open);
    assert!(sips(&r.wait(1000)).is_empty());
    // A second connection from the same process starts again at odometry (0, 0, 0).
    assert!(r.emu.status().x_mm > 200.0, "{:?}", r.emu.status());
    handshake(&mut r);
    r.wait(100);
    r.send(ARIA_OPEN);
    let s = sips(&r.wait(200));
    assert!(!s.is_empty());
    assert_eq!((s[0].x_raw, s[0].y_raw, s[0].th_raw), (0, 0, 0));
}

#[test]
fn a_pulse_between_sync2_and_open_is_ignored_not_echoed() {
    let mut r = Robot::new();
    handshake(&mut r);
    // Between SYNC2 and OPEN a PULSE has the bytes of SYNC0: a robot that echoed it would send ARIA a
    // type-0 packet ("No packet handler wanted packet with ID: 0x0") and lose the handshake.
    assert!(r.send(PULSE).is_empty());
    assert!(r.send(ARIA_CONFIG).len() > 6, "CONFIG answered before OPEN");
    assert!(r.send(ARIA_OPEN).is_empty());
    assert!(r.emu.status().open);
    assert!(!sips(&r.wait(200)).is_empty());
}

#[test]
fn aria_recovers_a_robot_left_open() {
    let mut r = Robot::new();
    handshake(&mut r);
    r.send(ARIA_OPEN);
    r.send(ENABLE_1);
    r.send(VEL_200);
    r.wait(1000);
    // A new ARIA process: its SYNC0 is a PULSE to the open robot, which keeps streaming; ARIA sees the
    // 0x32 SIP instead of a SYNC0 reply and sends CLOSE 1, then SYNC0 again.
    let out = r.send(SYNC0);
    assert!(
        packets(&out).is_empty(),
        "an open robot does not echo SYNC0"
    );
    assert!(!sips(&r.wait(100)).is_empty());
    assert!(r.send(ARIA_CLOSE).is_empty());
    assert!(!r.emu.status().open);
    assert!(sips(&r.wait(500)).is_empty());
    handshake(&mut r);
}

#[test]
fn the_ros_driver_connects_sets_up_drives_and_shuts_down() {
    let mut r = Robot::new();
    handshake(&mut r);
    // A bare OPEN, 200 ms, PULSE, 200 ms.
    assert!(r.send(SYNC1).is_empty());
    assert!(r.emu.status().open);
    r.wait(200);
    assert!(packets(&r.send(PULSE)).is_empty());
    r.wait(200);
    // SONAR 0: the SIPs carry no readings any more.
    r.send(SONAR_0);
    r.wait(100);
    assert!(sips(&r.wait(300)).iter().all(|s| s.sonar.is_empty()));
    // The PTZ camera set-up (GETAUX, TTY2): not a P2DX command; no reply, the robot carries on.
    assert!(r.send(GETAUX_0).is_empty());
    assert!(r.send(TTY2_PTZ_POWER_ON).is_empty());
    assert!(!sips(&r.wait(300)).is_empty());
    // Drive a little, then SETO as the driver builds it (the type byte, no value): odometry to 0.
    r.send(ENABLE_1);
    r.send(VEL_200);
    r.send(RVEL_M30);
    r.wait(1500);
    assert!(r.emu.status().x_mm > 50.0);
    r.send(ROS_SETO);
    let s = sips(&r.wait(100));
    assert!(
        s.last().unwrap().x_raw <= 30,
        "SETO did not reset the odometry: {:?}",
        s.last()
    );
    // Shutdown: STOP, 200 ms, a bare CLOSE.
    r.send(VEL_0);
    r.send(STOP);
    assert_eq!(r.emu.status().target_v_mm_s, 0.0);
    assert_eq!(r.emu.status().target_w_deg_s, 0.0);
    r.wait(200);
    r.send(SYNC2);
    assert!(!r.emu.status().open);
    assert!(sips(&r.wait(500)).is_empty());
}
