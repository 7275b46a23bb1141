//! The robot side of the graph: the P2OS link behind the [`RobotPort`] port (for the real robot, a
//! TCP simulator and the built-in simulated robot alike), and the simulated robot itself, the P2OS
//! emulator driving the simulated [`World`] at the far end of an in-process byte pipe.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::{Clock, Time, Wake};
use crate::config::SafetyConfig;
use crate::fusion::PostureMeasurement;
use crate::p2os::emulator::{Emulator, EmulatorParams};
use crate::p2os::link::{Link, P2osEvent};
use crate::p2os::robot::{paper_omega_from_rvel_deg_s, rvel_deg_s_from_paper_omega};
use crate::p2os::transport::Transport;
use crate::pipeline::{
    LinkEvent, PostureSample, RobotPort, RobotPortError, RobotSample, TruthSample,
};
use crate::runtime::chan::Sender;
use crate::runtime::stage::{Ctx, StopReason};
use crate::runtime::stats::Stats;
use crate::sim::emulated::EmulatedCorridor;
use crate::sim::faults::SonarFaults;
use crate::sim::pipe::PipeEnd;
use crate::sim::world::{Truth, World};
use crate::sonar::{self, SonarParams};
use crate::telemetry::recording::Recorder;
use crate::vision::RobotPose;

/// The command slew limiter: the commanded forward and rotational velocities change no faster than
/// the robot's acceleration limits ([`SafetyConfig`]), so that the robot can follow what it is told
/// and the inverse-dynamics model stays valid. A stop is passed at once (the robot's own deceleration
/// applies) and resets the limiter, as does a reconnect (the robot was stopped).
#[derive(Debug, Clone)]
pub struct SlewLimiter {
    limits: SafetyConfig,
    last: Option<(Time, f64, f64)>,
    limited: u64,
}

impl SlewLimiter {
    /// A limiter with the limits of `limits`, starting from rest.
    pub fn new(limits: &SafetyConfig) -> SlewLimiter {
        SlewLimiter {
            limits: limits.clone(),
            last: None,
            limited: 0,
        }
    }

    /// Forgets the previous command: the robot is at rest.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Commands limited so far.
    pub fn limited(&self) -> u64 {
        self.limited
    }

    /// The command to send at `now` for the wanted `v` (m/s) and `omega` (rad/s, paper sign).
    pub fn limit(&mut self, now: Time, v: f64, omega: f64) -> (f64, f64) {
        if (v == 0.0 && omega == 0.0) || !v.is_finite() || !omega.is_finite() {
            self.last = None;
            return (v, omega);
        }
        let (t0, v0, w0) = self.last.unwrap_or((now, 0.0, 0.0));
        let dt = now
            .saturating_since(t0)
            .min(Duration::from_millis(self.limits.max_step_ms))
            .as_secs_f64();
        let dt = if self.last.is_none() {
            self.limits.max_step_ms as f64 / 1000.0
        } else {
            dt
        };
        let step = |cur: f64, want: f64, acc: f64, dec: f64| -> f64 {
            let speeding_up = want.abs() > cur.abs() && want * cur >= 0.0;
            let max = if speeding_up { acc } else { dec } * dt;
            cur + (want - cur).clamp(-max, max)
        };
        let l = &self.limits;
        let v1 = step(
            v0,
            v,
            l.trans_accel_mm_s2 / 1000.0,
            l.trans_decel_mm_s2 / 1000.0,
        );
        let w1 = step(
            w0,
            omega,
            l.rot_accel_deg_s2.to_radians(),
            l.rot_decel_deg_s2.to_radians(),
        );
        if v1 != v || w1 != omega {
            self.limited += 1;
        }
        self.last = Some((now, v1, w1));
        (v1, w1)
    }
}

