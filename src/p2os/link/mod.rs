//! The robot link: the P2OS connection state machine, keep-alive, velocity commands, link-loss
//! detection with reconnect and backoff, and shutdown, over any [`Transport`].
//!
//! Single-threaded and driven by the caller: [`Link::poll`] reads what the transport has (waiting at
//! most `read_timeout_ms`, the only real wait), advances the state machine on the `now` it is given and
//! appends [`P2osEvent`]s; [`Link::command`] sends a velocity command; [`Link::shutdown`] stops the robot
//! and closes. Every timer runs on the `Time` values passed in, so a test with the mock transport and a
//! zero read timeout runs without sleeping. Call `poll` at least every 100 ms.
//!
//! Connection, as the Pioneer's own client (ARIA's `ArRobot::asyncConnectHandler`) makes it, and safe for
//! the peers that echo whatever they get during the handshake (AMRISim, MobileSim):
//! 1. **Listen** `listen_ms` without sending anything. A robot still open from an earlier client streams
//!    SIPs; it is sent CLOSE (which stops it) and, after `close_settle_ms`, listened to again. It is never
//!    sent a SYNC0, which an open robot takes as a PULSE that resumes its last motion.
//! 2. **Sync**: SYNC0, SYNC1, SYNC2, nothing else, each waiting `sync_timeout_ms` for its reply. A reply
//!    for another step (a late duplicate, or a peer answering out of sequence) is ignored and counted; a
//!    timeout restarts at SYNC0, as ARIA does, after listening again (a robot plugged back in meanwhile
//!    is heard before it is sent anything); the second timeout of an attempt sends CLOSE first (ARIA's
//!    "close possible old connection", for a robot left synced but not open); after `sync_retries`
//!    timeouts the attempt fails, the transport is closed and reopened with exponential backoff.
//! 3. **Open**: the SYNC2 reply names the robot (name, class, subclass); the sub-model is resolved from
//!    the subclass ([`RobotConfig::resolve`]; a key set in `[robot]` wins) and logged; then OPEN,
//!    ENABLE 1, SONAR 1, a zero VEL/RVEL and a CONFIG request go out in one write (the robot's CONFIG
//!    packet is logged when it comes).
//!
//! With [`Link::give_up_after`], no connection within that time from [`Link::connect`] is a failure:
//! [`P2osEvent::Failed`] with what was heard ([`ConnectFailure`]), and the link shuts. Later losses never
//! give up. While running, the current motion command (or PULSE) is re-sent whenever `keepalive_ms` passed
//! without a write; no valid packet for `loss_timeout_ms`, or a closed transport, is a loss: the caller
//! gets [`P2osEvent::Lost`], the transport is reopened with exponential backoff, and after a reconnect the
//! robot is stopped and no earlier command is replayed; motion resumes only with the caller's next
//! [`Link::command`].

use std::time::Duration;

use super::sonar_table::SonarTable;
use crate::clock::Time;

mod handshake;
mod motion;
mod params;
mod running;

pub use motion::MotionCommand;
pub use params::{LinkParams, LinkStats};

use super::command::ClientCommand;
pub use super::connect::{ConnectFailure, Heard, RobotId};
use super::model::RobotModel;
use super::packet::{DecodeStats, StreamDecoder};
use super::robot::{RobotConfig, RobotParams};
use super::sip::{Odometry, RobotState, Sip};
use super::transport::{Transport, TransportError};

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
pub enum P2osEvent {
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
    /// The link gave up: no connection within the connect timeout, or a robot agvd cannot drive. The
    /// link is shut; nothing more will come.
    Failed(ConnectFailure),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Listening before the handshake; SYNC0 at `until`.
    Listen { until: Time },
    /// Waiting for the reply to SYNC`step`.
    Sync { step: u8, sent_at: Time },
    /// CLOSE sent during the connection; discarding input until `until`, then listening again.
    Settle { until: Time },
    /// Open and streaming.
    Running,
    /// Transport closed; reopen at `retry_at`.
    Down { retry_at: Time },
    /// Shut down for good.
    Shut,
}

/// The P2OS link to one robot.
pub struct Link {
    transport: Box<dyn Transport>,
    config: RobotConfig,
    robot: RobotParams,
    model: &'static RobotModel,
    params: LinkParams,
    decoder: StreamDecoder,
    odometry: Odometry,
    sonar: SonarTable,
    phase: Phase,
    /// Timeouts in the current connection attempt.
    attempt_timeouts: u32,
    id: Option<RobotId>,
    ever_connected: bool,
    started_at: Time,
    give_up_at: Option<(Time, Duration)>,
    heard: Heard,
    heard_decode_base: DecodeStats,
    backoff: Duration,
    last_rx: Time,
    last_tx: Time,
    motion: Option<(i16, i16)>,
    /// The robot's CONFIG packet was logged for this connection.
    config_seen: bool,
    pending: Vec<P2osEvent>,
    stats: LinkStats,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("transport", &self.transport.describe())
            .field("phase", &self.phase)
            .field("robot", &self.id)
            .field("model", &self.model.name)
            .field("stats", &self.stats)
            .finish()
    }
}

