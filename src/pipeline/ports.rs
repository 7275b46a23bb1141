//! The boundaries of the stage graph: the traits that hardware, simulation, replay and the maths plug
//! into. The stage bodies in [`super::graph`] only ever see these traits, so the robot, the simulator and
//! a replay run the same stage code (the copper-rs idea: only sources and sinks change).

use crate::clock::{Clock, Time};
use crate::p2os::connect::ConnectFailure;
use crate::p2os::transport::TransportError;
use crate::vision::Frame;

use super::msg::{FlowSample, PostureSample, RobotSample, VelocityCommand};
use super::row::TelemetryRow;

/// Why a camera produced no frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraFault {
    /// A recorded sequence ended: the run is over (replay) or the camera stage ends (fixtures).
    EndOfInput,
    /// The device failed (unplugged, read error...): vision is invalid until a reopen succeeds.
    Failed(String),
}

/// A frame source: a V4L2 camera, a video file, recorded images, or the simulator's renderer.
pub trait Camera: Send {
    /// Captures the next frame, stamped `now` (the clock's time of capture).
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault>;
    /// Tries to reopen the device after a fault.
    fn reopen(&mut self, now: Time) -> Result<(), CameraFault>;
}

/// A per-frame estimator: the optical flow or the perspective lines.
pub trait FrameEstimator<T>: Send {
    /// Processes one frame; the result carries the frame's stamp.
    fn process(&mut self, frame: &Frame) -> T;
}

/// What the robot link reports.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// The first connection to the robot is made (it is open, enabled and stopped).
    Connected,
    /// A decoded SIP.
    Sample(RobotSample),
    /// The link was lost (no data within the loss timeout, a closed socket, a reset robot).
    Lost(String),
    /// The link is back; the port has already commanded zero velocity.
    Restored,
}

/// Why the robot port failed: fatal for the run.
#[derive(Debug, thiserror::Error)]
pub enum RobotPortError {
    /// The link gave up: no robot completed the handshake in time, or one agvd cannot drive (boxed:
    /// what was heard is large).
    #[error(transparent)]
    Connect(Box<ConnectFailure>),
    /// The connection could not be closed (the final stop may not have reached the robot).
    #[error(transparent)]
    Close(#[from] TransportError),
}

impl From<ConnectFailure> for RobotPortError {
    fn from(e: ConnectFailure) -> Self {
        RobotPortError::Connect(Box::new(e))
    }
}

/// The robot: P2OS over serial or TCP, or the simulated robot behind the same protocol.
pub trait RobotPort: Send {
    /// Reads what the robot sent, waiting on `clock` at most until `until`, appending events to
    /// `events`. Keeps the link alive and reconnects by itself; an `Err` is fatal for the run.
    fn poll(
        &mut self,
        clock: &Clock,
        until: Time,
        events: &mut Vec<LinkEvent>,
    ) -> Result<(), RobotPortError>;
    /// Sends a motion command (the port saturates it to the robot's limits and converts units). It
    /// cannot fail: a command while the link is down is dropped and counted by the port.
    fn command(&mut self, now: Time, command: &VelocityCommand);
    /// Stops the drives, disables the motors and closes the connection.
    fn shutdown(&mut self, now: Time) -> Result<(), RobotPortError>;
}

/// The newest input of each source at a control tick, each `None` when absent or older than the
/// configured age.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInputs {
    /// The tick's time.
    pub now: Time,
    /// The tick's number (0 first).
    pub tick: u64,
    /// Newest flow estimate.
    pub flow: Option<FlowSample>,
    /// Newest perspective-lines posture.
    pub vision: Option<PostureSample>,
    /// Newest robot sample (sonar posture and odometry).
    pub robot: Option<RobotSample>,
}

/// The fusion-and-control step.
pub trait Controller: Send {
    /// Every robot sample, in order, as it arrives (odometry for the rate estimator).
    fn on_robot(&mut self, sample: &RobotSample);
    /// One control tick: fills the controller's columns of `row` and returns the command.
    fn tick(&mut self, inputs: &TickInputs, row: &mut TelemetryRow) -> VelocityCommand;
    /// `Some(reason)` once the controller has given up: the run ends with it.
    fn gave_up(&self) -> Option<String> {
        None
    }
    /// Whether the last tick had no sensing source.
    fn blind(&self) -> bool {
        false
    }
    /// Whether the controller has done its task (`agvd identify`'s sequence): the run ends.
    fn finished(&self) -> bool {
        false
    }
}

/// Where telemetry rows go.
pub trait TelemetrySink: Send {
    /// Writes one row.
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError>;
    /// Flushes everything written so far.
    fn flush(&mut self) -> Result<(), SinkError>;
}

/// Why a telemetry sink failed: the sink's own error (a CSV file that cannot be written, for
/// instance), whose message and source it passes on unchanged.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct SinkError(Box<dyn std::error::Error + Send + Sync + 'static>);

impl SinkError {
    /// Wraps the sink's error `e`.
    pub fn new(e: impl std::error::Error + Send + Sync + 'static) -> SinkError {
        SinkError(Box::new(e))
    }
}
