//! The one corridor model (`agvd::sim::scene::CorridorScene`) against independent truth: what the P2OS
//! emulator's sonar reports when it drives in the simulator's world (`EmulatedCorridor`), computed by
//! hand from the P2DX ring poses (`p2os::robot::P2DX_SONAR_RING`), and what the renderer's ground truth
//! (`Renderer::hit_at`) says a pixel sees, computed by hand from the pinhole camera. The same scene gives
//! both: a door in it is a room to the sonar and a door gap to the camera.

use agvd::clock::Time;
use agvd::p2os::ClientCommand;
use agvd::p2os::emulator::{Emulator, EmulatorParams};
use agvd::p2os::packet::StreamDecoder;
use agvd::p2os::robot::P2DX_SONAR_RING;
use agvd::p2os::sip::Sip;
use agvd::sim::Renderer;
use agvd::sim::emulated::EmulatedCorridor;
use agvd::sim::render::{HitKind, Material};
use agvd::sim::scene::{CorridorScene, Door, Side};
use agvd::sim::world::WorldConfig;
use agvd::vision::{CameraParams, RobotPose};

mod corridor_common;
use corridor_common::corridor_config;

/// The P2DX's RangeConvFactor, mm per raw unit.
const RANGE_CONV: f64 = 0.268;
/// The P2DX's sonar maximum, mm: what a transducer without an echo reports.
const MAX_MM: f64 = 5000.0;

/// Opens an emulated P2DX standing still in `config`'s world and returns each transducer's last
/// reported range after 1 s (every disc fires every 320 ms), mm.
fn ranges(config: &WorldConfig) -> [f64; 16] {
    let world = EmulatedCorridor::from_config(config, 1).unwrap();
    let mut emu = Emulator::new(world, EmulatorParams::default(), Time::ZERO);
    let bytes: Vec<u8> = [
        ClientCommand::Sync0,
        ClientCommand::Sync1,
        ClientCommand::Sync2,
        ClientCommand::Open,
        ClientCommand::Enable(1),
    ]
    .iter()
    .flat_map(|c| c.encode().as_bytes().to_vec())
    .collect();
    let mut out = Vec::new();
    emu.handle(Time::ZERO, &bytes, &mut out);
    out.clear();
    for k in 1..=100 {
        emu.handle(Time::from_millis(10 * k), &[], &mut out);
    }
    let mut got = [f64::NAN; 16];
    for p in StreamDecoder::default().decode(Time::ZERO, &out) {
        if let Ok(sip) = Sip::decode(&p) {
            for r in sip.sonar.as_slice() {
                got[usize::from(r.number)] = f64::from(r.range_raw) * RANGE_CONV;
            }
        }
    }
    got
}

/// Each reading within half a raw unit of the hand-computed range (`None`: no echo, the maximum).
fn assert_ranges(got: &[f64; 16], want: &[Option<f64>; 16]) {
    for i in 0..16 {
        let w = want[i].unwrap_or(MAX_MM);
        assert!(
            (got[i] - w).abs() <= RANGE_CONV / 2.0 + 1e-9,
            "S{i}: {} mm, hand-computed {w} mm",
            got[i]
        );
    }
}

#[test]
fn the_emulated_sonar_reads_the_hand_computed_wall_distances() {
    // 0.2 m right of centre, heading along the corridor: x = 1.2 m from the left wall. The side
    // transducers face the walls square on and read their perpendicular distance less their own
    // 136 mm offset from the axis: S0 and S15 (left) 1200 − 136, S7 and S8 (right) 800 − 136. Every
    // other beam is 40° or more off the walls' normals (the specular limit is 17°), and S3, S4 (±10°)
    // and S11, S12 (±170°) look along the corridor at ends 50 m and 10 m away, beyond 5 m.
    let mut want = [None; 16];
    want[0] = Some(1064.0);
    want[15] = Some(1064.0);
    want[7] = Some(664.0);
    want[8] = Some(664.0);
    assert_ranges(&ranges(&corridor_config(0.2, 0.0)), &want);
}

