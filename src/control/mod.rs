//! Control: the posture and optical-flow controllers, inverse-dynamics compensation and their parameters.
