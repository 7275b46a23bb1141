//! The simulated world as the P2OS robot emulator's world ([`EmulatedCorridor`]): the emulator hands it
//! the velocities its drives run at, and reads back the ranges of the world's sonar ring and the motion
//! its encoders would count. This is how the daemon's simulated robot, `agvd robot-sim` and the link
//! tests drive the one corridor model ([`crate::sim::scene::CorridorScene`] inside the [`World`]);
//! `p2os` itself knows only its [`Environment`] trait.

use std::sync::{Arc, Mutex, MutexGuard};

use crate::clock::Time;
use crate::p2os::emulator::Environment;
use crate::p2os::robot::SONAR_COUNT;
use crate::sim::faults::SonarFaults;
use crate::sim::world::{Truth, World, WorldConfig, WorldError};

/// The simulated world as the emulator's world: each step moves the world's plant, fires its sonar ring
/// (through the injected sonar faults, if any) and reads its odometry.
pub struct EmulatedCorridor {
    world: Arc<Mutex<World>>,
    /// Injected sonar faults, with the time of the step being taken.
    faults: Option<(SonarFaults, Time)>,
    /// The range each transducer read at its last firing (the emulator asks per transducer).
    ranges: [Option<f64>; SONAR_COUNT],
    /// The odometric (v, ω) of the last step: the plant's actual motion, with encoder noise.
    actual: (f64, f64),
}

impl EmulatedCorridor {
    /// The emulator's view of `world` (shared: the simulator reads its truth meanwhile).
    pub fn new(world: Arc<Mutex<World>>) -> EmulatedCorridor {
        EmulatedCorridor {
            world,
            faults: None,
            ranges: [None; SONAR_COUNT],
            actual: (0.0, 0.0),
        }
    }

    /// The emulator's view of a new world built from `config` and `seed` (see [`World::new`]).
    pub fn from_config(config: &WorldConfig, seed: u64) -> Result<EmulatedCorridor, WorldError> {
        Ok(EmulatedCorridor::new(Arc::new(Mutex::new(World::new(
            config, seed,
        )?))))
    }

    /// The same, with `faults` applied to every sonar firing; `now` is the time of the first step (see
    /// [`EmulatedCorridor::set_time`]).
    pub fn with_sonar_faults(mut self, faults: SonarFaults, now: Time) -> EmulatedCorridor {
        self.faults = Some((faults, now));
        self
    }

    /// Tells the sonar faults the time of the steps that follow (they are scheduled on the run's
    /// clock, which the emulator's world steps do not carry).
    pub fn set_time(&mut self, now: Time) {
        if let Some((_, t)) = &mut self.faults {
            *t = now;
        }
    }

    /// The world (shared).
    pub fn world(&self) -> &Arc<Mutex<World>> {
        &self.world
    }

    /// The world's ground truth now.
    pub fn truth(&self) -> Truth {
        self.lock().truth()
    }

    fn lock(&self) -> MutexGuard<'_, World> {
        self.world.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Environment for EmulatedCorridor {
    fn step(&mut self, v_m_s: f64, omega_paper_rad_s: f64, dt_s: f64) {
        let mut w = self.world.lock().unwrap_or_else(|e| e.into_inner());
        if let Err(e) = w.step(v_m_s, omega_paper_rad_s, dt_s) {
            tracing::error!(error = %e, "simulated world step failed");
        }
        for (i, r) in self.ranges.iter_mut().enumerate() {
            *r = w.fire_sonar(i);
            if let Some((f, now)) = &mut self.faults {
                *r = f.apply(*now, i, *r);
            }
        }
        self.actual = w.odometry();
    }

    fn sonar_range(&self, i: usize) -> Option<f64> {
        self.ranges.get(i).copied().flatten()
    }

    fn actual_motion(&self) -> Option<(f64, f64)> {
        Some(self.actual)
    }
}