#[test]
fn a_heading_shifts_each_side_transducer_by_its_own_lever_arm() {
    // θ = 10° toward the right wall, on the centreline. Robot axes in the world: forward (sin θ, cos θ),
    // left (−cos θ, sin θ). A transducer at (x_f, y_l) mm sits at x = 1 + (x_f sin θ − y_l cos θ)/1000 m;
    // its beam is θ off the wall's normal (< 17°), so it reads that x (left wall) or 2 − x (right wall).
    let th = 10f64.to_radians();
    let x = |i: usize| {
        let s = &P2DX_SONAR_RING[i];
        1000.0 + s.x_mm * th.sin() - s.y_mm * th.cos()
    };
    let mut want = [None; 16];
    for i in [0, 15] {
        want[i] = Some(x(i));
    }
    for i in [7, 8] {
        want[i] = Some(2000.0 - x(i));
    }
    // S0: 1000 + 69 sin 10° − 136 cos 10° = 878.05 mm; S15: 1000 − 157 sin 10° − 136 cos 10° = 838.80.
    assert!((x(0) - 878.05).abs() < 0.01 && (x(15) - 838.80).abs() < 0.01);
    // S3 (+10°) now looks straight down the corridor, at the far end 50 m away, and S11 (−170°) straight
    // back at the start wall, 10 m behind: both beyond range.
    assert_ranges(&ranges(&corridor_config(0.0, th)), &want);
}

#[test]
fn the_corridor_ends_are_walls() {
    // 1 m from the start wall, on the centreline: S11 and S12 (±170°, 10° off the wall's normal) sit
    // 255 mm behind the axle and read 1000 − 255 mm.
    let mut cfg = corridor_config(0.0, 0.0);
    cfg.start_along_m = 1.0;
    let mut want = [None; 16];
    for i in [0, 15, 7, 8] {
        want[i] = Some(864.0);
    }
    want[11] = Some(745.0);
    want[12] = Some(745.0);
    assert_ranges(&ranges(&cfg), &want);
}

/// The default camera: f = α λ = 166 000 × 0.0054 = 896.4 px, principal point (320, 240), pitched
/// down γ = 5°, 0.31 m above the floor.
fn camera() -> CameraParams {
    CameraParams::default()
}

/// The ray of pixel (u, v) in the robot frame (right, forward, up), worked from the pinhole: the
/// camera-frame ray (u − 320, v − 240, f) with the image's y axis pointing (0, sin γ, −cos γ) and the
/// optical axis (0, cos γ, sin γ).
fn ray(u: f64, v: f64) -> [f64; 3] {
    let (f, g) = (896.4, (-5f64).to_radians());
    let (a, b) = (u - 320.0, v - 240.0);
    [a, b * g.sin() + f * g.cos(), -b * g.cos() + f * g.sin()]
}

