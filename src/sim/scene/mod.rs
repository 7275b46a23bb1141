//! The corridor description the renderer draws and the simulator's world config embeds: size, wall sections
//! (textured or plain), open doors, floor, ceiling, floor–wall contrast, lighting, sensor noise and seed;
//! the clutter real corridors have ([`Clutter`]: door frames, posters, skirting boards, ceiling lights,
//! floor tiles, reflections), the camera's exposure drift ([`Exposure`]) and the camera's vibration on
//! the robot ([`Vibration`], configured in `[world.vibration]`). Every one of these is off by default.

mod camera;
mod clutter;

pub use camera::{Exposure, Vibration};
pub use clutter::{
    CeilingLights, Clutter, DoorFrames, PosterRect, Posters, Reflections, Skirting, Tiles,
};

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::check::{Checker, Violation};
use crate::sim::random::{mix64, seeded};
use crate::vision::VisionError;

/// Why a corridor scene is unusable (the first problem found).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// A base field is out of its range; the rule it breaks.
    #[error("corridor scene: {0}")]
    Field(&'static str),
    /// A door with no width or height.
    #[error("corridor scene: door {0:?} needs width_m > 0, height_m > 0")]
    Door(Door),
    /// A clutter or exposure value is out of its range.
    #[error("corridor scene: {} = {}: {}", .0.key, .0.value, .0.rule)]
    Extra(Violation),
}

/// Which wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The wall at x = 0.
    Left,
    /// The wall at x = width.
    Right,
}

/// A wall surface finish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// Value-noise texture fixed to the wall (gives optical flow).
    Textured,
    /// Uniform albedo (no optical flow).
    Plain,
}

/// A stretch of one wall with one surface finish.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSection {
    /// Start of the stretch along the corridor, metres (≥ 0).
    pub y_start_m: f64,
    /// End of the stretch along the corridor, metres (> `y_start_m`).
    pub y_end_m: f64,
    /// Surface finish of the stretch.
    pub surface: Surface,
}

/// An open door: a dark gap in a wall from the floor up to its height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Door {
    /// The wall the door is in.
    pub side: Side,
    /// Position of the door's centre along the corridor, metres.
    pub y_m: f64,
    /// Door width along the corridor, metres (> 0).
    pub width_m: f64,
    /// Door height, metres (> 0).
    pub height_m: f64,
}

impl Default for Door {
    fn default() -> Self {
        Door {
            side: Side::Left,
            y_m: 10.0,
            width_m: 0.9,
            height_m: 2.0,
        }
    }
}

/// A straight corridor (world frame of method.md: left wall at x = 0, right wall at x = width, along +y from 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorridorScene {
    /// Corridor width d, metres (> 0).
    pub width_m: f64,
    /// Corridor length, metres (> 0); an end wall closes it at y = length.
    pub length_m: f64,
    /// Ceiling height above the floor, metres (> camera height).
    pub ceiling_height_m: f64,
    /// Surface of the left wall by stretch; positions no stretch covers are plain.
    pub left_wall: Vec<WallSection>,
    /// Surface of the right wall by stretch; positions no stretch covers are plain.
    pub right_wall: Vec<WallSection>,
    /// Open doors.
    pub doors: Vec<Door>,
    /// Mean wall grey level, in [0, 255].
    pub wall_albedo: f64,
    /// Wall texture amplitude as a fraction of the albedo, in [0, 1).
    pub texture_contrast: f64,
    /// Finest wall texture cell, metres (> 0.002).
    pub texture_scale_m: f64,
    /// Floor grey level, in [0, 255]; its difference to the walls is the floor–wall boundary contrast.
    pub floor_albedo: f64,
    /// Floor texture amplitude as a fraction of its albedo, in [0, 1).
    pub floor_texture_contrast: f64,
    /// Ceiling grey level, in [0, 255].
    pub ceiling_albedo: f64,
    /// Grey level of an open door's gap, in [0, 255].
    pub door_albedo: f64,
    /// Grey level of the end wall, in [0, 255].
    pub end_albedo: f64,
    /// Spacing of the ceiling lights along the corridor, metres (> 0).
    pub light_spacing_m: f64,
    /// Lighting variation: brightness swings by ± this fraction between lights, in [0, 1).
    pub light_variation: f64,
    /// Sensor noise standard deviation, grey levels (≥ 0).
    pub noise_sigma: f64,
    /// Seed of the texture and noise (and of the poster layout, the exposure drift and the vibration).
    pub seed: u64,
    /// Clutter on the walls, floor and ceiling (`[world.corridor.clutter]`); every kind off by default.
    pub clutter: Clutter,
    /// The camera's exposure drift (`[world.corridor.exposure]`); off by default.
    pub exposure: Exposure,
}

