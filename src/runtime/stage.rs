//! Stage threads and their supervision: the shared stage context, the stop signal, the supervisor that
//! turns a failed or panicking stage into a safe stop, the drift-free control tick, and the
//! newest-estimate-with-age holder that keeps the control stage from ever waiting on a late stage.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::clock::{Clock, Time, Wake};
use crate::runtime::chan::Receiver;
use crate::runtime::stats::Stats;

/// Why the run stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// `--duration` (or the config's `run.duration_s`) elapsed.
    Duration,
    /// SIGINT or SIGTERM.
    Signal(i32),
    /// A stage returned an error or panicked.
    StageFailed {
        /// The stage's name.
        stage: String,
        /// What it reported.
        error: String,
    },
    /// The input ran out (replay, recorded fixtures).
    EndOfInput,
    /// A source at the hardware boundary ended the run (the simulator's world when its robot hits a
    /// wall: `sim::world::COLLISION`); what it reported.
    Halted(String),
    /// Control gave up (blind for too long); the reason.
    GaveUp(String),
    /// The controller finished its task (`agvd identify`).
    Finished,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::Duration => write!(f, "duration elapsed"),
            StopReason::Signal(s) => write!(f, "signal {s}"),
            StopReason::StageFailed { stage, error } => {
                write!(f, "stage `{stage}` failed: {error}")
            }
            StopReason::EndOfInput => write!(f, "end of input"),
            StopReason::Halted(why) => write!(f, "{why}"),
            StopReason::GaveUp(why) => write!(f, "control gave up: {why}"),
            StopReason::Finished => write!(f, "the controller finished"),
        }
    }
}

/// The run's stop request: set once, by the first reason; every stage polls it. It also carries the
/// last-resort path of a second signal: [`StopSignal::hurry`] asks the robot link's owner to stop the
/// robot now, without waiting for control's last command, and [`StopSignal::wait_robot_stopped`] waits
/// (bounded) until it says it has ([`StopSignal::confirm_robot_stopped`]).
#[derive(Clone, Default)]
pub struct StopSignal {
    flag: Arc<AtomicBool>,
    reason: Arc<Mutex<Option<StopReason>>>,
    urgent: Arc<AtomicBool>,
    robot_stopped: Arc<(Mutex<bool>, Condvar)>,
}

impl StopSignal {
    /// A signal not yet raised.
    pub fn new() -> StopSignal {
        StopSignal::default()
    }

    /// Raises the signal; the first reason given is kept.
    pub fn request(&self, reason: StopReason) {
        let mut r = self.reason.lock().unwrap_or_else(|e| e.into_inner());
        if r.is_none() {
            tracing::info!(%reason, "stop requested");
            *r = Some(reason);
        }
        self.flag.store(true, Ordering::Release);
    }

    /// Whether a stop was requested.
    pub fn is_requested(&self) -> bool {
        self.flag.load(Ordering::Acquire)
    }

    /// The first reason given, if any.
    pub fn reason(&self) -> Option<StopReason> {
        self.reason
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// The flag itself, for signal handlers (`signal_hook::flag::register`).
    pub fn flag(&self) -> Arc<AtomicBool> {
        self.flag.clone()
    }

    /// Raises the signal (with `reason` if it is the first) and asks the robot link's owner to stop
    /// the robot at once: it skips the grace period it gives control for its last command.
    pub fn hurry(&self, reason: StopReason) {
        self.urgent.store(true, Ordering::Release);
        self.request(reason);
    }

    /// Whether [`StopSignal::hurry`] was called.
    pub fn is_urgent(&self) -> bool {
        self.urgent.load(Ordering::Acquire)
    }

    /// The robot link's owner has commanded its final stop (or the run has no robot any more).
    pub fn confirm_robot_stopped(&self) {
        let (done, cond) = &*self.robot_stopped;
        *done.lock().unwrap_or_else(|e| e.into_inner()) = true;
        cond.notify_all();
    }

    /// Whether [`StopSignal::confirm_robot_stopped`] was called.
    pub fn robot_stopped(&self) -> bool {
        *self
            .robot_stopped
            .0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
    }

    /// Waits until the robot's final stop is confirmed, at most `timeout` of wall-clock time (a
    /// signal handler's bound, not run time); returns whether it was.
    pub fn wait_robot_stopped(&self, timeout: Duration) -> bool {
        let (done, cond) = &*self.robot_stopped;
        let guard = done.lock().unwrap_or_else(|e| e.into_inner());
        let (guard, _) = cond
            .wait_timeout_while(guard, timeout, |d| !*d)
            .unwrap_or_else(|e| e.into_inner());
        *guard
    }
}

/// What every stage gets: the clock, the counters and the stop signal.
#[derive(Clone)]
pub struct Ctx {
    /// The run's clock.
    pub clock: Clock,
    /// The run's counters.
    pub stats: Stats,
    /// The run's stop signal.
    pub stop: StopSignal,
}

impl Ctx {
    /// A context on `clock` with fresh counters and stop signal.
    pub fn new(clock: Clock) -> Ctx {
        Ctx {
            clock,
            stats: Stats::new(),
            stop: StopSignal::new(),
        }
    }
}

/// Starts stages and turns their failures into a safe stop.
pub struct Supervisor {
    ctx: Ctx,
    handles: Vec<(String, JoinHandle<()>)>,
    errors: Arc<Mutex<Vec<(String, String)>>>,
}

fn panic_message(p: &(dyn Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic with a non-string payload".to_string()
    }
}

impl Supervisor {
    /// A supervisor for stages sharing `ctx`.
    pub fn new(ctx: Ctx) -> Supervisor {
        Supervisor {
            ctx,
            handles: Vec::new(),
            errors: Arc::default(),
        }
    }

