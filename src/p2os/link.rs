//! The robot link: the P2OS connection state machine, keep-alive, velocity commands, link-loss
//! detection with reconnect and backoff, and shutdown, over any [`Transport`].
//!
//! Single-threaded and driven by the caller: [`Link::poll`] reads what the transport has (waiting at
//! most `read_timeout_ms`, the only real wait), advances the state machine on the `now` it is given and
//! appends [`LinkEvent`]s; [`Link::command`] sends a velocity command; [`Link::shutdown`] stops the robot
//! and closes. Every timer runs on the `Time` values passed in, so a test with the mock transport and a
//! zero read timeout runs without sleeping. Call `poll` at least every 100 ms.
//!
//! Connection: SYNC0, SYNC1, SYNC2, each waiting `sync_timeout_ms` for its echo and re-sent up to
//! `sync_retries` times; the SYNC2 reply names the robot. A SIP during sync means the robot is still open
//! from an earlier client: CLOSE, wait `close_settle_ms` discarding input, start again. Then OPEN,
//! ENABLE 1, SONAR 1 and a zero VEL/RVEL. While running, the current motion command (or PULSE) is re-sent
//! whenever `keepalive_ms` passed without a write; no valid packet for `loss_timeout_ms`, or a closed
//! transport, is a loss: the caller gets [`LinkEvent::Lost`], the transport is reopened with exponential
//! backoff, and after a reconnect the robot is stopped and no earlier command is replayed; motion resumes
//! only with the caller's next [`Link::command`].

use std::time::Duration;

use crate::clock::Time;
use crate::config::Checker;
use crate::sonar::SonarTable;

use super::command::Command;
use super::packet::{DecodeStats, StreamDecoder};
use super::robot::{RobotParams, rvel_deg_s_from_paper_omega};
use super::sip::{Odometry, RobotState, Sip, is_sip_type, sonar_range_mm};
use super::transport::{Transport, TransportError};

/// Timing of the link.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkParams {
    /// How long to wait for each SYNC reply, ms (in [50, 5000]). Default 500 (ARIA 1000, ROS 200).
    pub sync_timeout_ms: u64,
    /// How many times each SYNC is sent before the attempt fails (in [1, 20]). Default 3.
    pub sync_retries: u32,
    /// After a CLOSE sent during sync (a robot left open), input is discarded this long before SYNC0
    /// again, ms (in [0, 5000]). Default 300.
    pub close_settle_ms: u64,
    /// The longest gap between two writes while running, ms (in [50, 1000]; below the robot's 2 s
    /// watchdog with margin). Default 400.
    pub keepalive_ms: u64,
    /// No valid packet for this long is a lost link, ms (in [150, 1000]: SIPs come every 100 ms, loss must
    /// be seen within 1 s). Default 600.
    pub loss_timeout_ms: u64,
    /// First reconnect delay after a loss, ms (in [10, 10000]). Default 250.
    pub backoff_min_ms: u64,
    /// Largest reconnect delay, ms (≥ `backoff_min_ms`, ≤ 60000). Default 4000.
    pub backoff_max_ms: u64,
    /// The transport read timeout of one poll, ms (in [0, 100]; 0: never wait). Default 10.
    pub read_timeout_ms: u64,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            sync_timeout_ms: 500,
            sync_retries: 3,
            close_settle_ms: 300,
            keepalive_ms: 400,
            loss_timeout_ms: 600,
            backoff_min_ms: 250,
            backoff_max_ms: 4000,
            read_timeout_ms: 10,
        }
    }
}

