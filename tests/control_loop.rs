//! The per-tick integration API: stop requests and their reasons, the modes, the speed decision,
//! parameter errors, determinism.

use agvd::clock::Time;
use agvd::control::{
    ControlError, ControlLoop, ControlMode, ControllerParams, FlowMeasurement, Measured, StopCause,
    TickMeasurements,
};
use agvd::fusion::{FusionParams, PostureMeasurement};

const R: f64 = 200.0 / 166_000.0;
const LAMBDA: f64 = 0.0054;

fn new_loop() -> ControlLoop {
    ControlLoop::new(&ControllerParams::default(), &FusionParams::default()).unwrap()
}

fn ms(t: u64) -> Time {
    Time::from_millis(t)
}

/// A measurement current at whatever tick it is given to (stamped after every tick of these tests):
/// fused as it is, with nothing to bring forward.
fn current<T>(value: T) -> Option<Measured<T>> {
    Some(Measured {
        at: Time::MAX,
        value,
    })
}

fn posture(x: f64, theta: f64) -> Option<Measured<PostureMeasurement>> {
    current(PostureMeasurement { x: Some(x), theta })
}

/// A flow with ω_f = 0 and imbalance 0 at ω = 0 (robot on the centreline, straight).
fn flow() -> Option<Measured<FlowMeasurement>> {
    current(FlowMeasurement {
        rdot_x1: 1e-5,
        rdot_x2: -1e-5,
        r_x1: R,
        focal_length: LAMBDA,
    })
}

fn inputs(t: u64, mode: ControlMode) -> TickMeasurements {
    TickMeasurements {
        now: ms(t),
        sonar: posture(0.1, 0.0),
        vision: posture(0.1, 0.0),
        flow: flow(),
        mode,
        forward_speed: 0.2,
    }
}

#[test]
fn every_stop_reason() {
    // No odometry at all: nothing can be compensated.
    let mut c = new_loop();
    let o = c.step(&inputs(0, ControlMode::Fused));
    assert_eq!(o.stop, Some(StopCause::NoOdometry));
    assert_eq!((o.omega_command, o.forward_speed), (0.0, 0.0));
    assert!(o.stop_requested() && o.omega_variance.is_none());
    // Odometry, but older than rate.max_age (0.5 s) at the tick.
    c.push_odometry(ms(100), 0.0, 0.0).unwrap();
    let o = c.step(&inputs(700, ControlMode::Fused));
    assert_eq!(o.stop, Some(StopCause::NoOdometry));

    // Fresh odometry: each mode stops only when its own controllers have nothing.
    let mut c = new_loop();
    c.push_odometry(ms(0), 0.0, 0.0).unwrap();
    let none = TickMeasurements {
        sonar: None,
        vision: None,
        flow: None,
        ..inputs(0, ControlMode::Fused)
    };
    assert_eq!(c.step(&none).stop, Some(StopCause::NoController));
    let o = c.step(&TickMeasurements {
        mode: ControlMode::Posture,
        ..none
    });
    assert_eq!(o.stop, Some(StopCause::StaleState));
    let o = c.step(&TickMeasurements {
        mode: ControlMode::Flow,
        ..none
    });
    assert_eq!(o.stop, Some(StopCause::NoFlow));
    // Flow mode ignores postures; posture mode ignores flow.
    let o = c.step(&TickMeasurements {
        mode: ControlMode::Flow,
        flow: flow(),
        ..none
    });
    assert!(o.stop.is_none() && o.flow.valid && !o.posture.valid);
    let o = c.step(&TickMeasurements {
        mode: ControlMode::Posture,
        sonar: posture(0.0, 0.0),
        flow: flow(),
        ..none
    });
    assert!(o.stop.is_none() && o.posture.valid && !o.flow.valid);
    // A bad nominal speed.
    for v in [f64::NAN, -0.1, f64::INFINITY] {
        let o = c.step(&TickMeasurements {
            forward_speed: v,
            ..inputs(0, ControlMode::Fused)
        });
        assert_eq!(o.stop, Some(StopCause::BadSpeed));
        assert_eq!(o.forward_speed, 0.0);
    }
    assert_eq!(StopCause::NoController.as_str(), "no-controller");
    assert_eq!(c.counters().stops, 6);
}

