//! The corridor description the renderer draws and the simulator's world config embeds: size, wall sections
//! (textured or plain), open doors, floor, ceiling, floor–wall contrast, lighting, sensor noise and seed;
//! the clutter real corridors have ([`Clutter`]: door frames, posters, skirting boards, ceiling lights,
//! floor tiles, reflections), the camera's exposure drift ([`Exposure`]) and the camera's vibration on
//! the robot ([`Vibration`], configured in `[world.vibration]`). Every one of these is off by default.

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

/// Dark frames (architraves) around the open doors, on the wall: `width_m` wide on both sides of the
/// gap and above it (`[world.corridor.clutter.door_frames]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DoorFrames {
    /// Draw them. Default false.
    pub enabled: bool,
    /// Width of the frame around the gap, metres. In [0.01, 0.3]. Default 0.07.
    pub width_m: f64,
    /// Grey level of the frame (lit like the walls), in [0, 255]. Default 60.
    pub albedo: f64,
}

impl Default for DoorFrames {
    fn default() -> Self {
        DoorFrames {
            enabled: false,
            width_m: 0.07,
            albedo: 60.0,
        }
    }
}

/// Posters: plain rectangles of contrasting grey on both walls (`[world.corridor.clutter.posters]`);
/// their layout is [`CorridorScene::posters`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Posters {
    /// Draw them. Default false.
    pub enabled: bool,
    /// One poster slot every this far along each wall, metres. In [0.5, 50]; more than `width_m`. Default 3.5.
    pub spacing_m: f64,
    /// Probability that a slot has a poster, in [0, 1]. Default 0.6.
    pub fill: f64,
    /// Poster width along the corridor, metres. In [0.05, 3]. Default 0.6.
    pub width_m: f64,
    /// Poster height, metres. In [0.05, 2]. Default 0.85.
    pub height_m: f64,
    /// Height of the poster's lower edge above the floor, metres. In [0, 2]. Default 1.0.
    pub bottom_m: f64,
    /// Darkest poster grey level, in [0, 255]. Default 30.
    pub albedo_min: f64,
    /// Brightest poster grey level, in [`albedo_min`, 255]. Default 245.
    ///
    /// [`albedo_min`]: Posters::albedo_min
    pub albedo_max: f64,
}

impl Default for Posters {
    fn default() -> Self {
        Posters {
            enabled: false,
            spacing_m: 3.5,
            fill: 0.6,
            width_m: 0.6,
            height_m: 0.85,
            bottom_m: 1.0,
            albedo_min: 30.0,
            albedo_max: 245.0,
        }
    }
}

/// One poster of [`CorridorScene::posters`]: a rectangle on a wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosterRect {
    /// The wall.
    pub side: Side,
    /// Start along the corridor, metres.
    pub y0_m: f64,
    /// End along the corridor, metres.
    pub y1_m: f64,
    /// Lower edge above the floor, metres.
    pub z0_m: f64,
    /// Upper edge above the floor, metres.
    pub z1_m: f64,
    /// Grey level (lit like the walls).
    pub albedo: f64,
}

/// Skirting boards: a darker strip `height_m` high along the bottom of both side walls, broken by the
/// door gaps (`[world.corridor.clutter.skirting]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Skirting {
    /// Draw them. Default false.
    pub enabled: bool,
    /// Height of the board, metres. In [0.01, 0.5]. Default 0.08.
    pub height_m: f64,
    /// Grey level of the board (lit like the walls, untextured), in [0, 255]. Default 95.
    pub albedo: f64,
}

impl Default for Skirting {
    fn default() -> Self {
        Skirting {
            enabled: false,
            height_m: 0.08,
            albedo: 95.0,
        }
    }
}

/// Ceiling lights: bright rectangles on the ceiling's centreline, one every `light_spacing_m` (see
/// [`CorridorScene::light_positions`]) (`[world.corridor.clutter.ceiling_lights]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CeilingLights {
    /// Draw them. Default false.
    pub enabled: bool,
    /// Length of a light along the corridor, metres. In [0.05, 5]; less than `light_spacing_m`. Default 1.2.
    pub length_m: f64,
    /// Width of a light across the corridor, metres. In [0.05, 2]; less than the corridor. Default 0.3.
    pub width_m: f64,
    /// Grey level of a light (emitted: not shaded by `light_variation`), in [0, 255]. Default 250.
    pub albedo: f64,
}

impl Default for CeilingLights {
    fn default() -> Self {
        CeilingLights {
            enabled: false,
            length_m: 1.2,
            width_m: 0.3,
            albedo: 250.0,
        }
    }
}

