//! Independent robot peers for agvd's link, written from the real programs' sources (facts, not code)
//! and sharing nothing with agvd's own P2OS code: their own framing and checksum, their own motion.
//!
//! [`Peer::Amrisim`] behaves as AMRISim's emulated Pioneer (reedhedges/AMRISim `EmulatePioneer.cc` and
//! `ClientPacketReceiver.cpp` at 08bc3a43, robot model `p2de` from `PioneerRobotModels.world.inc`):
//! - one client at a time; nothing is sent until the client talks;
//! - during the handshake every packet with a good checksum is a SYNC: its type byte is echoed, an
//!   out-of-sequence type is adopted ("Recieved out of sequence SYNC packet: got %d, expecting %d"), the
//!   reply to 2 is "AMRISim\0Pioneer\0p2de\0" and begins the session; the 11th handshake packet closes the
//!   connection; a type of 3 or more ends the handshake without a session (no SIPs ever);
//! - after it: OPEN starts a SIP (type 0x32, every 100 ms, all 16 sonar readings, the trailing fields);
//!   CLOSE closes the socket; ENABLE, VEL, RVEL, STOP, SETO, CONFIG (its own short CONFIG packet); an
//!   argument that is missing reads 0; anything else is ignored;
//! - positions are mm / 0.969 (p2de's DistConvFactor) in a wrapping int16, heading in whole degrees
//!   over 0.001534 rad per unit, wheel speeds in mm/s, sonar ranges mm / 0.268;
//! - it tracks RVEL with a static gain (AMRISim: 1) and ramps at the p2de's Stage accelerations (0.3 /
//!   0.6 m/s², 1.74 rad/s²); odometry restarts at (0, 0, 0) with every connection, motors start enabled
//!   and are disabled by every disconnect; its watchdog only warns;
//! - its receiver wedges for the rest of the session when a packet's tail arrives in a later read
//!   together with more bytes (the split-packet bug of `ClientPacketReceiver::readData`).
//!
//! The others are what a user may point agvd at by mistake: a peer that accepts and says nothing, one
//! that answers in another protocol, one stuck answering SYNC1.

#![allow(dead_code)]

use std::io::{ErrorKind, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the peer on the other end of the socket is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Peer {
    /// AMRISim's emulated p2de; RVEL is tracked with this static gain.
    Amrisim {
        /// Turn rate reached per deg/s of RVEL (AMRISim: 1).
        rot_gain: f64,
        /// Close the first session after this long (a simulator restarted), then serve again.
        drop_after: Option<Duration>,
        /// After dropping, refuse every later connection (the simulator is gone).
        stay_down: bool,
    },
    /// Accepts, reads, never answers.
    Silent,
    /// Answers whatever it gets with a line of text (an HTTP server).
    Http,
    /// Answers every packet with SYNC1's echo.
    StuckSync1,
}

impl Peer {
    /// AMRISim with its own unity rotational gain.
    pub fn amrisim() -> Peer {
        Peer::Amrisim {
            rot_gain: 1.0,
            drop_after: None,
            stay_down: false,
        }
    }
}

/// One packet the peer received.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// Seconds since the connection was accepted.
    pub t: f64,
    /// Type (command) byte.
    pub kind: u8,
    /// Argument bytes.
    pub data: Vec<u8>,
    /// Received during the handshake.
    pub in_handshake: bool,
}

/// What the peer saw, for the test to check.
#[derive(Debug, Clone, Default)]
pub struct Log {
    /// Connections accepted.
    pub accepted: u64,
    /// Seconds from accept to the SYNC2 reply, per connection that got one.
    pub session_begun_after_s: Vec<f64>,
    /// Every packet of every connection, in order.
    pub packets: Vec<Received>,
    /// Out-of-sequence handshake packets: (got, expecting).
    pub out_of_sequence: Vec<(u8, u8)>,
    /// Packets with a bad checksum (dropped).
    pub bad_checksums: u64,
    /// The receiver wedged (split-packet bug).
    pub wedged: bool,
    /// SIPs sent.
    pub sips: u64,
    /// The odometric pose encoded in the last SIP: x, y (mm, in the session's odometry frame), heading
    /// (deg, whole).
    pub last_sip_odometry: (f64, f64, f64),
    /// The last (left, right) wheel speeds sent, mm/s.
    pub last_wheels: (i16, i16),
    /// Sonar 0's range in the last SIP, mm (before conversion to units).
    pub last_sonar0_mm: f64,
    /// Distance driven over all sessions, mm.
    pub distance_mm: f64,
    /// The robot's measured turn rate (deg/s, counter-clockwise) at the last SIP.
    pub turn_rate_deg_s: f64,
}

