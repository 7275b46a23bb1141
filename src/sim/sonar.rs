//! The simulated sonar ring: the range each Pioneer 2-DX transducer reads in the corridor.
//!
//! A transducer hears a flat surface only when the surface's normal lies within its beam (the specular
//! limit: a wall seen more obliquely reflects the ping away and returns nothing); it then reads the
//! perpendicular distance, the first echo of its cone. An open door removes the wall there, and the ping
//! reaches the room behind it (a range far beyond the corridor, as a real door gives). The two ends of
//! the corridor are walls too. Ranges beyond the maximum are no reading. Noise is Gaussian, growing
//! with range, and a reading can drop out at random; both are seeded.

use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::p2os::robot::SonarPose;
use crate::sim::random::SimRng;
use crate::sim::scene::{CorridorScene, Side};
use crate::vision::RobotPose;

/// The sonar model's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarModel {
    /// Half-width of the beam in which a surface normal returns an echo, degrees (the paper: about 17°).
    /// In (0, 45].
    pub specular_limit_deg: f64,
    /// Longest range reported, mm (the P2DX board: 5000). In [500, 10000].
    pub max_range_mm: f64,
    /// Range noise standard deviation at zero range, mm. ≥ 0.
    pub noise_mm: f64,
    /// Range noise growth, standard deviation per mm of range. In [0, 0.2].
    pub noise_per_mm: f64,
    /// Multiplies both noise terms (a noisier environment for sweeps), dimensionless. Default 1. In
    /// [0, 10].
    pub noise_scale: f64,
    /// Probability that a firing returns nothing. In [0, 1].
    pub dropout: f64,
    /// Depth of the room behind an open door, m. > 0.
    pub room_depth_m: f64,
}

impl Default for SonarModel {
    fn default() -> Self {
        SonarModel {
            specular_limit_deg: 17.0,
            max_range_mm: 5000.0,
            noise_mm: 3.0,
            noise_per_mm: 0.005,
            noise_scale: 1.0,
            dropout: 0.0,
            room_depth_m: 3.0,
        }
    }
}