impl Default for CorridorScene {
    fn default() -> Self {
        let length_m = 60.0;
        let textured = |len: f64| {
            vec![WallSection {
                y_start_m: 0.0,
                y_end_m: len,
                surface: Surface::Textured,
            }]
        };
        CorridorScene {
            width_m: 2.0,
            length_m,
            ceiling_height_m: 2.5,
            left_wall: textured(length_m),
            right_wall: textured(length_m),
            doors: Vec::new(),
            wall_albedo: 170.0,
            texture_contrast: 0.35,
            texture_scale_m: 0.03,
            floor_albedo: 70.0,
            floor_texture_contrast: 0.08,
            ceiling_albedo: 215.0,
            door_albedo: 25.0,
            end_albedo: 130.0,
            light_spacing_m: 3.0,
            light_variation: 0.12,
            noise_sigma: 2.0,
            seed: 1,
            clutter: Clutter::default(),
            exposure: Exposure::default(),
        }
    }
}

impl CorridorScene {
    /// The paper's experiment (section VI): a textured first half with open doors on both sides, and a
    /// second half whose walls are plain, `length_m` long.
    pub fn paper_experiment(length_m: f64) -> CorridorScene {
        let half = length_m / 2.0;
        let sections = vec![
            WallSection {
                y_start_m: 0.0,
                y_end_m: half,
                surface: Surface::Textured,
            },
            WallSection {
                y_start_m: half,
                y_end_m: length_m,
                surface: Surface::Plain,
            },
        ];
        let door = |side, y_m| Door {
            side,
            y_m,
            ..Door::default()
        };
        CorridorScene {
            length_m,
            left_wall: sections.clone(),
            right_wall: sections,
            doors: vec![door(Side::Left, half * 0.4), door(Side::Right, half * 0.7)],
            ..CorridorScene::default()
        }
    }

    /// Checks every field's range, the clutter's and the exposure's included (the first violation).
    pub fn validate(&self) -> Result<(), SceneError> {
        self.validate_base()?;
        let mut c = Checker::default();
        self.check_extras("corridor", &mut c);
        match c.violations.into_iter().next() {
            Some(v) => Err(SceneError::Extra(v)),
            None => Ok(()),
        }
    }