/// Floor tiles: grout lines on a square grid, one family along the corridor (x = const) and one across
/// it (y = const) (`[world.corridor.clutter.tiles]`). The lines are drawn with their exact coverage of
/// each pixel's footprint on the floor (box-filtered), so lines thinner than a pixel fade to grey
/// rather than alias.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tiles {
    /// Draw them. Default false.
    pub enabled: bool,
    /// Tile size (grout line spacing), metres. In [0.05, 5]. Default 0.6.
    pub size_m: f64,
    /// Grout line width, metres. In [0.001, size_m / 4]. Default 0.008.
    pub grout_width_m: f64,
    /// Grout grey level (lit like the floor), in [0, 255]. Default 40.
    pub grout_albedo: f64,
    /// Position of one line along the corridor, metres right of the centreline (x̃). In [−5, 5]. Default 0.
    pub origin_x_m: f64,
    /// Position of one line across the corridor, metres along it. In [−5, 5]. Default 0.
    pub origin_y_m: f64,
}

impl Default for Tiles {
    fn default() -> Self {
        Tiles {
            enabled: false,
            size_m: 0.6,
            grout_width_m: 0.008,
            grout_albedo: 40.0,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
        }
    }
}

/// Reflections: a glossy floor mirrors the ceiling lights (their size from [`CeilingLights`], drawn or
/// not), blurred (`[world.corridor.clutter.reflections]`). A floor point seen along a ray going down
/// adds `strength` × the light's grey level × the light's footprint, smoothed over `blur_m`, at the
/// point where the mirrored ray meets the ceiling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reflections {
    /// Draw them. Default false.
    pub enabled: bool,
    /// Fraction of the light's grey level reflected, in [0, 1]. Default 0.25.
    pub strength: f64,
    /// Half-width of the blur on the mirrored ceiling, metres (the light's edges ramp linearly over
    /// 2 × this). In [0.001, 2]. Default 0.3.
    pub blur_m: f64,
}

impl Default for Reflections {
    fn default() -> Self {
        Reflections {
            enabled: false,
            strength: 0.25,
            blur_m: 0.3,
        }
    }
}

/// Clutter real corridors have (`[world.corridor.clutter]`): each kind has its own `enabled` key, off
/// by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Clutter {
    /// Dark frames around the doors.
    pub door_frames: DoorFrames,
    /// Posters on the walls.
    pub posters: Posters,
    /// Skirting boards along the bottom of the walls.
    pub skirting: Skirting,
    /// Bright lights on the ceiling.
    pub ceiling_lights: CeilingLights,
    /// Floor tiles (grout lines).
    pub tiles: Tiles,
    /// The ceiling lights mirrored on a glossy floor.
    pub reflections: Reflections,
}

impl Clutter {
    /// True when any kind is enabled.
    pub fn any(&self) -> bool {
        self.door_frames.enabled
            || self.posters.enabled
            || self.skirting.enabled
            || self.ceiling_lights.enabled
            || self.tiles.enabled
            || self.reflections.enabled
    }

    /// Pushes a violation for every field out of its range (keys `{prefix}.kind.field`), whether the
    /// kind is enabled or not.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |kind: &str, f: &str| format!("{prefix}.{kind}.{f}");
        let f = &self.door_frames;
        c.within(&k("door_frames", "width_m"), f.width_m, 0.01, 0.3);
        c.within(&k("door_frames", "albedo"), f.albedo, 0.0, 255.0);
        let p = &self.posters;
        c.within(&k("posters", "spacing_m"), p.spacing_m, 0.5, 50.0);
        c.within(&k("posters", "fill"), p.fill, 0.0, 1.0);
        c.within(&k("posters", "width_m"), p.width_m, 0.05, 3.0);
        c.check(
            p.width_m < p.spacing_m,
            &k("posters", "width_m"),
            p.width_m,
            "must be less than spacing_m",
        );
        c.within(&k("posters", "height_m"), p.height_m, 0.05, 2.0);
        c.within(&k("posters", "bottom_m"), p.bottom_m, 0.0, 2.0);
        c.within(&k("posters", "albedo_min"), p.albedo_min, 0.0, 255.0);
        c.within(
            &k("posters", "albedo_max"),
            p.albedo_max,
            p.albedo_min.clamp(0.0, 255.0),
            255.0,
        );
        let s = &self.skirting;
        c.within(&k("skirting", "height_m"), s.height_m, 0.01, 0.5);
        c.within(&k("skirting", "albedo"), s.albedo, 0.0, 255.0);
        let l = &self.ceiling_lights;
        c.within(&k("ceiling_lights", "length_m"), l.length_m, 0.05, 5.0);
        c.within(&k("ceiling_lights", "width_m"), l.width_m, 0.05, 2.0);
        c.within(&k("ceiling_lights", "albedo"), l.albedo, 0.0, 255.0);
        let t = &self.tiles;
        c.within(&k("tiles", "size_m"), t.size_m, 0.05, 5.0);
        c.within(
            &k("tiles", "grout_width_m"),
            t.grout_width_m,
            0.001,
            (t.size_m / 4.0).max(0.001),
        );
        c.within(&k("tiles", "grout_albedo"), t.grout_albedo, 0.0, 255.0);
        c.within(&k("tiles", "origin_x_m"), t.origin_x_m, -5.0, 5.0);
        c.within(&k("tiles", "origin_y_m"), t.origin_y_m, -5.0, 5.0);
        let r = &self.reflections;
        c.within(&k("reflections", "strength"), r.strength, 0.0, 1.0);
        c.within(&k("reflections", "blur_m"), r.blur_m, 0.001, 2.0);
    }
}