impl SonarModel {
    /// Pushes a violation for every bad field, keys under `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.within(
            &format!("{prefix}.specular_limit_deg"),
            self.specular_limit_deg,
            1e-3,
            45.0,
        );
        c.within(
            &format!("{prefix}.max_range_mm"),
            self.max_range_mm,
            500.0,
            10_000.0,
        );
        c.non_negative(&format!("{prefix}.noise_mm"), self.noise_mm);
        c.within(
            &format!("{prefix}.noise_per_mm"),
            self.noise_per_mm,
            0.0,
            0.2,
        );
        c.within(
            &format!("{prefix}.noise_scale"),
            self.noise_scale,
            0.0,
            10.0,
        );
        c.within(&format!("{prefix}.dropout"), self.dropout, 0.0, 1.0);
        c.positive(&format!("{prefix}.room_depth_m"), self.room_depth_m);
    }

    /// The noiseless range of transducer `sonar` at `pose`, mm, or `None` (specular miss, out of range).
    pub fn ideal_range_mm(
        &self,
        scene: &CorridorScene,
        pose: &RobotPose,
        sonar: &SonarPose,
    ) -> Option<f64> {
        let (s, c) = pose.theta.sin_cos();
        // Robot axes in the world (x across to the right, y along): forward f, left l.
        let f = (s, c);
        let l = (-c, s);
        let px = pose.x + (sonar.x_mm * f.0 + sonar.y_mm * l.0) / 1000.0;
        let py = pose.y + (sonar.x_mm * f.1 + sonar.y_mm * l.1) / 1000.0;
        let (sp, cp) = sonar.heading_deg.to_radians().sin_cos();
        let dir = (cp * f.0 + sp * l.0, cp * f.1 + sp * l.1);
        let cos_limit = self.specular_limit_deg.to_radians().cos();
        let d = scene.width_m;
        let mut best: Option<f64> = None;
        let mut consider = |r: f64| {
            if r > 0.0 && best.is_none_or(|b| r < b) {
                best = Some(r);
            }
        };
        // Left wall (x = 0): the ping travels along −x to it.
        if -dir.0 >= cos_limit {
            let wall = if scene.door_at(Side::Left, py, 0.5) {
                -self.room_depth_m
            } else {
                0.0
            };
            consider(px - wall);
        }
        // Right wall (x = d).
        if dir.0 >= cos_limit {
            let wall = if scene.door_at(Side::Right, py, 0.5) {
                d + self.room_depth_m
            } else {
                d
            };
            consider(wall - px);
        }
        // The corridor's far end (y = length) and its start (y = 0).
        if dir.1 >= cos_limit {
            consider(scene.length_m - py);
        }
        if -dir.1 >= cos_limit {
            consider(py);
        }
        let mm = best? * 1000.0;
        (mm <= self.max_range_mm).then_some(mm)
    }

    /// One firing: the ideal range with noise and dropouts drawn from `rng`.
    pub fn fire(
        &self,
        scene: &CorridorScene,
        pose: &RobotPose,
        sonar: &SonarPose,
        rng: &mut SimRng,
    ) -> Option<f64> {
        let dropped = rng.random::<f64>() < self.dropout;
        let noise: f64 = rng.sample(StandardNormal);
        let r = self.ideal_range_mm(scene, pose, sonar)?;
        if dropped {
            return None;
        }
        let r = r + noise * self.noise_scale * (self.noise_mm + self.noise_per_mm * r);
        Some(r.clamp(0.0, self.max_range_mm))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::p2os::robot::P2DX_SONAR_RING;
    use crate::sim::random::seeded;
    use crate::sim::scene::Door;

    fn scene() -> CorridorScene {
        CorridorScene {
            width_m: 2.0,
            length_m: 40.0,
            doors: Vec::new(),
            ..CorridorScene::default()
        }
    }

    #[test]
    fn side_sonars_read_the_wall_distance_minus_their_offset() {
        let m = SonarModel::default();
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: 0.0,
        };
        // S0 sits 136 mm left of the axis, facing left: 1000 − 136 mm. S7 the same on the right.
        for i in [0, 7, 8, 15] {
            let r = m
                .ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[i])
                .unwrap();
            assert!((r - 864.0).abs() < 1e-9, "S{i}: {r}");
        }
        // Offset 0.3 m to the right: left pair 1300 − 136, right pair 700 − 136.
        let pose = RobotPose { x: 1.3, ..pose };
        let r0 = m
            .ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[0])
            .unwrap();
        let r7 = m
            .ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[7])
            .unwrap();
        assert!(
            (r0 - 1164.0).abs() < 1e-9 && (r7 - 564.0).abs() < 1e-9,
            "{r0} {r7}"
        );
    }

    #[test]
    fn heading_changes_front_and_rear_ranges_as_the_geometry_says() {
        let m = SonarModel::default();
        let th = 10f64.to_radians();
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: th,
        };
        // Heading right: S0 (front left, 69 mm forward) is farther from the left wall than S15 (157 mm back).
        let s0 = m
            .ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[0])
            .unwrap();
        let s15 = m
            .ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[15])
            .unwrap();
        // Hand computation: x of S0 = 1 + (69 sin θ − 136 cos θ)/1000; the beam (−cos θ, sin θ) meets x = 0
        // at the perpendicular distance x itself, since the normal is within 17°.
        let want0 = (1.0 + (69.0 * th.sin() - 136.0 * th.cos()) / 1000.0) * 1000.0;
        let want15 = (1.0 + (-157.0 * th.sin() - 136.0 * th.cos()) / 1000.0) * 1000.0;
        assert!((s0 - want0).abs() < 1e-9 && (s15 - want15).abs() < 1e-9);
        assert!(s0 > s15);
    }

    #[test]
    fn beyond_the_specular_limit_the_side_wall_is_silent() {
        let m = SonarModel::default();
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: 20f64.to_radians(),
        };
        assert_eq!(m.ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[0]), None);
        let pose = RobotPose {
            theta: 16f64.to_radians(),
            ..pose
        };
        assert!(
            m.ideal_range_mm(&scene(), &pose, &P2DX_SONAR_RING[0])
                .is_some()
        );
    }

    #[test]
    fn an_open_door_reads_the_room_behind_it_and_the_far_end_is_a_wall() {
        let m = SonarModel::default();
        let mut sc = scene();
        sc.doors.push(Door {
            side: Side::Left,
            y_m: 10.0,
            width_m: 0.9,
            ..Door::default()
        });
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: 0.0,
        };
        let r = m.ideal_range_mm(&sc, &pose, &P2DX_SONAR_RING[0]).unwrap();
        assert!((r - (864.0 + 3000.0)).abs() < 1e-9, "{r}");
        // S3 looks 10° right of forward: the far end, 30 m away, is beyond the 5 m range.
        assert_eq!(m.ideal_range_mm(&sc, &pose, &P2DX_SONAR_RING[3]), None);
        let near_end = RobotPose { y: 38.0, ..pose };
        let r3 = m
            .ideal_range_mm(&sc, &near_end, &P2DX_SONAR_RING[3])
            .unwrap();
        let want = (2.0 - 0.166) * 1000.0;
        assert!((r3 - want).abs() < 1e-9, "{r3}");
    }

    #[test]
    fn firing_is_seeded_noise_around_the_ideal_range() {
        let m = SonarModel::default();
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: 0.0,
        };
        let mut a = seeded(7);
        let mut b = seeded(7);
        let ra: Vec<_> = (0..200)
            .map(|_| {
                m.fire(&scene(), &pose, &P2DX_SONAR_RING[0], &mut a)
                    .unwrap()
            })
            .collect();
        let rb: Vec<_> = (0..200)
            .map(|_| {
                m.fire(&scene(), &pose, &P2DX_SONAR_RING[0], &mut b)
                    .unwrap()
            })
            .collect();
        assert_eq!(ra, rb);
        let mean = ra.iter().sum::<f64>() / 200.0;
        let sd = (ra.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 199.0).sqrt();
        let want_sd = 3.0 + 0.005 * 864.0;
        assert!(
            (mean - 864.0).abs() < 3.0 * want_sd / 200f64.sqrt() + 0.5,
            "{mean}"
        );
        assert!((sd - want_sd).abs() < 0.25 * want_sd, "{sd}");
    }

    #[test]
    fn noise_scale_multiplies_each_draw() {
        let pose = RobotPose {
            x: 1.0,
            y: 10.0,
            theta: 0.0,
        };
        let base = SonarModel::default();
        let noisy = SonarModel {
            noise_scale: 3.0,
            ..base.clone()
        };
        let (mut a, mut b) = (seeded(11), seeded(11));
        for _ in 0..100 {
            let r1 = base
                .fire(&scene(), &pose, &P2DX_SONAR_RING[0], &mut a)
                .unwrap();
            let r3 = noisy
                .fire(&scene(), &pose, &P2DX_SONAR_RING[0], &mut b)
                .unwrap();
            // The same Gaussian draw, three times the deviation from the ideal 864 mm.
            assert!(
                ((r3 - 864.0) - 3.0 * (r1 - 864.0)).abs() < 1e-9,
                "{r1} {r3}"
            );
        }
    }
}