#[test]
fn fused_mode_uses_both_and_an_absent_source_contributes_nothing() {
    let mut c = new_loop();
    c.push_odometry(ms(0), 0.0, 0.0).unwrap();
    let o = c.step(&inputs(0, ControlMode::Fused));
    assert!(o.flow.valid && o.posture.valid && o.stop.is_none());
    assert!((o.flow.weight + o.posture.weight - 1.0).abs() < 1e-12);
    // The fused command lies between the two commands.
    let (f, p) = (o.flow.command.unwrap(), o.posture.command.unwrap());
    assert!(o.omega_command >= f.min(p) - 1e-15 && o.omega_command <= f.max(p) + 1e-15);
    // Without flow, the fused command is the posture command exactly.
    c.push_odometry(ms(100), 0.0, 0.0).unwrap();
    let o = c.step(&TickMeasurements {
        flow: None,
        ..inputs(200, ControlMode::Fused)
    });
    assert!(!o.flow.valid && o.flow.weight == 0.0 && o.posture.weight == 1.0);
    assert_eq!(o.omega_command, o.posture.command.unwrap());
    // Right of centre, straight: the posture law turns left (ω < 0, paper convention).
    assert!(o.posture_desired.unwrap() < 0.0);
}

#[test]
fn sonar_posture_mode_withholds_vision() {
    let mut c = new_loop();
    c.push_odometry(ms(0), 0.0, 0.0).unwrap();
    let o = c.step(&TickMeasurements {
        vision: posture(-0.3, 0.0),
        ..inputs(0, ControlMode::SonarPosture)
    });
    assert!(o.state.sonar.used && !o.state.vision.used && !o.state.vision.present);
    assert!(!o.flow.valid && o.posture.valid);
    // The fused state moved toward the sonar's +0.1, not the vision's −0.3.
    assert!(o.state.state[0] > 0.0);
}

#[test]
fn speed_drops_as_the_posture_ages_and_flow_mode_keeps_it() {
    let mut p = ControllerParams::default();
    p.speed.full_speed_std_x = 0.02;
    p.speed.min_speed_std_x = 0.2;
    let f = FusionParams {
        max_stale_ticks: 10_000,
        process_noise_x: 0.01,
        ..FusionParams::default()
    };
    let mut c = ControlLoop::new(&p, &f).unwrap();
    let mut last_speed = f64::INFINITY;
    for k in 0..40u64 {
        c.push_odometry(ms(200 * k), 0.0, 0.0).unwrap();
        let fresh = k == 0;
        let o = c.step(&TickMeasurements {
            sonar: if fresh { posture(0.0, 0.0) } else { None },
            vision: if fresh { posture(0.0, 0.0) } else { None },
            flow: None,
            ..inputs(200 * k, ControlMode::Posture)
        });
        assert!(o.stop.is_none());
        // Covariance grows without measurements and the speed never rises.
        assert!(o.forward_speed <= last_speed);
        last_speed = o.forward_speed;
        if k == 39 {
            let std_x = o.state.covariance[(0, 0)].sqrt();
            assert!(std_x > 0.2, "σ_x = {std_x}");
            assert!((o.forward_speed - 0.2 * 0.25).abs() < 1e-12);
            assert_eq!(o.speed_factor, 0.25);
        }
    }
    // Flow mode does not slow down for the posture's uncertainty.
    let o = c.step(&TickMeasurements {
        sonar: None,
        vision: None,
        ..inputs(8000, ControlMode::Flow)
    });
    assert_eq!((o.forward_speed, o.speed_factor), (0.2, 1.0));
}