/// Most reads per poll (so that a flooding peer cannot starve the caller).
const MAX_READS_PER_POLL: usize = 8;

fn loss_reason(e: &TransportError) -> LossReason {
    match e {
        TransportError::Closed { .. } => LossReason::Closed,
        _ => LossReason::Error,
    }
}

impl Link {
    /// Starts connecting over an open `transport` at `now` (see the module doc: listen, then SYNC0).
    /// `robot` is the `[robot]` section: the sub-model (or `auto`) and its overrides. Drive it with
    /// [`Link::poll`] until [`P2osEvent::Connected`].
    pub fn connect(
        transport: Box<dyn Transport>,
        robot: &RobotConfig,
        params: &LinkParams,
        now: Time,
    ) -> Link {
        let mut link = Link {
            transport,
            config: robot.clone(),
            robot: robot.provisional(),
            model: robot.fixed_model().unwrap_or_else(super::model::p2dx),
            params: params.clone(),
            decoder: StreamDecoder::default(),
            odometry: Odometry::new(),
            sonar: SonarTable::default(),
            phase: Phase::Down { retry_at: now },
            attempt_timeouts: 0,
            id: None,
            ever_connected: false,
            started_at: now,
            give_up_at: None,
            heard: Heard::default(),
            heard_decode_base: DecodeStats::default(),
            backoff: Duration::from_millis(params.backoff_min_ms),
            last_rx: now,
            last_tx: now,
            motion: None,
            config_seen: false,
            pending: Vec::new(),
            stats: LinkStats::default(),
        };
        link.start_attempt(now);
        link
    }

    /// Gives up when no robot has completed the handshake `timeout` after [`Link::connect`]: the next
    /// poll then reports [`P2osEvent::Failed`] and the link shuts. Only the first connection can fail so;
    /// after a loss the link reconnects for as long as it is polled.
    pub fn give_up_after(mut self, timeout: Duration) -> Link {
        self.give_up_at = Some((self.started_at + timeout, timeout));
        self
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

    /// The sub-model in use: the connected robot's (or the forced one, or the P2DX before any robot
    /// answered).
    pub fn model(&self) -> &'static RobotModel {
        self.model
    }

    /// The robot's parameters in use (the model's, with the config's overrides).
    pub fn robot(&self) -> &RobotParams {
        &self.robot
    }

    /// What was heard since the last connection (or since the start), for diagnosis.
    pub fn heard(&self) -> Heard {
        let mut h = self.heard.clone();
        h.decode = self.decoder.stats().since(&self.heard_decode_base);
        h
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

    /// The latest time by which [`Link::poll`] must be called again for the link's own timers (listen,
    /// SYNC timeout, settle, reconnect, keep-alive, loss detection, the connect deadline); `None` after
    /// shutdown. While the link is down, `poll` returns at once without waiting, so a caller's loop
    /// should sleep until this (or its own next deadline) rather than poll in a spin.
    pub fn next_wakeup(&self) -> Option<Time> {
        let ms = Duration::from_millis;
        let timer = match self.phase {
            Phase::Listen { until } | Phase::Settle { until } => until,
            Phase::Sync { sent_at, .. } => sent_at + ms(self.params.sync_timeout_ms),
            Phase::Running => (self.last_tx + ms(self.params.keepalive_ms))
                .min(self.last_rx + ms(self.params.loss_timeout_ms)),
            Phase::Down { retry_at } => retry_at,
            Phase::Shut => return None,
        };
        Some(match self.give_up_at {
            Some((at, _)) if !self.ever_connected => timer.min(at),
            _ => timer,
        })
    }

    /// The transport's endpoint.
    pub fn endpoint(&self) -> &str {
        self.transport.describe()
    }

    fn write(&mut self, cmds: &[ClientCommand], now: Time) -> Result<(), TransportError> {
        // One write for the whole batch where it fits: a simulator that reads a packet split across two
        // reads may lose it (AMRISim's receiver), so packets are never split between writes.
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
            self.transport
                .write_all(buf.get(..n).unwrap_or(&[]))
                .map_err(|e| {
                    tracing::debug!(endpoint = self.transport.describe(), "write: {e}");
                    e
                })?;
        }
        self.last_tx = now;
        Ok(())
    }

