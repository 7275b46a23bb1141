//! Tick overrun (issue 7, row 7) and the command watchdog (safety envelope): a controller stand-in
//! that sleeps past its tick under the virtual clock. The overrun is counted, the schedule stays on
//! the k·period grid with the missed ticks skipped (no drift, no burst), and the link replaces the
//! command that aged beyond its limit by a stop.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use agvd::clock::{Clock, Time};
use agvd::pipeline::RobotPortError;
use agvd::pipeline::{
    Controller, FlowSample, FrameEstimator, LinkEvent, Parts, PostureSample, RobotPort,
    RobotSample, Settings, TelemetrySink, TickInputs, VelocityCommand, run,
};
use agvd::pipeline::{SinkError, TelemetryRow};
use agvd::runtime::stage::Ctx;
use agvd::vision::Frame;

struct NoFlow;
impl FrameEstimator<FlowSample> for NoFlow {
    fn process(&mut self, f: &Frame) -> FlowSample {
        FlowSample {
            stamp: f.stamp,
            seq: f.seq,
            flow: None,
            tracks: [0, 0],
        }
    }
}
struct NoLines;
impl FrameEstimator<PostureSample> for NoLines {
    fn process(&mut self, f: &Frame) -> PostureSample {
        PostureSample {
            stamp: f.stamp,
            seq: f.seq,
            posture: None,
            quality: 0.0,
            pitch_rad: None,
        }
    }
}

/// A robot that reports a sample every 100 ms and records every command with the time it arrived.
struct Robot {
    next: Time,
    seq: u64,
    log: Arc<Mutex<Vec<(Time, VelocityCommand)>>>,
}

impl RobotPort for Robot {
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        ev: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError> {
        clock.sleep_until(self.next.min(until));
        let now = clock.now();
        if now >= self.next {
            let sonar = PostureSample {
                stamp: now,
                seq: self.seq,
                posture: None,
                quality: 0.0,
                pitch_rad: None,
            };
            ev.push(LinkEvent::Sample(RobotSample {
                stamp: now,
                seq: self.seq,
                sonar,
                omega_rad_s: 0.0,
                speed_m_s: 0.2,
                motors_enabled: true,
            }));
            self.seq += 1;
            self.next += Duration::from_millis(100);
        }
        Ok(())
    }
    fn command(&mut self, now: Time, c: &VelocityCommand) {
        self.log.lock().unwrap().push((now, *c));
    }
    fn shutdown(&mut self, _now: Time) -> Result<(), RobotPortError> {
        Ok(())
    }
}

/// Drives at 0.2 m/s; at tick `stall_at` it takes `stall` of (virtual) time to decide.
struct SlowController {
    clock: Clock,
    stall_at: u64,
    stall: Duration,
    ticks: Arc<Mutex<Vec<Time>>>,
}

impl Controller for SlowController {
    fn on_robot(&mut self, _s: &RobotSample) {}
    fn tick(&mut self, inputs: &TickInputs, _row: &mut TelemetryRow) -> VelocityCommand {
        self.ticks.lock().unwrap().push(inputs.now);
        if inputs.tick == self.stall_at {
            self.clock.sleep(self.stall);
        }
        VelocityCommand {
            stamp: inputs.now,
            speed_m_s: 0.2,
            omega_rad_s: 0.01,
        }
    }
}