    /// The shared context.
    pub fn ctx(&self) -> &Ctx {
        &self.ctx
    }

    /// Starts stage `name` with scheduling `priority` (virtual clock: lower runs first at equal times).
    /// If `body` returns an error or panics, its message is recorded and the run's stop is requested;
    /// the stage's channel ends are dropped as it unwinds, so its neighbours see it gone.
    pub fn spawn<F, E>(&mut self, name: &str, priority: u32, body: F) -> std::io::Result<()>
    where
        F: FnOnce(Ctx) -> Result<(), E> + Send + 'static,
        E: std::fmt::Display,
    {
        let ctx = self.ctx.clone();
        let errors = self.errors.clone();
        let stage = name.to_string();
        let handle = self.ctx.clock.spawn(name, priority, move || {
            let stop = ctx.stop.clone();
            let span = tracing::info_span!("stage", name = %stage);
            let _enter = span.enter();
            let failure = match catch_unwind(AssertUnwindSafe(|| body(ctx))) {
                Ok(Ok(())) => None,
                Ok(Err(e)) => Some(e.to_string()),
                Err(p) => Some(format!("panicked: {}", panic_message(p.as_ref()))),
            };
            if let Some(e) = failure {
                tracing::error!(stage = %stage, error = %e, "stage failed; stopping the robot");
                errors
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push((stage.clone(), e.clone()));
                stop.request(StopReason::StageFailed {
                    stage: stage.clone(),
                    error: e,
                });
            }
        })?;
        self.handles.push((name.to_string(), handle));
        Ok(())
    }

    /// Lets the stages run (virtual clock) and waits for all of them to finish.
    /// Returns the stages' errors in the order they happened.
    pub fn join(self) -> Vec<(String, String)> {
        self.ctx.clock.release();
        for (name, h) in self.handles {
            if h.join().is_err() {
                // The stage's own catch_unwind already reported it; a join error here means the
                // panic escaped the wrapper (a panic in a Drop during unwinding).
                self.errors
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push((name, "panicked while unwinding".to_string()));
            }
        }
        let mut guard = self.errors.lock().unwrap_or_else(|e| e.into_inner());
        std::mem::take(&mut *guard)
    }
}

/// The control tick: fires at `start + k·period` exactly. When the stage is late by one period or
/// more it counts an overrun, logs it, and resumes on the next future multiple (no drift, no burst of
/// catch-up ticks).
pub struct Ticker {
    period: Duration,
    start: Time,
    k: u64,
    overruns: Arc<AtomicU64>,
}

impl Ticker {
    /// A ticker of `period` whose first tick is at `start`; overruns go to counter `ticks.overrun`.
    pub fn new(ctx: &Ctx, start: Time, period: Duration) -> Ticker {
        let period = period.max(Duration::from_micros(1));
        Ticker {
            period,
            start,
            k: 0,
            overruns: ctx.stats.counter("ticks.overrun"),
        }
    }

    fn at(&self, k: u64) -> Time {
        let ns = u64::try_from(self.period.as_nanos())
            .unwrap_or(u64::MAX)
            .saturating_mul(k);
        self.start + Duration::from_nanos(ns)
    }

    /// Sleeps until the next tick and returns its scheduled time, or `None` if the virtual run halted.
    pub fn wait(&mut self, clock: &Clock) -> Option<Time> {
        let now = clock.now();
        let mut due = self.at(self.k);
        if now >= due + self.period {
            let behind = (now - self.start).as_nanos() / self.period.as_nanos().max(1);
            let next_k = u64::try_from(behind).unwrap_or(u64::MAX).saturating_add(1);
            let missed = next_k - self.k;
            self.overruns.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(missed_ticks = missed, late_by = ?(now - due), "control tick overrun");
            self.k = next_k;
            due = self.at(self.k);
        }
        if clock.sleep_until(due) == Wake::Halted {
            return None;
        }
        self.k += 1;
        Some(due)
    }

    /// Ticks fired so far.
    pub fn count(&self) -> u64 {
        self.k
    }
}

/// Something carrying the time it describes.
pub trait Stamped {
    /// The clock time of the measurement.
    fn stamp(&self) -> Time;
}

/// The newest message of one input, and the rule that an old one counts as absent.
pub struct Latest<T> {
    value: Option<T>,
    max_age: Duration,
    stale: Arc<AtomicU64>,
    was_fresh: bool,
}

impl<T: Stamped + Send + 'static> Latest<T> {
    /// Holds the newest `T`; older than `max_age` it is absent, counted in `stale.<name>` when it ages out.
    pub fn new(ctx: &Ctx, name: &str, max_age: Duration) -> Latest<T> {
        Latest {
            value: None,
            max_age,
            stale: ctx.stats.counter(&format!("stale.{name}")),
            was_fresh: false,
        }
    }

    /// Takes everything queued on `rx`, keeping the newest. Never waits; a producer that is gone
    /// leaves the last value to age out.
    pub fn update(&mut self, rx: &Receiver<T>) {
        if let Ok(Some((v, _))) = rx.latest() {
            self.value = Some(v);
        }
    }

    /// Replaces the held value directly.
    pub fn set(&mut self, v: T) {
        self.value = Some(v);
    }

    /// The newest value if it is at most `max_age` old at `now`.
    pub fn fresh(&mut self, now: Time) -> Option<&T> {
        let fresh = self
            .value
            .as_ref()
            .is_some_and(|v| now.saturating_since(v.stamp()) <= self.max_age);
        if self.was_fresh && !fresh {
            self.stale.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                counter = "stale",
                "an estimate aged out; treating it as absent"
            );
        }
        self.was_fresh = fresh;
        if fresh { self.value.as_ref() } else { None }
    }
}