    /// Reads the transport, advances the state machine to `now` and appends what happened to `events`.
    pub fn poll(&mut self, now: Time, events: &mut Vec<P2osEvent>) {
        events.append(&mut self.pending);
        if let Some((at, timeout)) = self.give_up_at
            && !self.ever_connected
            && now >= at
            && self.phase != Phase::Shut
        {
            let failure = ConnectFailure::Timeout {
                endpoint: self.transport.describe().to_string(),
                after: timeout,
                heard: self.heard(),
            };
            self.fail(failure, events);
            return;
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
                        self.start_attempt(now);
                    }
                    Err(e) => {
                        self.stats.reopen_failures += 1;
                        self.heard.reopen_failures += 1;
                        self.heard.last_reopen_error = Some(e.to_string());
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
                    if self.phase == Phase::Running {
                        self.lose(now, loss_reason(&e), events);
                    } else {
                        self.fail_attempt(now, &e);
                    }
                    return;
                }
            };
            timeout = Duration::ZERO;
            if self.phase != Phase::Running {
                self.heard.bytes += n as u64;
            }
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

    fn timers(&mut self, now: Time, events: &mut Vec<P2osEvent>) {
        let ms = Duration::from_millis;
        match self.phase {
            Phase::Listen { until } => {
                if now >= until {
                    self.send_sync(0, now);
                }
            }
            Phase::Sync { step, sent_at } => {
                if now.saturating_since(sent_at) < ms(self.params.sync_timeout_ms) {
                    return;
                }
                self.stats.sync_timeouts += 1;
                self.attempt_timeouts += 1;
                if self.attempt_timeouts >= self.params.sync_retries {
                    self.stats.sync_failures += 1;
                    tracing::warn!(
                        endpoint = self.transport.describe(),
                        retry_in = ?self.backoff,
                        "no robot completed the handshake (no reply to SYNC{step}); {}",
                        self.heard().diagnosis()
                    );
                    self.transport.close();
                    self.schedule_retry(now);
                } else if self.attempt_timeouts == 2 {
                    // A robot left synced but never opened may ignore SYNC0: ARIA closes it first.
                    tracing::debug!(step, "no reply to SYNC{step}: CLOSE, then sync again");
                    self.stats.closes_on_silence += 1;
                    self.close_robot(now);
                } else {
                    // Listen again before SYNC0: a robot plugged back in meanwhile may be open and
                    // streaming, and must get CLOSE rather than a SYNC0 (a PULSE to it).
                    tracing::debug!(step, "no reply to SYNC{step}: listen, then SYNC0 again");
                    self.listen(now);
                }
            }
            Phase::Settle { until } => {
                if now >= until {
                    self.listen(now);
                }
            }
            Phase::Running => {
                if now.saturating_since(self.last_rx) >= ms(self.params.loss_timeout_ms) {
                    self.lose(now, LossReason::Silence, events);
                    return;
                }
                if now.saturating_since(self.last_tx) >= ms(self.params.keepalive_ms) {
                    let r = match self.motion {
                        Some((v, w)) => {
                            self.write(&[ClientCommand::Vel(v), ClientCommand::RVel(w)], now)
                        }
                        None => self.write(&[ClientCommand::Pulse], now),
                    };
                    self.stats.keepalives += 1;
                    if let Err(e) = r {
                        self.lose(now, loss_reason(&e), events);
                    }
                }
            }
            Phase::Down { .. } | Phase::Shut => {}
        }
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
            &[
                ClientCommand::Vel(m.vel_mm_s),
                ClientCommand::RVel(m.rvel_deg_s),
            ],
            now,
        ) {
            Ok(()) => {
                self.stats.commands_sent += 1;
                self.motion = Some((m.vel_mm_s, m.rvel_deg_s));
                Some(m)
            }
            Err(e) => {
                let mut lost = Vec::new();
                self.lose(now, loss_reason(&e), &mut lost);
                self.pending.append(&mut lost);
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
                    ClientCommand::Vel(0),
                    ClientCommand::RVel(0),
                    ClientCommand::Enable(0),
                    ClientCommand::Close,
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

/// The last line of defence: a link dropped while the robot is open (its owner panicked, or forgot
/// [`Link::shutdown`]) still stops the robot, disables its motors and closes the connection, in one
/// write bounded by the transport's write timeout, so the robot is never left driving until its own
/// watchdog fires.
impl Drop for Link {
    fn drop(&mut self) {
        if self.phase == Phase::Running {
            let at = self.last_tx;
            let sent = self.shutdown(at);
            tracing::warn!(
                endpoint = self.transport.describe(),
                stopped = sent.is_ok(),
                "robot link dropped while open: robot stopped, motors disabled, link closed"
            );
        }
    }
}
