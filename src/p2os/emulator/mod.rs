//! The robot side of P2OS as a library component: a Pioneer 2-DX microcontroller emulator.
//!
//! It answers the handshake like a P2DX (SYNC0/1 echoed, SYNC2 answered with name, `Pioneer`, `P2DX`),
//! after OPEN streams a SIP every `sip_period_ms`, fires each of its two sonar arrays one disc per
//! `sonar_period_ms` and reports only the readings new since the last SIP, obeys VEL, RVEL, ENABLE,
//! SONAR, STOP, E_STOP, SETA/SETRA, SETO and CLOSE with acceleration limits, stops the drives when its
//! watchdog expires and resumes on the next packet, and drops bad packets silently (counted). Motion and
//! sonar ranges come from a pluggable [`Environment`] (the simulator's corridor is one: `sim::emulated`; this
//! module knows no corridor).
//!
//! Sans-IO and driven by `Time`: [`Emulator::handle`] advances to `now` and takes client bytes,
//! appending the robot's bytes to an output buffer. [`RobotServer`] / [`serve_tcp`] serve it over TCP on
//! the real clock, one client at a time, as MobileSim and AMRISim do on port 8101.
//!
//! Here: the [`Environment`] trait, the parameters, the state and its accessors; what each command
//! does in `obey.rs`, time, motion, sonar and SIPs in `motion.rs`, the servers in `server.rs`.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use crate::check::Checker;
use crate::clock::{Clock, Time};
use crate::runtime::delay::DelayLine;

use super::command::{ClientCommand, num};
use super::config_packet::{ConfigPacket, FIELD_COUNT};
use super::packet::{DecodeStats, EncodedPacket, StreamDecoder};
use super::robot::{
    RobotParams, SONAR_COUNT, ccw_rad_s_from_paper_omega, paper_omega_from_ccw_rad_s,
};
use super::sip::{HEADING_UNITS, POS_MASK, SIP_MOVING, SIP_STOPPED, Sip, SonarReading};

mod motion;
mod obey;
mod server;

pub use server::{RobotServer, ServerControl, ServerError, serve_port, serve_pty, serve_tcp};

/// What the robot moves in: its motion and what its sonars see.
pub trait Environment: Send {
    /// Advances the world by `dt_s` seconds while the robot moves at `v_m_s` forward and turns at
    /// `omega_paper_rad_s` (the paper's convention: positive clockwise seen from above).
    fn step(&mut self, v_m_s: f64, omega_paper_rad_s: f64, dt_s: f64);
    /// The range in millimetres from transducer `i` (0–15) to the nearest echo; `None`: no echo.
    fn sonar_range(&self, i: usize) -> Option<f64>;
    /// The velocities the robot really moved at over the last [`Environment::step`] (forward m/s, paper ω
    /// rad/s), when the world models the drives' own dynamics; the emulator's odometry then follows
    /// them, as a real robot's encoders follow its wheels. `None`: the commanded velocities are exact.
    fn actual_motion(&self) -> Option<(f64, f64)> {
        None
    }
}

/// The emulated robot's parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorParams {
    /// Robot name in the SYNC2 reply (1–40 printable characters). Default `agvd-sim`.
    pub name: String,
    /// Class in the SYNC2 reply. Default `Pioneer`.
    pub class: String,
    /// Subclass in the SYNC2 reply. Default `P2DX`.
    pub subclass: String,
    /// SIP period, ms (in [20, 1000]). Default 100.
    pub sip_period_ms: u64,
    /// Each sonar array fires one disc this often, ms (in [10, 1000]). Default 40 (25 Hz).
    pub sonar_period_ms: u64,
    /// Drives stop when no client packet arrived for this long, ms (in [100, 60000]). Default 2000.
    pub watchdog_ms: u64,
    /// Translational acceleration, mm/s² (> 0). Default 300 (SETA changes it).
    pub trans_accel_mm_s2: f64,
    /// Translational deceleration, mm/s² (> 0). Default 300.
    pub trans_decel_mm_s2: f64,
    /// Rotational acceleration, deg/s² (> 0). Default 100 (SETRA changes it).
    pub rot_accel_deg_s2: f64,
    /// Rotational deceleration, deg/s² (> 0). Default 100.
    pub rot_decel_deg_s2: f64,
    /// Battery voltage reported, decivolts (in [0, 255]). Default 125.
    pub battery_dv: u8,
    /// Append the optional trailing fields of later firmware (battery ×10, charge state, rotational
    /// velocity, fault flags). Default false (a P2OS-era P2DX).
    pub trailing_fields: bool,
    /// Integration step of the world, ms (in [1, 50]). Default 10.
    pub physics_step_ms: u64,
    /// Delay of the client's bytes before the robot sees them, ms (in [0, 1000]). Default 0.
    pub command_latency_ms: u64,
    /// Delay of the robot's bytes before the client gets them, ms (in [0, 1000]). Default 0.
    pub sip_latency_ms: u64,
    /// The robot's conversion factors and velocity limits.
    pub robot: RobotParams,
}

