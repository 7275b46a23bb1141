//! The robot side of the graph: the P2OS link behind the [`RobotPort`] port (for the real robot, a
//! TCP simulator and the built-in simulated robot alike), and the simulated robot itself, the P2OS
//! emulator driving the simulated [`World`] at the far end of an in-process byte pipe.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::clock::{Clock, Time, Wake};
use crate::fusion::PostureMeasurement;
use crate::p2os::emulator::{Emulator, EmulatorParams, World as EmulatedWorld};
use crate::p2os::link::{Link, LinkEvent as P2osEvent};
use crate::p2os::robot::{paper_omega_from_rvel_deg_s, rvel_deg_s_from_paper_omega};
use crate::p2os::transport::Transport;
use crate::pipeline::{LinkEvent, PostureSample, RobotPort, RobotSample, TruthSample};
use crate::runtime::chan::Sender;
use crate::runtime::stage::{Ctx, StageResult, StopReason};
use crate::sim::pipe::PipeEnd;
use crate::sim::world::{Truth, World};
use crate::sonar::{self, SonarParams};
use crate::telemetry::record::TruthLog;
use crate::vision::RobotPose;

/// The P2OS link as the graph's robot port.
pub struct LinkPort {
    link: Link,
    sonar: SonarParams,
    events: Vec<P2osEvent>,
    seq: u64,
    rvel_carry: f64,
}

impl LinkPort {
    /// Wraps a link (already connecting); `sonar` configures the sonar posture estimate.
    pub fn new(link: Link, sonar: &SonarParams) -> LinkPort {
        LinkPort {
            link,
            sonar: sonar.clone(),
            events: Vec::with_capacity(8),
            seq: 0,
            rvel_carry: 0.0,
        }
    }

    /// The link's counters.
    pub fn link(&self) -> &Link {
        &self.link
    }
}