impl LinkParams {
    /// Pushes a violation for every bad range or relation, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within_u64(&k("sync_timeout_ms"), self.sync_timeout_ms, 50, 5000);
        c.within_u64(&k("sync_retries"), u64::from(self.sync_retries), 1, 20);
        c.within_u64(&k("close_settle_ms"), self.close_settle_ms, 0, 5000);
        c.within_u64(&k("keepalive_ms"), self.keepalive_ms, 50, 1000);
        c.within_u64(&k("loss_timeout_ms"), self.loss_timeout_ms, 150, 1000);
        c.within_u64(&k("backoff_min_ms"), self.backoff_min_ms, 10, 10_000);
        c.check(
            self.backoff_max_ms >= self.backoff_min_ms && self.backoff_max_ms <= 60_000,
            &k("backoff_max_ms"),
            self.backoff_max_ms,
            "must be >= backoff_min_ms and <= 60000",
        );
        c.within_u64(&k("read_timeout_ms"), self.read_timeout_ms, 0, 100);
    }
}

/// What the SYNC2 reply says about the robot.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RobotId {
    /// Robot name (e.g. `AMRISim`, or the robot's configured name).
    pub name: String,
    /// Class, `Pioneer`.
    pub class: String,
    /// Subclass, `P2DX`, `P2DE`, `p2de`, ...
    pub subclass: String,
}

impl RobotId {
    /// Parses the SYNC2 reply data: three NUL-terminated strings (missing ones are empty).
    pub fn parse(data: &[u8]) -> RobotId {
        let mut parts = data.split(|&b| b == 0).map(|s| {
            let s = String::from_utf8_lossy(s);
            s.chars().filter(|c| !c.is_control()).collect::<String>()
        });
        RobotId {
            name: parts.next().unwrap_or_default(),
            class: parts.next().unwrap_or_default(),
            subclass: parts.next().unwrap_or_default(),
        }
    }
}

/// One SIP, decoded and converted, with the sonar table after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotUpdate {
    /// When it arrived.
    pub at: Time,
    /// The raw SIP.
    pub sip: Sip,
    /// Odometry and velocities in physical units.
    pub state: RobotState,
    /// The latest reading of every transducer, this SIP's included.
    pub sonar: SonarTable,
}

/// Why the link was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossReason {
    /// No valid packet within `loss_timeout_ms`.
    Silence,
    /// The transport reported the connection closed.
    Closed,
    /// The transport failed otherwise (read or write error).
    Error,
}

/// What the link reports to the control loop.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // Kept inline: no allocation per SIP.
pub enum LinkEvent {
    /// First connection made: the robot is open, enabled, its sonar on and its velocity zero.
    Connected(RobotId),
    /// Connected again after a loss; the robot was stopped and no earlier command is in force.
    Reconnected(RobotId),
    /// A SIP.
    Robot(RobotUpdate),
    /// The link was lost; commands are dropped until the next `Reconnected`.
    Lost {
        /// Why.
        reason: LossReason,
        /// When the loss was detected.
        at: Time,
    },
}

/// The link's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkStats {
    /// The packet decoder's counters (all connections).
    pub decode: DecodeStats,
    /// SIPs decoded.
    pub sips: u64,
    /// SIP-typed packets too short for their fields (dropped).
    pub bad_sips: u64,
    /// Other robot packets, skipped.
    pub skipped_packets: u64,
    /// Connections completed (the first and every reconnect).
    pub connects: u64,
    /// Losses of a running link.
    pub losses: u64,
    /// SYNC replies that did not come in time (each re-send).
    pub sync_timeouts: u64,
    /// Connection attempts abandoned after the retries.
    pub sync_failures: u64,
    /// CLOSEs sent because SIPs arrived during sync.
    pub closes_during_sync: u64,
    /// Failed transport reopen attempts.
    pub reopen_failures: u64,
    /// Motion commands sent (VEL + RVEL pairs), keep-alive re-sends not included.
    pub commands_sent: u64,
    /// Motion commands dropped because the link was not running.
    pub commands_dropped: u64,
    /// Motion commands clipped to the velocity limits.
    pub commands_saturated: u64,
    /// Motion commands with a non-finite value, sent as zero.
    pub commands_nonfinite: u64,
    /// Keep-alive writes (motion re-sends or PULSE).
    pub keepalives: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Waiting for the echo of SYNC`step`.
    Sync { step: u8, sent_at: Time, tries: u32 },
    /// CLOSE sent during sync; discarding input until `until`.
    Settle { until: Time },
    /// Open and streaming.
    Running,
    /// Transport closed; reopen at `retry_at`.
    Down { retry_at: Time },
    /// Shut down for good.
    Shut,
}

