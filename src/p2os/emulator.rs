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
    pub fn for_model(model: &super::model::RobotModel) -> EmulatorParams {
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

fn ramp(current: f64, target: f64, accel: f64, decel: f64, dt: f64) -> f64 {
    let speeding_up = target.abs() > current.abs() && target * current >= 0.0;
    let rate = if speeding_up { accel } else { decel };
    let max = rate * dt;
    current + (target - current).clamp(-max, max)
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

    fn obey(&mut self, now: Time, c: ClientCommand, out: &mut Vec<u8>) {
        self.stats.commands += 1;
        if let Some(log) = self.log.as_mut() {
            log.push((now, c));
        }
        if !self.open {
            self.obey_unopened(now, c, out);
            return;
        }
        let max_v = self.p.robot.max_velocity_mm_s;
        let max_w = self.p.robot.max_rot_velocity_deg_s;
        match c {
            ClientCommand::Close => {
                tracing::info!("emulator: closed by the client");
                self.close();
            }
            ClientCommand::Config(_) => self.send_config(out),
            ClientCommand::Enable(v) => {
                self.motors = v != 0;
                if !self.motors {
                    self.target_v = 0.0;
                    self.target_w = 0.0;
                }
            }
            ClientCommand::Sonar(v) => {
                self.sonar_on = v != 0;
                if !self.sonar_on {
                    self.pending = [None; SONAR_COUNT];
                }
            }
            ClientCommand::Vel(v) if self.motors => {
                self.target_v = f64::from(v).clamp(-max_v, max_v);
            }
            ClientCommand::RVel(w) if self.motors => {
                self.target_w = f64::from(w).clamp(-max_w, max_w);
            }
            ClientCommand::Stop => {
                self.target_v = 0.0;
                self.target_w = 0.0;
            }
            ClientCommand::EStop => {
                self.target_v = 0.0;
                self.target_w = 0.0;
                self.v = 0.0;
                self.w = 0.0;
            }
            ClientCommand::SetA(a) if a != 0 => {
                let a = f64::from(a);
                if a > 0.0 {
                    self.accel.0 = a;
                } else {
                    self.accel.1 = -a;
                }
            }
            ClientCommand::SetRa(a) if a != 0 => {
                let a = f64::from(a);
                if a > 0.0 {
                    self.accel.2 = a;
                } else {
                    self.accel.3 = -a;
                }
            }
            ClientCommand::SetO => {
                self.x = 0.0;
                self.y = 0.0;
                self.th = 0.0;
            }
            // PULSE, OPEN and everything else: nothing to do (the watchdog was fed above).
            _ => {}
        }
    }

    /// The handshake, as a P2OS robot keeps it: SYNC0, SYNC1, SYNC2 in order, each echoed (SYNC2 answered
    /// with name, class and subclass), then OPEN. A SYNC0 restarts the handshake from any step before
    /// the last; after SYNC2 the robot waits for OPEN and ignores a PULSE (the same bytes as SYNC0),
    /// while CLOSE returns it to waiting for SYNC0 (ARIA's recovery of a robot left synced). Anything
    /// else is ignored, never echoed.
    fn obey_unopened(&mut self, now: Time, c: ClientCommand, out: &mut Vec<u8>) {
        match (self.sync_state, c.number()) {
            (0..=2, num::PULSE) => {
                Self::send(out, ClientCommand::Sync0.encode());
                self.sync_state = 1;
            }
            (1, num::OPEN) => {
                Self::send(out, ClientCommand::Sync1.encode());
                self.sync_state = 2;
            }
            (2, num::CLOSE) => {
                let mut data = [0u8; 128];
                let mut n = 0;
                for s in [&self.p.name, &self.p.class, &self.p.subclass] {
                    let b = s.as_bytes();
                    let b = b.get(..b.len().min(40)).unwrap_or(&[]);
                    if let Some(dst) = data.get_mut(n..n + b.len()) {
                        dst.copy_from_slice(b);
                    }
                    n += b.len() + 1;
                }
                if let Ok(f) = EncodedPacket::encode(num::CLOSE, data.get(..n).unwrap_or(&[])) {
                    Self::send(out, f);
                }
                self.sync_state = 3;
            }
            (3, num::OPEN) => {
                self.open = true;
                self.stats.opens += 1;
                self.sonar_on = true;
                self.motors = false;
                self.target_v = 0.0;
                self.target_w = 0.0;
                // Odometry starts again at (0, 0, 0) with every connection.
                self.x = 0.0;
                self.y = 0.0;
                self.th = 0.0;
                self.next_sip = now + Duration::from_millis(self.p.sip_period_ms);
                self.next_sonar = now + Duration::from_millis(self.p.sonar_period_ms);
                self.disc = [0, 8];
                tracing::info!("emulator: opened");
            }
            (3, num::CLOSE) => {
                tracing::debug!("emulator: CLOSE while synced: waiting for SYNC0 again");
                self.sync_state = 0;
            }
            (3, num::CONFIG) => self.send_config(out),
            _ => {
                self.stats.ignored_unopened += 1;
                tracing::debug!(
                    command = c.name(),
                    sync_state = self.sync_state,
                    "emulator: ignored before OPEN"
                );
            }
        }
    }

    /// Answers CONFIG with the robot's CONFIG packet (type 0x20), whatever its argument.
    fn send_config(&mut self, out: &mut Vec<u8>) {
        let u = |x: f64| x.round().clamp(0.0, f64::from(u16::MAX)) as u16;
        let (a, d, ra, rd) = self.accel;
        let r = &self.p.robot;
        let config = ConfigPacket::p2dx(
            &self.p.name,
            &self.p.subclass,
            &self.p.name,
            u(self.p.watchdog_ms as f64),
            self.p.sip_period_ms.min(255) as u8,
            u(a),
            u(d),
            u(ra),
            u(rd),
            u(r.max_velocity_mm_s),
            u(r.max_rot_velocity_deg_s),
        );
        match config.encode(FIELD_COUNT) {
            Ok(f) => {
                Self::send(out, f);
                self.stats.configs_sent += 1;
            }
            Err(e) => tracing::warn!("emulator: cannot encode the CONFIG packet: {e}"),
        }
    }

    fn advance(&mut self, now: Time, out: &mut Vec<u8>) {
        let step = Duration::from_millis(self.p.physics_step_ms.max(1));
        while self.t < now {
            let next = (self.t + step)
                .min(now)
                .min(self.next_sip)
                .min(self.next_sonar);
            let dt = next.saturating_since(self.t).as_secs_f64();
            self.integrate(dt);
            self.t = next;
            if self.open
                && !self.tripped
                && self.t.saturating_since(self.last_client)
                    > Duration::from_millis(self.p.watchdog_ms)
            {
                self.tripped = true;
                self.stats.watchdog_trips += 1;
                tracing::warn!("emulator: watchdog expired: drives stopped");
            }
            if self.t >= self.next_sonar {
                self.fire_sonar();
                self.next_sonar += Duration::from_millis(self.p.sonar_period_ms);
            }
            if self.t >= self.next_sip {
                self.send_sip(out);
                self.next_sip += Duration::from_millis(self.p.sip_period_ms);
            }
        }
    }

    fn integrate(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let (tv, tw) = if self.motors && !self.tripped {
            (self.target_v, self.target_w)
        } else {
            (0.0, 0.0)
        };
        let (a, d, ra, rd) = self.accel;
        let v0 = self.v;
        let w0 = self.w;
        self.v = ramp(self.v, tv, a, d, dt);
        self.w = ramp(self.w, tw, ra, rd, dt);
        let v = (v0 + self.v) / 2.0;
        let w = ((w0 + self.w) / 2.0).to_radians();
        self.world
            .step(v / 1000.0, paper_omega_from_ccw_rad_s(w), dt);
        let (v, w) = match self.world.actual_motion() {
            Some((v_m_s, omega_paper)) => (v_m_s * 1000.0, ccw_rad_s_from_paper_omega(omega_paper)),
            None => (v, w),
        };
        self.measured = (v, w.to_degrees());
        let mid = self.th + w * dt / 2.0;
        self.x += v * mid.cos() * dt;
        self.y += v * mid.sin() * dt;
        self.th += w * dt;
    }

    fn fire_sonar(&mut self) {
        if !(self.open && self.sonar_on) {
            return;
        }
        let conv = self.p.robot.range_conv_factor;
        let max = self.p.robot.sonar_max_range_mm;
        for a in 0..2 {
            let i = self.disc[a];
            let mm = self
                .world
                .sonar_range(i)
                .filter(|r| r.is_finite() && *r >= 0.0);
            let mm = mm.unwrap_or(max).min(max);
            let raw = (mm / conv).round().clamp(0.0, f64::from(u16::MAX)) as u16;
            if let Some(slot) = self.pending.get_mut(i) {
                *slot = Some(raw);
            }
            self.stats.sonar_fired += 1;
            self.disc[a] = if a == 0 {
                (i + 1) % 8
            } else {
                8 + (i + 1 - 8) % 8
            };
        }
    }

    fn send_sip(&mut self, out: &mut Vec<u8>) {
        if !self.open {
            return;
        }
        let r = &self.p.robot;
        let pos = |mm: f64| -> u16 {
            let units = (mm / r.dist_conv_factor).round() as i64;
            (units & i64::from(POS_MASK)) as u16
        };
        // The heading modulo a turn, in units of AngleConvFactor (4096 units ≈ one turn).
        let th_units = (super::sip::wrap_pi(self.th) / r.angle_conv_factor).round() as i64;
        let th_raw = th_units.rem_euclid(i64::from(HEADING_UNITS)) as i16;
        // Wheel speeds giving v and ω: ω = (R − L)/2 × DiffConvFactor.
        let (mv, mw) = self.measured;
        let w_rad = mw.to_radians();
        let half_diff = w_rad / r.diff_conv_factor;
        let wheel = |mm_s: f64| (mm_s / r.vel_conv_factor).round().clamp(-32768.0, 32767.0) as i16;
        let moving = mv != 0.0 || mw != 0.0;
        let mut sip = Sip {
            kind: if moving { SIP_MOVING } else { SIP_STOPPED },
            x_raw: pos(self.x),
            y_raw: pos(self.y),
            th_raw,
            left_vel_raw: wheel(mv - half_diff),
            right_vel_raw: wheel(mv + half_diff),
            battery_dv: self.p.battery_dv,
            flags: u16::from(self.motors) | if self.sonar_on { 0b110 } else { 0 },
            ..Sip::default()
        };
        for (i, slot) in self.pending.iter_mut().enumerate() {
            if let Some(raw) = slot.take() {
                sip.sonar.push(SonarReading {
                    number: i as u8,
                    range_raw: raw,
                });
            }
        }
        if self.p.trailing_fields {
            sip.trailing.battery_decivolts = Some(u16::from(self.p.battery_dv));
            sip.trailing.charge_state = Some(0);
            sip.trailing.rot_vel_raw = Some((mw * 10.0).round().clamp(-32768.0, 32767.0) as i16);
            sip.trailing.fault_flags = Some(0);
        }
        if let Ok(f) = sip.encode() {
            Self::send(out, f);
            self.stats.sips += 1;
        }
    }
}

// ---------------------------------------------------------------------------------------------------
// TCP server

/// Errors of the robot servers.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The pseudo-terminal could not be created.
    #[error("robot-sim: creating a pseudo-terminal: {0}")]
    Pty(#[source] serialport::Error),
    /// The listening socket could not be set up.
    #[error("robot-sim: {action} {addr}: {source}")]
    Listen {
        /// What failed.
        action: &'static str,
        /// The address.
        addr: SocketAddr,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

/// Shared control of a running [`RobotServer`].
#[derive(Debug, Default)]
pub struct ServerControl {
    stop: AtomicBool,
    kick: AtomicBool,
    clients: AtomicU64,
}

impl ServerControl {
    /// Asks the server to return (it closes the current client first).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was asked for.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Closes the current client's socket mid-run (as a robot reset or a dead link would).
    pub fn kick(&self) {
        self.kick.store(true, Ordering::SeqCst);
    }

    /// Clients accepted so far.
    pub fn clients(&self) -> u64 {
        self.clients.load(Ordering::SeqCst)
    }
}

/// A TCP server for one emulated robot, one client at a time.
#[derive(Debug)]
pub struct RobotServer {
    listener: TcpListener,
    addr: SocketAddr,
    control: Arc<ServerControl>,
}

impl RobotServer {
    /// Binds `listen` (port 0 picks a free port).
    pub fn bind(listen: SocketAddr) -> Result<RobotServer, ServerError> {
        let err = |action, source| ServerError::Listen {
            action,
            addr: listen,
            source,
        };
        let listener = TcpListener::bind(listen).map_err(|e| err("bind", e))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| err("set non-blocking", e))?;
        let addr = listener.local_addr().map_err(|e| err("local address", e))?;
        Ok(RobotServer {
            listener,
            addr,
            control: Arc::new(ServerControl::default()),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The control handle (stop, kick).
    pub fn control(&self) -> Arc<ServerControl> {
        self.control.clone()
    }

    /// Serves `emu` until [`ServerControl::stop`], on `clock` (use [`Clock::real`]).
    pub fn run<W: Environment>(
        &self,
        emu: &mut Emulator<W>,
        clock: &Clock,
    ) -> Result<(), ServerError> {
        let tick = Duration::from_millis(10);
        let mut out = Vec::with_capacity(1024);
        while !self.control.stopping() {
            match self.listener.accept() {
                Ok((stream, peer)) => {
                    self.control.clients.fetch_add(1, Ordering::SeqCst);
                    tracing::info!(%peer, "robot-sim: client connected");
                    self.control.kick.store(false, Ordering::SeqCst);
                    self.serve_client(stream, emu, clock, &mut out);
                    emu.disconnect();
                    tracing::info!(%peer, "robot-sim: client gone");
                }
                Err(e)
                    if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted =>
                {
                    out.clear();
                    emu.handle(clock.now(), &[], &mut out);
                    clock.sleep(tick);
                }
                Err(e) => {
                    tracing::warn!("robot-sim: accept: {e}");
                    clock.sleep(tick);
                }
            }
        }
        Ok(())
    }

    fn serve_client<W: Environment>(
        &self,
        mut stream: TcpStream,
        emu: &mut Emulator<W>,
        clock: &Clock,
        out: &mut Vec<u8>,
    ) {
        if stream.set_nonblocking(false).is_err()
            || stream
                .set_read_timeout(Some(Duration::from_millis(5)))
                .is_err()
            || stream
                .set_write_timeout(Some(Duration::from_secs(1)))
                .is_err()
        {
            return;
        }
        let _ = stream.set_nodelay(true);
        let mut buf = [0u8; 1024];
        loop {
            if self.control.stopping() || self.control.kick.swap(false, Ordering::SeqCst) {
                let _ = stream.shutdown(std::net::Shutdown::Both);
                return;
            }
            let n = match stream.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    0
                }
                Err(_) => return,
            };
            out.clear();
            emu.handle(clock.now(), buf.get(..n).unwrap_or(&[]), out);
            if !out.is_empty() && stream.write_all(out).is_err() {
                return;
            }
        }
    }
}

/// Serves an emulated P2DX in `world` over TCP at `listen` (the lead's `agvd robot-sim --listen`) on the
/// real clock until `stop` is set. Returns the emulator's counters.
pub fn serve_tcp<W: Environment>(
    listen: SocketAddr,
    params: EmulatorParams,
    world: W,
    stop: Arc<AtomicBool>,
) -> Result<EmulatorStats, ServerError> {
    let server = RobotServer::bind(listen)?;
    tracing::info!(addr = %server.local_addr(), "robot-sim: listening");
    let clock = Clock::real();
    let mut emu = Emulator::new(world, params, clock.now());
    let control = server.control();
    let watcher = {
        let control = control.clone();
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::SeqCst) && !control.stopping() {
                std::thread::sleep(Duration::from_millis(20));
            }
            control.stop();
        })
    };
    let r = server.run(&mut emu, &clock);
    control.stop();
    let _ = watcher.join();
    r.map(|()| emu.stats())
}

