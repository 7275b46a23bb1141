//! SIGINT and SIGTERM: the first asks the run to stop safely (the robot is stopped, disabled and the
//! link closed; telemetry is flushed); a second one, if the safe stop hangs, exits at once, but first
//! has the robot link's owner send one stop (VEL 0, RVEL 0, ENABLE 0, CLOSE), waiting at most
//! [`LAST_STOP_WAIT`] for it. `agvd experiment` runs many simulated runs, each with its own stop
//! signal: a [`RunGroup`] holds those under way, and [`install_group`] stops them all on the first
//! signal (the experiment then starts no new run and exits 128 + signal).

use std::sync::{Arc, Mutex};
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

/// Why the signal handlers could not be installed.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// The SIGINT/SIGTERM handlers could not be registered.
    #[error("cannot install the SIGINT/SIGTERM handlers: {0}")]
    Install(#[source] std::io::Error),
    /// The thread that turns signals into stop requests could not be started.
    #[error("cannot start the signal thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// How long a second signal waits for the robot's last stop before the process exits.
pub const LAST_STOP_WAIT: Duration = Duration::from_millis(100);

/// Installs the handlers; each signal is turned into a stop request on `stop`.
pub fn install(stop: StopSignal) -> Result<SignalGuard, SignalError> {
    install_with(stop, |code| std::process::exit(code))
}

/// [`install`], with `exit` called (with 128 + the signal) where the second signal ends the process.
/// For tests; the daemon passes `std::process::exit`.
pub fn install_with(
    stop: StopSignal,
    exit: impl Fn(i32) + Send + 'static,
) -> Result<SignalGuard, SignalError> {
    let last = stop.clone();
    spawn_handler(
        move |sig| {
            tracing::warn!(
                signal = sig,
                "signal received: stopping the robot and shutting down"
            );
            stop.request(StopReason::Signal(sig));
        },
        move |sig| {
            last_stop(std::slice::from_ref(&last), sig);
            exit(128 + sig);
        },
    )
}

/// The second signal's last stop: every run's link owner stops its robot at once (it no longer waits
/// for control); the process does not wait for them longer than [`LAST_STOP_WAIT`] in all.
fn last_stop(runs: &[StopSignal], sig: i32) {
    for r in runs {
        r.hurry(StopReason::Signal(sig));
    }
    // Each run's share of the wait, so that all of them together take no longer.
    let each = LAST_STOP_WAIT / u32::try_from(runs.len().max(1)).unwrap_or(u32::MAX);
    let stopped = runs.iter().all(|r| r.wait_robot_stopped(each));
    if stopped {
        eprintln!("agvd: second signal {sig}: robot stopped; exiting now");
    } else {
        eprintln!(
            "agvd: second signal {sig}: the robot's stop was not confirmed within {} ms; exiting now",
            LAST_STOP_WAIT.as_millis()
        );
    }
}

/// The handler thread: `first` on the first SIGINT or SIGTERM, `second` on every later one.
fn spawn_handler(
    first: impl Fn(i32) + Send + 'static,
    second: impl Fn(i32) + Send + 'static,
) -> Result<SignalGuard, SignalError> {
    let mut signals = Signals::new([SIGINT, SIGTERM]).map_err(SignalError::Install)?;
    let handle = signals.handle();
    let thread = std::thread::Builder::new()
        .name("signals".to_string())
        .spawn(move || {
            let mut seen = 0;
            for sig in signals.forever() {
                seen += 1;
                if seen == 1 {
                    first(sig);
                } else {
                    second(sig);
                }
            }
        })
        .map_err(SignalError::Thread)?;
    Ok(SignalGuard {
        handle,
        thread: Some(thread),
    })
}

/// The runs under way that one signal stops together (`agvd experiment`'s): each run has its own
/// stop signal, so that one run ending by its duration does not end the others. Cheap to clone;
/// clones share the group.
#[derive(Clone, Default)]
pub struct RunGroup {
    inner: Arc<Mutex<Group>>,
}

#[derive(Default)]
struct Group {
    signal: Option<i32>,
    next_id: u64,
    runs: Vec<(u64, StopSignal)>,
}

/// A run's membership of a [`RunGroup`]; it leaves the group when dropped.
pub struct GroupMember {
    group: RunGroup,
    id: u64,
    stop: StopSignal,
}

impl GroupMember {
    /// The run's stop signal (for its stage context).
    pub fn stop(&self) -> StopSignal {
        self.stop.clone()
    }
}

impl Drop for GroupMember {
    fn drop(&mut self) {
        self.group.lock().runs.retain(|(id, _)| *id != self.id);
    }
}

impl RunGroup {
    /// An empty group, not signalled.
    pub fn new() -> RunGroup {
        RunGroup::default()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Group> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A new run's stop signal in the group; already raised if the group was signalled.
    pub fn enter(&self) -> GroupMember {
        let stop = StopSignal::new();
        let mut g = self.lock();
        if let Some(sig) = g.signal {
            stop.request(StopReason::Signal(sig));
        }
        let id = g.next_id;
        g.next_id += 1;
        g.runs.push((id, stop.clone()));
        GroupMember {
            group: self.clone(),
            id,
            stop,
        }
    }

    /// Stops every run under way and every later one, for signal `sig` (the first one is kept).
    pub fn signal(&self, sig: i32) {
        let mut g = self.lock();
        g.signal.get_or_insert(sig);
        for (_, r) in &g.runs {
            r.request(StopReason::Signal(sig));
        }
    }

    /// The signal that stopped the group, if any.
    pub fn signalled(&self) -> Option<i32> {
        self.lock().signal
    }

    fn runs(&self) -> Vec<StopSignal> {
        self.lock().runs.iter().map(|(_, s)| s.clone()).collect()
    }
}

/// Installs the handlers for a [`RunGroup`]: the first signal stops every run in it, a second one
/// has each run's link stop its robot (waiting at most [`LAST_STOP_WAIT`]) and exits with 128 + the
/// signal.
pub fn install_group(group: RunGroup) -> Result<SignalGuard, SignalError> {
    install_group_with(group, |code| std::process::exit(code))
}

/// [`install_group`], with `exit` called where the second signal ends the process. For tests.
pub fn install_group_with(
    group: RunGroup,
    exit: impl Fn(i32) + Send + 'static,
) -> Result<SignalGuard, SignalError> {
    let last = group.clone();
    spawn_handler(
        move |sig| {
            tracing::warn!(signal = sig, "signal received: stopping every run");
            group.signal(sig);
        },
        move |sig| {
            last_stop(&last.runs(), sig);
            exit(128 + sig);
        },
    )
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signalled_group_stops_its_runs_and_every_later_one_but_not_those_that_left() {
        let group = RunGroup::new();
        let a = group.enter();
        let gone = group.enter();
        let gone_stop = gone.stop();
        drop(gone);
        assert_eq!(group.signalled(), None);
        assert!(!a.stop().is_requested());
        group.signal(15);
        group.signal(2);
        assert_eq!(group.signalled(), Some(15));
        assert_eq!(a.stop().reason(), Some(StopReason::Signal(15)));
        assert!(!gone_stop.is_requested(), "a run that left is not stopped");
        let later = group.enter();
        assert_eq!(later.stop().reason(), Some(StopReason::Signal(15)));
        assert_eq!(group.runs().len(), 2);
    }

    #[test]
    fn one_run_ending_does_not_stop_the_others() {
        let group = RunGroup::new();
        let a = group.enter();
        let b = group.enter();
        a.stop().request(StopReason::Duration);
        assert!(!b.stop().is_requested());
        assert_eq!(group.signalled(), None);
    }
}
