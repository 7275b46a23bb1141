//! The per-tick path allocates nothing: a counting global allocator around `push_odometry` and `step`
//! in every mode, with every source present and absent.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use agvd::clock::Time;
use agvd::control::{
    ControlLoop, ControlMode, ControllerParams, FlowMeasurement, Measured, TickMeasurements,
};
use agvd::fusion::{FusionParams, PostureMeasurement};

/// `value` taken at `at`.
fn stamp<T>(at: Time, value: Option<T>) -> Option<Measured<T>> {
    value.map(|value| Measured { at, value })
}

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_tick_allocates_nothing() {
    let mut c = ControlLoop::new(&ControllerParams::default(), &FusionParams::default()).unwrap();
    let p = Some(PostureMeasurement {
        x: Some(0.05),
        theta: 0.01,
    });
    let f = Some(FlowMeasurement {
        rdot_x1: 5e-5,
        rdot_x2: -5e-5,
        r_x1: 200.0 / 166_000.0,
        focal_length: 0.0054,
    });
    let modes = [
        ControlMode::Fused,
        ControlMode::Flow,
        ControlMode::Posture,
        ControlMode::SonarPosture,
    ];
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut stops = 0;
    for k in 0..400u64 {
        let t = 200 * k;
        if k % 13 != 5 {
            let _ = c.push_odometry(Time::from_millis(t), 0.01, 0.2);
        }
        let _ = c.push_odometry(Time::from_millis(t + 100), f64::NAN, 0.2);
        let out = c.step(&TickMeasurements {
            now: Time::from_millis(t + 100),
            sonar: stamp(
                Time::from_millis(t + 100),
                if k % 3 == 0 { None } else { p },
            ),
            vision: stamp(
                Time::from_millis(t + 100),
                if k % 5 == 0 { None } else { p },
            ),
            flow: stamp(
                Time::from_millis(t + 100),
                if k % 7 == 0 { None } else { f },
            ),
            mode: modes[(k / 50) as usize % 4],
            forward_speed: if k == 77 { f64::NAN } else { 0.2 },
        });
        stops += usize::from(out.stop.is_some());
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(stops > 0);
    assert_eq!(after - before, 0, "the tick path allocated");
}