#[test]
fn saturation_is_reported_and_counted() {
    let p = ControllerParams {
        max_omega: 0.01,
        ..ControllerParams::default()
    };
    let mut c = ControlLoop::new(&p, &FusionParams::default()).unwrap();
    c.push_odometry(ms(0), 0.0, 0.0).unwrap();
    let o = c.step(&TickMeasurements {
        sonar: posture(0.5, 0.3),
        vision: posture(0.5, 0.3),
        ..inputs(0, ControlMode::Posture)
    });
    assert!(o.saturated && o.omega_command.abs() == 0.01);
    assert!(o.omega_unsaturated.unwrap().abs() > 0.01);
    assert_eq!(c.counters().saturated, 1);
}

#[test]
fn bad_parameters_name_their_keys() {
    let mut p = ControllerParams::default();
    p.posture.k_s1 = -1.0;
    let f = FusionParams {
        sonar_floor_x: 0.0,
        ..FusionParams::default()
    };
    let Err(ControlError::InvalidParams(v)) = ControlLoop::new(&p, &f) else {
        panic!("accepted bad parameters");
    };
    let keys: Vec<&str> = v.iter().map(|v| v.key.as_str()).collect();
    assert_eq!(keys, ["controllers.posture.k_s1", "fusion.sonar_floor_x"]);
    let msg = ControlError::InvalidParams(v).to_string();
    assert!(msg.contains("controllers.posture.k_s1 = -1"), "{msg}");
}

#[test]
fn odometry_errors_and_time_reversal_are_counted_not_fatal() {
    let mut c = new_loop();
    assert!(c.push_odometry(ms(100), f64::NAN, 0.0).is_err());
    c.push_odometry(ms(100), 0.0, 0.0).unwrap();
    assert!(c.push_odometry(ms(50), 0.0, 0.0).is_err());
    assert_eq!(c.counters().odometry_rejected, 2);
    let a = c.step(&inputs(200, ControlMode::Fused));
    let b = c.step(&inputs(150, ControlMode::Fused));
    assert!(a.stop.is_none() && b.stop.is_none());
    assert_eq!(b.dt, 0.0);
    assert_eq!(c.counters().time_reversals, 1);
}

#[test]
fn mode_names_are_kebab_case() {
    #[derive(serde::Deserialize)]
    struct W {
        mode: ControlMode,
    }
    let w: W = toml::from_str("mode = \"sonar-posture\"").unwrap();
    assert_eq!(w.mode, ControlMode::SonarPosture);
    assert!(toml::from_str::<W>("mode = \"sonar_posture\"").is_err());
    for m in [
        ControlMode::Fused,
        ControlMode::Flow,
        ControlMode::Posture,
        ControlMode::SonarPosture,
    ] {
        let w: W = toml::from_str(&format!("mode = \"{}\"", m.as_str())).unwrap();
        assert_eq!(w.mode, m);
    }
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let run = || {
        let mut c = new_loop();
        let mut outs = Vec::new();
        for k in 0..50u64 {
            let x = 0.1 * (k as f64 * 0.37).sin();
            c.push_odometry(ms(200 * k), 0.01 * (k as f64).cos(), 0.0)
                .unwrap();
            c.push_odometry(ms(200 * k + 100), 0.01 * (k as f64 + 0.5).cos(), 0.0)
                .unwrap();
            outs.push(c.step(&TickMeasurements {
                sonar: posture(x, 0.01),
                vision: if k % 7 == 0 {
                    None
                } else {
                    posture(x + 0.002, 0.0)
                },
                ..inputs(200 * k + 100, ControlMode::Fused)
            }));
        }
        outs
    };
    let (a, b) = (run(), run());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.omega_command.to_bits(), y.omega_command.to_bits());
        assert_eq!(x.state.state[0].to_bits(), y.state.state[0].to_bits());
        assert_eq!(x, y);
    }
    // A cloned loop continues exactly like the original.
    let mut c = new_loop();
    c.push_odometry(ms(0), 0.0, 0.0).unwrap();
    c.step(&inputs(0, ControlMode::Fused));
    let mut d = c.clone();
    c.push_odometry(ms(100), 0.02, 0.0).unwrap();
    d.push_odometry(ms(100), 0.02, 0.0).unwrap();
    assert_eq!(
        c.step(&inputs(200, ControlMode::Fused)),
        d.step(&inputs(200, ControlMode::Fused))
    );
}
