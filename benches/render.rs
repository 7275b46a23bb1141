//! Per-frame cost of the corridor renderer (placeholder; filled in with the clutter benches).
use agvd::vision::{CameraParams, CorridorScene, Renderer, RobotPose};
use criterion::{Criterion, criterion_group, criterion_main};

fn render(c: &mut Criterion) {
    let r = Renderer::new(
        &CorridorScene::paper_experiment(30.0),
        &CameraParams::default(),
    )
    .expect("renderer");
    let mut k = 0u64;
    c.bench_function("render/plain", |b| {
        b.iter(|| {
            k += 1;
            let pose = RobotPose {
                x: 1.0,
                y: 2.0 + 0.04 * (k % 600) as f64,
                theta: 0.02,
            };
            r.render(&pose, k)
        })
    });
}

criterion_group!(benches, render);
criterion_main!(benches);
