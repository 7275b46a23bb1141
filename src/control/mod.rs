//! Control: the posture and optical-flow controllers behind inverse-dynamics compensation of the
//! robot's identified dynamics, the odometry rate estimator, the stage 2 fusion of the two controllers'
//! commands, their parameters, and the per-tick step the runtime calls. Pure maths; no I/O, no
//! allocation per tick.

mod dynamics;
mod flow;
mod posture;
mod rate;

pub use dynamics::{
    AngularRates, DesiredRotation, LoopGains, RobotDynamics, compensate, inverse_dynamics,
};
pub use flow::{FlowCommand, FlowGains, FlowLaw, FlowMeasurement};
pub use posture::{PostureGains, sinc, sinc_derivative};
pub use rate::{RateError, RateEstimator, RateParams};
