//! The clutter real corridors have ([`Clutter`]): door frames, posters, skirting boards, ceiling
//! lights, floor tiles and reflections, each off by default, with their validation.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

use super::Side;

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
/// their layout is [`CorridorScene::posters`](super::CorridorScene::posters).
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

/// One poster of [`CorridorScene::posters`](super::CorridorScene::posters): a rectangle on a wall.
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
/// [`CorridorScene::light_positions`](super::CorridorScene::light_positions)) (`[world.corridor.clutter.ceiling_lights]`).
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
