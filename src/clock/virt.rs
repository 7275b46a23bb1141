//! The virtual clock's deterministic scheduler.
//!
//! Stage threads register as participants. One token circulates: only its holder runs. A holder gives
//! the token up when it blocks (a sleep, or a wait on conditions such as "this channel is not empty");
//! the scheduler then hands it to the ready participant with the lowest (priority, id), advancing
//! virtual time to the earliest deadline when nobody is ready at the current instant. When nobody is
//! ready and no deadline is pending, the run is halted and every waiter wakes with `Wake::Halted`.
//!
//! **Compute sections.** A holder may give the token up for a pure computation
//! ([`Scheduler::begin_section`]): work on its own data only, with no channel and no clock wait. While
//! any section is open, the token goes only to ready participants of an open section's *tier*
//! (priority / [`TIER`]), so stages of one tier (the two vision estimators) compute in parallel; every
//! other stage waits, and time does not advance. When no participant of those tiers is ready and every
//! open section has ended, the participants in sections take the token back one at a time, in
//! (priority, id) order. Each decision depends only on what token holders did (which participants are
//! ready, which opened a section), never on which computation finishes first, so the schedule stays a
//! pure function of the inputs. A section ends when its computation returns, unwinds, or the
//! participant touches a channel or the clock.

use std::cell::Cell;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use super::{Time, Wake};

/// A condition a stage can wait on under the virtual clock (for example "channel not empty").
///
/// `is_ready` is evaluated by the scheduler while it holds its own lock, so it must be cheap and must
/// never block or touch the clock.
pub trait Ready: Send + Sync {
    /// Whether a waiter on this condition can make progress now.
    fn is_ready(&self) -> bool;
}

thread_local! {
    static CURRENT: Cell<Option<usize>> = const { Cell::new(None) };
    /// Whether this thread's participant is in a compute section.
    static IN_SECTION: Cell<bool> = const { Cell::new(false) };
}

/// Priorities `TIER·k` to `TIER·k + TIER − 1` form tier `k`: the stages that may compute together.
pub(super) const TIER: u32 = 10;

#[derive(Clone)]
pub(super) struct Scheduler(Arc<SchedulerCore>);

struct SchedulerCore {
    state: Mutex<State>,
}

struct State {
    now: Time,
    running: Option<usize>,
    released: bool,
    halted: bool,
    parts: Vec<Part>,
}

struct Part {
    name: String,
    priority: u32,
    wait: Wait,
    conds: Vec<Arc<dyn Ready>>,
    /// Signalled when this participant gets the token (or the run halts). One per participant, so
    /// a hand-off wakes only the new holder, not every stage thread.
    turn: Arc<Condvar>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Wait {
    Starting,
    Running,
    Blocked {
        deadline: Option<Time>,
    },
    /// In a compute section without the token; `finished` once its computation has returned.
    Section {
        finished: bool,
    },
    Done,
}

/// The condition variables to signal once the scheduler's lock is released: the next holder's, or
/// every participant's on a halt (rare). No allocation on the hand-off path.
#[must_use]
enum Wakeup {
    /// Nobody (no holder yet).
    Nobody,
    /// The next holder.
    One(Arc<Condvar>),
    /// Everyone (the run halted).
    All(Vec<Arc<Condvar>>),
}

impl Wakeup {
    fn notify(self) {
        match self {
            Wakeup::Nobody => {}
            Wakeup::One(c) => c.notify_one(),
            Wakeup::All(cs) => cs.iter().for_each(|c| c.notify_one()),
        }
    }
}

/// What [`State::pick`] found.
enum Pick {
    /// This participant runs next.
    Run(usize),
    /// Compute sections are still running: the last one to end picks again.
    Pending,
    /// Nothing can ever run.
    Nothing,
}

impl State {
    fn runnable(&self, p: &Part) -> bool {
        match p.wait {
            Wait::Starting => true,
            Wait::Blocked { deadline } => {
                deadline.is_some_and(|d| d <= self.now) || p.conds.iter().any(|c| c.is_ready())
            }
            Wait::Running | Wait::Section { .. } | Wait::Done => false,
        }
    }