#[test]
fn ground_truth_is_the_hand_computed_intersection_with_floor_walls_and_ceiling() {
    let r = Renderer::new(&CorridorScene::default(), &camera()).unwrap();
    let pose = RobotPose {
        x: 1.0,
        y: 5.0,
        theta: 0.0,
    };
    let tan5 = 5f64.to_radians().tan();
    let sin5 = 5f64.to_radians().sin();
    // The principal point looks along the optical axis, 5° down: the floor 0.31 / tan 5° = 3.5433 m
    // ahead, 0.31 / sin 5° = 3.5569 m along the axis.
    let hit = r.hit_at(&pose, 320.0, 240.0).unwrap();
    assert_eq!((hit.kind, hit.material), (HitKind::Floor, Material::Floor));
    assert!((0.31 / tan5 - 3.5433).abs() < 1e-4 && (0.31 / sin5 - 3.5569).abs() < 1e-4);
    assert!((hit.point.x - 1.0).abs() < 1e-4, "{:?}", hit.point);
    assert!(
        (hit.point.y - (5.0 + 0.31 / tan5)).abs() < 1e-4,
        "{:?}",
        hit.point
    );
    assert!(hit.point.z.abs() < 1e-4 && (hit.depth_m - 0.31 / sin5).abs() < 1e-4);
    // Pixel (0, 100): 320 px left, so the left wall 1 m away is reached at t = 1/320 (in units of the
    // ray), before the ceiling (2.19 m up at 61 px per unit: t = 0.036) and the floor (the ray rises).
    // The depth along the axis is t f = 896.4 / 320 = 2.80125 m.
    let d = ray(0.0, 100.0);
    let t = 1.0 / 320.0;
    assert!(d[2] > 0.0 && 2.19 / d[2] > t);
    let hit = r.hit_at(&pose, 0.0, 100.0).unwrap();
    assert_eq!(
        (hit.kind, hit.material),
        (HitKind::LeftWall, Material::Wall)
    );
    let want = [0.0, 5.0 + t * d[1], 0.31 + t * d[2]];
    assert!((want[1] - 7.8287).abs() < 1e-4 && (want[2] - 0.5017).abs() < 1e-4);
    for k in 0..3 {
        assert!(
            (hit.point[k] - want[k]).abs() < 1e-4,
            "{:?} vs {want:?}",
            hit.point
        );
    }
    assert!((hit.depth_m - 2.80125).abs() < 1e-4, "{}", hit.depth_m);
    // The same on the right: pixel (639, 100) meets x = 2 at t = 1/319.
    let d = ray(639.0, 100.0);
    let hit = r.hit_at(&pose, 639.0, 100.0).unwrap();
    assert_eq!(hit.kind, HitKind::RightWall);
    assert!((hit.point.x - 2.0).abs() < 1e-4 && (hit.point.y - (5.0 + d[1] / 319.0)).abs() < 1e-4);
    assert!((hit.depth_m - 896.4 / 319.0).abs() < 1e-4);
    // The top centre pixel (320, 0) rises to the 2.5 m ceiling: t = 2.19 / up.
    let d = ray(320.0, 0.0);
    let t = 2.19 / d[2];
    let hit = r.hit_at(&pose, 320.0, 0.0).unwrap();
    assert_eq!(
        (hit.kind, hit.material),
        (HitKind::Ceiling, Material::Ceiling)
    );
    assert!((hit.point.y - (5.0 + t * d[1])).abs() < 1e-3 && (hit.point.z - 2.5).abs() < 1e-4);
    assert!((hit.depth_m - t * 896.4).abs() < 1e-3);
}

#[test]
fn a_door_in_the_scene_is_a_room_to_the_sonar_and_a_gap_to_the_camera() {
    // An open door in the left wall, 0.9 m wide, centred 7.83 m along.
    let door = Door {
        side: Side::Left,
        y_m: 7.83,
        width_m: 0.9,
        ..Door::default()
    };
    let mut cfg = corridor_config(0.0, 0.0);
    cfg.start_along_m = door.y_m;
    cfg.corridor.doors = vec![door];
    // Sonar: S0 (69 mm ahead) and S15 (157 mm behind) face the gap and read the room's back wall,
    // sonar.room_depth_m = 3 m behind the wall: 1000 + 3000 − 136 mm; the right side is a wall.
    assert_eq!(cfg.sonar.room_depth_m, 3.0);
    let mut want = [None; 16];
    want[0] = Some(3864.0);
    want[15] = Some(3864.0);
    want[7] = Some(864.0);
    want[8] = Some(864.0);
    assert_ranges(&ranges(&cfg), &want);
    // Camera: from 5 m along, pixel (0, 100) meets the left wall 7.83 m along and 0.50 m up (above):
    // inside the gap. 1.2 m further along it would see the wall again.
    let r = Renderer::new(&cfg.corridor, &camera()).unwrap();
    let at = |y: f64| {
        let pose = RobotPose {
            x: 1.0,
            y,
            theta: 0.0,
        };
        r.hit_at(&pose, 0.0, 100.0).unwrap()
    };
    let hit = at(5.0);
    assert_eq!((hit.kind, hit.material), (HitKind::Door, Material::DoorGap));
    assert!((hit.point.y - 7.8287).abs() < 1e-3);
    assert_eq!(at(3.8).kind, HitKind::LeftWall);
}