/// The translational and rotational command as sent: VEL (mm/s) and RVEL (deg/s, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotionCommand {
    /// VEL, mm/s, + forward.
    pub vel_mm_s: i16,
    /// RVEL, deg/s, + counter-clockwise.
    pub rvel_deg_s: i16,
    /// Whether either value was clipped to its limit.
    pub saturated: bool,
    /// Whether an input was not finite (and taken as zero).
    pub nonfinite: bool,
}

impl MotionCommand {
    /// Converts the paper's command (v in m/s forward, ω in rad/s clockwise-positive) to VEL/RVEL,
    /// rounded to whole units and saturated to the robot's limits.
    pub fn from_paper(v_m_s: f64, omega_paper_rad_s: f64, robot: &RobotParams) -> MotionCommand {
        let nonfinite = !(v_m_s.is_finite() && omega_paper_rad_s.is_finite());
        let conv = |x: f64, limit: f64| -> (i16, bool) {
            if !x.is_finite() {
                return (0, false);
            }
            let lim = limit.clamp(0.0, 32767.0).floor();
            let r = x.round();
            if r.abs() > lim {
                ((lim * r.signum()) as i16, true)
            } else {
                (r as i16, false)
            }
        };
        let (vel, sv) = conv(v_m_s * 1000.0, robot.max_velocity_mm_s);
        let (rvel, sr) = conv(
            rvel_deg_s_from_paper_omega(omega_paper_rad_s),
            robot.max_rot_velocity_deg_s,
        );
        MotionCommand {
            vel_mm_s: vel,
            rvel_deg_s: rvel,
            saturated: sv || sr,
            nonfinite,
        }
    }
}

/// The P2OS link to one robot.
pub struct Link {
    transport: Box<dyn Transport>,
    robot: RobotParams,
    params: LinkParams,
    decoder: StreamDecoder,
    odometry: Odometry,
    sonar: SonarTable,
    phase: Phase,
    id: Option<RobotId>,
    ever_connected: bool,
    backoff: Duration,
    last_rx: Time,
    last_tx: Time,
    motion: Option<(i16, i16)>,
    pending_loss: Option<(LossReason, Time)>,
    stats: LinkStats,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("transport", &self.transport.describe())
            .field("phase", &self.phase)
            .field("robot", &self.id)
            .field("stats", &self.stats)
            .finish()
    }
}

/// Most reads per poll (so that a flooding peer cannot starve the caller).
const MAX_READS_PER_POLL: usize = 8;

impl Link {
    /// Starts connecting over an open `transport` at `now`: stops any motion a robot left open may still
    /// have, then sends SYNC0. Drive it with [`Link::poll`] until [`LinkEvent::Connected`].
    pub fn connect(
        transport: Box<dyn Transport>,
        robot: &RobotParams,
        params: &LinkParams,
        now: Time,
    ) -> Link {
        let mut link = Link {
            transport,
            robot: robot.clone(),
            params: params.clone(),
            decoder: StreamDecoder::default(),
            odometry: Odometry::new(),
            sonar: SonarTable::default(),
            phase: Phase::Down { retry_at: now },
            id: None,
            ever_connected: false,
            backoff: Duration::from_millis(params.backoff_min_ms),
            last_rx: now,
            last_tx: now,
            motion: None,
            pending_loss: None,
            stats: LinkStats::default(),
        };
        link.start_sync(now);
        link
    }

