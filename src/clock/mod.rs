//! Time for the whole daemon: the [`Time`] type and the [`Clock`] that produces it.
//!
//! Logic never reads the operating system's clock: it asks a [`Clock`]. On the robot that is the real
//! monotonic clock. In simulation and replay it is a virtual clock, which is also a deterministic
//! scheduler: every stage thread is registered with it ([`Clock::spawn`]), exactly one of them runs at a
//! time, and virtual time only advances when every stage is blocked (sleeping, or waiting on an empty
//! [`crate::runtime::chan`] channel). Which stage runs next is decided by (time, stage priority), never
//! by the operating system, so a run is a pure function of its inputs: the same config and seed give
//! byte-identical output whatever the thread scheduling, and as fast as the machine allows.

mod time;
mod virt;

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use time::Time;
pub use virt::Ready;

use virt::Scheduler;

/// The run's clock: real (monotonic, for the robot) or virtual (simulation and replay).
///
/// Cheap to clone; all clones share one timeline.
#[derive(Clone)]
pub struct Clock {
    inner: Arc<Backend>,
}

enum Backend {
    Real { epoch: Instant },
    Virtual(Scheduler),
}

/// Why a wait on the clock returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// One of the awaited conditions is ready (or, under the real clock, may be: re-check it).
    Ready,
    /// The deadline passed first.
    Deadline,
    /// The virtual scheduler found every stage blocked with nothing left to wake it: the run is over.
    Halted,
}

impl Clock {
    /// The real monotonic clock; its epoch is now.
    pub fn real() -> Clock {
        Clock {
            inner: Arc::new(Backend::Real {
                epoch: Instant::now(),
            }),
        }
    }

    /// A virtual clock starting at [`Time::ZERO`]. Stages must be started with [`Clock::spawn`] and
    /// released with [`Clock::release`].
    pub fn virtual_clock() -> Clock {
        Clock {
            inner: Arc::new(Backend::Virtual(Scheduler::new())),
        }
    }

    /// True for the virtual clock.
    pub fn is_virtual(&self) -> bool {
        matches!(*self.inner, Backend::Virtual(_))
    }

    /// The current time.
    pub fn now(&self) -> Time {
        match &*self.inner {
            Backend::Real { epoch } => {
                Time::from_nanos(u64::try_from(epoch.elapsed().as_nanos()).unwrap_or(u64::MAX))
            }
            Backend::Virtual(s) => s.now(),
        }
    }

    /// The real-clock `Instant` for `t`, for OS timeouts (real clock only; `None` under the virtual one).
    pub(crate) fn instant_of(&self, t: Time) -> Option<Instant> {
        match &*self.inner {
            Backend::Real { epoch } => Some(
                epoch
                    .checked_add(Duration::from_nanos(t.as_nanos()))
                    .unwrap_or_else(|| *epoch + Duration::from_secs(86_400 * 365 * 100)),
            ),
            Backend::Virtual(_) => None,
        }
    }

    /// Blocks the calling stage until `t`. Returns [`Wake::Halted`] if the virtual run ended instead.
    pub fn sleep_until(&self, t: Time) -> Wake {
        match &*self.inner {
            Backend::Real { .. } => {
                let now = self.now();
                if t > now {
                    std::thread::sleep(t - now);
                }
                Wake::Deadline
            }
            Backend::Virtual(s) => s.wait(&[], Some(t)),
        }
    }

    /// Runs `f`, a pure computation of the calling stage (its own data only: no channel, no clock
    /// wait, no state shared with another stage of its priority tier), and returns its result.
    ///
    /// Real clock: just calls `f`. Virtual clock: the stage gives up its turn while `f` runs, so other
    /// stages of its tier (priorities with the same tens digit) may run and compute at the same time;
    /// stages of other tiers wait and time does not advance (the scheduler's module doc says why this
    /// keeps runs deterministic). A channel operation or clock wait inside `f` first ends the section
    /// (the stage waits for its turn again), so a mistake costs the parallelism, not the determinism
    /// of those operations.
    pub fn compute<R>(&self, f: impl FnOnce() -> R) -> R {
        match &*self.inner {
            Backend::Real { .. } => f(),
            Backend::Virtual(s) => {
                if !s.begin_section() {
                    return f();
                }
                let section = virt::SectionGuard::new(s.clone());
                let out = f();
                drop(section);
                out
            }
        }
    }

    /// Under the virtual clock, ends the calling stage's compute section if it is in one (see
    /// [`Clock::compute`]); channels call it before they touch their queue.
    pub(crate) fn end_compute(&self) {
        if let Backend::Virtual(s) = &*self.inner {
            s.end_section();
        }
    }