impl Default for EmulatorParams {
    fn default() -> Self {
        EmulatorParams {
            name: "agvd-sim".to_string(),
            class: "Pioneer".to_string(),
            subclass: "P2DX".to_string(),
            sip_period_ms: 100,
            sonar_period_ms: 40,
            watchdog_ms: 2000,
            trans_accel_mm_s2: 300.0,
            trans_decel_mm_s2: 300.0,
            rot_accel_deg_s2: 100.0,
            rot_decel_deg_s2: 100.0,
            battery_dv: 125,
            trailing_fields: false,
            physics_step_ms: 10,
            command_latency_ms: 0,
            sip_latency_ms: 0,
            robot: RobotParams::default(),
        }
    }
}

impl EmulatorParams {
    /// The emulated robot as sub-model `model`: its SYNC2 subclass (upper case, as P2OS firmware gives
    /// it), conversion factors and limits; everything else as [`EmulatorParams::default`].
    pub fn for_model(model: &crate::p2os::model::RobotModel) -> EmulatorParams {
        EmulatorParams {
            subclass: model.name.to_uppercase(),
            robot: model.params,
            ..EmulatorParams::default()
        }
    }

    /// Pushes a violation for every bad range, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        for (f, v) in [
            ("name", &self.name),
            ("class", &self.class),
            ("subclass", &self.subclass),
        ] {
            c.check(
                !v.is_empty() && v.len() <= 40 && v.chars().all(|ch| ch.is_ascii_graphic()),
                &k(f),
                v,
                "must be 1 to 40 printable ASCII characters",
            );
        }
        c.within_u64(&k("sip_period_ms"), self.sip_period_ms, 20, 1000);
        c.within_u64(&k("sonar_period_ms"), self.sonar_period_ms, 10, 1000);
        c.within_u64(&k("watchdog_ms"), self.watchdog_ms, 100, 60_000);
        c.positive(&k("trans_accel_mm_s2"), self.trans_accel_mm_s2);
        c.positive(&k("trans_decel_mm_s2"), self.trans_decel_mm_s2);
        c.positive(&k("rot_accel_deg_s2"), self.rot_accel_deg_s2);
        c.positive(&k("rot_decel_deg_s2"), self.rot_decel_deg_s2);
        c.within_u64(&k("physics_step_ms"), self.physics_step_ms, 1, 50);
        c.within_u64(&k("command_latency_ms"), self.command_latency_ms, 0, 1000);
        c.within_u64(&k("sip_latency_ms"), self.sip_latency_ms, 0, 1000);
        self.robot.check(&k("robot"), c);
    }
}

/// The emulator's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EmulatorStats {
    /// The decoder's counters over client bytes.
    pub decode: DecodeStats,
    /// Valid client packets that are not a valid command (unknown number, bad argument): ignored.
    pub bad_commands: u64,
    /// Commands obeyed (or deliberately ignored in the current state).
    pub commands: u64,
    /// SIPs sent.
    pub sips: u64,
    /// Sonar discs fired.
    pub sonar_fired: u64,
    /// Watchdog expiries.
    pub watchdog_trips: u64,
    /// Connections opened (OPEN received).
    pub opens: u64,
    /// Commands ignored before OPEN (not part of the handshake in the robot's state).
    pub ignored_unopened: u64,
    /// CONFIG packets sent.
    pub configs_sent: u64,
}

