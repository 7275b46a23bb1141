//! SIGINT and SIGTERM: the first asks the run to stop safely (the robot is stopped, disabled and the
//! link closed; telemetry is flushed); a second one, if the safe stop hangs, exits at once, but first
//! has the robot link's owner send one stop (VEL 0, RVEL 0, ENABLE 0, CLOSE), waiting at most
//! [`LAST_STOP_WAIT`] for it.

use std::thread::JoinHandle;
use std::time::Duration;

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::{Handle, Signals};

use crate::runtime::stage::{StopReason, StopSignal};

/// The installed handlers; dropping it uninstalls them and ends their thread.
pub struct SignalGuard {
    handle: Handle,
    thread: Option<JoinHandle<()>>,
}

/// How long a second signal waits for the robot's last stop before the process exits.
pub const LAST_STOP_WAIT: Duration = Duration::from_millis(100);

/// Installs the handlers; each signal is turned into a stop request on `stop`.
pub fn install(stop: StopSignal) -> Result<SignalGuard, String> {
    install_with(stop, |code| std::process::exit(code))
}

/// [`install`], with `exit` called (with 128 + the signal) where the second signal ends the process.
/// For tests; the daemon passes `std::process::exit`.
pub fn install_with(
    stop: StopSignal,
    exit: impl Fn(i32) + Send + 'static,
) -> Result<SignalGuard, String> {
    let mut signals = Signals::new([SIGINT, SIGTERM])
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handlers: {e}"))?;
    let handle = signals.handle();
    let thread = std::thread::Builder::new()
        .name("signals".to_string())
        .spawn(move || {
            let mut seen = 0;
            for sig in signals.forever() {
                seen += 1;
                if seen == 1 {
                    tracing::warn!(
                        signal = sig,
                        "signal received: stopping the robot and shutting down"
                    );
                    stop.request(StopReason::Signal(sig));
                } else {
                    // The link's owner stops the robot at once (it no longer waits for control);
                    // the process does not wait for it longer than LAST_STOP_WAIT.
                    stop.hurry(StopReason::Signal(sig));
                    let stopped = stop.wait_robot_stopped(LAST_STOP_WAIT);
                    if stopped {
                        eprintln!("agvd: second signal {sig}: robot stopped; exiting now");
                    } else {
                        eprintln!(
                            "agvd: second signal {sig}: the robot's stop was not confirmed within {} ms; exiting now",
                            LAST_STOP_WAIT.as_millis()
                        );
                    }
                    exit(128 + sig);
                }
            }
        })
        .map_err(|e| format!("cannot start the signal thread: {e}"))?;
    Ok(SignalGuard {
        handle,
        thread: Some(thread),
    })
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