    /// The counters.
    pub fn stats(&self) -> LinkStats {
        let mut s = self.stats;
        s.decode = self.decoder.stats();
        s
    }

    /// Whether the link is open and streaming.
    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// The robot named by the last SYNC2 reply.
    pub fn robot_id(&self) -> Option<&RobotId> {
        self.id.as_ref()
    }

    /// The latest sonar readings.
    pub fn sonar(&self) -> &SonarTable {
        &self.sonar
    }

    /// The motion command in force (VEL mm/s, RVEL deg/s), re-sent as keep-alive; `None` after a
    /// (re)connect until the next [`Link::command`].
    pub fn motion(&self) -> Option<(i16, i16)> {
        self.motion
    }

    /// The latest time by which [`Link::poll`] must be called again for the link's own timers (SYNC
    /// timeout, settle, reconnect, keep-alive, loss detection); `None` after shutdown. While the link is
    /// down, `poll` returns at once without waiting, so a caller's loop should sleep until this (or its
    /// own next deadline) rather than poll in a spin.
    pub fn next_wakeup(&self) -> Option<Time> {
        let ms = Duration::from_millis;
        match self.phase {
            Phase::Sync { sent_at, .. } => Some(sent_at + ms(self.params.sync_timeout_ms)),
            Phase::Settle { until } => Some(until),
            Phase::Running => Some(
                (self.last_tx + ms(self.params.keepalive_ms))
                    .min(self.last_rx + ms(self.params.loss_timeout_ms)),
            ),
            Phase::Down { retry_at } => Some(retry_at),
            Phase::Shut => None,
        }
    }

    /// The transport's endpoint.
    pub fn endpoint(&self) -> &str {
        self.transport.describe()
    }

    fn write(&mut self, cmds: &[Command], now: Time) -> Result<(), TransportError> {
        let mut buf = [0u8; 128];
        let mut n = 0;
        for c in cmds {
            let f = c.encode();
            let b = f.as_bytes();
            if n + b.len() > buf.len() {
                self.transport
                    .write_all(buf.get(..n).unwrap_or(&[]))
                    .map_err(|e| {
                        tracing::debug!(endpoint = self.transport.describe(), "write: {e}");
                        e
                    })?;
                n = 0;
            }
            if let Some(dst) = buf.get_mut(n..n + b.len()) {
                dst.copy_from_slice(b);
                n += b.len();
            }
        }
        if n > 0 {
            self.transport.write_all(buf.get(..n).unwrap_or(&[]))?;
        }
        self.last_tx = now;
        Ok(())
    }

    /// Reopened (or fresh) transport: stop first, then SYNC0.
    fn start_sync(&mut self, now: Time) {
        self.decoder.clear();
        // Harmless to a robot waiting for SYNC0 (it ignores other packets); stops one left open.
        let r = self.write(&[Command::Vel(0), Command::RVel(0), Command::Sync0], now);
        match r {
            Ok(()) => {
                self.phase = Phase::Sync {
                    step: 0,
                    sent_at: now,
                    tries: 1,
                }
            }
            Err(e) => self.fail_attempt(now, &e),
        }
    }

    fn fail_attempt(&mut self, now: Time, e: &TransportError) {
        tracing::debug!(
            endpoint = self.transport.describe(),
            "connect attempt failed: {e}"
        );
        self.transport.close();
        self.schedule_retry(now);
    }

    fn schedule_retry(&mut self, now: Time) {
        self.phase = Phase::Down {
            retry_at: now + self.backoff,
        };
        self.backoff = (self.backoff * 2).min(Duration::from_millis(self.params.backoff_max_ms));
    }

    fn lose(&mut self, now: Time, reason: LossReason, events: &mut Vec<LinkEvent>) {
        let was_running = self.phase == Phase::Running;
        self.transport.close();
        self.motion = None;
        self.schedule_retry(now);
        if was_running {
            self.stats.losses += 1;
            tracing::warn!(
                endpoint = self.transport.describe(),
                ?reason,
                "robot link lost"
            );
            events.push(LinkEvent::Lost { reason, at: now });
        }
    }