/// The emulator's state, for tests and logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorStatus {
    /// Sync state: 0 waiting for SYNC0, 1 and 2 after SYNC0 and SYNC1, 3 ready for OPEN.
    pub sync_state: u8,
    /// Open (streaming SIPs).
    pub open: bool,
    /// Motors enabled.
    pub motors_enabled: bool,
    /// Sonar arrays firing.
    pub sonar_on: bool,
    /// The watchdog has stopped the drives.
    pub watchdog_tripped: bool,
    /// Commanded translational velocity, mm/s.
    pub target_v_mm_s: f64,
    /// Commanded rotational velocity, deg/s counter-clockwise.
    pub target_w_deg_s: f64,
    /// Actual translational velocity, mm/s.
    pub v_mm_s: f64,
    /// Actual rotational velocity, deg/s counter-clockwise.
    pub w_deg_s: f64,
    /// Odometry x, mm (start frame: +x forward, +y left).
    pub x_mm: f64,
    /// Odometry y, mm.
    pub y_mm: f64,
    /// Odometry heading, rad counter-clockwise.
    pub th_rad: f64,
}

/// A Pioneer 2-DX's P2OS side, over an [`Environment`].
pub struct Emulator<W: Environment> {
    world: W,
    p: EmulatorParams,
    decoder: StreamDecoder,
    t: Time,
    sync_state: u8,
    open: bool,
    motors: bool,
    sonar_on: bool,
    tripped: bool,
    last_client: Time,
    target_v: f64,
    target_w: f64,
    v: f64,
    w: f64,
    /// The velocities the odometry last followed (mm/s, deg/s counter-clockwise): the world's actual
    /// motion when it reports one, else `v` and `w`.
    measured: (f64, f64),
    accel: (f64, f64, f64, f64),
    x: f64,
    y: f64,
    th: f64,
    next_sip: Time,
    next_sonar: Time,
    disc: [usize; 2],
    pending: [Option<u16>; SONAR_COUNT],
    stats: EmulatorStats,
    log: Option<Vec<(Time, ClientCommand)>>,
    /// The link's latency each way, and the bytes it is holding.
    to_robot: DelayLine,
    to_client: DelayLine,
    due_in: Vec<u8>,
    due_out: Vec<u8>,
}

impl<W: Environment> std::fmt::Debug for Emulator<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("status", &self.status())
            .field("stats", &self.stats)
            .finish()
    }
}

impl<W: Environment> Emulator<W> {
    /// A robot at rest, powered on at `now` and waiting for SYNC0.
    pub fn new(world: W, params: EmulatorParams, now: Time) -> Emulator<W> {
        let (params_command_latency, params_sip_latency) =
            (params.command_latency_ms, params.sip_latency_ms);
        let accel = (
            params.trans_accel_mm_s2,
            params.trans_decel_mm_s2,
            params.rot_accel_deg_s2,
            params.rot_decel_deg_s2,
        );
        Emulator {
            world,
            p: params,
            decoder: StreamDecoder::default(),
            t: now,
            sync_state: 0,
            open: false,
            motors: false,
            sonar_on: false,
            tripped: false,
            last_client: now,
            target_v: 0.0,
            target_w: 0.0,
            v: 0.0,
            w: 0.0,
            measured: (0.0, 0.0),
            accel,
            x: 0.0,
            y: 0.0,
            th: 0.0,
            next_sip: Time::MAX,
            next_sonar: Time::MAX,
            disc: [0, 8],
            pending: [None; SONAR_COUNT],
            stats: EmulatorStats::default(),
            log: None,
            to_robot: DelayLine::new(Duration::from_millis(params_command_latency)),
            to_client: DelayLine::new(Duration::from_millis(params_sip_latency)),
            due_in: Vec::with_capacity(1024),
            due_out: Vec::with_capacity(1024),
        }
    }