/// The camera's exposure drift (`[world.corridor.exposure]`): a global gain on every pixel of a frame
/// before the sensor noise, like an auto-exposure wandering. Frame k (the renderer's noise key) has
/// gain g(k) = 2^(drift_stops · n(k / period_frames)), where n is smooth seeded value noise in [−1, 1]:
/// uniform values at the integers, blended by smoothstep between them. A pure function of the seed
/// and k ([`crate::sim::render::Renderer::exposure_gain`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Exposure {
    /// Largest excursion of the gain, in stops (factors of 2): the gain stays within
    /// [2^−drift_stops, 2^drift_stops]. 0 turns the drift off. In [0, 2]. Default 0.
    pub drift_stops: f64,
    /// Correlation length of the drift, frames (a new random level every this many frames). In
    /// [1, 100000]. Default 25 (5 s at 5 frames/s).
    pub period_frames: f64,
}

impl Default for Exposure {
    fn default() -> Self {
        Exposure {
            drift_stops: 0.0,
            period_frames: 25.0,
        }
    }
}

impl Exposure {
    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.within(&format!("{prefix}.drift_stops"), self.drift_stops, 0.0, 2.0);
        c.within(
            &format!("{prefix}.period_frames"),
            self.period_frames,
            1.0,
            100_000.0,
        );
    }
}

/// The camera's vibration on the robot (`[world.vibration]`): per-frame pitch and roll jitter (white,
/// Gaussian, from the frame's noise key) plus a low-frequency pitching and rolling as the robot drives
/// over floor bumps (a function of the distance along the corridor: four sinusoids of wavelengths
/// `bump_wavelength_m` × 2^−1, 2^−½, 1 and 2^½ with seeded phases, scaled so that their RMS over a
/// long drive is the configured one). Pitch is positive up (adds to `vision.camera.gamma_deg`); roll is
/// about the optical axis, positive with the camera's right side down (a horizontal world line then
/// rises to the right in the image). All default 0 (off). See
/// [`crate::sim::render::Renderer::camera_jitter`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vibration {
    /// RMS of the per-frame (white) pitch jitter, degrees. In [0, 5]. Default 0.
    pub pitch_rms_deg: f64,
    /// RMS of the per-frame (white) roll jitter, degrees. In [0, 5]. Default 0.
    pub roll_rms_deg: f64,
    /// RMS of the low-frequency pitching on floor bumps, degrees. In [0, 5]. Default 0.
    pub bump_pitch_rms_deg: f64,
    /// RMS of the low-frequency rolling on floor bumps, degrees. In [0, 5]. Default 0.
    pub bump_roll_rms_deg: f64,
    /// Central wavelength of the floor bumps along the corridor, metres. In [0.05, 100]. Default 1.5.
    pub bump_wavelength_m: f64,
}

impl Default for Vibration {
    fn default() -> Self {
        Vibration {
            pitch_rms_deg: 0.0,
            roll_rms_deg: 0.0,
            bump_pitch_rms_deg: 0.0,
            bump_roll_rms_deg: 0.0,
            bump_wavelength_m: 1.5,
        }
    }
}

impl Vibration {
    /// True when any amplitude is nonzero.
    pub fn any(&self) -> bool {
        self.pitch_rms_deg != 0.0
            || self.roll_rms_deg != 0.0
            || self.bump_pitch_rms_deg != 0.0
            || self.bump_roll_rms_deg != 0.0
    }

    /// True when the camera may roll (a roll amplitude is nonzero).
    pub fn rolls(&self) -> bool {
        self.roll_rms_deg != 0.0 || self.bump_roll_rms_deg != 0.0
    }

    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within(&k("pitch_rms_deg"), self.pitch_rms_deg, 0.0, 5.0);
        c.within(&k("roll_rms_deg"), self.roll_rms_deg, 0.0, 5.0);
        c.within(&k("bump_pitch_rms_deg"), self.bump_pitch_rms_deg, 0.0, 5.0);
        c.within(&k("bump_roll_rms_deg"), self.bump_roll_rms_deg, 0.0, 5.0);
        c.within(&k("bump_wavelength_m"), self.bump_wavelength_m, 0.05, 100.0);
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