    /// Blocks the calling stage for `d`.
    pub fn sleep(&self, d: Duration) -> Wake {
        self.sleep_until(self.now() + d)
    }

    /// Virtual clock: blocks the calling stage until one of `conds` is ready or `deadline` passes.
    /// Real clock: not used (channels block on the OS directly); returns [`Wake::Ready`] at once.
    pub(crate) fn wait_virtual(&self, conds: &[&Arc<dyn Ready>], deadline: Option<Time>) -> Wake {
        match &*self.inner {
            Backend::Real { .. } => Wake::Ready,
            Backend::Virtual(s) => s.wait(conds, deadline),
        }
    }

    /// Starts a stage thread named `name`. Under the virtual clock the thread is registered with the
    /// scheduler before this returns, and among stages ready at the same instant the lower `priority`
    /// runs first. The closure's result (or its panic, as an error) comes back through the handle.
    pub fn spawn<F, T>(&self, name: &str, priority: u32, f: F) -> std::io::Result<JoinHandle<T>>
    where
        F: FnOnce() -> T + Send + 'static,
        T: Send + 'static,
    {
        let builder = std::thread::Builder::new().name(name.to_string());
        match &*self.inner {
            Backend::Real { .. } => builder.spawn(f),
            Backend::Virtual(s) => {
                let pid = s.register(name, priority);
                let sched = s.clone();
                builder.spawn(move || {
                    sched.enter(pid);
                    let guard = virt::ExitGuard::new(sched, pid);
                    let out = f();
                    drop(guard);
                    out
                })
            }
        }
    }

    /// Virtual clock: lets the registered stages start running (call once, after spawning them).
    /// Real clock: does nothing.
    pub fn release(&self) {
        if let Backend::Virtual(s) = &*self.inner {
            s.release();
        }
    }

    /// Virtual clock: ends the run; every blocked stage wakes with [`Wake::Halted`].
    /// Real clock: does nothing (stages stop through their stop flags and channels).
    pub fn halt(&self) {
        if let Backend::Virtual(s) = &*self.inner {
            s.halt();
        }
    }
}

