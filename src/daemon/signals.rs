//! SIGINT and SIGTERM: the first asks the run to stop safely (the robot is stopped, disabled and the
//! link closed; telemetry is flushed); a second one, if the safe stop hangs, exits at once.

use std::thread::JoinHandle;

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::{Handle, Signals};

use crate::runtime::stage::{StopReason, StopSignal};

/// The installed handlers; dropping it uninstalls them and ends their thread.
pub struct SignalGuard {
    handle: Handle,
    thread: Option<JoinHandle<()>>,
}

/// Installs the handlers; each signal is turned into a stop request on `stop`.
pub fn install(stop: StopSignal) -> Result<SignalGuard, String> {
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
                    eprintln!("agvd: second signal {sig}: exiting now");
                    std::process::exit(128 + sig);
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
