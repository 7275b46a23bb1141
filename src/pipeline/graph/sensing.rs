//! The sensing stages: the camera on its frame period (reopening with backoff after a fault) and
//! the frame estimators (flow, lines) that turn each frame into a stamped estimate.

use super::*;

pub(super) fn camera_stage(ctx: &Ctx, s: &Settings, cam: &mut dyn Camera, outs: &[Sender<Frame>]) {
    let clock = &ctx.clock;
    let faults = ctx.stats.counter("camera.faults");
    let mut ticker = Ticker::new(ctx, clock.now(), s.frame_period);
    let mut backoff = s.camera_backoff;
    while !ctx.stop.is_requested() {
        let Some(now) = ticker.wait(clock) else { break };
        if ctx.stop.is_requested() {
            break;
        }
        let fault = match cam.grab(now) {
            Ok(frame) => {
                backoff = s.camera_backoff;
                let mut open = 0;
                for out in outs {
                    if out.send(frame.clone()).is_ok() {
                        open += 1;
                    }
                }
                if open == 0 {
                    return;
                }
                None
            }
            Err(CameraFault::EndOfInput) => {
                tracing::info!("camera: end of the recorded frames");
                return;
            }
            Err(CameraFault::Failed(e)) => Some(e),
        };
        if let Some(why) = fault {
            faults.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(fault = %why, retry_in = ?backoff, "camera fault: vision invalid, reopening");
            loop {
                if clock.sleep(backoff) == Wake::Halted || ctx.stop.is_requested() {
                    return;
                }
                backoff = (backoff * 2).min(s.camera_backoff_max);
                match cam.reopen(clock.now()) {
                    Ok(()) => {
                        tracing::info!("camera reopened");
                        break;
                    }
                    Err(CameraFault::EndOfInput) => return,
                    Err(CameraFault::Failed(e)) => {
                        faults.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(error = %e, retry_in = ?backoff, "camera reopen failed");
                    }
                }
            }
            ticker = Ticker::new(ctx, clock.now(), s.frame_period);
        }
    }
}

/// Runs `est` on every frame; an estimate that is not finite leaves the stage invalid, counted as
/// `nonfinite` (a `faults.nonfinite.*` name).
pub(super) fn estimator_stage<T: Send + Finite + 'static>(
    ctx: &Ctx,
    est: &mut dyn FrameEstimator<T>,
    frames: Receiver<Frame>,
    out: Sender<T>,
    nonfinite: &str,
) {
    let faults = ctx.stats.counter(nonfinite);
    loop {
        if ctx.stop.is_requested() {
            return;
        }
        match frames.recv() {
            Ok(frame) => {
                let _span = tracing::debug_span!("frame", seq = frame.seq).entered();
                // A pure computation: under the virtual clock the other estimator runs meanwhile.
                let mut estimate = ctx.clock.compute(|| est.process(&frame));
                if estimate.invalidate_nonfinite() {
                    faults.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(
                        counter = nonfinite,
                        seq = frame.seq,
                        "a non-finite estimate: invalid for this frame"
                    );
                }
                if out.send(estimate).is_err() {
                    return;
                }
            }
            Err(RecvError::Timeout) => {}
            Err(RecvError::Disconnected | RecvError::Halted) => return,
        }
    }
}
