//! One full fusion-and-control tick: two odometry SIPs, stage 1 (sonar + vision posture DIF), both
//! controllers with inverse dynamics, stage 2 command fusion, saturation and the speed decision.
//!
//! Run: `cargo bench --bench fusion`.

use std::hint::black_box;

use agvd::clock::Time;
use agvd::control::{
    ControlLoop, ControlMode, ControllerParams, FlowMeasurement, Measured, TickMeasurements,
};
use agvd::fusion::{FusionParams, PostureMeasurement, StateFusion};
use criterion::{Criterion, criterion_group, criterion_main};

/// `value` taken at `at`.
fn stamp<T>(at: Time, value: Option<T>) -> Option<Measured<T>> {
    value.map(|value| Measured { at, value })
}

fn inputs(k: u64) -> TickMeasurements {
    let x = 0.05 * (k as f64 * 0.01).sin();
    TickMeasurements {
        now: Time::from_millis(200 * k),
        sonar: stamp(
            Time::from_millis(200 * k),
            Some(PostureMeasurement {
                x: Some(x),
                theta: 0.01,
            }),
        ),
        vision: stamp(
            Time::from_millis(200 * k),
            Some(PostureMeasurement {
                x: Some(x + 0.003),
                theta: 0.008,
            }),
        ),
        flow: stamp(
            Time::from_millis(200 * k),
            Some(FlowMeasurement {
                rdot_x1: 5.4e-5,
                rdot_x2: -5.3e-5,
                r_x1: 200.0 / 166_000.0,
                focal_length: 0.0054,
            }),
        ),
        mode: ControlMode::Fused,
        forward_speed: 0.2,
    }
}

/// One daemon tick at tick number `k`: the two SIPs of the 200 ms period, then the control step.
fn tick(ctl: &mut ControlLoop, k: &mut u64) -> agvd::control::TickOutput {
    let t = 200 * *k;
    let w = 0.01 * (*k as f64 * 0.05).cos();
    // Finite, in-order samples: these cannot be refused.
    let _ = ctl.push_odometry(Time::from_millis(t), w, 0.2);
    let _ = ctl.push_odometry(Time::from_millis(t + 100), w, 0.2);
    let out = ctl.step(&inputs(*k));
    *k += 1;
    out
}

fn bench(c: &mut Criterion) {
    let mut ctl = ControlLoop::new(&ControllerParams::default(), &FusionParams::default())
        .expect("default parameters are valid");
    let mut k = 0u64;
    for _ in 0..100 {
        tick(&mut ctl, &mut k);
    }
    c.bench_function(
        "control_loop_tick (2 SIPs + stage 1 + controllers + stage 2)",
        |b| b.iter(|| black_box(tick(black_box(&mut ctl), &mut k))),
    );

    let mut s1 = StateFusion::new(&FusionParams::default()).expect("default parameters are valid");
    let sonar = Some(PostureMeasurement {
        x: Some(0.02),
        theta: 0.01,
    });
    let vision = Some(PostureMeasurement {
        x: Some(0.021),
        theta: 0.008,
    });
    c.bench_function("stage1_state_fusion_step", |b| {
        b.iter(|| black_box(s1.step(0.2, 0.2, 0.01, black_box(sonar), black_box(vision))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
