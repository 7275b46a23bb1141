//! The robot link's stage: samples in, commands out, the link's health, and the safe stop that
//! always ends with a stop, the motors disabled and the link closed.

use super::*;

/// How long the link waits for control's last command after a stop is requested.
const STOP_GRACE: Duration = Duration::from_secs(1);

/// The link stage's hold on the robot port: however the stage ends, the robot is stopped, its motors
/// disabled and the link closed. On the way out of its loop the stage does it itself and calls
/// [`PortGuard::done`]; a panic unwinding through the stage (in the port or in the stage's own code)
/// does it in `drop`, with [`RobotPort::shutdown`]: one write, bounded by the transport's write
/// timeout. A second panic in the port there is caught and reported, never an abort.
struct PortGuard<'a> {
    port: &'a mut dyn RobotPort,
    ctx: &'a Ctx,
    done: bool,
}

impl PortGuard<'_> {
    /// The stage has stopped the robot and shut the port itself.
    fn done(&mut self) {
        self.done = true;
        self.ctx.stop.confirm_robot_stopped();
    }
}

impl Drop for PortGuard<'_> {
    fn drop(&mut self) {
        if self.done {
            return;
        }
        let now = self.ctx.clock.now();
        let port = &mut *self.port;
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| port.shutdown(now))) {
            Ok(Ok(())) => tracing::error!(
                "the link stage is unwinding: robot stopped, motors disabled and link closed"
            ),
            Ok(Err(e)) => {
                tracing::error!(error = %e, "the link stage is unwinding: the final stop failed")
            }
            Err(_) => tracing::error!(
                "the link stage is unwinding: the robot port panicked again on the final stop"
            ),
        }
        self.ctx.stop.confirm_robot_stopped();
    }
}

pub(super) fn link_stage(
    ctx: &Ctx,
    s: &Settings,
    port: &mut dyn RobotPort,
    commands: Receiver<VelocityCommand>,
    robot: Sender<RobotSample>,
    report: &std::sync::Mutex<LinkReport>,
) -> Result<(), StageError> {
    let mut guard = PortGuard {
        port,
        ctx,
        done: false,
    };
    let port: &mut dyn RobotPort = &mut *guard.port;
    let clock = &ctx.clock;
    let lost = ctx.stats.counter("link.lost");
    let restored = ctx.stats.counter("link.restored");
    let stale = ctx.stats.counter("link.stale_commands");
    let nonfinite_sonar = ctx.stats.counter(finite::counter::SONAR);
    let nonfinite_odometry = ctx.stats.counter(finite::counter::ODOMETRY);
    let mut events = Vec::with_capacity(16);
    let mut last: Option<VelocityCommand> = None;
    let mut health = LinkHealth::default();
    let mut down_since: Option<Time> = None;
    let mut outcome = Ok(());
    let note = |cmd: VelocityCommand, health: &LinkHealth| {
        let mut r = report.lock().unwrap_or_else(|e| e.into_inner());
        r.sent += 1;
        r.last = Some(cmd);
        r.health = *health;
    };
    let too_old = |cmd: &VelocityCommand, now: Time| {
        !cmd.is_stop() && now.saturating_since(cmd.stamp) > s.command_max_age
    };
    let mut stop_seen: Option<Time> = None;
    loop {
        let now = clock.now();
        match commands.latest() {
            Ok(Some((cmd, _))) => {
                // A command handed over late (a stalled control stage) is not sent: the watchdog below
                // sends a stop in its place.
                last = Some(cmd);
                if !too_old(&cmd, now) {
                    port.command(now, &cmd);
                    note(cmd, &health);
                }
            }
            Ok(None) => {}
            Err(_) => break,
        }
        // The watchdog: a command older than its age limit never keeps the robot moving.
        if let Some(cmd) = last
            && too_old(&cmd, now)
        {
            stale.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(age = ?now.saturating_since(cmd.stamp), "no fresh command: stopping the robot");
            let stop = VelocityCommand::stop(now);
            port.command(now, &stop);
            note(stop, &health);
            last = Some(stop);
        }
        // Control's last command is a stop and then it hangs up (the `Err` above); a control stage that
        // does not hang up within the grace period is not waited for.
        if ctx.stop.is_requested() {
            if ctx.stop.is_urgent() {
                tracing::warn!("stopping the robot now (second signal)");
                break;
            }
            let seen = *stop_seen.get_or_insert(now);
            if now.saturating_since(seen) > STOP_GRACE {
                tracing::warn!("control did not finish within the stop grace period");
                break;
            }
        }
        events.clear();
        if let Err(e) = port.poll(clock, now + s.link_poll, &mut events) {
            outcome = Err(StageError::Robot(e));
            break;
        }
        for ev in events.drain(..) {
            match ev {
                LinkEvent::Sample(mut sample) => {
                    let bad = finite::check_robot(&mut sample);
                    if bad.sonar {
                        nonfinite_sonar.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(seq = sample.seq, "a non-finite sonar posture: invalid");
                    }
                    if bad.odometry {
                        nonfinite_odometry.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(
                            seq = sample.seq,
                            omega = sample.omega_rad_s,
                            speed = sample.speed_m_s,
                            "a non-finite odometry: refused by control"
                        );
                    }
                    // Control may have gone (shutdown): the samples are simply not needed any more.
                    let _ = robot.send(sample);
                }
                LinkEvent::Connected => {
                    health.connected_at = Some(clock.now());
                }
                LinkEvent::Lost(why) => {
                    lost.fetch_add(1, Ordering::Relaxed);
                    health.losses += 1;
                    down_since.get_or_insert(clock.now());
                    tracing::warn!(reason = %why, "robot link lost; reconnecting");
                    last = None;
                }
                LinkEvent::Restored => {
                    restored.fetch_add(1, Ordering::Relaxed);
                    if let Some(t) = down_since.take() {
                        health.down += clock.now().saturating_since(t);
                    }
                    tracing::info!("robot link restored");
                }
            }
        }
        if clock.is_virtual() && clock.now() == now {
            // A port that did not wait (nothing to read) must not spin the virtual clock in place.
            if clock.sleep_until(now + s.link_poll) == Wake::Halted {
                break;
            }
        }
    }
    let now = clock.now();
    if let Some(t) = down_since {
        health.down += now.saturating_since(t);
        health.down_at_end = true;
    }
    let stop = VelocityCommand::stop(now);
    port.command(now, &stop);
    note(stop, &health);
    report.lock().unwrap_or_else(|e| e.into_inner()).health = health;
    let shut = port.shutdown(now);
    guard.done();
    tracing::info!(
        commands = report.lock().unwrap_or_else(|e| e.into_inner()).sent,
        "robot stopped, disabled and link closed"
    );
    outcome?;
    shut.map_err(StageError::Close)
}
