//! Unit tests of the per-tick control loop's non-finite guards: a posture or a flow that is not
//! finite is counted per source and not fused, and an overflowing flow controller is counted.

use super::*;
use crate::fusion::SourceReport;

const V: f64 = 0.2;

fn at_ms(ms: u64) -> Time {
    Time::from_nanos(ms * 1_000_000)
}

fn posture(x: f64, theta: f64) -> Option<Measured<PostureMeasurement>> {
    Some(Measured {
        at: at_ms(200),
        value: PostureMeasurement { x: Some(x), theta },
    })
}

/// A loop with odometry (ω = 0, v = 0.2 m/s) up to 200 ms, and the inputs of its tick at 200 ms.
fn loop_at_200ms() -> (ControlLoop, TickMeasurements) {
    let mut ctl = ControlLoop::new(&ControllerParams::default(), &FusionParams::default()).unwrap();
    for ms in [0, 100, 200] {
        ctl.push_odometry(at_ms(ms), 0.0, V).unwrap();
    }
    let inputs = TickMeasurements {
        now: at_ms(200),
        sonar: None,
        vision: None,
        flow: None,
        mode: ControlMode::Fused,
        forward_speed: V,
    };
    (ctl, inputs)
}

#[test]
fn a_non_finite_posture_is_not_fused_and_is_counted_per_source() {
    let (mut ctl, inputs) = loop_at_200ms();
    let out = ctl.step(&TickMeasurements {
        sonar: posture(f64::NAN, 0.0),
        vision: posture(0.1, f64::INFINITY),
        ..inputs
    });
    assert!(!out.state.sonar.present && !out.state.vision.present);
    assert!(out.state.stale, "nothing was fused");
    assert_eq!(out.stop, Some(StopCause::NoController));
    let c = ctl.counters();
    assert_eq!((c.nonfinite_sonar, c.nonfinite_vision), (1, 1));
    assert_eq!(c.nonfinite_state, 0);
    // A finite one at the next tick is fused.
    let out = ctl.step(&TickMeasurements {
        now: at_ms(400),
        sonar: Some(Measured {
            at: at_ms(400),
            value: PostureMeasurement {
                x: Some(0.1),
                theta: 0.0,
            },
        }),
        ..inputs
    });
    assert!(out.state.sonar.used && !out.state.stale);
    assert_eq!(ctl.counters().nonfinite_sonar, 1);
}

#[test]
fn a_non_finite_flow_and_a_flow_controller_overflow_are_each_counted() {
    let good = FlowMeasurement {
        rdot_x1: 1e-4,
        rdot_x2: -1e-4,
        r_x1: -8e-4,
        focal_length: 0.0054,
    };
    let flow = |f| {
        Some(Measured {
            at: at_ms(200),
            value: f,
        })
    };
    let (mut ctl, inputs) = loop_at_200ms();
    let out = ctl.step(&TickMeasurements {
        flow: flow(FlowMeasurement {
            rdot_x2: f64::NAN,
            ..good
        }),
        mode: ControlMode::Flow,
        ..inputs
    });
    assert!(!out.flow.valid);
    assert_eq!(out.stop, Some(StopCause::NoFlow));
    assert_eq!(ctl.counters().nonfinite_flow, 1);
    assert_eq!(ctl.counters().nonfinite_flow_controller, 0);
    // Finite flows whose sum overflows: ω_f = −(ṙ₁ + ṙ₂)/(2K) = −∞ inside the controller.
    let (mut ctl, inputs) = loop_at_200ms();
    let out = ctl.step(&TickMeasurements {
        flow: flow(FlowMeasurement {
            rdot_x1: f64::MAX,
            rdot_x2: f64::MAX,
            ..good
        }),
        mode: ControlMode::Flow,
        ..inputs
    });
    assert!(!out.flow.valid && out.flow_detail.is_none());
    assert_eq!(out.stop, Some(StopCause::NoFlow));
    assert_eq!(
        (
            ctl.counters().nonfinite_flow,
            ctl.counters().nonfinite_flow_controller
        ),
        (0, 1)
    );
    // The same good flow gives a finite command and counts nothing.
    let (mut ctl, inputs) = loop_at_200ms();
    let out = ctl.step(&TickMeasurements {
        flow: flow(good),
        mode: ControlMode::Flow,
        ..inputs
    });
    assert!(out.flow.valid && out.stop.is_none() && out.omega_command.is_finite());
    assert_eq!(ctl.counters().nonfinite_flow_controller, 0);
}

#[test]
fn a_non_finite_stage_1_output_is_made_stale_at_the_initial_covariance() {
    let report = SourceReport {
        present: true,
        used: true,
        variance: Vector2::new(f64::NAN, 1e-4),
        weight: Vector2::new(0.5, f64::INFINITY),
        ..SourceReport::default()
    };
    let mut out = StateFusionOutput {
        state: Vector2::new(f64::NAN, 0.01),
        covariance: Matrix2::new(1e-3, 0.0, 0.0, 1e-4),
        sonar: report,
        vision: SourceReport::default(),
        fresh: true,
        ticks_since_fresh: 0,
        stale: false,
        error: None,
    };
    assert!(!state_is_finite(&out));
    let params = FusionParams::default();
    invalidate_state(&mut out, &params);
    assert!(state_is_finite(&out));
    assert!(out.stale && !out.fresh && !out.sonar.used);
    assert_eq!(out.state, Vector2::zeros());
    // initial_std_x = 1 m, initial_std_theta = 0.5 rad.
    assert_eq!(out.covariance, Matrix2::new(1.0, 0.0, 0.0, 0.25));
    assert_eq!(out.sonar.variance, Vector2::new(0.0, 1e-4));
    assert_eq!(out.sonar.weight, Vector2::zeros());
    assert_eq!(out.error, Some(FusionError::NonFinite("stage 1 output")));
    // A finite output passes the check as it is.
    let ok = StateFusionOutput {
        state: Vector2::new(0.1, 0.0),
        ..out
    };
    assert!(state_is_finite(&ok));
}

#[test]
fn a_non_finite_stage_2_output_is_caught() {
    let base = FusedCommand {
        command: 0.3,
        unsaturated: Some(0.3),
        variance: Some(1e-3),
        saturated: false,
        stop: false,
        flow: ControllerReport::default(),
        posture: ControllerReport::default(),
        error: None,
    };
    assert!(fused_is_finite(&base));
    assert!(fused_is_finite(&FusedCommand {
        unsaturated: None,
        variance: None,
        ..base
    }));
    for bad in [
        FusedCommand {
            command: f64::NAN,
            ..base
        },
        // Saturation would turn an infinite command into the limit: still a fault.
        FusedCommand {
            command: 0.87,
            unsaturated: Some(f64::INFINITY),
            saturated: true,
            ..base
        },
        FusedCommand {
            variance: Some(f64::NAN),
            ..base
        },
    ] {
        assert!(!fused_is_finite(&bad), "{bad:?}");
    }
}
