//! Control: the posture and optical-flow controllers behind the inner loop (the robust inversion of the
//! robot's identified gain, or the paper's inverse dynamics), the odometry rate estimator and trace, the stage 2 fusion of the two controllers'
//! commands, their parameters, and the per-tick step the runtime calls ([`ControlLoop`]). Pure maths; no
//! I/O, no allocation per tick.

mod command;
mod dynamics;
mod flow;
mod params;
mod posture;
mod rate;
mod recovery;
mod tick;
mod trace;

pub use command::{
    CommandFusion, CommandFusionParams, ControllerCommand, ControllerId, ControllerReport,
    FusedCommand, Weighting,
};
pub use dynamics::{
    AngularRates, DesiredRotation, InnerLoop, InnerMode, LoopGains, RobotDynamics, RobustParams,
    compensate, inverse_dynamics,
};
pub use flow::{FlowCommand, FlowGains, FlowLaw, FlowMeasurement};
pub use params::{ControllerParams, SpeedParams};
pub use posture::{PostureGains, sinc, sinc_derivative};
pub use rate::{RateError, RateEstimator, RateParams};
pub use recovery::{Recovery, RecoveryParams, RecoveryPhase, RecoveryStep};
pub use tick::{
    ControlCounters, ControlError, ControlLoop, ControlMode, Measured, StopCause, TickMeasurements,
    TickOutput,
};
pub use trace::OdometryTrace;