    /// Reads the transport, advances the state machine to `now` and appends what happened to `events`.
    pub fn poll(&mut self, now: Time, events: &mut Vec<LinkEvent>) {
        if let Some((reason, at)) = self.pending_loss.take() {
            events.push(LinkEvent::Lost { reason, at });
        }
        match self.phase {
            Phase::Shut => return,
            Phase::Down { retry_at } => {
                if now < retry_at {
                    return;
                }
                match self.transport.reopen() {
                    Ok(()) => {
                        tracing::info!(endpoint = self.transport.describe(), "transport reopened");
                        self.start_sync(now);
                    }
                    Err(e) => {
                        self.stats.reopen_failures += 1;
                        tracing::debug!("reopen failed: {e}");
                        self.schedule_retry(now);
                    }
                }
                return;
            }
            _ => {}
        }
        let mut timeout = Duration::from_millis(self.params.read_timeout_ms);
        for _ in 0..MAX_READS_PER_POLL {
            let mut rx = [0u8; 512];
            let n = match self.transport.read(&mut rx, timeout) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) => {
                    let reason = match e {
                        TransportError::Closed { .. } => LossReason::Closed,
                        _ => LossReason::Error,
                    };
                    self.lose(now, reason, events);
                    return;
                }
            };
            timeout = Duration::ZERO;
            // The decoder is taken out so that each packet is handled, in order, as it is decoded: a
            // packet may change the phase and with it what the following ones mean.
            let mut decoder = std::mem::take(&mut self.decoder);
            for p in decoder.decode(now, rx.get(..n).unwrap_or(&[])) {
                self.handle(now, &p, events);
            }
            self.decoder = decoder;
            if matches!(self.phase, Phase::Down { .. } | Phase::Shut) {
                return;
            }
        }
        self.timers(now, events);
    }

    fn timers(&mut self, now: Time, events: &mut Vec<LinkEvent>) {
        match self.phase {
            Phase::Sync {
                step,
                sent_at,
                tries,
            } => {
                if now.saturating_since(sent_at)
                    < Duration::from_millis(self.params.sync_timeout_ms)
                {
                    return;
                }
                self.stats.sync_timeouts += 1;
                if tries >= self.params.sync_retries {
                    self.stats.sync_failures += 1;
                    tracing::debug!(step, "no reply to SYNC{step}: attempt failed");
                    self.transport.close();
                    self.schedule_retry(now);
                    return;
                }
                // A SYNC0 reaching a robot still open from before would be a PULSE that resumes its
                // last motion: stop it first, every time.
                let r = if step == 0 {
                    self.write(&[Command::Vel(0), Command::RVel(0), Command::Sync0], now)
                } else {
                    self.write(&[sync_command(step)], now)
                };
                match r {
                    Ok(()) => {
                        self.phase = Phase::Sync {
                            step,
                            sent_at: now,
                            tries: tries + 1,
                        }
                    }
                    Err(e) => self.fail_attempt(now, &e),
                }
            }
            Phase::Settle { until } => {
                if now >= until {
                    self.start_sync(now);
                }
            }
            Phase::Running => {
                if now.saturating_since(self.last_rx)
                    >= Duration::from_millis(self.params.loss_timeout_ms)
                {
                    self.lose(now, LossReason::Silence, events);
                    return;
                }
                if now.saturating_since(self.last_tx)
                    >= Duration::from_millis(self.params.keepalive_ms)
                {
                    let r = match self.motion {
                        Some((v, w)) => self.write(&[Command::Vel(v), Command::RVel(w)], now),
                        None => self.write(&[Command::Pulse], now),
                    };
                    self.stats.keepalives += 1;
                    if let Err(e) = r {
                        let reason = match e {
                            TransportError::Closed { .. } => LossReason::Closed,
                            _ => LossReason::Error,
                        };
                        self.lose(now, reason, events);
                    }
                }
            }
            Phase::Down { .. } | Phase::Shut => {}
        }
    }

    fn handle(&mut self, now: Time, p: &super::packet::Packet, events: &mut Vec<LinkEvent>) {
        match self.phase {
            Phase::Sync { step, .. } => {
                if is_sip_type(p.kind()) {
                    // The robot is still open from an earlier client.
                    self.stats.closes_during_sync += 1;
                    tracing::info!("SIPs during sync: closing the robot's old connection");
                    match self.write(&[Command::Close], now) {
                        Ok(()) => {
                            self.phase = Phase::Settle {
                                until: now + Duration::from_millis(self.params.close_settle_ms),
                            }
                        }
                        Err(e) => self.fail_attempt(now, &e),
                    }
                    return;
                }
                if p.kind() != step {
                    return;
                }
                let r = match step {
                    0 | 1 => {
                        let next = step + 1;
                        self.write(&[sync_command(next)], now).map(|_| {
                            self.phase = Phase::Sync {
                                step: next,
                                sent_at: now,
                                tries: 1,
                            };
                        })
                    }
                    _ => {
                        let id = RobotId::parse(p.data());
                        self.open(now, id, events)
                    }
                };
                if let Err(e) = r {
                    self.fail_attempt(now, &e);
                }
            }
            Phase::Settle { .. } => {}
            Phase::Running => {
                self.last_rx = now;
                if !is_sip_type(p.kind()) {
                    self.stats.skipped_packets += 1;
                    return;
                }
                match Sip::decode(p) {
                    Ok(sip) => {
                        self.stats.sips += 1;
                        let state = self.odometry.update(&sip, &self.robot);
                        for r in sip.sonar.as_slice() {
                            let mm = sonar_range_mm(r, &self.robot);
                            self.sonar.record(
                                usize::from(r.number),
                                mm,
                                self.robot.sonar_max_range_mm,
                                now,
                            );
                        }
                        events.push(LinkEvent::Robot(RobotUpdate {
                            at: now,
                            sip,
                            state,
                            sonar: self.sonar,
                        }));
                    }
                    Err(e) => {
                        self.stats.bad_sips += 1;
                        tracing::debug!("bad SIP dropped: {e}");
                    }
                }
            }
            Phase::Down { .. } | Phase::Shut => {}
        }
    }

    fn open(
        &mut self,
        now: Time,
        id: RobotId,
        events: &mut Vec<LinkEvent>,
    ) -> Result<(), TransportError> {
        self.write(
            &[
                Command::Open,
                Command::Enable(1),
                Command::Sonar(1),
                Command::Vel(0),
                Command::RVel(0),
            ],
            now,
        )?;
        tracing::info!(
            endpoint = self.transport.describe(),
            name = id.name,
            class = id.class,
            subclass = id.subclass,
            "robot connected"
        );
        self.phase = Phase::Running;
        self.last_rx = now;
        self.motion = None;
        self.odometry.reset();
        self.sonar.clear();
        self.backoff = Duration::from_millis(self.params.backoff_min_ms);
        self.stats.connects += 1;
        self.id = Some(id.clone());
        events.push(if self.ever_connected {
            LinkEvent::Reconnected(id)
        } else {
            LinkEvent::Connected(id)
        });
        self.ever_connected = true;
        Ok(())
    }

    /// Sends the paper's command (v m/s forward, ω rad/s clockwise-positive) as VEL and RVEL, saturated
    /// to the robot's limits; it stays in force (re-sent as keep-alive) until the next one. Returns what
    /// was sent, or `None` when the link is not running (the command is dropped, not queued).
    pub fn command(
        &mut self,
        v_m_s: f64,
        omega_paper_rad_s: f64,
        now: Time,
    ) -> Option<MotionCommand> {
        if self.phase != Phase::Running {
            self.stats.commands_dropped += 1;
            return None;
        }
        let m = MotionCommand::from_paper(v_m_s, omega_paper_rad_s, &self.robot);
        self.stats.commands_saturated += u64::from(m.saturated);
        self.stats.commands_nonfinite += u64::from(m.nonfinite);
        match self.write(
            &[Command::Vel(m.vel_mm_s), Command::RVel(m.rvel_deg_s)],
            now,
        ) {
            Ok(()) => {
                self.stats.commands_sent += 1;
                self.motion = Some((m.vel_mm_s, m.rvel_deg_s));
                Some(m)
            }
            Err(e) => {
                let reason = match e {
                    TransportError::Closed { .. } => LossReason::Closed,
                    _ => LossReason::Error,
                };
                self.transport.close();
                self.motion = None;
                self.stats.losses += 1;
                self.schedule_retry(now);
                self.pending_loss = Some((reason, now));
                None
            }
        }
    }

    /// Stops the robot and closes the P2OS connection: zero velocity, ENABLE 0, CLOSE (when running).
    /// Later polls and commands do nothing; the transport itself is closed when the link is dropped.
    pub fn shutdown(&mut self, now: Time) -> Result<(), TransportError> {
        let r = match self.phase {
            Phase::Running => self.write(
                &[
                    Command::Vel(0),
                    Command::RVel(0),
                    Command::Enable(0),
                    Command::Close,
                ],
                now,
            ),
            _ => Ok(()),
        };
        // The transport stays open until the link is dropped, so that the last bytes are delivered (a
        // pty discards unread bytes on hang-up; a socket closed at once may lose them too).
        self.phase = Phase::Shut;
        self.motion = None;
        r
    }
}

