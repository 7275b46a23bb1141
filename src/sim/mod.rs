//! The simulated world that stands in for the hardware: the corridor ([`scene`], the one model of it),
//! the robot's plant in it, its sonar ring and collisions ([`world`]), the rendered camera ([`render`],
//! [`camera`]), the world as the P2OS emulator's ([`emulated`]), the byte pipe that stands in for the
//! serial cable, fault injection, and the recorded frame fixtures. Only sources and sinks live here;
//! the logic the daemon runs is the same as on the robot.

pub mod camera;
pub mod emulated;
pub mod faults;
pub mod fixtures;
pub mod pipe;
pub mod plant;
pub mod random;
pub mod render;
pub mod scene;
pub mod sonar;
pub mod world;

pub use camera::RenderSource;
pub use fixtures::record_fixtures;
pub use render::Renderer;
pub use scene::{Clutter, CorridorScene, Exposure, Vibration};