/// The link's counters as the run's counters (`link.*`), refreshed at every poll.
struct LinkCounters {
    packets: Arc<AtomicU64>,
    garbage_bytes: Arc<AtomicU64>,
    bad_checksum: Arc<AtomicU64>,
    truncated: Arc<AtomicU64>,
    bad_count: Arc<AtomicU64>,
    sips: Arc<AtomicU64>,
    bad_sips: Arc<AtomicU64>,
    skipped: Arc<AtomicU64>,
    commands_dropped: Arc<AtomicU64>,
    commands_saturated: Arc<AtomicU64>,
    commands_slewed: Arc<AtomicU64>,
    stale_refused: Arc<AtomicU64>,
    reopen_failures: Arc<AtomicU64>,
    sync_failures: Arc<AtomicU64>,
    sync_timeouts: Arc<AtomicU64>,
    sync_out_of_sequence: Arc<AtomicU64>,
    closes_during_sync: Arc<AtomicU64>,
    closes_on_silence: Arc<AtomicU64>,
    connects: Arc<AtomicU64>,
}

impl LinkCounters {
    fn new(stats: &Stats) -> LinkCounters {
        let c = |n: &str| stats.counter(n);
        LinkCounters {
            packets: c("link.packets"),
            garbage_bytes: c("link.garbage_bytes"),
            bad_checksum: c("link.dropped.bad_checksum"),
            truncated: c("link.dropped.truncated"),
            bad_count: c("link.dropped.bad_count"),
            sips: c("link.sips"),
            bad_sips: c("link.dropped.bad_sips"),
            skipped: c("link.skipped_packets"),
            commands_dropped: c("link.commands_dropped"),
            commands_saturated: c("link.commands_saturated"),
            commands_slewed: c("link.commands_slew_limited"),
            stale_refused: c("link.stale_refused"),
            reopen_failures: c("link.reopen_failures"),
            sync_failures: c("link.sync_failures"),
            sync_timeouts: c("link.sync_timeouts"),
            sync_out_of_sequence: c("link.sync_out_of_sequence"),
            closes_during_sync: c("link.closes_during_sync"),
            closes_on_silence: c("link.closes_on_silence"),
            connects: c("link.connects"),
        }
    }

    fn publish(&self, link: &Link, slew: &SlewLimiter, stale_refused: u64) {
        let s = link.stats();
        let set = |c: &AtomicU64, v: u64| c.store(v, Ordering::Relaxed);
        set(&self.packets, s.decode.packets);
        set(&self.garbage_bytes, s.decode.garbage_bytes);
        set(&self.bad_checksum, s.decode.bad_checksum);
        set(&self.truncated, s.decode.truncated);
        set(&self.bad_count, s.decode.bad_count);
        set(&self.sips, s.sips);
        set(&self.bad_sips, s.bad_sips);
        set(&self.skipped, s.skipped_packets);
        set(&self.commands_dropped, s.commands_dropped);
        set(&self.commands_saturated, s.commands_saturated);
        set(&self.commands_slewed, slew.limited());
        set(&self.stale_refused, stale_refused);
        set(&self.reopen_failures, s.reopen_failures);
        set(&self.sync_failures, s.sync_failures);
        set(&self.sync_timeouts, s.sync_timeouts);
        set(&self.sync_out_of_sequence, s.sync_out_of_sequence);
        set(&self.closes_during_sync, s.closes_during_sync);
        set(&self.closes_on_silence, s.closes_on_silence);
        set(&self.connects, s.connects);
    }
}

/// The P2OS link as the graph's robot port.
pub struct LinkPort {
    link: Link,
    sonar: SonarParams,
    events: Vec<P2osEvent>,
    seq: u64,
    sonar_seq: u64,
    last_sonar: Option<(f64, f64, Time)>,
    rvel_carry: f64,
    slew: SlewLimiter,
    max_age: Option<Duration>,
    stale_refused: u64,
    counters: Option<LinkCounters>,
    recorder: Option<Recorder>,
}

impl LinkPort {
    /// Wraps a link (already connecting); `sonar` configures the sonar posture estimate. Commands go
    /// out unlimited until [`LinkPort::with_safety`].
    pub fn new(link: Link, sonar: &SonarParams) -> LinkPort {
        LinkPort {
            link,
            sonar: sonar.clone(),
            events: Vec::with_capacity(8),
            seq: 0,
            sonar_seq: 0,
            last_sonar: None,
            rvel_carry: 0.0,
            slew: SlewLimiter::new(&SafetyConfig {
                trans_accel_mm_s2: 5000.0,
                trans_decel_mm_s2: 5000.0,
                rot_accel_deg_s2: 2000.0,
                rot_decel_deg_s2: 2000.0,
                max_step_ms: 2000,
                ..SafetyConfig::default()
            }),
            max_age: None,
            stale_refused: 0,
            counters: None,
            recorder: None,
        }
    }