struct Sink;
impl TelemetrySink for Sink {
    fn write(&mut self, _r: &TelemetryRow) -> Result<(), SinkError> {
        Ok(())
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

struct Outcome {
    ticks: Vec<Time>,
    commands: Vec<(Time, VelocityCommand)>,
    ctx: Ctx,
}

fn run_stall(stall_at: u64, stall: Duration) -> Outcome {
    let clock = Clock::virtual_clock();
    let ctx = Ctx::new(clock.clone());
    let ticks = Arc::new(Mutex::new(Vec::new()));
    let log = Arc::new(Mutex::new(Vec::new()));
    let parts = Parts {
        camera: None,
        flow: Box::new(NoFlow),
        lines: Box::new(NoLines),
        robot: Box::new(Robot {
            next: Time::ZERO,
            seq: 0,
            log: log.clone(),
        }),
        controller: Box::new(SlowController {
            clock: clock.clone(),
            stall_at,
            stall,
            ticks: ticks.clone(),
        }),
        telemetry: Box::new(Sink),
        truth: None,
        extra: Vec::new(),
    };
    let settings = Settings {
        duration: Some(Duration::from_secs(6)),
        ..Settings::default()
    };
    run(ctx.clone(), &settings, parts).expect("the graph runs");
    let ticks = ticks.lock().unwrap().clone();
    let commands = log.lock().unwrap().clone();
    Outcome {
        ticks,
        commands,
        ctx,
    }
}

#[test]
fn an_overrun_is_counted_and_the_schedule_skips_ahead_on_the_grid() {
    // Tick 5 (t = 1.0 s) takes 2.05 s: ticks 6..=15 (1.2 s ... 3.0 s) are missed.
    let o = run_stall(5, Duration::from_millis(2050));
    assert_eq!(o.ctx.stats.get("ticks.overrun"), 1);
    let ms: Vec<u64> = o.ticks.iter().map(|t| t.as_nanos() / 1_000_000).collect();
    let mut want: Vec<u64> = (0..=5).map(|k| k * 200).collect();
    // The body ends at 3.05 s; the next tick is the next multiple of 200 ms after it, 3.2 s, then
    // every 200 ms on the same grid: no catch-up burst, no drift.
    want.extend((16..=30).map(|k| k * 200));
    assert_eq!(ms, want);
    for t in &o.ticks {
        assert_eq!(t.as_nanos() % 200_000_000, 0, "tick off the grid at {t}");
    }
}

#[test]
fn no_overrun_without_a_slow_tick() {
    let o = run_stall(u64::MAX, Duration::ZERO);
    assert_eq!(o.ctx.stats.get("ticks.overrun"), 0);
    let ms: Vec<u64> = o.ticks.iter().map(|t| t.as_nanos() / 1_000_000).collect();
    assert_eq!(ms, (0..=30).map(|k| k * 200).collect::<Vec<_>>());
}

#[test]
fn the_watchdog_replaces_a_command_older_than_its_limit_by_a_stop() {
    // The last command before the stall is tick 4's, stamped 0.8 s; tick 5 (1.0 s) then takes
    // 2.05 s. The link must not let the robot drive on beyond Settings::command_max_age (600 ms).
    let o = run_stall(5, Duration::from_millis(2050));
    let limit = Duration::from_millis(600);
    let poll = Settings::default().link_poll;
    let last_drive = Time::from_millis(800);
    let stop = o
        .commands
        .iter()
        .find(|(at, c)| c.is_stop() && *at > last_drive)
        .expect("a stop during the stall");
    let age = stop.0.saturating_since(last_drive);
    assert!(
        age > limit && age <= limit + poll,
        "stop sent {age:?} after the last command"
    );
    // Nothing but that stop reaches the port until control is back (3.05 s).
    let back = Time::from_millis(3050);
    for (at, c) in &o.commands {
        if *at > last_drive + limit && *at < back {
            assert!(c.is_stop(), "{c:?} sent at {at} during the stall");
        }
    }
    // Tick 5's own command comes out of the stall 2.05 s old. The graph hands it to the port
    // (agvd's LinkPort refuses it and sends a stop instead: see faults_safety.rs) and its watchdog
    // follows it with a stop at the same instant; a stale command is never left in force.
    for (k, (at, c)) in o.commands.iter().enumerate() {
        if !c.is_stop() && at.saturating_since(c.stamp) > limit {
            let next = o
                .commands
                .get(k + 1)
                .expect("a command after the stale one");
            assert!(
                next.1.is_stop() && next.0 == *at,
                "stale {c:?} at {at} left in force"
            );
        }
    }
    assert_eq!(o.ctx.stats.get("link.stale_commands"), 2);
    // The robot's last word is a stop.
    assert!(o.commands.last().unwrap().1.is_stop());
}
