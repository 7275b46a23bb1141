//! The virtual clock's deterministic scheduler.
//!
//! Stage threads register as participants. One token circulates: only its holder runs. A holder gives
//! the token up when it blocks (a sleep, or a wait on conditions such as "this channel is not empty");
//! the scheduler then hands it to the ready participant with the lowest (priority, id), advancing
//! virtual time to the earliest deadline when nobody is ready at the current instant. When nobody is
//! ready and no deadline is pending, the run is halted and every waiter wakes with `Wake::Halted`.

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
}

#[derive(Clone)]
pub(super) struct Scheduler(Arc<Shared>);

struct Shared {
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
    Blocked { deadline: Option<Time> },
    Done,
}

impl State {
    fn runnable(&self, p: &Part) -> bool {
        match p.wait {
            Wait::Starting => true,
            Wait::Blocked { deadline } => {
                deadline.is_some_and(|d| d <= self.now) || p.conds.iter().any(|c| c.is_ready())
            }
            Wait::Running | Wait::Done => false,
        }
    }

    /// Picks the next participant to run, advancing time if needed; `None` means nothing can ever run.
    fn pick(&mut self) -> Option<usize> {
        loop {
            let best = (0..self.parts.len())
                .filter(|&i| self.runnable(&self.parts[i]))
                .min_by_key(|&i| (self.parts[i].priority, i));
            if let Some(i) = best {
                self.parts[i].wait = Wait::Running;
                return Some(i);
            }
            let next = self
                .parts
                .iter()
                .filter_map(|p| match p.wait {
                    Wait::Blocked { deadline: Some(d) } if d > self.now => Some(d),
                    _ => None,
                })
                .min()?;
            self.now = next;
        }
    }

    /// Gives the token to the next participant (or halts the run when there is none) and wakes it
    /// (or, on a halt, everyone).
    fn hand_off(&mut self) {
        self.choose();
        self.wake();
    }

    /// Wakes the token's holder; after a halt, every participant.
    fn wake(&self) {
        if self.halted {
            for p in &self.parts {
                p.turn.notify_one();
            }
        } else if let Some(i) = self.running {
            self.parts[i].turn.notify_one();
        }
    }

    fn choose(&mut self) {
        if self.halted {
            self.running = None;
            return;
        }
        self.running = self.pick();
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
        Scheduler(Arc::new(Shared {
            state: Mutex::new(State {
                now: Time::ZERO,
                running: None,
                released: false,
                halted: false,
                parts: Vec::new(),
            }),
        }))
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
            st.hand_off();
        }
        pid
    }

    /// Called first thing on a participant's own thread: waits for its first turn.
    pub(super) fn enter(&self, pid: usize) {
        CURRENT.with(|c| c.set(Some(pid)));
        let mut st = self.lock();
        let turn = Arc::clone(&st.parts[pid].turn);
        while st.running != Some(pid) && !st.halted {
            st = turn.wait(st).unwrap_or_else(|e| e.into_inner());
        }
    }

    pub(super) fn release(&self) {
        let mut st = self.lock();
        st.released = true;
        if st.running.is_none() && !st.halted {
            st.hand_off();
        } else {
            st.wake();
        }
    }

    pub(super) fn halt(&self) {
        let mut st = self.lock();
        st.halted = true;
        st.wake();
    }

    pub(super) fn wait(&self, conds: &[&Arc<dyn Ready>], deadline: Option<Time>) -> Wake {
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
        st.hand_off();
        let turn = Arc::clone(&st.parts[pid].turn);
        while st.running != Some(pid) && !st.halted {
            st = turn.wait(st).unwrap_or_else(|e| e.into_inner());
        }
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
            st.hand_off();
        }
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
