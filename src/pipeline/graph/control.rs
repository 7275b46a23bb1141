//! The control tick and the telemetry sink: the newest fresh estimate of each source per tick, the
//! controller's command (a stop when it is not finite), and every row written with the simulator's
//! ground truth of its tick.

use super::*;

pub(super) fn control_stage(
    ctx: &Ctx,
    s: &Settings,
    controller: &mut dyn Controller,
    inputs: ControlInputs,
    commands: Sender<VelocityCommand>,
    telemetry: Sender<TickRow>,
    report: &ControlReport,
) -> Result<(), StageError> {
    let clock = &ctx.clock;
    let start = clock.now();
    let mut ticker = Ticker::new(ctx, start, s.tick);
    let mut flow: Latest<FlowSample> = Latest::new(ctx, "flow", s.max_age);
    let mut lines: Latest<PostureSample> = Latest::new(ctx, "lines", s.max_age);
    let mut robot: Latest<RobotSample> = Latest::new(ctx, "robot", s.max_age);
    let end = s.duration.map(|d| start + d);
    let nonfinite_command = ctx.stats.counter(finite::counter::COMMAND);
    let mut last_tick = start;
    while let Some(now) = ticker.wait(clock) {
        last_tick = now;
        if ctx.stop.is_requested() {
            break;
        }
        if end.is_some_and(|e| now > e) {
            ctx.stop.request(StopReason::Duration);
            break;
        }
        let _span = tracing::debug_span!("tick", n = ticker.count()).entered();
        flow.update(&inputs.flow);
        lines.update(&inputs.lines);
        while let Ok(Some(sample)) = inputs.robot.try_recv() {
            controller.on_robot(&sample);
            robot.set(sample);
        }
        let tick = ticker.count() - 1;
        let ins = TickInputs {
            now,
            tick,
            flow: flow.fresh(now).copied(),
            vision: lines.fresh(now).copied(),
            robot: robot.fresh(now).copied(),
        };
        let mut row = TelemetryRow {
            time_s: now.saturating_since(start).as_secs_f64(),
            tick,
            flow_fresh: ins.flow.is_some(),
            vision_fresh: ins.vision.is_some(),
            sonar_fresh: ins.robot.is_some(),
            ..TelemetryRow::default()
        };
        if let Some(r) = &ins.robot {
            row.omega_meas_rad_s = Some(r.omega_rad_s);
            row.speed_meas_m_s = Some(r.speed_m_s);
        }
        let cmd = match finite::finite_command(controller.tick(&ins, &mut row)) {
            Ok(cmd) => cmd,
            Err(stop) => {
                nonfinite_command.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(tick, "a non-finite command: the robot is sent a stop");
                row.omega_cmd_rad_s = Some(0.0);
                row.speed_cmd_m_s = Some(0.0);
                row.stop = true;
                stop
            }
        };
        report.ticks.fetch_add(1, Ordering::Relaxed);
        if commands.send(cmd).is_err() {
            return Err(StageError::Gone("robot link"));
        }
        if telemetry.send(TickRow { at: now, row }).is_err() {
            return Err(StageError::Gone("telemetry"));
        }
        if let Some(why) = controller.gave_up() {
            tracing::error!("control gave up: {why}");
            ctx.stop.request(StopReason::GaveUp(why));
            break;
        }
        if controller.finished() {
            ctx.stop.request(StopReason::Finished);
            break;
        }
    }
    report
        .ended_blind
        .store(controller.blind(), Ordering::Relaxed);
    // The last word to the robot is always a stop.
    let _ = commands.send(VelocityCommand::stop(last_tick.max(clock.now())));
    Ok(())
}

/// Writes every row to the sink, with the ground truth (simulation only) as it was at the row's tick:
/// the simulator's truth reaches telemetry here, never through control.
pub(super) fn telemetry_stage(
    ctx: &Ctx,
    sink: &mut dyn TelemetrySink,
    rows: Receiver<TickRow>,
    truth_rx: Option<Receiver<TruthSample>>,
    max_age: Duration,
    written: &std::sync::atomic::AtomicU64,
) -> Result<(), StageError> {
    let mut truth: Latest<TruthSample> = Latest::new(ctx, "truth", max_age);
    let mut result = Ok(());
    loop {
        match rows.recv() {
            Ok(TickRow { at, mut row }) => {
                if let Some(rx) = &truth_rx {
                    truth.update(rx);
                    if let Some(t) = truth.fresh(at) {
                        row.true_lateral_m = Some(t.lateral_m);
                        row.true_heading_rad = Some(t.heading_rad);
                        row.true_along_m = Some(t.along_m);
                    }
                }
                if result.is_ok() {
                    result = sink.write(&row);
                    if result.is_ok() {
                        written.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Err(RecvError::Timeout) => {}
            Err(RecvError::Disconnected | RecvError::Halted) => break,
        }
    }
    let flushed = sink.flush();
    result?;
    Ok(flushed?)
}
