//! Shared by the tests that put the P2OS emulator in the simulator's corridor
//! (`agvd::sim::emulated::EmulatedCorridor` over `agvd::sim::world::World`, the one corridor model):
//! a straight corridor with noiseless sonar and odometry, so that what the link reports can be
//! compared with the world's truth exactly.
#![allow(dead_code)]

use agvd::sim::emulated::EmulatedCorridor;
use agvd::sim::scene::CorridorScene;
use agvd::sim::sonar::SonarModel;
use agvd::sim::world::WorldConfig;

/// Where along the corridor the robot starts, m: more than the sonar's 5 m range from either end.
pub const START_ALONG_M: f64 = 10.0;

/// The corridor's width, m.
pub const WIDTH_M: f64 = 2.0;

/// A 2 m wide, 60 m long corridor without doors (`CorridorScene::default()`), the robot at lateral
/// offset `lateral_m` (right of centre positive) and heading `heading_rad` (toward the right wall
/// positive), [`START_ALONG_M`] along; noiseless sonar and odometry; the default plant (a P2DX-like
/// velocity loop) and footprint.
pub fn corridor_config(lateral_m: f64, heading_rad: f64) -> WorldConfig {
    let corridor = CorridorScene::default();
    assert_eq!(corridor.width_m, WIDTH_M);
    WorldConfig {
        start_lateral_m: lateral_m,
        start_heading_deg: heading_rad.to_degrees(),
        start_along_m: START_ALONG_M,
        odometry_noise: 0.0,
        corridor,
        sonar: SonarModel {
            noise_mm: 0.0,
            noise_per_mm: 0.0,
            ..SonarModel::default()
        },
        ..WorldConfig::default()
    }
}

/// The emulator's world in [`corridor_config`]'s corridor.
pub fn corridor(lateral_m: f64, heading_rad: f64) -> EmulatedCorridor {
    EmulatedCorridor::from_config(&corridor_config(lateral_m, heading_rad), 1)
        .expect("a valid world")
}