// ---------------------------------------------------------------------------------------------------
// Serial / pseudo-terminal server

/// Serves `emu` on an open serial port (the robot's end of a cable or of a pseudo-terminal) on `clock`
/// until `stop` is set. Like a real robot, it does not notice a client going away: only the watchdog
/// and the next client's CLOSE-and-resync do.
pub fn serve_port<W: Environment>(
    port: &mut dyn serialport::SerialPort,
    emu: &mut Emulator<W>,
    clock: &Clock,
    stop: &AtomicBool,
) {
    let _ = port.set_timeout(Duration::from_millis(5));
    let mut buf = [0u8; 1024];
    let mut out = Vec::with_capacity(1024);
    while !stop.load(Ordering::SeqCst) {
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => 0,
            Err(_) => {
                // No client end open (a pty master with its slave closed): wait for one.
                clock.sleep(Duration::from_millis(5));
                0
            }
        };
        out.clear();
        emu.handle(clock.now(), buf.get(..n).unwrap_or(&[]), &mut out);
        if !out.is_empty() && port.write_all(&out).is_err() {
            tracing::debug!("robot-sim: write to the serial port failed");
        }
    }
}

/// Serves an emulated P2DX on a new pseudo-terminal on the real clock until `stop` is set: a serial
/// client (agvd with `serial:<path>`, ARIA, the ROS driver) opens the path given to `on_ready`.
pub fn serve_pty<W: Environment>(
    params: EmulatorParams,
    world: W,
    stop: Arc<AtomicBool>,
    on_ready: impl FnOnce(&str),
) -> Result<EmulatorStats, ServerError> {
    let (mut master, slave) = serialport::TTYPort::pair().map_err(ServerError::Pty)?;
    let path = serialport::SerialPort::name(&slave).unwrap_or_default();
    tracing::info!(path, "robot-sim: serving on a pseudo-terminal");
    on_ready(&path);
    let clock = Clock::real();
    let mut emu = Emulator::new(world, params, clock.now());
    // The slave end stays open here so that the master never sees a hang-up between clients.
    serve_port(&mut master, &mut emu, &clock, &stop);
    drop(slave);
    Ok(emu.stats())
}