    /// Limits the commands' rates of change to `safety`'s acceleration limits, and refuses a motion
    /// command older than `max_age` (stamp to sending), sending a stop in its place.
    pub fn with_safety(mut self, safety: &SafetyConfig, max_age: Duration) -> LinkPort {
        self.slew = SlewLimiter::new(safety);
        self.max_age = Some(max_age);
        self
    }

    /// Motion commands refused (a stop sent instead) because they were older than their age limit.
    pub fn stale_refused(&self) -> u64 {
        self.stale_refused
    }

    /// Records each SIP's sonar ranges into `rec` (`--record`).
    pub fn with_recorder(mut self, rec: Option<Recorder>) -> LinkPort {
        self.recorder = rec;
        self
    }

    /// Publishes the link's counters (decoder drops, SIPs, dropped commands...) as `link.*` in `stats`.
    pub fn with_stats(mut self, stats: &Stats) -> LinkPort {
        self.counters = Some(LinkCounters::new(stats));
        self
    }

    /// The link's counters.
    pub fn link(&self) -> &Link {
        &self.link
    }
}

impl RobotPort for LinkPort {
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        out: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError> {
        loop {
            let before = clock.now();
            self.link.poll(before, &mut self.events);
            let had = !self.events.is_empty();
            for ev in self.events.drain(..) {
                match ev {
                    P2osEvent::Connected(_) => out.push(LinkEvent::Connected),
                    P2osEvent::Reconnected(id) => {
                        tracing::info!(name = %id.name, "robot reconnected; it was stopped");
                        self.slew.reset();
                        out.push(LinkEvent::Restored);
                    }
                    P2osEvent::Failed(why) => {
                        if let Some(c) = &self.counters {
                            c.publish(&self.link, &self.slew, self.stale_refused);
                        }
                        return Err(why.into());
                    }
                    P2osEvent::Lost { reason, at } => {
                        self.slew.reset();
                        out.push(LinkEvent::Lost(format!("{reason:?} at {at}")))
                    }
                    P2osEvent::Robot(u) => {
                        if let Some(rec) = &self.recorder {
                            crate::telemetry::recording::tap::sonar_ranges(rec, u.at, &u.sonar);
                        }
                        let ring = &self.link.model().sonar;
                        let estimate =
                            match sonar::estimate_with_ring(&u.sonar, u.at, &self.sonar, ring) {
                                Ok(p) => Some(p),
                                Err(why) => {
                                    tracing::trace!(%why, "sonar estimate invalid");
                                    None
                                }
                            };
                        // A SIP that brought no new lateral reading repeats the last estimate: it
                        // keeps its sequence number, so that it is fused once.
                        let key = estimate.map(|p| (p.x_tilde_m, p.theta_rad, p.at));
                        if key != self.last_sonar || key.is_none() {
                            self.sonar_seq += 1;
                        }
                        self.last_sonar = key;
                        let seq = self.seq;
                        self.seq += 1;
                        out.push(LinkEvent::Sample(RobotSample {
                            stamp: u.at,
                            seq,
                            sonar: PostureSample {
                                stamp: estimate.map_or(u.at, |p| p.at),
                                seq: self.sonar_seq,
                                posture: estimate.map(|p| PostureMeasurement {
                                    x: Some(p.x_tilde_m),
                                    theta: p.theta_rad,
                                }),
                                quality: f64::from(u8::from(estimate.is_some())),
                                pitch_rad: None,
                            },
                            omega_rad_s: u.state.omega_paper_rad_s,
                            speed_m_s: u.state.v_mm_s / 1000.0,
                            motors_enabled: u.state.motors_enabled,
                        }));
                    }
                }
            }
            if let Some(c) = &self.counters {
                c.publish(&self.link, &self.slew, self.stale_refused);
            }
            let now = clock.now();
            if now >= until || had {
                return Ok(());
            }
            // While the link is down or syncing, poll may return at once: sleep until the link's own
            // next timer (a reconnect attempt, a SYNC timeout) or our deadline, not in a spin. A poll
            // that took no time at all also yields a millisecond.
            let mut wake = if self.link.is_running() {
                now
            } else {
                self.link.next_wakeup().unwrap_or(until)
            };
            if now == before {
                wake = wake.max(now + Duration::from_millis(1));
            }
            if wake > now && clock.sleep_until(wake.min(until)) == Wake::Halted {
                return Ok(());
            }
        }
    }