impl std::fmt::Debug for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = if self.is_virtual() { "virtual" } else { "real" };
        write!(f, "Clock({kind}, now {})", self.now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn virtual_sleep_orders_by_time_then_priority() {
        let clock = Clock::virtual_clock();
        let log = Arc::new(Mutex::new(Vec::new()));
        let mut handles = Vec::new();
        for (name, prio, period_ms) in [("b", 2u32, 100u64), ("a", 1, 150), ("c", 0, 300)] {
            let (c, l) = (clock.clone(), log.clone());
            handles.push(
                clock
                    .spawn(name, prio, move || {
                        for k in 1..=3u64 {
                            if c.sleep_until(Time::from_millis(k * period_ms)) == Wake::Halted {
                                return;
                            }
                            l.lock()
                                .unwrap()
                                .push(format!("{name}@{}", c.now().as_nanos() / 1_000_000));
                        }
                    })
                    .unwrap(),
            );
        }
        clock.release();
        for h in handles {
            h.join().unwrap();
        }
        let got = log.lock().unwrap().clone();
        // At 300 ms three stages wake together: priority 0 (c), then 1 (a), then 2 (b).
        let want = [
            "b@100", "a@150", "b@200", "c@300", "a@300", "b@300", "a@450", "c@600", "c@900",
        ];
        assert_eq!(got, want);
        assert_eq!(clock.now(), Time::from_millis(900));
    }

    #[test]
    fn virtual_time_does_not_pass_while_a_stage_computes() {
        let clock = Clock::virtual_clock();
        let c = clock.clone();
        let h = clock
            .spawn("busy", 0, move || {
                let before = c.now();
                std::thread::sleep(Duration::from_millis(20)); // real work takes no virtual time
                let after = c.now();
                c.sleep(Duration::from_secs(3600));
                (before, after, c.now())
            })
            .unwrap();
        clock.release();
        let (before, after, end) = h.join().unwrap();
        assert_eq!(before, after);
        assert_eq!(end, Time::from_millis(3_600_000));
    }

    #[test]
    fn a_panicking_stage_releases_the_scheduler() {
        let clock = Clock::virtual_clock();
        let c = clock.clone();
        let bad = clock
            .spawn("bad", 0, || -> () { panic!("injected") })
            .unwrap();
        let good = clock
            .spawn("good", 1, move || {
                c.sleep(Duration::from_millis(500));
                c.now()
            })
            .unwrap();
        clock.release();
        assert!(bad.join().is_err());
        assert_eq!(good.join().unwrap(), Time::from_millis(500));
    }

    #[test]
    fn halt_wakes_blocked_stages() {
        let clock = Clock::virtual_clock();
        let c = clock.clone();
        let sleeper = clock
            .spawn("sleeper", 1, move || c.sleep(Duration::from_secs(10)))
            .unwrap();
        let c2 = clock.clone();
        let halter = clock
            .spawn("halter", 0, move || {
                c2.sleep(Duration::from_secs(1));
                c2.halt();
            })
            .unwrap();
        clock.release();
        halter.join().unwrap();
        assert_eq!(sleeper.join().unwrap(), Wake::Halted);
        assert_eq!(clock.now(), Time::from_millis(1000));
    }

    /// Waits (real time, at most 10 s) until `n` threads have arrived; true if they all did. Two
    /// compute sections that did not run at the same time could never both see the other arrive.
    fn rendezvous(met: &(Mutex<u32>, std::sync::Condvar), n: u32) -> bool {
        let (count, cv) = met;
        let mut k = count.lock().unwrap();
        *k += 1;
        cv.notify_all();
        let (k, _) = cv
            .wait_timeout_while(k, Duration::from_secs(10), |k| *k < n)
            .unwrap();
        *k >= n
    }

    #[test]
    fn stages_of_one_tier_compute_together_while_other_tiers_wait() {
        let clock = Clock::virtual_clock();
        let log = Arc::new(Mutex::new(Vec::new()));
        let met = Arc::new((Mutex::new(0u32), std::sync::Condvar::new()));
        let mut handles = Vec::new();
        // a and b share tier 3; c (tier 4) is ready at the same instant and must wait for both.
        for (name, prio) in [("c", 40u32), ("b", 31), ("a", 30)] {
            let (c, l, m) = (clock.clone(), log.clone(), met.clone());
            handles.push(
                clock
                    .spawn(name, prio, move || {
                        c.sleep_until(Time::from_millis(100));
                        l.lock().unwrap().push(format!("{name} before"));
                        if name == "c" {
                            return;
                        }
                        let together = c.compute(|| rendezvous(&m, 2));
                        let now = c.now().as_nanos() / 1_000_000;
                        l.lock()
                            .unwrap()
                            .push(format!("{name} after@{now} together={together}"));
                    })
                    .unwrap(),
            );
        }
        clock.release();
        for h in handles {
            h.join().unwrap();
        }
        let got = log.lock().unwrap().clone();
        let want = [
            "a before",
            "b before",
            "a after@100 together=true",
            "b after@100 together=true",
            "c before",
        ];
        assert_eq!(got, want);
    }

    #[test]
    fn a_clock_wait_inside_a_compute_section_ends_it_and_keeps_the_order() {
        let clock = Clock::virtual_clock();
        let log = Arc::new(Mutex::new(Vec::new()));
        let mut handles = Vec::new();
        // a sleeps inside its computation: the section ends there and virtual time resumes, so the
        // run is the sequential one (b, of another tier, wakes at 50 ms while a sleeps to 80 ms).
        for (name, prio, nap) in [("a", 30u32, 80u64), ("b", 40, 50)] {
            let (c, l) = (clock.clone(), log.clone());
            handles.push(
                clock
                    .spawn(name, prio, move || {
                        let at = c.compute(|| {
                            c.sleep(Duration::from_millis(nap));
                            c.now().as_nanos() / 1_000_000
                        });
                        l.lock().unwrap().push(format!("{name}@{at}"));
                    })
                    .unwrap(),
            );
        }
        clock.release();
        for h in handles {
            h.join().unwrap();
        }
        assert_eq!(*log.lock().unwrap(), ["b@50", "a@80"]);
    }

    #[test]
    fn a_panic_inside_a_compute_section_releases_the_scheduler() {
        let clock = Clock::virtual_clock();
        let c = clock.clone();
        let bad = clock
            .spawn("bad", 30, move || c.compute(|| panic!("injected")))
            .unwrap();
        let c = clock.clone();
        let good = clock
            .spawn("good", 31, move || {
                c.compute(|| ());
                c.sleep(Duration::from_millis(500));
                c.now()
            })
            .unwrap();
        clock.release();
        assert!(bad.join().is_err());
        assert_eq!(good.join().unwrap(), Time::from_millis(500));
    }

    #[test]
    fn compute_under_the_real_clock_just_runs() {
        assert_eq!(Clock::real().compute(|| 6 * 7), 42);
    }

    #[test]
    fn real_clock_advances() {
        let clock = Clock::real();
        let a = clock.now();
        clock.sleep(Duration::from_millis(2));
        assert!(clock.now() >= a + Duration::from_millis(2));
        assert!(!clock.is_virtual());
    }
}
