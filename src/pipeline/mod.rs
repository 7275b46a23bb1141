//! The daemon's stage graph: the messages between stages, the ports that hardware, simulation and
//! replay plug into, the finiteness checks at the stage boundaries, and the threads, channels, tick and
//! safe stop that run them.

pub mod finite;
pub mod graph;
pub mod msg;
pub mod ports;
pub mod row;

pub use graph::{ExtraStage, GraphError, LinkHealth, Parts, RunReport, Settings, StageError, run};
pub use msg::{FlowSample, PostureSample, RobotSample, TruthSample, VelocityCommand};
pub use ports::{
    Camera, CameraFault, Controller, FrameEstimator, LinkEvent, RobotPort, RobotPortError,
    SinkError, TelemetrySink, TickInputs,
};
pub use row::TelemetryRow;