fn sync_command(step: u8) -> Command {
    match step {
        0 => Command::Sync0,
        1 => Command::Sync1,
        _ => Command::Sync2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_command_to_vel_rvel() {
        let r = RobotParams::default();
        // ω = +0.5 rad/s (clockwise, the paper) is RVEL −28.65 → −29 deg/s.
        let m = MotionCommand::from_paper(0.2, 0.5, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.saturated), (200, -29, false));
        let m = MotionCommand::from_paper(-0.1234, -0.1, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s), (-123, 6));
        // Saturation at the configured limits.
        let m = MotionCommand::from_paper(5.0, -20.0, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.saturated), (2200, 500, true));
        let tight = RobotParams {
            max_velocity_mm_s: 300.0,
            max_rot_velocity_deg_s: 20.5,
            ..RobotParams::default()
        };
        let m = MotionCommand::from_paper(-0.4, 1.0, &tight);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.saturated), (-300, -20, true));
        let m = MotionCommand::from_paper(f64::NAN, f64::INFINITY, &r);
        assert_eq!((m.vel_mm_s, m.rvel_deg_s, m.nonfinite), (0, 0, true));
    }

    #[test]
    fn robot_id_from_sync2() {
        let id = RobotId::parse(b"AMRISim\0Pioneer\0p2de\0");
        assert_eq!(
            (id.name.as_str(), id.class.as_str(), id.subclass.as_str()),
            ("AMRISim", "Pioneer", "p2de")
        );
        assert_eq!(RobotId::parse(b"x").class, "");
    }

    #[test]
    fn params_check() {
        let mut c = Checker::default();
        LinkParams::default().check("link", &mut c);
        assert!(c.violations.is_empty());
        let bad = LinkParams {
            loss_timeout_ms: 1500,
            backoff_min_ms: 500,
            backoff_max_ms: 100,
            ..LinkParams::default()
        };
        bad.check("link", &mut c);
        let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(keys, ["link.loss_timeout_ms", "link.backoff_max_ms"]);
    }
}