    /// Picks the next participant to run, advancing time if needed (never while a compute section is
    /// open: see the module doc).
    fn pick(&mut self) -> Pick {
        let in_section = |p: &Part| matches!(p.wait, Wait::Section { .. });
        if self.parts.iter().any(in_section) {
            let open = |tier: u32| {
                self.parts
                    .iter()
                    .any(|p| in_section(p) && p.priority / TIER == tier)
            };
            let best = (0..self.parts.len())
                .filter(|&i| self.runnable(&self.parts[i]) && open(self.parts[i].priority / TIER))
                .min_by_key(|&i| (self.parts[i].priority, i));
            let chosen = best.or_else(|| {
                let finished = |p: &Part| matches!(p.wait, Wait::Section { finished: true });
                if self.parts.iter().all(|p| !in_section(p) || finished(p)) {
                    (0..self.parts.len())
                        .filter(|&i| in_section(&self.parts[i]))
                        .min_by_key(|&i| (self.parts[i].priority, i))
                } else {
                    None
                }
            });
            return match chosen {
                Some(i) => {
                    self.parts[i].wait = Wait::Running;
                    Pick::Run(i)
                }
                None => Pick::Pending,
            };
        }
        loop {
            let best = (0..self.parts.len())
                .filter(|&i| self.runnable(&self.parts[i]))
                .min_by_key(|&i| (self.parts[i].priority, i));
            if let Some(i) = best {
                self.parts[i].wait = Wait::Running;
                return Pick::Run(i);
            }
            let next = self
                .parts
                .iter()
                .filter_map(|p| match p.wait {
                    Wait::Blocked { deadline: Some(d) } if d > self.now => Some(d),
                    _ => None,
                })
                .min();
            match next {
                Some(t) => self.now = t,
                None => return Pick::Nothing,
            }
        }
    }

    /// Gives the token to the next participant (or halts the run when there is none); the caller
    /// wakes it (or, on a halt, everyone) with the returned [`Wakeup`] once it has let go of the
    /// lock, so that the woken thread does not run only to block on the lock the waker still holds
    /// (on this machine that doubled the context switches of a mission).
    fn hand_off(&mut self) -> Wakeup {
        self.choose();
        self.wake()
    }

    /// Whom to wake: the token's holder; after a halt, every participant.
    fn wake(&self) -> Wakeup {
        if self.halted {
            Wakeup::All(self.parts.iter().map(|p| Arc::clone(&p.turn)).collect())
        } else {
            match self.running {
                Some(i) => Wakeup::One(Arc::clone(&self.parts[i].turn)),
                None => Wakeup::Nobody,
            }
        }
    }

    fn choose(&mut self) {
        if self.halted {
            self.running = None;
            return;
        }
        self.running = match self.pick() {
            Pick::Run(i) => Some(i),
            Pick::Pending => {
                self.running = None;
                return;
            }
            Pick::Nothing => None,
        };
        if self.running.is_none() && self.parts.iter().any(|p| p.wait != Wait::Done) {
            let blocked: Vec<&str> = self
                .parts
                .iter()
                .filter(|p| p.wait != Wait::Done)
                .map(|p| p.name.as_str())
                .collect();
            tracing::debug!(?blocked, now = %self.now, "virtual clock: every stage blocked, halting");
            self.halted = true;
        }
    }
}

impl Scheduler {
    pub(super) fn new() -> Scheduler {
        Scheduler(Arc::new(SchedulerCore {
            state: Mutex::new(State {
                now: Time::ZERO,
                running: None,
                released: false,
                halted: false,
                parts: Vec::new(),
            }),
        }))
    }

    /// Waits on the participant's condition variable, with the lock `st` released meanwhile, until
    /// participant `pid` holds the token or the run halts; returns the lock. The waker signals after
    /// releasing the lock; the check and the sleep are under it, so no wake-up is lost.
    fn await_turn<'a>(
        &'a self,
        pid: usize,
        mut st: MutexGuard<'a, State>,
    ) -> MutexGuard<'a, State> {
        let turn = Arc::clone(&st.parts[pid].turn);
        while st.running != Some(pid) && !st.halted {
            st = turn.wait(st).unwrap_or_else(|e| e.into_inner());
        }
        st
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.0.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(super) fn now(&self) -> Time {
        self.lock().now
    }

    pub(super) fn register(&self, name: &str, priority: u32) -> usize {
        let mut st = self.lock();
        st.parts.push(Part {
            name: name.to_string(),
            priority,
            wait: Wait::Starting,
            conds: Vec::new(),
            turn: Arc::new(Condvar::new()),
        });
        let pid = st.parts.len() - 1;
        if st.released && st.running.is_none() && !st.halted {
            let w = st.hand_off();
            drop(st);
            w.notify();
        }
        pid
    }