impl RobotPort for LinkPort {
    fn poll(&mut self, clock: &Clock, until: Time, out: &mut Vec<LinkEvent>) -> Result<(), String> {
        loop {
            let before = clock.now();
            self.link.poll(before, &mut self.events);
            let had = !self.events.is_empty();
            for ev in self.events.drain(..) {
                match ev {
                    P2osEvent::Connected(id) => {
                        tracing::info!(name = %id.name, class = %id.class, subclass = %id.subclass, endpoint = self.link.endpoint(), "robot connected");
                    }
                    P2osEvent::Reconnected(id) => {
                        tracing::info!(name = %id.name, "robot reconnected; it was stopped");
                        out.push(LinkEvent::Restored);
                    }
                    P2osEvent::Lost { reason, at } => {
                        out.push(LinkEvent::Lost(format!("{reason:?} at {at}")))
                    }
                    P2osEvent::Robot(u) => {
                        let posture = match sonar::estimate_robust(&u.sonar, u.at, &self.sonar) {
                            Ok((p, _)) => Some(PostureMeasurement {
                                x: p.x_tilde_m,
                                theta: p.theta_rad,
                            }),
                            Err(why) => {
                                tracing::trace!(%why, "sonar estimate invalid");
                                None
                            }
                        };
                        let seq = self.seq;
                        self.seq += 1;
                        out.push(LinkEvent::Sample(RobotSample {
                            stamp: u.at,
                            seq,
                            sonar: PostureSample {
                                stamp: u.at,
                                seq,
                                posture,
                                quality: f64::from(u8::from(posture.is_some())),
                            },
                            omega_rad_s: u.state.omega_paper_rad_s,
                            speed_m_s: u.state.v_mm_s / 1000.0,
                            motors_enabled: u.state.motors_enabled,
                        }));
                    }
                }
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

    fn command(&mut self, now: Time, command: &crate::pipeline::Command) -> Result<(), String> {
        // RVEL is a whole number of deg/s, so the small corrections of a robot near the centreline
        // (|ω| < 0.5 deg/s) would all round to zero and the robot would never finish turning. The
        // rounding error is carried to the next command (error feedback), so the mean rotation over a
        // few ticks is the one asked for. A stop is exact and clears the carry.
        let omega = if command.omega_rad_s == 0.0 || !command.omega_rad_s.is_finite() {
            self.rvel_carry = 0.0;
            command.omega_rad_s
        } else {
            let want = rvel_deg_s_from_paper_omega(command.omega_rad_s) + self.rvel_carry;
            let sent = want.round();
            self.rvel_carry = (want - sent).clamp(-0.5, 0.5);
            paper_omega_from_rvel_deg_s(sent)
        };
        // A command while the link is down is dropped by the link (counted): after a reconnect the robot
        // is stopped and only the next command moves it.
        if self.link.command(command.speed_m_s, omega, now).is_none() {
            self.rvel_carry = 0.0;
        }
        Ok(())
    }

    fn shutdown(&mut self, now: Time) -> Result<(), String> {
        self.link.shutdown(now).map_err(|e| e.to_string())
    }
}

/// The simulated world as the emulator's world: the emulator hands it the velocities its drives run
/// at; its sonar ranges come from the corridor model.
pub struct EmulatedCorridor {
    world: Arc<Mutex<World>>,
    /// The range each transducer read at its last firing (the emulator asks per transducer).
    ranges: [Option<f64>; 16],
    /// The odometric (v, ω) of the last step: the plant's actual motion, with encoder noise.
    actual: (f64, f64),
}

impl EmulatedCorridor {
    /// The emulator's view of `world`.
    pub fn new(world: Arc<Mutex<World>>) -> EmulatedCorridor {
        EmulatedCorridor {
            world,
            ranges: [None; 16],
            actual: (0.0, 0.0),
        }
    }
}

impl EmulatedWorld for EmulatedCorridor {
    fn step(&mut self, v_m_s: f64, omega_paper_rad_s: f64, dt_s: f64) {
        let mut w = self.world.lock().unwrap_or_else(|e| e.into_inner());
        if let Err(e) = w.step(v_m_s, omega_paper_rad_s, dt_s) {
            tracing::error!(error = %e, "simulated world step failed");
        }
        for (i, r) in self.ranges.iter_mut().enumerate() {
            *r = w.fire_sonar(i);
        }
        self.actual = w.odometry();
    }

    fn sonar_range(&self, i: usize) -> Option<f64> {
        self.ranges.get(i).copied().flatten()
    }

    fn actual_motion(&self) -> Option<(f64, f64)> {
        Some(self.actual)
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
    pub truth_log: Option<TruthLog>,
    /// The pose for the camera.
    pub pose: SharedPose,
    /// The emulator's time step.
    pub step: Duration,
}

impl SimRobot {
    /// The stage body.
    pub fn run(mut self, ctx: &Ctx) -> StageResult {
        let clock = &ctx.clock;
        let corridor = EmulatedCorridor {
            world: self.world.clone(),
            ranges: [None; 16],
            actual: (0.0, 0.0),
        };
        let mut emu = Emulator::new(corridor, self.emulator.clone(), clock.now());
        let mut input = vec![0u8; 4096];
        let mut output = Vec::with_capacity(4096);
        let mut collided = false;
        let mut next = clock.now();
        loop {
            let now = clock.now();
            let n = match self.pipe.read(&mut input, Duration::ZERO) {
                Ok(n) => n,
                Err(_) => break, // the link hung up: the run is over
            };
            output.clear();
            emu.handle(now, &input[..n], &mut output);
            if !output.is_empty() && self.pipe.write_all(&output).is_err() {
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
            if let Some(log) = &self.truth_log {
                log.write(&sample);
            }
            let _ = self.truth.send(sample);
            let hit = self
                .world
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .collided();
            if hit && !collided {
                collided = true;
                ctx.stop.request(StopReason::Collision);
            }
            next += self.step;
            if clock.sleep_until(next) == Wake::Halted {
                break;
            }
        }
        if let Some(log) = &self.truth_log {
            log.flush();
        }
        Ok(())
    }
}