    fn command(&mut self, now: Time, command: &crate::pipeline::VelocityCommand) {
        // No command older than its age limit reaches the robot, whoever hands it over late.
        let stop;
        let command = match self.max_age {
            Some(max) if !command.is_stop() && now.saturating_since(command.stamp) > max => {
                self.stale_refused += 1;
                tracing::warn!(age = ?now.saturating_since(command.stamp), "stale command refused: stopping the robot");
                stop = crate::pipeline::VelocityCommand::stop(now);
                &stop
            }
            _ => command,
        };
        // RVEL is a whole number of deg/s, so the small corrections of a robot near the centreline
        // (|ω| < 0.5 deg/s) would all round to zero and the robot would never finish turning. The
        // rounding error is carried to the next command (error feedback), so the mean rotation over a
        // few ticks is the one asked for. A stop is exact and clears the carry.
        let (speed, omega) = if self.link.is_running() {
            self.slew.limit(now, command.speed_m_s, command.omega_rad_s)
        } else {
            (command.speed_m_s, command.omega_rad_s)
        };
        let omega = if omega == 0.0 || !omega.is_finite() {
            self.rvel_carry = 0.0;
            omega
        } else {
            let want = rvel_deg_s_from_paper_omega(omega) + self.rvel_carry;
            let sent = want.round();
            self.rvel_carry = (want - sent).clamp(-0.5, 0.5);
            paper_omega_from_rvel_deg_s(sent)
        };
        // A command while the link is down is dropped by the link (counted): after a reconnect the robot
        // is stopped and only the next command moves it.
        if self.link.command(speed, omega, now).is_none() {
            self.rvel_carry = 0.0;
            self.slew.reset();
        }
        if let Some(c) = &self.counters {
            c.publish(&self.link, &self.slew, self.stale_refused);
        }
    }

    fn shutdown(&mut self, now: Time) -> Result<(), RobotPortError> {
        Ok(self.link.shutdown(now)?)
    }
}

/// The simulated robot's counters as the run's counters (`robot.*`): what it sent, and the client
/// packets its decoder dropped.
struct EmulatorCounters {
    sips: Arc<AtomicU64>,
    packets: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
    bad_commands: Arc<AtomicU64>,
    watchdog: Arc<AtomicU64>,
    opens: Arc<AtomicU64>,
}

impl EmulatorCounters {
    fn new(stats: &Stats) -> EmulatorCounters {
        EmulatorCounters {
            sips: stats.counter("robot.sips_sent"),
            packets: stats.counter("robot.packets"),
            dropped: stats.counter("robot.dropped.packets"),
            bad_commands: stats.counter("robot.dropped.bad_commands"),
            watchdog: stats.counter("robot.watchdog_trips"),
            opens: stats.counter("robot.opens"),
        }
    }

    fn publish(&self, s: &crate::p2os::emulator::EmulatorStats) {
        let set = |c: &AtomicU64, v: u64| c.store(v, Ordering::Relaxed);
        set(&self.sips, s.sips);
        set(&self.packets, s.decode.packets);
        set(&self.dropped, s.decode.dropped());
        set(&self.bad_commands, s.bad_commands);
        set(&self.watchdog, s.watchdog_trips);
        set(&self.opens, s.opens);
    }
}

/// The simulated robot's shared pose, read by the rendering camera at each grab.
#[derive(Clone)]
pub struct SharedPose(pub Arc<Mutex<RobotPose>>);