/// A running peer.
pub struct PeerServer {
    /// The port it listens on (loopback).
    pub port: u16,
    /// What it saw.
    pub log: Arc<Mutex<Log>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PeerServer {
    /// Starts `peer` on a free loopback port.
    pub fn start(peer: Peer) -> PeerServer {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let port = listener.local_addr().unwrap().port();
        let log = Arc::new(Mutex::new(Log::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (log, stop) = (log.clone(), stop.clone());
            std::thread::spawn(move || serve(listener, peer, &log, &stop))
        };
        PeerServer {
            port,
            log,
            stop,
            thread: Some(thread),
        }
    }

    /// `127.0.0.1:<port>`.
    pub fn address(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// A copy of what it saw so far.
    pub fn log(&self) -> Log {
        self.log.lock().unwrap().clone()
    }
}

impl Drop for PeerServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(listener: TcpListener, peer: Peer, log: &Mutex<Log>, stop: &AtomicBool) {
    let mut world = Robot::new();
    let mut dropped_once = false;
    while !stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                if dropped_once
                    && matches!(
                        peer,
                        Peer::Amrisim {
                            stay_down: true,
                            ..
                        }
                    )
                {
                    drop(stream);
                    continue;
                }
                log.lock().unwrap().accepted += 1;
                let drop_after = match peer {
                    Peer::Amrisim { drop_after, .. } if !dropped_once => drop_after,
                    _ => None,
                };
                let dropped = session(stream, peer, drop_after, &mut world, log, stop);
                dropped_once |= dropped;
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

// ---------------------------------------------------------------------------------------------------
// Framing, written from the P2OS rules (the facts sheet), not from agvd's codec.

/// The P2OS checksum over type and data.
pub fn checksum(bytes: &[u8]) -> u16 {
    let mut sum: u32 = 0;
    let mut pairs = bytes.chunks_exact(2);
    for p in &mut pairs {
        sum = (sum + ((u32::from(p[0]) << 8) | u32::from(p[1]))) & 0xFFFF;
    }
    if let [last] = pairs.remainder() {
        sum ^= u32::from(*last);
    }
    sum as u16
}

/// A whole packet: `FA FB count kind data checksum`.
pub fn frame(kind: u8, data: &[u8]) -> Vec<u8> {
    let mut body = vec![kind];
    body.extend_from_slice(data);
    let c = checksum(&body);
    let mut f = vec![0xFA, 0xFB, (body.len() + 2) as u8];
    f.extend_from_slice(&body);
    f.extend_from_slice(&[(c >> 8) as u8, c as u8]);
    f
}

/// AMRISim's receiver (`ClientPacketReceiver::readData`), with its split-packet behaviour.
struct Receiver {
    state: u8,
    len: usize,
    count: usize,
    buf: Vec<u8>,
    wedged: bool,
}

impl Receiver {
    fn new() -> Receiver {
        Receiver {
            state: 0,
            len: 0,
            count: 0,
            buf: Vec::new(),
            wedged: false,
        }
    }

    /// One read's bytes; returns the packets with a good checksum and counts the bad ones.
    fn read(&mut self, bytes: &[u8], bad: &mut u64) -> Vec<(u8, Vec<u8>)> {
        let mut out = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            match self.state {
                0 => {
                    if bytes[i] == 0xFA {
                        self.state = 1;
                    }
                    i += 1;
                }
                1 => {
                    self.state = if bytes[i] == 0xFB { 2 } else { 0 };
                    i += 1;
                }
                2 => {
                    self.len = usize::from(bytes[i]);
                    self.count = 0;
                    self.buf.clear();
                    self.state = 3;
                    i += 1;
                }
                _ => {
                    // AMRISim copies min(n − i, length) bytes, the whole length and not what remains:
                    // a tail that arrives with more bytes behind it overshoots and never completes.
                    let take = (bytes.len() - i).min(self.len);
                    self.buf.extend_from_slice(&bytes[i..i + take]);
                    self.count += take;
                    i += take;
                    if self.count == self.len {
                        self.state = 0;
                        if self.len >= 3 {
                            let body = &self.buf[..self.len - 2];
                            let want = u16::from_be_bytes([
                                self.buf[self.len - 2],
                                self.buf[self.len - 1],
                            ]);
                            if checksum(body) == want {
                                out.push((body[0], body[1..].to_vec()));
                            } else {
                                *bad += 1;
                            }
                        } else {
                            *bad += 1;
                        }
                    } else if self.count > self.len {
                        self.wedged = true;
                    }
                }
            }
        }
        out
    }
}

/// AMRISim's `getIntFromPacket`: 0x1B negates, anything else (or nothing) reads as given; missing
/// bytes read 0.
fn int_arg(data: &[u8]) -> i32 {
    let tag = data.first().copied().unwrap_or(0);
    let v = i32::from(i16::from_le_bytes([
        data.get(1).copied().unwrap_or(0),
        data.get(2).copied().unwrap_or(0),
    ]));
    if tag == 0x1B { -v } else { v }
}

// ---------------------------------------------------------------------------------------------------
// The robot: a p2de in a 2 m corridor along +X, walls at Y = ±1000 mm.

const DIST_CONV: f64 = 0.969;
const ANGLE_CONV: f64 = 0.001534;
const RANGE_CONV: f64 = 0.268;
const DIFF_CONV: f64 = 0.0056;
/// ARIA's params/p2de.p sonar units: x, y (mm), heading (deg).
const RING: [(f64, f64, f64); 16] = [
    (69.0, 136.0, 90.0),
    (114.0, 119.0, 50.0),
    (148.0, 78.0, 30.0),
    (166.0, 27.0, 10.0),
    (166.0, -27.0, -10.0),
    (148.0, -78.0, -30.0),
    (114.0, -119.0, -50.0),
    (69.0, -136.0, -90.0),
    (-157.0, -136.0, -90.0),
    (-203.0, -119.0, -130.0),
    (-237.0, -78.0, -150.0),
    (-255.0, -27.0, -170.0),
    (-255.0, 27.0, 170.0),
    (-237.0, 78.0, 150.0),
    (-203.0, 119.0, 130.0),
    (-157.0, 136.0, 90.0),
];

struct Robot {
    /// True pose: mm, mm, rad (counter-clockwise).
    x: f64,
    y: f64,
    th: f64,
    /// Odometry origin of this session (true pose at its start).
    odo0: (f64, f64, f64),
    v: f64,
    w: f64,
    target_v: f64,
    target_w: f64,
    motors: bool,
}

impl Robot {
    fn new() -> Robot {
        Robot {
            x: 1000.0,
            y: 0.0,
            th: 0.0,
            odo0: (1000.0, 0.0, 0.0),
            v: 0.0,
            w: 0.0,
            target_v: 0.0,
            target_w: 0.0,
            motors: true,
        }
    }

    fn step(&mut self, dt: f64, rot_gain: f64, log: &Mutex<Log>) {
        let ramp = |cur: f64, want: f64, up: f64, down: f64| {
            let rate = if want.abs() > cur.abs() && want * cur >= 0.0 {
                up
            } else {
                down
            };
            cur + (want - cur).clamp(-rate * dt, rate * dt)
        };
        let (tv, tw) = if self.motors {
            (
                self.target_v.clamp(-750.0, 750.0),
                (self.target_w * rot_gain).clamp(-99.7, 99.7),
            )
        } else {
            (0.0, 0.0)
        };
        self.v = ramp(self.v, tv, 300.0, 600.0);
        self.w = ramp(self.w, tw, 99.7, 99.7);
        self.x += self.v * self.th.cos() * dt;
        self.y += self.v * self.th.sin() * dt;
        self.th += self.w.to_radians() * dt;
        log.lock().unwrap().distance_mm += self.v.abs() * dt;
    }

    /// The session's odometric pose: mm, mm, rad.
    fn odometry(&self) -> (f64, f64, f64) {
        let (x0, y0, t0) = self.odo0;
        let (dx, dy) = (self.x - x0, self.y - y0);
        let (c, s) = (t0.cos(), t0.sin());
        (dx * c + dy * s, -dx * s + dy * c, self.th - t0)
    }

    fn sonar_mm(&self, i: usize) -> f64 {
        let (sx, sy, h) = RING[i];
        let (c, s) = (self.th.cos(), self.th.sin());
        let py = self.y + sx * s + sy * c;
        let a = self.th + h.to_radians();
        // An echo only within 17° of the wall's normal (±Y).
        if a.sin().abs() < 17f64.to_radians().cos() {
            return 5000.0;
        }
        let wall = if a.sin() > 0.0 { 1000.0 } else { -1000.0 };
        ((wall - py) / a.sin()).clamp(0.0, 5000.0)
    }

    fn sip(&self, log: &Mutex<Log>) -> Vec<u8> {
        let (ox, oy, oth) = self.odometry();
        let deg = oth.to_degrees().round();
        let wrap = |mm: f64| ((mm / DIST_CONV) as i64 as i16).to_le_bytes();
        let th = ((deg.to_radians() / ANGLE_CONV) as i64 as i16).to_le_bytes();
        let trans = self.v.round();
        let rot = self.w.round();
        let half = (rot / DIFF_CONV).to_radians();
        let (l, r) = ((trans - half) as i16, (trans + half) as i16);
        let mut d = Vec::new();
        d.extend_from_slice(&wrap(ox));
        d.extend_from_slice(&wrap(oy));
        d.extend_from_slice(&th);
        d.extend_from_slice(&l.to_le_bytes());
        d.extend_from_slice(&r.to_le_bytes());
        d.push(130); // 13.0 V
        d.extend_from_slice(&[0, 0]); // stall and bumpers
        d.extend_from_slice(&[0, 0]); // control
        let flags: u16 = u16::from(self.motors) | 0x1E;
        d.extend_from_slice(&flags.to_le_bytes());
        d.push(0); // compass
        d.push(16);
        let mut sonar0 = 0.0;
        for i in 0..16 {
            let mm = self.sonar_mm(i);
            if i == 0 {
                sonar0 = mm;
            }
            d.push(i as u8);
            d.extend_from_slice(&((mm / RANGE_CONV).round() as u16).to_le_bytes());
        }
        d.extend_from_slice(&[0, 0, 0, 0xFF, 0xFF]); // gripper, analog select, analog, digin, digout
        d.extend_from_slice(&130i16.to_le_bytes()); // battery × 10
        d.push(0); // charge state
        d.extend_from_slice(&((rot * 10.0) as i16).to_le_bytes());
        d.extend_from_slice(&[0, 0, 0, 0]); // fault flags, lateral velocity
        d.push(0x81); // temperature −127
        d.push(0); // state of charge
        let mut g = log.lock().unwrap();
        g.sips += 1;
        g.last_sip_odometry = (ox, oy, deg);
        g.last_wheels = (l, r);
        g.last_sonar0_mm = sonar0;
        g.turn_rate_deg_s = self.w;
        frame(0x32, &d)
    }
}

/// AMRISim's CONFIG reply for p2de with its session defaults (EmulatePioneer::handleCommand, CONFIG).
fn amrisim_config() -> Vec<u8> {
    let mut d = Vec::new();
    let s = |d: &mut Vec<u8>, t: &str| {
        d.extend_from_slice(t.as_bytes());
        d.push(0);
    };
    let w = |d: &mut Vec<u8>, v: u16| d.extend_from_slice(&v.to_le_bytes());
    s(&mut d, "Pioneer");
    s(&mut d, "p2de");
    s(&mut d, "SIM");
    d.push(0);
    for _ in 0..4 {
        w(&mut d, 9999);
    }
    w(&mut d, 400);
    s(&mut d, "AMRISim");
    d.extend_from_slice(&[100, 0, 0]);
    w(&mut d, 0); // gripper
    w(&mut d, 1); // front sonar
    d.push(1); // rear sonar (a byte)
    w(&mut d, 0);
    w(&mut d, 0);
    w(&mut d, 2000); // watchdog
    d.push(0);
    for v in [0, 0, 0, 0, 150, 3000, 100, 100, 0, 0, 0, 300, 300, 0, 0, 0] {
        w(&mut d, v);
    }
    d.extend_from_slice(&[0, 0, 0, 0, 2, 0]);
    w(&mut d, 0); // drift factor
    d.extend_from_slice(&[0, 0]);
    w(&mut d, 0);
    w(&mut d, 0);
    s(&mut d, "S.0");
    w(&mut d, 0);
    w(&mut d, 0);
    d.push(0);
    for v in [9999, 9999, 0, 0, 0, 0] {
        w(&mut d, v);
    }
    frame(0x20, &d)
}

/// Serves one connection; returns whether it was dropped on purpose (`drop_after`).
fn session(
    mut stream: TcpStream,
    peer: Peer,
    drop_after: Option<Duration>,
    robot: &mut Robot,
    log: &Mutex<Log>,
    stop: &AtomicBool,
) -> bool {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(5)));
    let start = Instant::now();
    let mut rx = Receiver::new();
    let mut sync_seq: u8 = 0;
    let mut attempts = 0;
    let mut handshake_done = false;
    let mut session_begun = false;
    let mut sips_on = false;
    let mut next_sip = start;
    let mut last = start;
    let rot_gain = match peer {
        Peer::Amrisim { rot_gain, .. } => rot_gain,
        _ => 1.0,
    };
    // A new session: odometry from here.
    robot.odo0 = (robot.x, robot.y, robot.th);
    let mut buf = [0u8; 414];
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            break false;
        }
        let now = Instant::now();
        let dt = now.duration_since(last).as_secs_f64();
        last = now;
        robot.step(dt, rot_gain, log);
        if drop_after.is_some_and(|d| now.duration_since(start) >= d) {
            break true;
        }
        if sips_on && now >= next_sip {
            next_sip += Duration::from_millis(100);
            if stream.write_all(&robot.sip(log)).is_err() {
                break false;
            }
        }
        let n = match stream.read(&mut buf) {
            Ok(0) => break false,
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(_) => break false,
        };
        let t = now.duration_since(start).as_secs_f64();
        match peer {
            Peer::Silent => continue,
            Peer::Http => {
                let _ = stream.write_all(b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n");
                continue;
            }
            _ => {}
        }
        if rx.wedged {
            log.lock().unwrap().wedged = true;
            continue;
        }
        let packets = {
            let mut g = log.lock().unwrap();
            let mut bad = 0;
            let p = rx.read(&buf[..n], &mut bad);
            g.bad_checksums += bad;
            p
        };
        for (kind, data) in packets {
            log.lock().unwrap().packets.push(Received {
                t,
                kind,
                data: data.clone(),
                in_handshake: !handshake_done,
            });
            if peer == Peer::StuckSync1 {
                let _ = stream.write_all(&frame(1, &[]));
                continue;
            }
            if !handshake_done {
                attempts += 1;
                if attempts > 10 {
                    // "Failed to handshake after 10 iterations of trying! Closing connection."
                    return false;
                }
                if kind != sync_seq {
                    log.lock().unwrap().out_of_sequence.push((kind, sync_seq));
                    sync_seq = kind;
                }
                if sync_seq == 2 {
                    let mut id = Vec::new();
                    for s in ["AMRISim", "Pioneer", "p2de"] {
                        id.extend_from_slice(s.as_bytes());
                        id.push(0);
                    }
                    if stream.write_all(&frame(2, &id)).is_err() {
                        return false;
                    }
                    session_begun = true;
                    log.lock().unwrap().session_begun_after_s.push(t);
                } else if stream.write_all(&frame(sync_seq, &[])).is_err() {
                    return false;
                }
                sync_seq = sync_seq.saturating_add(1);
                handshake_done = sync_seq >= 3;
                continue;
            }
            match kind {
                1 if session_begun => {
                    if !sips_on {
                        next_sip = Instant::now() + Duration::from_millis(100);
                    }
                    sips_on = true;
                }
                2 => {
                    // "Got CLOSE command, closing connection."
                    robot.motors = false;
                    robot.target_v = 0.0;
                    robot.target_w = 0.0;
                    return false;
                }
                4 => {
                    robot.motors = int_arg(&data) != 0;
                    if !robot.motors {
                        robot.target_v = 0.0;
                        robot.target_w = 0.0;
                    }
                }
                7 => robot.odo0 = (robot.x, robot.y, robot.th),
                11 if robot.motors => robot.target_v = f64::from(int_arg(&data)),
                21 if robot.motors => robot.target_w = f64::from(int_arg(&data)),
                18 => {
                    let _ = stream.write_all(&amrisim_config());
                }
                29 => {
                    robot.target_v = 0.0;
                    robot.target_w = 0.0;
                }
                _ => {}
            }
        }
    };
    // Disconnect: stop, motors off (they stay off for the next session), odometry restarts.
    robot.motors = false;
    robot.target_v = 0.0;
    robot.target_w = 0.0;
    result
}