    /// Called first thing on a participant's own thread: waits for its first turn.
    pub(super) fn enter(&self, pid: usize) {
        CURRENT.with(|c| c.set(Some(pid)));
        let st = self.lock();
        drop(self.await_turn(pid, st));
    }

    pub(super) fn release(&self) {
        let mut st = self.lock();
        st.released = true;
        let w = if st.running.is_none() && !st.halted {
            st.hand_off()
        } else {
            st.wake()
        };
        drop(st);
        w.notify();
    }

    pub(super) fn halt(&self) {
        let mut st = self.lock();
        st.halted = true;
        let w = st.wake();
        drop(st);
        w.notify();
    }

    /// Opens a compute section for the calling participant, which must hold the token: gives the token
    /// up (see the module doc). False, and nothing changes, when the caller is not a participant
    /// holding the token, is already in a section, or the run has halted.
    pub(super) fn begin_section(&self) -> bool {
        let Some(pid) = CURRENT.with(|c| c.get()) else {
            return false;
        };
        if IN_SECTION.with(|c| c.get()) {
            return false;
        }
        let mut st = self.lock();
        if st.halted || st.running != Some(pid) {
            return false;
        }
        st.parts[pid].wait = Wait::Section { finished: false };
        IN_SECTION.with(|c| c.set(true));
        let w = st.hand_off();
        drop(st);
        w.notify();
        true
    }

    /// Ends the calling participant's compute section, if it is in one: waits until it holds the
    /// token again (or the run halts).
    pub(super) fn end_section(&self) {
        if !IN_SECTION.with(|c| c.replace(false)) {
            return;
        }
        let Some(pid) = CURRENT.with(|c| c.get()) else {
            return;
        };
        let mut st = self.lock();
        if let Wait::Section { finished } = &mut st.parts[pid].wait {
            *finished = true;
        }
        if st.running.is_none() && !st.halted {
            let w = st.hand_off();
            drop(st);
            w.notify();
            st = self.lock();
        }
        drop(self.await_turn(pid, st));
    }

    pub(super) fn wait(&self, conds: &[&Arc<dyn Ready>], deadline: Option<Time>) -> Wake {
        self.end_section();
        let Some(pid) = CURRENT.with(|c| c.get()) else {
            tracing::error!(
                "virtual clock: wait called from a thread that is not a registered stage"
            );
            return Wake::Halted;
        };
        let mut st = self.lock();
        if st.halted {
            return Wake::Halted;
        }
        if conds.iter().any(|c| c.is_ready()) {
            return Wake::Ready;
        }
        if deadline.is_some_and(|d| d <= st.now) {
            return Wake::Deadline;
        }
        {
            let part = &mut st.parts[pid];
            part.conds.clear();
            part.conds.extend(conds.iter().map(|c| Arc::clone(c)));
            part.wait = Wait::Blocked { deadline };
        }
        let w = st.hand_off();
        drop(st);
        w.notify();
        let st = self.lock();
        let mut st = self.await_turn(pid, st);
        let part = &mut st.parts[pid];
        let ready = part.conds.iter().any(|c| c.is_ready());
        part.conds.clear();
        if ready {
            Wake::Ready
        } else if st.halted {
            Wake::Halted
        } else {
            Wake::Deadline
        }
    }

    fn exit(&self, pid: usize) {
        let mut st = self.lock();
        st.parts[pid].wait = Wait::Done;
        st.parts[pid].conds.clear();
        if st.running == Some(pid) {
            let w = st.hand_off();
            drop(st);
            w.notify();
        }
    }
}

/// Ends a compute section when its computation returns or unwinds.
pub(super) struct SectionGuard(Scheduler);

impl SectionGuard {
    pub(super) fn new(sched: Scheduler) -> SectionGuard {
        SectionGuard(sched)
    }
}

impl Drop for SectionGuard {
    fn drop(&mut self) {
        self.0.end_section();
    }
}

/// Marks a participant done when its thread ends, normally or by panic, and passes the token on.
pub(super) struct ExitGuard {
    sched: Scheduler,
    pid: usize,
}

impl ExitGuard {
    pub(super) fn new(sched: Scheduler, pid: usize) -> ExitGuard {
        ExitGuard { sched, pid }
    }
}

impl Drop for ExitGuard {
    fn drop(&mut self) {
        self.sched.exit(self.pid);
        CURRENT.with(|c| c.set(None));
    }
}