impl SharedPose {
    /// The pose now.
    pub fn get(&self) -> RobotPose {
        *self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The simulated robot's stage: every `step`, hands the emulator what the link wrote, writes back what
/// the robot says, publishes the ground truth and watches for a collision. Ends when the link hangs up.
pub struct SimRobot {
    /// The world (shared with the emulator's world adapter).
    pub world: Arc<Mutex<World>>,
    /// The emulator's parameters.
    pub emulator: EmulatorParams,
    /// The robot's end of the pipe.
    pub pipe: PipeEnd,
    /// Ground truth for telemetry.
    pub truth: Sender<TruthSample>,
    /// Where the ground truth is recorded (`--record`).
    pub truth_log: Option<Recorder>,
    /// The pose for the camera.
    pub pose: SharedPose,
    /// The emulator's time step.
    pub step: Duration,
    /// Injected sonar faults.
    pub sonar_faults: Option<SonarFaults>,
    /// Bumped by the fault layer when the link reconnects after a cut: the robot drops its connection
    /// and waits for SYNC0, as after a reset.
    pub epoch: Option<Arc<AtomicU64>>,
}

impl SimRobot {
    /// The stage body.
    pub fn run(mut self, ctx: &Ctx) {
        let clock = &ctx.clock;
        let mut corridor = EmulatedCorridor::new(self.world.clone());
        if let Some(f) = self.sonar_faults.take() {
            corridor = corridor.with_sonar_faults(f, clock.now());
        }
        let mut emu = Emulator::new(corridor, self.emulator.clone(), clock.now());
        // The robot's side of "stop first": after every OPEN, is the first VEL a zero one?
        emu.set_logging(true);
        let mut awaiting_vel = false;
        let stopped_first = ctx.stats.counter("robot.opens_stopped_first");
        let moved_first = ctx.stats.counter("robot.opens_moved_first");
        let mut input = vec![0u8; 4096];
        let mut output = Vec::with_capacity(4096);
        let mut collided = false;
        let mut next = clock.now();
        let mut epoch = self.epoch.as_ref().map_or(0, |e| e.load(Ordering::Acquire));
        let emu_counters = EmulatorCounters::new(&ctx.stats);
        loop {
            let now = clock.now();
            if let Some(e) = &self.epoch {
                let cur = e.load(Ordering::Acquire);
                if cur != epoch {
                    epoch = cur;
                    tracing::info!("simulated robot: fresh connection (after a link fault)");
                    emu.disconnect();
                }
            }
            emu.world_mut().set_time(now);
            let n = match self.pipe.read(&mut input, Duration::ZERO) {
                Ok(n) => n,
                // The link hung up: the run is over once its last bytes have reached the robot.
                Err(_) if emu.input_in_flight() => 0,
                Err(_) => break,
            };
            output.clear();
            emu.handle(now, &input[..n], &mut output);
            let opened = emu.status().open;
            for (_, c) in emu.take_log() {
                match c {
                    // An OPEN the robot obeyed (one before the handshake is ignored by it).
                    crate::p2os::command::ClientCommand::Open if opened => awaiting_vel = true,
                    crate::p2os::command::ClientCommand::Vel(v) if awaiting_vel => {
                        awaiting_vel = false;
                        let c = if v == 0 { &stopped_first } else { &moved_first };
                        c.fetch_add(1, Ordering::Relaxed);
                    }
                    _ => {}
                }
            }
            if !output.is_empty() && self.pipe.write_all(&output).is_err() && !emu.input_in_flight()
            {
                break;
            }
            let truth: Truth = self.world.lock().unwrap_or_else(|e| e.into_inner()).truth();
            *self.pose.0.lock().unwrap_or_else(|e| e.into_inner()) = truth.pose;
            let sample = TruthSample {
                stamp: now,
                lateral_m: truth.lateral_m,
                heading_rad: truth.pose.theta,
                along_m: truth.pose.y,
            };
            if let Some(rec) = &self.truth_log {
                rec.truth(&sample);
            }
            let _ = self.truth.send(sample);
            let hit = self
                .world
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .collided();
            if hit && !collided {
                collided = true;
                ctx.stop
                    .request(StopReason::Halted(crate::sim::world::COLLISION.to_string()));
            }
            emu_counters.publish(&emu.stats());
            next += self.step;
            if clock.sleep_until(next) == Wake::Halted {
                break;
            }
        }
        emu_counters.publish(&emu.stats());
    }
}