    /// The world.
    pub fn world(&self) -> &W {
        &self.world
    }

    /// The world, mutably (to place the robot or open doors).
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }

    /// The counters.
    pub fn stats(&self) -> EmulatorStats {
        let mut s = self.stats;
        s.decode = self.decoder.stats();
        s
    }

    /// Starts (or stops) recording every command obeyed, with its time.
    pub fn set_logging(&mut self, on: bool) {
        self.log = if on { Some(Vec::new()) } else { None };
    }

    /// The commands recorded since the last call (see [`Emulator::set_logging`]).
    pub fn take_log(&mut self) -> Vec<(Time, ClientCommand)> {
        self.log.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// Places the odometry (mm, mm, rad counter-clockwise), as SETO does for the origin.
    pub fn set_odometry(&mut self, x_mm: f64, y_mm: f64, th_rad: f64) {
        self.x = x_mm;
        self.y = y_mm;
        self.th = th_rad;
    }

    /// The state now.
    pub fn status(&self) -> EmulatorStatus {
        EmulatorStatus {
            sync_state: self.sync_state,
            open: self.open,
            motors_enabled: self.motors,
            sonar_on: self.sonar_on,
            watchdog_tripped: self.tripped,
            target_v_mm_s: self.target_v,
            target_w_deg_s: self.target_w,
            v_mm_s: self.v,
            w_deg_s: self.w,
            x_mm: self.x,
            y_mm: self.y,
            th_rad: self.th,
        }
    }

    /// Advances to `now`, then takes the client's `input` bytes; the robot's bytes are appended to `out`.
    pub fn handle(&mut self, now: Time, input: &[u8], out: &mut Vec<u8>) {
        if self.p.command_latency_ms == 0 && self.p.sip_latency_ms == 0 {
            self.handle_now(now, input, out);
            return;
        }
        // The link's latency: the client's bytes reach the robot, and the robot's the client, late.
        let mut due_in = std::mem::take(&mut self.due_in);
        let mut due_out = std::mem::take(&mut self.due_out);
        due_in.clear();
        due_out.clear();
        self.to_robot.push(now, input);
        self.to_robot.pop_due(now, &mut due_in);
        self.handle_now(now, &due_in, &mut due_out);
        self.to_client.push(now, &due_out);
        self.to_client.pop_due(now, out);
        self.due_in = due_in;
        self.due_out = due_out;
    }

    fn handle_now(&mut self, now: Time, input: &[u8], out: &mut Vec<u8>) {
        self.advance(now, out);
        let mut decoder = std::mem::take(&mut self.decoder);
        for p in decoder.decode(now, input) {
            self.last_client = now;
            if self.tripped {
                self.tripped = false;
                tracing::info!("emulator: client packet after the watchdog: drives resume");
            }
            match ClientCommand::from_packet(&p) {
                Ok(c) => self.obey(now, c, out),
                Err(e) => {
                    self.stats.bad_commands += 1;
                    tracing::debug!("emulator: ignored packet: {e}");
                }
            }
        }
        self.decoder = decoder;
    }

    /// Whether client bytes are still on their way to the robot (the link's latency).
    pub fn input_in_flight(&self) -> bool {
        !self.to_robot.is_empty()
    }

    /// The client went away (socket closed): the robot closes as on CLOSE and waits for SYNC0.
    pub fn disconnect(&mut self) {
        self.close();
        self.decoder.clear();
        self.to_robot.clear();
        self.to_client.clear();
    }

    fn close(&mut self) {
        self.open = false;
        self.sync_state = 0;
        self.motors = false;
        self.sonar_on = false;
        self.target_v = 0.0;
        self.target_w = 0.0;
        self.tripped = false;
        self.next_sip = Time::MAX;
        self.next_sonar = Time::MAX;
        self.pending = [None; SONAR_COUNT];
    }

    fn send(out: &mut Vec<u8>, f: EncodedPacket) {
        out.extend_from_slice(f.as_bytes());
    }
}