    /// Pushes a violation for the scene's base fields (one for the section, key `prefix`) and one
    /// per bad clutter or exposure key (`{prefix}.clutter.…`, `{prefix}.exposure.…`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        if let Err(e) = self.validate_base() {
            c.check(false, prefix, "(section)", &e.to_string());
        }
        self.check_extras(prefix, c);
    }

    fn check_extras(&self, prefix: &str, c: &mut Checker) {
        self.clutter.check(&format!("{prefix}.clutter"), c);
        self.exposure.check(&format!("{prefix}.exposure"), c);
        let cl = &self.clutter;
        if cl.skirting.enabled {
            c.check(
                cl.skirting.height_m < self.ceiling_height_m,
                &format!("{prefix}.clutter.skirting.height_m"),
                cl.skirting.height_m,
                "must be below the ceiling",
            );
        }
        if cl.posters.enabled {
            let p = &cl.posters;
            c.check(
                p.bottom_m + p.height_m < self.ceiling_height_m,
                &format!("{prefix}.clutter.posters.height_m"),
                p.height_m,
                "bottom_m + height_m must be below the ceiling",
            );
        }
        if cl.ceiling_lights.enabled || cl.reflections.enabled {
            c.check(
                cl.ceiling_lights.width_m < self.width_m
                    && cl.ceiling_lights.length_m < self.light_spacing_m,
                &format!("{prefix}.clutter.ceiling_lights"),
                "(section)",
                "a light must be narrower than the corridor and shorter than light_spacing_m",
            );
        }
    }

    /// The posters on the walls (empty unless `clutter.posters.enabled`): one slot every `spacing_m`
    /// along each wall (the right wall's slots half a spacing on), each filled with probability
    /// `fill`, its centre jittered by up to ±20 % of the spacing, its grey level drawn in
    /// [`albedo_min`, `albedo_max`] and kept at least 30 grey levels from the wall's; a poster that
    /// would overlap a door (with its frame and 0.1 m to spare) or the corridor's ends is left out.
    /// A pure function of the scene (its seed).
    ///
    /// [`albedo_min`]: Posters::albedo_min
    /// [`albedo_max`]: Posters::albedo_max
    pub fn posters(&self) -> Vec<PosterRect> {
        let p = &self.clutter.posters;
        if !p.enabled {
            return Vec::new();
        }
        let frame = if self.clutter.door_frames.enabled {
            self.clutter.door_frames.width_m
        } else {
            0.0
        };
        let mut out = Vec::new();
        for (n, side) in [Side::Left, Side::Right].into_iter().enumerate() {
            let mut rng = seeded(mix64(self.seed ^ 0x706F_7374_6572) ^ n as u64);
            let slots = (self.length_m / p.spacing_m).ceil() as u64 + 1;
            for k in 0..slots {
                let (r_fill, r_pos, r_alb): (f64, f64, f64) =
                    (rng.random(), rng.random(), rng.random());
                let y = (k as f64 + 0.5 + 0.5 * n as f64) * p.spacing_m
                    + (r_pos - 0.5) * 0.4 * p.spacing_m;
                let (y0, y1) = (y - p.width_m / 2.0, y + p.width_m / 2.0);
                let clear_of_doors = self.doors.iter().filter(|d| d.side == side).all(|d| {
                    y1 < d.y_m - d.width_m / 2.0 - frame - 0.1
                        || y0 > d.y_m + d.width_m / 2.0 + frame + 0.1
                });
                if r_fill >= p.fill || y0 < 0.1 || y1 > self.length_m - 0.1 || !clear_of_doors {
                    continue;
                }
                let mut albedo = p.albedo_min + (p.albedo_max - p.albedo_min) * r_alb;
                if (albedo - self.wall_albedo).abs() < 30.0 {
                    albedo = if albedo >= self.wall_albedo && self.wall_albedo + 30.0 <= 255.0 {
                        self.wall_albedo + 30.0
                    } else if self.wall_albedo >= 30.0 {
                        self.wall_albedo - 30.0
                    } else {
                        self.wall_albedo + 30.0
                    };
                }
                out.push(PosterRect {
                    side,
                    y0_m: y0,
                    y1_m: y1,
                    z0_m: p.bottom_m,
                    z1_m: p.bottom_m + p.height_m,
                    albedo,
                });
            }
        }
        out
    }

    /// Positions of the ceiling lights' centres along the corridor, metres: every `light_spacing_m`
    /// from y = 0 to the corridor's length (where `light_variation`'s brightness peaks), on the
    /// centreline.
    pub fn light_positions(&self) -> Vec<f64> {
        let n = (self.length_m / self.light_spacing_m).floor() as usize;
        (0..=n).map(|k| k as f64 * self.light_spacing_m).collect()
    }

    fn validate_base(&self) -> Result<(), SceneError> {
        let fin = |v: f64| v.is_finite();
        let grey = |v: f64| fin(v) && (0.0..=255.0).contains(&v);
        let frac = |v: f64| fin(v) && (0.0..1.0).contains(&v);
        let checks: [(bool, &'static str); 13] = [
            (fin(self.width_m) && self.width_m > 0.0, "width_m > 0"),
            (fin(self.length_m) && self.length_m > 0.0, "length_m > 0"),
            (
                fin(self.ceiling_height_m) && self.ceiling_height_m > 0.0,
                "ceiling_height_m > 0",
            ),
            (grey(self.wall_albedo), "wall_albedo in [0, 255]"),
            (frac(self.texture_contrast), "texture_contrast in [0, 1)"),
            (
                fin(self.texture_scale_m) && self.texture_scale_m > 0.002,
                "texture_scale_m > 0.002",
            ),
            (
                grey(self.floor_albedo) && frac(self.floor_texture_contrast),
                "floor albedo/contrast",
            ),
            (
                grey(self.ceiling_albedo) && grey(self.door_albedo),
                "ceiling/door albedo in [0, 255]",
            ),
            (grey(self.end_albedo), "end_albedo in [0, 255]"),
            (
                fin(self.light_spacing_m) && self.light_spacing_m > 0.0,
                "light_spacing_m > 0",
            ),
            (frac(self.light_variation), "light_variation in [0, 1)"),
            (
                fin(self.noise_sigma) && self.noise_sigma >= 0.0,
                "noise_sigma >= 0",
            ),
            (
                self.left_wall
                    .iter()
                    .chain(&self.right_wall)
                    .all(|s| fin(s.y_start_m) && s.y_end_m > s.y_start_m),
                "wall sections need y_end_m > y_start_m",
            ),
        ];
        if let Some(&(_, what)) = checks.iter().find(|(ok, _)| !ok) {
            return Err(SceneError::Field(what));
        }
        if let Some(d) = self
            .doors
            .iter()
            .find(|d| !(fin(d.y_m) && d.width_m > 0.0 && d.height_m > 0.0))
        {
            return Err(SceneError::Door(d.clone()));
        }
        Ok(())
    }

    /// The surface of wall `side` at position `y` along the corridor (the first stretch containing it).
    pub fn surface_at(&self, side: Side, y: f64) -> Surface {
        let sections = match side {
            Side::Left => &self.left_wall,
            Side::Right => &self.right_wall,
        };
        sections
            .iter()
            .find(|s| y >= s.y_start_m && y < s.y_end_m)
            .map_or(Surface::Plain, |s| s.surface)
    }

    /// Whether wall `side` is open (a door) at position `y` and height `z`.
    pub fn door_at(&self, side: Side, y: f64, z: f64) -> bool {
        self.doors
            .iter()
            .any(|d| d.side == side && (y - d.y_m).abs() <= d.width_m / 2.0 && z <= d.height_m)
    }

    pub(crate) fn validated(&self) -> Result<(), VisionError> {
        self.validate()
            .map_err(|e| VisionError::Invalid(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_lookup() {
        let s = CorridorScene::paper_experiment(40.0);
        let text = toml::to_string(&s).unwrap();
        let back: CorridorScene = toml::from_str(&text).unwrap();
        assert_eq!(back, s);
        assert_eq!(s.surface_at(Side::Left, 5.0), Surface::Textured);
        assert_eq!(s.surface_at(Side::Right, 25.0), Surface::Plain);
        assert_eq!(s.surface_at(Side::Right, 45.0), Surface::Plain);
        assert!(s.door_at(Side::Left, 8.2, 1.0));
        assert!(!s.door_at(Side::Right, 8.2, 1.0));
        assert!(!s.door_at(Side::Left, 8.2, 2.1));
        let partial: CorridorScene =
            toml::from_str("width_m = 1.5\n[[doors]]\nside = \"right\"\ny_m = 3.0\n").unwrap();
        assert_eq!(partial.width_m, 1.5);
        assert_eq!(partial.doors[0].width_m, 0.9);
        assert!(toml::from_str::<CorridorScene>("widht_m = 1.5").is_err());
        assert!(
            CorridorScene {
                width_m: -1.0,
                ..CorridorScene::default()
            }
            .validate()
            .is_err()
        );
        assert!(s.validate().is_ok());
    }
}
