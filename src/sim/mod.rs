//! The simulated world that stands in for the hardware: the robot's plant, and (with the simulator) the
//! corridor, the sonar model and the robot emulator glue. Only sources and sinks live here; the logic the
//! daemon runs is the same as on the robot.

pub mod faults;
pub mod pipe;
pub mod plant;
pub mod sonar;
pub mod world;
