//! A deterministic ray-cast renderer of a [`CorridorScene`] through the [`CameraModel`] (pinhole, or
//! through the Brown–Conrady lens its distortion coefficients describe), with ground truth (the surface
//! hit, what it shows, and its depth along the optical axis).
//!
//! Everything is a pure function of (scene, camera, vibration, pose, noise key): textures are hash-based
//! value noise precomputed on lattices fixed to the walls and floor (so image motion is real optical
//! flow); sensor noise is drawn from a seeded table; the exposure gain and the camera's jitter are drawn
//! from the key (and, for floor bumps, the pose). Pixels where the material changes (floor–wall
//! boundary, door gaps and frames, posters, skirting, lights, ceiling) are re-rendered with 2×2
//! supersampling, so edges are anti-aliased as in a real camera; grout lines thinner than a pixel are
//! box-filtered over the pixel's footprint instead.
//!
//! Clutter ([`crate::vision::Clutter`]), exposure drift ([`crate::vision::Exposure`]), vibration
//! ([`crate::vision::Vibration`], [`Renderer::with_vibration`]) and lens distortion
//! ([`CameraParams::k1`] …) are all off by default; off, the frames are bit for bit those of the
//! renderer before they existed.
//!
//! Speed: each row's ray geometry (the three candidate hits, the nearest, the hit point, the lighting
//! phase, the floor clutter, the quantisation) is computed in branch-free loops the compiler vectorises,
//! with the very IEEE operations a ray cast alone performs (no libm calls: rounding and truncation by
//! the exact 1.5·2²³ trick), then each pixel is shaded (texture lookups, wall layout through a span
//! table); rows are dealt to threads in blocks, round robin, in two passes (shading, then
//! anti-aliasing). A pixel is computed the same way whatever the number of threads: the frames are
//! byte-identical.
//!
//! Ground truth ([`Renderer::hit_at`], [`Renderer::depth_map`], and their `_frame` forms for a
//! vibrating camera) takes pixel coordinates of the rendered image: with a distorting lens, the
//! distorted image.

use std::f32::consts::TAU;

use nalgebra::Vector3;

use crate::vision::camera::{CameraModel, CameraParams, RobotPose};
use crate::vision::scene::{CorridorScene, Side, Surface};
use crate::vision::{GrayImage, VisionError};

/// SplitMix64: a small, fast, seedable generator (also used as a 64-bit hash through [`mix64`]).
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> SplitMix64 {
        SplitMix64(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.0)
    }

    /// A uniform number in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal number (Box–Muller).
    pub fn next_gaussian(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64();
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// SplitMix64's finaliser: a good 64-bit mixing hash.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A value in [−1, 1] hashed from a seed and two lattice indices.
fn hash2(seed: u64, i: i64, j: i64) -> f32 {
    let h = mix64(
        seed ^ mix64(
            (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
        ),
    );
    (h >> 40) as f32 * (2.0 / (1u64 << 24) as f32) - 1.0
}

/// Multi-octave value noise, precomputed on a lattice over a rectangle of a surface and sampled bilinearly.
#[derive(Debug, Clone)]
struct Lattice {
    nu: usize,
    nv: usize,
    inv_cell: f32,
    /// Node (i, j) and the node above it, (i, j + 1), side by side at `j * nu + i`: a bilinear
    /// sample reads two neighbouring pairs, one cache line, instead of two rows apart (the
    /// renderer's texture lookups were bound by those misses).
    data: Vec<[f32; 2]>,
}

impl Lattice {
    const MAX_NODES: usize = 40_000_000;

    fn new(seed: u64, u_len: f64, v_len: f64, cell: f64) -> Result<Lattice, VisionError> {
        let nu = (u_len / cell).ceil() as usize + 2;
        let nv = (v_len / cell).ceil() as usize + 2;
        if nu.saturating_mul(nv) > Self::MAX_NODES {
            return Err(VisionError::Invalid(format!(
                "texture lattice {nu}×{nv} too large: raise texture_scale_m"
            )));
        }
        // Octaves at 1, 3 and 9 cells; the coarse ones are themselves value noise sampled at the nodes.
        let octave = |k: u64, i: usize, j: usize, period: usize| -> f32 {
            let (fi, fj) = (i as f32 / period as f32, j as f32 / period as f32);
            let (i0, j0) = (fi.floor(), fj.floor());
            let (a, b) = (fi - i0, fj - j0);
            let (i0, j0) = (i0 as i64, j0 as i64);
            let s = seed ^ mix64(k);
            let v00 = hash2(s, i0, j0);
            let v10 = hash2(s, i0 + 1, j0);
            let v01 = hash2(s, i0, j0 + 1);
            let v11 = hash2(s, i0 + 1, j0 + 1);
            let (sa, sb) = (a * a * (3.0 - 2.0 * a), b * b * (3.0 - 2.0 * b));
            (v00 * (1.0 - sa) + v10 * sa) * (1.0 - sb) + (v01 * (1.0 - sa) + v11 * sa) * sb
        };
        let mut flat = Vec::with_capacity(nu * nv);
        for j in 0..nv {
            for i in 0..nu {
                let v = 0.45 * octave(1, i, j, 1)
                    + 0.35 * octave(2, i, j, 3)
                    + 0.30 * octave(3, i, j, 9);
                flat.push(v.clamp(-1.0, 1.0));
            }
        }
        let data = (0..nu * nv)
            .map(|k| [flat[k], flat.get(k + nu).copied().unwrap_or(0.0)])
            .collect();
        Ok(Lattice {
            nu,
            nv,
            inv_cell: (1.0 / cell) as f32,
            data,
        })
    }

    /// The texture at surface coordinates (u, v), metres; clamped to the lattice.
    #[inline]
    fn sample(&self, u: f32, v: f32) -> f32 {
        let fu = (u * self.inv_cell).clamp(0.0, (self.nu - 2) as f32);
        let fv = (v * self.inv_cell).clamp(0.0, (self.nv - 2) as f32);
        let (iu, iv) = (fu as usize, fv as usize);
        let (a, b) = (fu - iu as f32, fv - iv as f32);
        self.sample_cell(iu, iv, a, b)
    }

    /// The texture in lattice cell (iu, iv) at fractions (a, b) across it.
    #[inline(always)]
    fn sample_cell(&self, iu: usize, iv: usize, a: f32, b: f32) -> f32 {
        let k = iv * self.nu + iu;
        // The lattice has a row above the last one sampled (`sample` clamps to nv − 2).
        match (self.data.get(k..k + 2), iv + 1 < self.nv) {
            (Some(&[l, r]), true) => {
                let top = l[0] + a * (r[0] - l[0]);
                let bot = l[1] + a * (r[1] - l[1]);
                top + b * (bot - top)
            }
            _ => 0.0,
        }
    }
}

/// What a viewing ray hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum HitKind {
    /// Nothing (a ray parallel to every surface).
    Nothing = 0,
    /// The floor.
    Floor = 1,
    /// The ceiling.
    Ceiling = 2,
    /// The left wall (x = 0).
    LeftWall = 3,
    /// The right wall (x = width).
    RightWall = 4,
    /// An open door's gap.
    Door = 5,
    /// The end wall (y = length) or the wall behind the start (y = 0).
    EndWall = 6,
}

/// What a pixel shows, finer than [`HitKind`]: the clutter a surface carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Nothing hit.
    Nothing,
    /// The floor (tiles, grout and reflections included).
    Floor,
    /// The ceiling between lights.
    Ceiling,
    /// A ceiling light.
    CeilingLight,
    /// A side wall's own surface (textured or plain).
    Wall,
    /// A skirting board.
    Skirting,
    /// A door frame.
    DoorFrame,
    /// A poster.
    Poster,
    /// An open door's gap.
    DoorGap,
    /// An end wall.
    EndWall,
}

/// Ground truth of one pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The surface hit.
    pub kind: HitKind,
    /// World point hit, metres.
    pub point: Vector3<f64>,
    /// Depth along the optical axis Z, metres.
    pub depth_m: f64,
    /// For a wall, its surface finish.
    pub surface: Option<Surface>,
    /// What the pixel shows there (the clutter included).
    pub material: Material,
}

/// The camera's attitude disturbance in one frame (see [`crate::vision::Vibration`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Jitter {
    /// Pitch added to the camera's tilt γ, radians (positive up).
    pub pitch_rad: f64,
    /// Roll about the optical axis, radians (positive: the camera's right side down).
    pub roll_rad: f64,
}

/// Sine and cosine of the pose's heading and its position, in f32 for the pixel loop.
#[derive(Clone, Copy)]
struct PoseF {
    x: f32,
    y: f32,
    st: f32,
    ct: f32,
}

/// Pixel material codes for the anti-aliasing pass (a pixel whose 4-neighbours differ is re-rendered);
/// 0–6 are [`HitKind`]'s.
const M_SKIRTING: u8 = 7;
const M_FRAME: u8 = 8;
const M_POSTER: u8 = 9;
const M_LIGHT: u8 = 10;

/// A wall's surface at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
enum WallHit {
    Door,
    Frame,
    Skirting,
    Poster(f32),
    Wall(bool),
}

/// Something on a wall over a stretch of y.
#[derive(Debug, Clone, Copy)]
enum Feature {
    /// An open door: |y − c| ≤ half and z ≤ top (the scene's own test, in f64).
    Door { c: f64, half: f64, top: f64 },
    /// A door frame's outer outline (the gap inside it is a [`Feature::Door`], tested first).
    Frame { c: f64, half: f64, top: f64 },
    /// A poster rectangle.
    Poster {
        y0: f64,
        y1: f64,
        z0: f64,
        z1: f64,
        albedo: f32,
    },
    /// A wall section [y0, y1) (the first one containing y wins, as `CorridorScene::surface_at`).
    Section { y0: f64, y1: f64, textured: bool },
}

impl Feature {
    fn bounds(&self) -> (f64, f64) {
        match *self {
            Feature::Door { c, half, .. } | Feature::Frame { c, half, .. } => (c - half, c + half),
            Feature::Poster { y0, y1, .. } | Feature::Section { y0, y1, .. } => (y0, y1),
        }
    }
    fn rank(&self) -> u8 {
        match self {
            Feature::Door { .. } => 0,
            Feature::Frame { .. } => 1,
            Feature::Poster { .. } => 2,
            Feature::Section { .. } => 3,
        }
    }
}

/// A stretch of a wall with the features that may cover it.
#[derive(Debug, Clone)]
struct Span {
    y0: f64,
    y1: f64,
    lo: usize,
    hi: usize,
    /// `Some(textured)` when the only candidate is one wall section that holds the whole stretch:
    /// every point of it is that section's surface (or the skirting).
    uniform: Option<bool>,
}

/// One wall's layout: spans between every feature edge, found through a coarse grid along y.
#[derive(Debug, Clone)]
struct WallMap {
    spans: Vec<Span>,
    feats: Vec<Feature>,
    grid: Vec<usize>,
    grid_y0: f64,
    grid_inv: f64,
    skirting_top: f64,
}

impl WallMap {
    /// Widening of every feature's stretch when listing the candidates of a span, metres: the exact
    /// tests are then made on the candidates, so a span edge's rounding never matters.
    const EPS: f64 = 1e-6;
    const CELL: f64 = 0.25;

    fn new(mut feats: Vec<Feature>, length: f64, skirting_top: f64) -> WallMap {
        // Doors first, then frames, posters, sections (in scene order: the sort is stable).
        feats.sort_by_key(Feature::rank);
        let mut cuts = vec![f64::NEG_INFINITY, f64::INFINITY];
        for f in &feats {
            let (a, b) = f.bounds();
            cuts.push(a - Self::EPS);
            cuts.push(b + Self::EPS);
        }
        cuts.retain(|c| !c.is_nan());
        cuts.sort_by(f64::total_cmp);
        cuts.dedup();
        let mut spans = Vec::new();
        let mut order = Vec::new();
        for w in cuts.windows(2) {
            let (y0, y1) = (w[0], w[1]);
            let lo = order.len();
            for f in &feats {
                let (a, b) = f.bounds();
                if a - Self::EPS < y1 && b + Self::EPS > y0 {
                    order.push(*f);
                }
            }
            let uniform = match order.get(lo..) {
                Some(
                    [
                        Feature::Section {
                            y0: a,
                            y1: b,
                            textured,
                        },
                    ],
                ) if *a <= y0 && y1 <= *b => Some(*textured),
                _ => None,
            };
            spans.push(Span {
                y0,
                y1,
                lo,
                hi: order.len(),
                uniform,
            });
        }
        let grid_y0 = -1.0;
        let cells = ((length + 2.0) / Self::CELL).ceil() as usize + 1;
        let grid = (0..cells)
            .map(|c| {
                let y = grid_y0 + c as f64 * Self::CELL;
                spans.iter().position(|s| s.y1 > y).unwrap_or(0)
            })
            .collect();
        WallMap {
            spans,
            feats: order,
            grid,
            grid_y0,
            grid_inv: 1.0 / Self::CELL,
            skirting_top,
        }
    }

    #[inline]
    fn classify(&self, y: f64, z: f64) -> WallHit {
        let mut hint = usize::MAX;
        self.classify_near(y, z, &mut hint)
    }

    /// [`WallMap::classify`] starting from span `hint` (the previous pixel's), which it updates.
    #[inline(always)]
    fn classify_near(&self, y: f64, z: f64, hint: &mut usize) -> WallHit {
        let mut i = *hint;
        if !self.spans.get(i).is_some_and(|s| y >= s.y0 && y < s.y1) {
            let c = ((y - self.grid_y0) * self.grid_inv).max(0.0) as usize;
            i = self
                .grid
                .get(c)
                .copied()
                .unwrap_or(self.spans.len().saturating_sub(1));
        }
        while i > 0 && self.spans.get(i).is_some_and(|s| y < s.y0) {
            i -= 1;
        }
        while self.spans.get(i).is_some_and(|s| y >= s.y1) {
            i += 1;
        }
        *hint = i;
        let Some(span) = self.spans.get(i) else {
            return WallHit::Wall(false);
        };
        if let Some(textured) = span.uniform {
            return if z < self.skirting_top {
                WallHit::Skirting
            } else {
                WallHit::Wall(textured)
            };
        }
        let feats = self.feats.get(span.lo..span.hi).unwrap_or(&[]);
        let mut rest = feats;
        while let Some((f, tail)) = rest.split_first() {
            match *f {
                Feature::Door { c, half, top } => {
                    if (y - c).abs() <= half && z <= top {
                        return WallHit::Door;
                    }
                }
                Feature::Frame { c, half, top } => {
                    if (y - c).abs() <= half && z <= top {
                        return WallHit::Frame;
                    }
                }
                _ => break,
            }
            rest = tail;
        }
        if z < self.skirting_top {
            return WallHit::Skirting;
        }
        for f in rest {
            match *f {
                Feature::Poster {
                    y0,
                    y1,
                    z0,
                    z1,
                    albedo,
                } if y >= y0 && y <= y1 && z >= z0 && z <= z1 => {
                    return WallHit::Poster(albedo);
                }
                Feature::Section { y0, y1, textured } if y >= y0 && y < y1 => {
                    return WallHit::Wall(textured);
                }
                _ => {}
            }
        }
        WallHit::Wall(false)
    }
}

/// Ceiling lights in f32 for the pixel loop (also the reflections' source).
#[derive(Debug, Clone, Copy)]
struct Lights {
    draw: bool,
    centre_x: f32,
    half_w: f32,
    half_l: f32,
    spacing: f32,
    inv_spacing: f32,
    last: f32,
    albedo: f32,
    /// Reflections: strength × albedo (0 when off) and the blur half-width.
    reflect: f32,
    blur: f32,
    inv_ramp: f32,
}

impl Lights {
    /// Whether ceiling point `hit` is on a light.
    #[inline]
    fn covers(&self, hit: [f32; 3]) -> bool {
        (hit[0] - self.centre_x).abs() <= self.half_w
            && (hit[1] - self.nearest(hit[1])).abs() <= self.half_l
    }

    /// The centre of the light nearest to y along the corridor.
    #[inline]
    fn nearest(&self, y: f32) -> f32 {
        floor_f32(y * self.inv_spacing + 0.5).clamp(0.0, self.last) * self.spacing
    }
}

/// Floor tiles in f32 for the pixel loop.
#[derive(Debug, Clone, Copy)]
struct TilesF {
    period: f32,
    inv_period: f32,
    grout: f32,
    albedo: f32,
    origin_x: f32,
    origin_y: f32,
}

impl TilesF {
    /// The fraction of [x − w/2, x + w/2] covered by the grout lines centred on origin + k·period.
    #[inline]
    fn coverage(&self, x: f32, w: f32, origin: f32) -> f32 {
        let w = w.max(1e-4);
        let s = x - origin + 0.5 * self.grout;
        let integral = |s: f32| {
            let n = floor_f32(s * self.inv_period);
            n * self.grout + (s - n * self.period).clamp(0.0, self.grout)
        };
        ((integral(s + 0.5 * w) - integral(s - 0.5 * w)) / w).clamp(0.0, 1.0)
    }
}

/// 2²³: adding it to a float in [0, 2²³) rounds it to an integer (the spacing of floats there is 1).
const TWO_23: f32 = 8_388_608.0;

/// `x.floor()` for |x| < 2²², branch-free and without integer conversions (so that loops of it
/// vectorise): (x + 1.5·2²³) − 1.5·2²³ rounds x to the nearest integer, exactly.
#[inline(always)]
fn floor_f32(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    let r = (x + MAGIC) - MAGIC;
    if r > x { r - 1.0 } else { r }
}

/// `x.trunc()`, exactly, for every f32 (NaN and infinities pass through), branch-free and without
/// integer conversions: |x| rounded to an integer by adding 2²³, then corrected down.
#[inline(always)]
fn trunc_f32(x: f32) -> f32 {
    let a = x.abs();
    let r = (a + TWO_23) - TWO_23;
    let t = if r > a { r - 1.0 } else { r };
    let t = if a >= TWO_23 { a } else { t };
    t.copysign(x)
}

/// `x.round().clamp(0.0, 255.0) as u8` (round half away from zero) without a libm call: the same value
/// for every input.
#[inline(always)]
fn to_u8(x: f32) -> u8 {
    // NaN and anything not above 0 round to 0; x − trunc(x) is exact.
    if x.is_nan() || x <= 0.0 {
        return 0;
    }
    if x >= 255.0 {
        return 255;
    }
    let t = x as u32;
    let up = u32::from(x - t as f32 >= 0.5);
    (t + up) as u8
}

/// [`to_u8`] without branches or integer conversions, for vectorised loops: the same value for every
/// input.
#[inline(always)]
fn to_u8_vec(x: f32) -> u8 {
    // NaN and x ≤ 0 → 0; above 255 → 255; then round half away from zero (y − floor(y) is exact);
    // an integer v in [0, 255] plus 2²³ has v in its low mantissa bits.
    let y = if x > 0.0 { x } else { 0.0 };
    let y = if y < 255.0 { y } else { 255.0 };
    let r = (y + TWO_23) - TWO_23;
    let fl = if r > y { r - 1.0 } else { r };
    let v = if y - fl >= 0.5 { fl + 1.0 } else { fl };
    (v + TWO_23).to_bits() as u8
}

/// A distorting lens's inverse on a coarse grid: the pinhole image point (a, b) (pixels from the
/// principal point) of the distorted pixels at every [`LensGrid::STEP`]-th column and row, from one
/// step outside the image to one past it, interpolated bilinearly in between. The map is a smooth
/// polynomial's inverse: over an 8-pixel cell the interpolation is off by ⅛·64 px²·|∂²r/∂u²|, under
/// 0.01 px for the lenses the config admits (`tests`: 0.02 px for k₁ = −0.3, k₂ = 0.1), and the grid
/// is 40 KB where a per-pixel table would be 2.5 MB of memory traffic per frame.
#[derive(Debug, Clone)]
struct LensGrid {
    nx: usize,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl LensGrid {
    const STEP: usize = 8;

    fn new(cam: &CameraModel) -> LensGrid {
        let (w, h) = cam.image_size();
        let s = Self::STEP;
        let (nx, ny) = ((w + 2 * s) / s + 2, (h + 2 * s) / s + 2);
        let (mut a, mut b) = (Vec::with_capacity(nx * ny), Vec::with_capacity(nx * ny));
        for j in 0..ny {
            for i in 0..nx {
                let (u, v) = ((i * s) as f64 - s as f64, (j * s) as f64 - s as f64);
                let rd = cam.r_from_pixel(u, v);
                let r = cam.undistort_r(rd).unwrap_or(rd);
                a.push(r.x as f32);
                b.push(r.y as f32);
            }
        }
        LensGrid { nx, a, b }
    }

    /// (a, b) at fractional pixel (u, v), u and v in [−STEP, size + STEP].
    fn at(&self, u: f64, v: f64) -> (f64, f64) {
        let s = Self::STEP as f64;
        let ny = self.a.len() / self.nx;
        let (gx, gy) = (
            ((u + s) / s).clamp(0.0, (self.nx - 1) as f64),
            ((v + s) / s).clamp(0.0, (ny - 1) as f64),
        );
        let (i, j) = ((gx as usize).min(self.nx - 2), (gy as usize).min(ny - 2));
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let lerp = |t: &[f32]| {
            let at = |i: usize, j: usize| t.get(j * self.nx + i).map_or(0.0, |&x| f64::from(x));
            let top = at(i, j) * (1.0 - fx) + at(i + 1, j) * fx;
            let bot = at(i, j + 1) * (1.0 - fx) + at(i + 1, j + 1) * fx;
            top * (1.0 - fy) + bot * fy
        };
        (lerp(&self.a), lerp(&self.b))
    }

    /// (a, b) of every pixel of row `v` into `a`, `b` (the row's width).
    fn row(&self, v: usize, a: &mut [f32], b: &mut [f32]) {
        let s = Self::STEP;
        let ny = self.a.len() / self.nx;
        let j = ((v + s) / s).min(ny - 2);
        let fy = ((v + s) - j * s) as f32 / s as f32;
        let node = |t: &[f32], i: usize| {
            let at = |j: usize| t.get(j * self.nx + i).copied().unwrap_or(0.0);
            at(j) + fy * (at(j + 1) - at(j))
        };
        for (u, (pa, pb)) in a.iter_mut().zip(b.iter_mut()).enumerate() {
            let i = ((u + s) / s).min(self.nx - 2);
            let fx = ((u + s) - i * s) as f32 / s as f32;
            let (a0, a1) = (node(&self.a, i), node(&self.a, i + 1));
            let (b0, b1) = (node(&self.b, i), node(&self.b, i + 1));
            *pa = a0 + fx * (a1 - a0);
            *pb = b0 + fx * (b1 - b0);
        }
    }
}

/// How one frame's rays are made.
#[derive(Clone)]
enum Rays {
    /// Pinhole, no roll: per-row forward/up components (the renderer's own tables when `None`: the
    /// nominal pitch) and per-column right components.
    Rows(Option<(Vec<f32>, Vec<f32>)>),
    /// Per pixel: undistorted image point (a, b) in pixels from the principal point (from the lens
    /// table, or the pixel itself for a pinhole), mapped linearly to (right, forward, up).
    General,
}

/// Everything about one frame that is the same for all its pixels.
#[derive(Clone)]
struct View {
    p: PoseF,
    gain: f32,
    noise_offset: usize,
    noise_stride: usize,
    /// The noise of pixel i is `noise_perm[i mod 2¹⁶]` (the table read with the frame's offset and
    /// stride, once; empty for a view that draws nothing).
    noise_perm: Vec<f32>,
    sin_g: f64,
    cos_g: f64,
    rays: Rays,
    /// (right, forward, up) = lin·(a, b, 1), rows of 3 (general rays; f64 for subsamples and truth).
    lin: [f64; 9],
    lin32: [f32; 9],
    /// World ray change per pixel step right and down: for the tiles' footprint on the floor.
    du: [f32; 3],
    dv: [f32; 3],
}

/// A block of rows for a thread: its first row, its pixels and, for the shading pass, its material
/// codes.
type RowJob<'a> = (usize, &'a mut [u8], Option<&'a mut [u8]>);

/// One row's rays and their hits, for the vectorised geometry pass.
#[derive(Default)]
struct RowScratch {
    rx: Vec<f32>,
    fwd: Vec<f32>,
    up: Vec<f32>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    t: Vec<f32>,
    kind: Vec<u32>,
    hx: Vec<f32>,
    hy: Vec<f32>,
    hz: Vec<f32>,
    light: Vec<u32>,
    val: Vec<f32>,
    noise: Vec<f32>,
    cover: Vec<f32>,
    refl: Vec<f32>,
    wx: Vec<f32>,
    wy: Vec<f32>,
    cx: Vec<f32>,
    /// The anti-aliasing pass's marked columns.
    marked: Vec<usize>,
}

impl RowScratch {
    fn resize(&mut self, n: usize) {
        for b in [
            &mut self.rx,
            &mut self.fwd,
            &mut self.up,
            &mut self.dx,
            &mut self.dy,
            &mut self.t,
            &mut self.hx,
            &mut self.hy,
            &mut self.hz,
            &mut self.val,
            &mut self.noise,
            &mut self.cover,
            &mut self.refl,
            &mut self.wx,
            &mut self.wy,
            &mut self.cx,
        ] {
            b.resize(n, 0.0);
        }
        self.kind.resize(n, 0);
        self.light.resize(n, 0);
    }
}

/// The renderer: a scene and a camera with precomputed ray geometry and textures.
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: CorridorScene,
    camera: CameraModel,
    vibration: crate::vision::scene::Vibration,
    threads: usize,
    col_rx: Vec<f32>,
    row_ry: Vec<f32>,
    row_fwd: Vec<f32>,
    row_up: Vec<f32>,
    /// For a distorting lens: the undistorted image point (a, b) of every pixel, on a coarse grid.
    lens: Option<LensGrid>,
    walls: [Lattice; 2],
    wall_maps: [WallMap; 2],
    floor: Lattice,
    light: Vec<f32>,
    noise: Vec<f32>,
    lights: Option<Lights>,
    tiles: Option<TilesF>,
    // The scene's constants as the pixel loop uses them.
    h: f32,
    ceil_h: f32,
    width: f32,
    length: f32,
    spacing: f32,
    wall_albedo: f32,
    texture_contrast: f32,
    floor_albedo: f32,
    floor_contrast: f32,
    ceiling_albedo: f32,
    door_albedo: f32,
    end_albedo: f32,
    frame_albedo: f32,
    skirting_albedo: f32,
}

const LIGHT_TABLE: usize = 1024;
/// The anti-aliasing's 2×2 supersampling offsets, pixels, in the order their shades are summed.
const SUBSAMPLES: [(f64, f64); 4] = [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)];
const NOISE_TABLE: usize = 1 << 16;

impl Renderer {
    /// Validates the scene and camera and precomputes rays, textures, lighting, clutter and the noise
    /// table. The camera's distortion coefficients (`k1`, `k2`, `p1`, `p2`) are the lens the frames are
    /// rendered through: pixel (u, v) of a frame shows the ray of the pinhole point
    /// [`CameraModel::undistort_r`] of (u, v). No vibration (see [`Renderer::with_vibration`]); the rows
    /// are split over one thread per core, at most 4 (see [`Renderer::with_threads`]).
    pub fn new(scene: &CorridorScene, camera: &CameraParams) -> Result<Renderer, VisionError> {
        scene.validated()?;
        let cam = CameraModel::new(camera)?;
        if scene.ceiling_height_m <= camera.mount_height_m {
            return Err(VisionError::Invalid(
                "corridor scene: ceiling below the camera".into(),
            ));
        }
        let (w, h) = cam.image_size();
        let pp = cam.principal_point();
        let col_rx = (0..w).map(|u| (u as f64 - pp.x) as f32).collect();
        let row_ry = (0..h).map(|v| (v as f64 - pp.y) as f32).collect();
        let (mut row_fwd, mut row_up) = (Vec::with_capacity(h), Vec::with_capacity(h));
        for v in 0..h {
            let d = cam.ray_robot(0.0, v as f64 - pp.y);
            row_fwd.push(d.y as f32);
            row_up.push(d.z as f32);
        }
        let lens = (!cam.is_pinhole()).then(|| LensGrid::new(&cam));
        let cell = scene.texture_scale_m;
        let seed = mix64(scene.seed);
        let walls = [
            Lattice::new(seed ^ 1, scene.length_m, scene.ceiling_height_m, cell)?,
            Lattice::new(seed ^ 2, scene.length_m, scene.ceiling_height_m, cell)?,
        ];
        let floor = Lattice::new(seed ^ 3, scene.width_m, scene.length_m, cell * 2.0)?;
        let light = (0..LIGHT_TABLE)
            .map(|i| {
                1.0 + scene.light_variation as f32 * (TAU * i as f32 / LIGHT_TABLE as f32).cos()
            })
            .collect();
        let mut rng = SplitMix64::new(seed ^ 0x006E_6F69_7365);
        let noise = (0..NOISE_TABLE)
            .map(|_| (rng.next_gaussian() * scene.noise_sigma) as f32)
            .collect();
        let cl = &scene.clutter;
        let wall_maps = [Side::Left, Side::Right].map(|side| {
            let sections = match side {
                Side::Left => &scene.left_wall,
                Side::Right => &scene.right_wall,
            };
            let mut feats: Vec<Feature> = sections
                .iter()
                .map(|s| Feature::Section {
                    y0: s.y_start_m,
                    y1: s.y_end_m,
                    textured: s.surface == Surface::Textured,
                })
                .collect();
            for d in scene.doors.iter().filter(|d| d.side == side) {
                feats.push(Feature::Door {
                    c: d.y_m,
                    half: d.width_m / 2.0,
                    top: d.height_m,
                });
                if cl.door_frames.enabled {
                    let fw = cl.door_frames.width_m;
                    feats.push(Feature::Frame {
                        c: d.y_m,
                        half: d.width_m / 2.0 + fw,
                        top: d.height_m + fw,
                    });
                }
            }
            for p in scene.posters().iter().filter(|p| p.side == side) {
                feats.push(Feature::Poster {
                    y0: p.y0_m,
                    y1: p.y1_m,
                    z0: p.z0_m,
                    z1: p.z1_m,
                    albedo: p.albedo as f32,
                });
            }
            let skirting_top = if cl.skirting.enabled {
                cl.skirting.height_m
            } else {
                f64::NEG_INFINITY
            };
            WallMap::new(feats, scene.length_m, skirting_top)
        });
        let lights = (cl.ceiling_lights.enabled || cl.reflections.enabled).then(|| {
            let l = &cl.ceiling_lights;
            let spacing = scene.light_spacing_m as f32;
            Lights {
                draw: l.enabled,
                centre_x: (scene.width_m / 2.0) as f32,
                half_w: (l.width_m / 2.0) as f32,
                half_l: (l.length_m / 2.0) as f32,
                spacing,
                inv_spacing: 1.0 / spacing,
                last: (scene.length_m / scene.light_spacing_m).floor() as f32,
                albedo: l.albedo as f32,
                reflect: if cl.reflections.enabled {
                    (cl.reflections.strength * l.albedo) as f32
                } else {
                    0.0
                },
                blur: cl.reflections.blur_m as f32,
                inv_ramp: (0.5 / cl.reflections.blur_m) as f32,
            }
        });
        let tiles = cl.tiles.enabled.then(|| {
            let t = &cl.tiles;
            TilesF {
                period: t.size_m as f32,
                inv_period: (1.0 / t.size_m) as f32,
                grout: t.grout_width_m as f32,
                albedo: t.grout_albedo as f32,
                origin_x: (t.origin_x_m + scene.width_m / 2.0) as f32,
                origin_y: t.origin_y_m as f32,
            }
        });
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 4);
        Ok(Renderer {
            scene: scene.clone(),
            vibration: crate::vision::scene::Vibration::default(),
            threads,
            col_rx,
            row_ry,
            row_fwd,
            row_up,
            lens,
            walls,
            wall_maps,
            floor,
            light,
            noise,
            lights,
            tiles,
            h: camera.mount_height_m as f32,
            ceil_h: scene.ceiling_height_m as f32,
            width: scene.width_m as f32,
            length: scene.length_m as f32,
            spacing: scene.light_spacing_m as f32,
            wall_albedo: scene.wall_albedo as f32,
            texture_contrast: scene.texture_contrast as f32,
            floor_albedo: scene.floor_albedo as f32,
            floor_contrast: scene.floor_texture_contrast as f32,
            ceiling_albedo: scene.ceiling_albedo as f32,
            door_albedo: scene.door_albedo as f32,
            end_albedo: scene.end_albedo as f32,
            frame_albedo: cl.door_frames.albedo as f32,
            skirting_albedo: cl.skirting.albedo as f32,
            camera: cam,
        })
    }

    /// The same renderer with the camera vibrating as `vibration` says (validated).
    pub fn with_vibration(
        mut self,
        vibration: &crate::vision::scene::Vibration,
    ) -> Result<Renderer, VisionError> {
        let mut c = crate::check::Checker::default();
        vibration.check("vibration", &mut c);
        if let Some(v) = c.violations.first() {
            return Err(VisionError::Invalid(format!(
                "{} = {}: {}",
                v.key, v.value, v.rule
            )));
        }
        self.vibration = vibration.clone();
        Ok(self)
    }

    /// The same renderer splitting each frame's rows over `threads` threads (0: one per core, at most
    /// 4). Every pixel is computed the same way whatever the split: the frames are byte-identical.
    pub fn with_threads(mut self, threads: usize) -> Renderer {
        self.threads = if threads == 0 {
            std::thread::available_parallelism()
                .map_or(1, |n| n.get())
                .clamp(1, 4)
        } else {
            threads.min(64)
        };
        self
    }

    /// The scene drawn.
    pub fn scene(&self) -> &CorridorScene {
        &self.scene
    }

    /// The camera model used (its distortion coefficients are the lens rendered through).
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The exposure gain of frame `noise_key` (see [`crate::vision::Exposure`]): 1 without drift.
    pub fn exposure_gain(&self, noise_key: u64) -> f64 {
        let e = &self.scene.exposure;
        if e.drift_stops == 0.0 {
            return 1.0;
        }
        let s = mix64(self.scene.seed ^ 0x6578_706F_7375_7265);
        let level =
            |i: i64| (mix64(s ^ mix64(i as u64)) >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0;
        let x = noise_key as f64 / e.period_frames;
        let i = x.floor();
        let f = x - i;
        let sm = f * f * (3.0 - 2.0 * f);
        let n = level(i as i64) * (1.0 - sm) + level(i as i64 + 1) * sm;
        (e.drift_stops * n).exp2()
    }

    /// The camera's pitch and roll disturbance in frame `noise_key` at `pose` (see
    /// [`crate::vision::Vibration`]): white jitter drawn from the key, plus the pitching and rolling
    /// on floor bumps at `pose.y`. Zero without vibration.
    pub fn camera_jitter(&self, pose: &RobotPose, noise_key: u64) -> Jitter {
        let vib = &self.vibration;
        if !vib.any() {
            return Jitter::default();
        }
        let seed = mix64(self.scene.seed ^ 0x7669_6272_6174_696F);
        let mut rng = SplitMix64::new(mix64(seed ^ mix64(noise_key.wrapping_add(7))));
        let white_pitch = rng.next_gaussian() * vib.pitch_rms_deg;
        let white_roll = rng.next_gaussian() * vib.roll_rms_deg;
        // Four sinusoids of wavelengths λ·2^(k/2 − 1), k = 0..4, seeded phases; each has RMS
        // 1/√2, so the sum scaled by √(2/4) has RMS 1 over a long drive.
        let bumps = |which: u64, rms: f64| {
            if rms == 0.0 {
                return 0.0;
            }
            let mut ph = SplitMix64::new(mix64(seed ^ which));
            let sum: f64 = (0..4)
                .map(|k| {
                    let lambda = vib.bump_wavelength_m * 2f64.powf(f64::from(k) / 2.0 - 1.0);
                    (std::f64::consts::TAU * (pose.y / lambda + ph.next_f64())).sin()
                })
                .sum();
            rms * (0.5f64).sqrt() * sum
        };
        Jitter {
            pitch_rad: (white_pitch + bumps(1, vib.bump_pitch_rms_deg)).to_radians(),
            roll_rad: (white_roll + bumps(2, vib.bump_roll_rms_deg)).to_radians(),
        }
    }

    fn check_pose(&self, pose: &RobotPose) -> Result<PoseF, VisionError> {
        let s = &self.scene;
        let ok = pose.theta.is_finite()
            && pose.x.is_finite()
            && pose.y.is_finite()
            && pose.x > 0.0
            && pose.x < s.width_m
            && pose.y >= 0.0
            && pose.y < s.length_m;
        if !ok {
            return Err(VisionError::Invalid(format!(
                "render: pose {pose:?} is outside the corridor"
            )));
        }
        let (st, ct) = pose.theta.sin_cos();
        Ok(PoseF {
            x: pose.x as f32,
            y: pose.y as f32,
            st: st as f32,
            ct: ct as f32,
        })
    }

    /// The per-frame constants: pose, exposure, noise selection and the rays of the camera disturbed
    /// by `jitter`.
    fn view(&self, pose: &RobotPose, noise_key: u64, jitter: Jitter) -> Result<View, VisionError> {
        let p = self.check_pose(pose)?;
        let key = mix64(self.scene.seed ^ mix64(noise_key.wrapping_add(1)));
        let (mut sin_g, mut cos_g) = self.camera.tilt_sin_cos();
        if jitter.pitch_rad != 0.0 {
            let g = self.camera.params().gamma_deg.to_radians() + jitter.pitch_rad;
            (sin_g, cos_g) = g.sin_cos();
        }
        let (sr, cr) = jitter.roll_rad.sin_cos();
        let f = self.camera.focal_px();
        let s = f / self.camera.focal_y_px();
        // (a, b·s) rolled by the roll, then pitched as `CameraModel::ray_robot` does.
        let lin = [
            cr,
            -sr * s,
            0.0,
            sr * sin_g,
            cr * s * sin_g,
            f * cos_g,
            -sr * cos_g,
            -cr * s * cos_g,
            f * sin_g,
        ];
        let general = self.lens.is_some() || jitter.roll_rad != 0.0;
        let rays = if general {
            Rays::General
        } else if jitter.pitch_rad != 0.0 {
            let (fwd, up) = self
                .row_ry
                .iter()
                .enumerate()
                .map(|(v, _)| {
                    let ry = v as f64 - self.camera.principal_point().y;
                    let d = ray_pitched(f, self.camera.focal_y_px(), 0.0, ry, sin_g, cos_g);
                    (d[1] as f32, d[2] as f32)
                })
                .unzip();
            Rays::Rows(Some((fwd, up)))
        } else {
            Rays::Rows(None)
        };
        let world = |r: f64, fw: f64, u: f64| {
            let (st, ct) = (f64::from(p.st), f64::from(p.ct));
            [
                (r * ct + fw * st) as f32,
                (-r * st + fw * ct) as f32,
                u as f32,
            ]
        };
        Ok(View {
            p,
            gain: self.exposure_gain(noise_key) as f32,
            noise_offset: (key as usize) & (NOISE_TABLE - 1),
            noise_stride: ((key >> 32) as usize | 1) & (NOISE_TABLE - 1),
            noise_perm: Vec::new(),
            sin_g,
            cos_g,
            rays,
            lin32: lin.map(|c| c as f32),
            du: world(lin[0], lin[3], lin[6]),
            dv: world(lin[1], lin[4], lin[7]),
            lin,
        })
    }

    /// Casts a ray (robot-frame forward and up components `fwd`, `up`, lateral `rx`; camera-z component f)
    /// and returns (kind, t, hit point, world direction across and along); the depth is t·f. Never
    /// [`HitKind::Door`]: the wall's layout says that.
    #[inline(always)]
    fn cast(&self, p: &PoseF, rx: f32, fwd: f32, up: f32) -> (HitKind, f32, [f32; 3], [f32; 2]) {
        let h = self.h;
        let dx = rx * p.ct + fwd * p.st;
        let dy = -rx * p.st + fwd * p.ct;
        let (mut kind, mut t) = if up < 0.0 {
            (HitKind::Floor, h / -up)
        } else if up > 0.0 {
            (HitKind::Ceiling, (self.ceil_h - h) / up)
        } else {
            (HitKind::Nothing, f32::INFINITY)
        };
        if dx < 0.0 {
            let tw = p.x / -dx;
            if tw < t {
                (kind, t) = (HitKind::LeftWall, tw);
            }
        } else if dx > 0.0 {
            let tw = (self.width - p.x) / dx;
            if tw < t {
                (kind, t) = (HitKind::RightWall, tw);
            }
        }
        let te = if dy > 0.0 {
            (self.length - p.y) / dy
        } else if dy < 0.0 {
            p.y / -dy
        } else {
            f32::INFINITY
        };
        if te < t {
            (kind, t) = (HitKind::EndWall, te);
        }
        let hit = [p.x + t * dx, p.y + t * dy, h + t * up];
        (kind, t, hit, [dx, dy])
    }

    /// The grey level and material code of a cast ray: its kind, hit point, the lighting at the hit
    /// (the lighting table at `hit[1] / light_spacing_m`) and, on the floor, its clutter (grout
    /// coverage, reflection: see [`Renderer::floor_clutter_row`]); `hint` is the wall
    /// span of the previous pixel.
    #[inline(always)]
    fn shade_hit(
        &self,
        kind: HitKind,
        hit: [f32; 3],
        light: f32,
        [cover, refl]: [f32; 2],
        hint: &mut usize,
    ) -> (f32, u8) {
        match kind {
            HitKind::Nothing | HitKind::Door => (0.0, 0),
            HitKind::Floor => {
                let tex = self.floor.sample(hit[0], hit[1]);
                let mut v = self.floor_albedo * (1.0 + self.floor_contrast * tex) * light;
                if let Some(tl) = &self.tiles {
                    v = v * (1.0 - cover) + tl.albedo * light * cover;
                }
                if self.lights.is_some_and(|l| l.reflect > 0.0) {
                    v += refl;
                }
                (v, HitKind::Floor as u8)
            }
            HitKind::Ceiling => {
                if let Some(l) = self.lights.as_ref().filter(|l| l.draw && l.covers(hit)) {
                    return (l.albedo, M_LIGHT);
                }
                (self.ceiling_albedo * light, HitKind::Ceiling as u8)
            }
            HitKind::LeftWall | HitKind::RightWall => {
                let (map, lat) = if kind == HitKind::LeftWall {
                    (&self.wall_maps[0], &self.walls[0])
                } else {
                    (&self.wall_maps[1], &self.walls[1])
                };
                match map.classify_near(f64::from(hit[1]), f64::from(hit[2]), hint) {
                    WallHit::Door => (self.door_albedo, HitKind::Door as u8),
                    WallHit::Frame => (self.frame_albedo * light, M_FRAME),
                    WallHit::Skirting => (self.skirting_albedo * light, M_SKIRTING),
                    WallHit::Poster(a) => (a * light, M_POSTER),
                    WallHit::Wall(textured) => {
                        let tex = if textured {
                            self.texture_contrast * lat.sample(hit[1], hit[2])
                        } else {
                            0.0
                        };
                        (self.wall_albedo * (1.0 + tex) * light, kind as u8)
                    }
                }
            }
            HitKind::EndWall => (self.end_albedo * light, HitKind::EndWall as u8),
        }
    }

    /// The sensor noise of pixel `i` in `view`'s frame: the table entry (offset + i·stride) mod 2¹⁶.
    /// Since 2¹⁶·stride ≡ 0, it depends on i mod 2¹⁶ only.
    #[inline(always)]
    fn noise(&self, view: &View, i: usize) -> f32 {
        match view.noise_perm.get(i & (NOISE_TABLE - 1)) {
            Some(&n) => n,
            None => self
                .noise
                .get((view.noise_offset + i.wrapping_mul(view.noise_stride)) & (NOISE_TABLE - 1))
                .copied()
                .unwrap_or(0.0),
        }
    }

    /// The frame's noise table in pixel order, [`Renderer::noise`] for i = 0..2¹⁶.
    fn noise_perm(&self, view: &View) -> Vec<f32> {
        (0..NOISE_TABLE)
            .map(|j| {
                self.noise
                    .get(
                        (view.noise_offset + j.wrapping_mul(view.noise_stride)) & (NOISE_TABLE - 1),
                    )
                    .copied()
                    .unwrap_or(0.0)
            })
            .collect()
    }

    /// The ray (right, forward, up) of image point (a, b) (pixels from the principal point, pinhole)
    /// under a general view.
    #[inline(always)]
    fn general_ray(l: &[f32; 9], a: f32, b: f32) -> (f32, f32, f32) {
        (
            l[0] * a + l[1] * b + l[2],
            l[3] * a + l[4] * b + l[5],
            l[6] * a + l[7] * b + l[8],
        )
    }

    /// Shades row `v`: grey levels into `px`, material codes into `kinds`. The rays' geometry and
    /// lighting are computed for the whole row first, in loops the compiler vectorises (the same
    /// IEEE operations as [`Renderer::cast`] and the lighting phase `(y / spacing).rem_euclid(1)`, so
    /// the same bits as a ray cast alone), then each
    /// pixel is shaded.
    fn shade_row(
        &self,
        view: &View,
        v: usize,
        px: &mut [u8],
        kinds: &mut [u8],
        sc: &mut RowScratch,
    ) {
        let w = self.col_rx.len();
        let base = v * w;
        let gain = view.gain;
        sc.resize(w);
        // 1. The rays.
        match &view.rays {
            Rays::Rows(rows) => {
                let (fwd, up) = match rows {
                    Some((f, u)) => (f.get(v).copied(), u.get(v).copied()),
                    None => (self.row_fwd.get(v).copied(), self.row_up.get(v).copied()),
                };
                let (Some(fwd), Some(up)) = (fwd, up) else {
                    return;
                };
                sc.rx.copy_from_slice(&self.col_rx);
                sc.fwd.fill(fwd);
                sc.up.fill(up);
            }
            Rays::General => {
                let l = view.lin32;
                let n = w;
                let (rx, fw, up) = (&mut sc.rx[..n], &mut sc.fwd[..n], &mut sc.up[..n]);
                match &self.lens {
                    Some(lens) => {
                        let (la, lb) = (&mut sc.wx[..n], &mut sc.wy[..n]);
                        lens.row(v, la, lb);
                        for i in 0..n {
                            (rx[i], fw[i], up[i]) = Self::general_ray(&l, la[i], lb[i]);
                        }
                    }
                    None => {
                        let b = self.row_ry.get(v).copied().unwrap_or(0.0);
                        let cols = &self.col_rx[..n];
                        for i in 0..n {
                            (rx[i], fw[i], up[i]) = Self::general_ray(&l, cols[i], b);
                        }
                    }
                }
            }
        }
        // 2. Geometry and lighting of the row, and the floor clutter if any.
        self.cast_row(&view.p, sc);
        if self.tiles.is_some() || self.lights.is_some_and(|l| l.reflect > 0.0) {
            self.floor_clutter_row(view, sc);
        }
        // 3. Shading.
        let mut hint = [usize::MAX; 2];
        let floor = sc.cover.iter().zip(&sc.refl);
        let hits = sc
            .kind
            .iter()
            .zip(&sc.hx)
            .zip(&sc.hy)
            .zip(&sc.hz)
            .zip(&sc.light);
        for (((((((&kind, &x), &y), &z), &li), (&cover, &refl)), val), k) in
            hits.zip(floor).zip(sc.val.iter_mut()).zip(kinds.iter_mut())
        {
            (*val, *k) = self.shade_one(kind, [x, y, z], li, [cover, refl], &mut hint);
        }
        // 4. Exposure, noise and quantisation, vectorised: the row's noise is one or two contiguous
        // stretches of the frame's noise in pixel order.
        let start = base & (NOISE_TABLE - 1);
        let first = w.min(NOISE_TABLE - start);
        match (
            view.noise_perm.get(start..start + first),
            view.noise_perm.get(..w - first),
        ) {
            (Some(a), Some(b)) => {
                for (n, &x) in sc.noise.iter_mut().zip(a.iter().chain(b)) {
                    *n = x;
                }
            }
            _ => {
                for (u, n) in sc.noise.iter_mut().enumerate() {
                    *n = self.noise(view, base + u);
                }
            }
        }
        for ((p, &val), &n) in px.iter_mut().zip(&sc.val).zip(&sc.noise) {
            *p = to_u8_vec(val * gain + n);
        }
    }

    /// The grey level and material code of a ray of [`Renderer::cast_row`]: its kind code, hit point,
    /// lighting index and floor clutter; `hint` holds each wall's span.
    #[inline(always)]
    fn shade_one(
        &self,
        kind: u32,
        hit: [f32; 3],
        li: u32,
        floor: [f32; 2],
        hint: &mut [usize; 2],
    ) -> (f32, u8) {
        let kind = match kind {
            1 => HitKind::Floor,
            2 => HitKind::Ceiling,
            3 => HitKind::LeftWall,
            4 => HitKind::RightWall,
            6 => HitKind::EndWall,
            _ => HitKind::Nothing,
        };
        let light = self.light.get(li as usize).copied().unwrap_or(1.0);
        let h = &mut hint[usize::from(kind == HitKind::RightWall)];
        self.shade_hit(kind, hit, light, floor, h)
    }

    /// The grey level and material code of ray `i` of the scratch after [`Renderer::cast_row`] (and
    /// [`Renderer::floor_clutter_row`] when there is floor clutter); `hint` holds each wall's span.
    #[inline(always)]
    fn shade_scratch(&self, sc: &RowScratch, i: usize, hint: &mut [usize; 2]) -> (f32, u8) {
        let at = |b: &[f32]| b.get(i).copied().unwrap_or(0.0);
        let (Some(&kind), Some(&li)) = (sc.kind.get(i), sc.light.get(i)) else {
            return (0.0, 0);
        };
        let hit = [at(&sc.hx), at(&sc.hy), at(&sc.hz)];
        self.shade_one(kind, hit, li, [at(&sc.cover), at(&sc.refl)], hint)
    }

    /// The floor clutter of every ray of a row (as if each hit the floor), in loops that vectorise:
    /// the grout's coverage of the pixel's footprint (the floor point P = C + t·d, t = h / −d_z, moves
    /// by ∂P/∂s = t (∂d/∂s − d ∂d_z/∂s / d_z) per pixel step s; the footprint's extent along x and y
    /// is the sum of the two steps'; the two families of lines cover c_x + c_y − c_x c_y) and the
    /// reflections' grey level ([`reflection`]).
    #[inline(never)]
    fn floor_clutter_row(&self, view: &View, sc: &mut RowScratch) {
        // Only over the pixels from the first floor hit to the last.
        let Some(lo) = sc.kind.iter().position(|&k| k == 1) else {
            return;
        };
        let hi = sc.kind.iter().rposition(|&k| k == 1).map_or(lo, |i| i + 1);
        let r = lo..hi;
        let n = hi - lo;
        let (t, x, y, dx, dy, up) = (
            &sc.t[r.clone()],
            &sc.hx[r.clone()],
            &sc.hy[r.clone()],
            &sc.dx[r.clone()],
            &sc.dy[r.clone()],
            &sc.up[r.clone()],
        );
        if let Some(tl) = &self.tiles {
            // In simple loops, one quantity each, so that the compiler vectorises them across
            // pixels.
            let (wx, wy, cx) = (&mut sc.wx[..n], &mut sc.wy[..n], &mut sc.cx[..n]);
            let cover = &mut sc.cover[r.clone()];
            let (du, dv) = (view.du, view.dv);
            for i in 0..n {
                let inv = 1.0 / up[i];
                let (ru, rv) = (du[2] * inv, dv[2] * inv);
                wx[i] = (t[i] * (du[0] - dx[i] * ru)).abs() + (t[i] * (dv[0] - dx[i] * rv)).abs();
                wy[i] = (t[i] * (du[1] - dy[i] * ru)).abs() + (t[i] * (dv[1] - dy[i] * rv)).abs();
            }
            for i in 0..n {
                cx[i] = tl.coverage(x[i], wx[i], tl.origin_x);
            }
            for i in 0..n {
                let cy = tl.coverage(y[i], wy[i], tl.origin_y);
                cover[i] = cx[i] + cy - cx[i] * cy;
            }
        }
        if let Some(l) = self.lights.as_ref().filter(|l| l.reflect > 0.0) {
            let refl = &mut sc.refl[r];
            let hh = self.h + self.ceil_h;
            for i in 0..n {
                refl[i] = reflection(l, hh, &view.p, dx[i], dy[i], up[i]);
            }
        }
    }

    /// [`Renderer::cast`] and the index of the lighting table for every ray of a row,
    /// branch-free so that it vectorises: every candidate t is computed and the nearest selected.
    #[inline(never)]
    fn cast_row(&self, p: &PoseF, sc: &mut RowScratch) {
        let n = sc.rx.len();
        let (h, ceil_h, width, length, spacing) =
            (self.h, self.ceil_h, self.width, self.length, self.spacing);
        let (zf, zc, wl, wr, ef, eb) = (h, ceil_h - h, p.x, width - p.x, length - p.y, p.y);
        let rx = &sc.rx[..n];
        let fwd = &sc.fwd[..n];
        let up = &sc.up[..n];
        let dxs = &mut sc.dx[..n];
        let dys = &mut sc.dy[..n];
        let ts = &mut sc.t[..n];
        let kinds = &mut sc.kind[..n];
        let hx = &mut sc.hx[..n];
        let hy = &mut sc.hy[..n];
        let hz = &mut sc.hz[..n];
        let light = &mut sc.light[..n];
        for i in 0..n {
            let (r, f, z) = (rx[i], fwd[i], up[i]);
            let dx = r * p.ct + f * p.st;
            let dy = -r * p.st + f * p.ct;
            // Floor or ceiling: h / −up = h / |up| and (H − h) / up, exactly.
            let tz = (if z < 0.0 { zf } else { zc }) / z.abs();
            let kz: u32 = if z < 0.0 {
                1
            } else if z > 0.0 {
                2
            } else {
                0
            };
            let tz = if kz == 0 { f32::INFINITY } else { tz };
            let tw = (if dx < 0.0 { wl } else { wr }) / dx.abs();
            let kw: u32 = if dx < 0.0 { 3 } else { 4 };
            let tw = if dx == 0.0 { f32::INFINITY } else { tw };
            let (k, t) = if tw < tz { (kw, tw) } else { (kz, tz) };
            let te = (if dy > 0.0 { ef } else { eb }) / dy.abs();
            let te = if dy == 0.0 { f32::INFINITY } else { te };
            let (k, t) = if te < t { (6, te) } else { (k, t) };
            let y = p.y + t * dy;
            dxs[i] = dx;
            dys[i] = dy;
            ts[i] = t;
            kinds[i] = k;
            hx[i] = p.x + t * dx;
            hy[i] = y;
            hz[i] = h + t * z;
            // The lighting: (y / spacing).rem_euclid(1) × table size (x % 1 is x − trunc(x), exactly).
            let q = y / spacing;
            let r = q - trunc_f32(q);
            let phase = if r < 0.0 { r + 1.0 } else { r };
            // `(phase * 1024) as usize` (NaN → 0), without a float-to-int conversion: an integer-valued
            // float in [0, 2²³) plus 2²³ holds it in its mantissa.
            let x = phase * LIGHT_TABLE as f32;
            let x = if x >= 0.0 { x } else { 0.0 };
            let x = if x < TWO_23 { floor_f32(x) } else { 0.0 };
            light[i] = (x + TWO_23).to_bits() & 0x007F_FFFF;
        }
    }

    /// The ray of fractional pixel (u, v) of the rendered image (for supersampling and ground truth),
    /// in f64.
    fn sub_ray(&self, view: &View, u: f64, v: f64) -> [f64; 3] {
        let pp = self.camera.principal_point();
        match view.rays {
            Rays::Rows(_) => ray_pitched(
                self.camera.focal_px(),
                self.camera.focal_y_px(),
                u - pp.x,
                v - pp.y,
                view.sin_g,
                view.cos_g,
            ),
            Rays::General => {
                let (a, b) = match &self.lens {
                    Some(lens) => lens.at(u, v),
                    None => (u - pp.x, v - pp.y),
                };
                let l = &view.lin;
                [
                    l[0] * a + l[1] * b + l[2],
                    l[3] * a + l[4] * b + l[5],
                    l[6] * a + l[7] * b + l[8],
                ]
            }
        }
    }

    /// Re-renders with 2×2 supersampling every pixel of row `v` (`out`) whose material differs from a
    /// 4-neighbour's (`kinds`: the whole frame's material codes). The row's subsamples go through the
    /// row pipeline together; a pixel is the mean of its four (summed in [`SUBSAMPLES`]' order).
    fn antialias_row(
        &self,
        view: &View,
        v: usize,
        kinds: &[u8],
        out: &mut [u8],
        marks: &mut Vec<bool>,
        sc: &mut RowScratch,
    ) {
        let w = self.col_rx.len();
        let h = self.row_ry.len();
        let row_of = |v: usize| kinds.get(v * w..(v + 1) * w);
        let Some(row) = row_of(v) else { return };
        // Byte compares that vectorise.
        marks.clear();
        marks.resize(w, false);
        for u in 0..w.saturating_sub(1) {
            let d = row[u] != row[u + 1];
            marks[u] |= d;
            marks[u + 1] |= d;
        }
        for other in [v.checked_sub(1), (v + 1 < h).then_some(v + 1)]
            .into_iter()
            .flatten()
        {
            if let Some(o) = row_of(other) {
                for ((m, a), b) in marks.iter_mut().zip(o).zip(row) {
                    *m |= a != b;
                }
            }
        }
        let mut marked = std::mem::take(&mut sc.marked);
        marked.clear();
        marked.extend((0..w).filter(|&u| marks[u]));
        if marked.is_empty() {
            sc.marked = marked;
            return;
        }
        sc.resize(4 * marked.len());
        for (j, &u) in marked.iter().enumerate() {
            for (s, (du, dv)) in SUBSAMPLES.iter().enumerate() {
                let d = self.sub_ray(view, u as f64 + du, v as f64 + dv);
                let i = 4 * j + s;
                (sc.rx[i], sc.fwd[i], sc.up[i]) = (d[0] as f32, d[1] as f32, d[2] as f32);
            }
        }
        self.cast_row(&view.p, sc);
        if self.tiles.is_some() || self.lights.is_some_and(|l| l.reflect > 0.0) {
            self.floor_clutter_row(view, sc);
        }
        let mut hint = [usize::MAX; 2];
        for (j, &u) in marked.iter().enumerate() {
            let mut acc = 0.0f32;
            for s in 0..4 {
                acc += self.shade_scratch(sc, 4 * j + s, &mut hint).0;
            }
            if let Some(px) = out.get_mut(u) {
                *px = to_u8(acc * 0.25 * view.gain + self.noise(view, v * w + u));
            }
        }
        sc.marked = marked;
    }

    /// Renders the view from `pose`; `noise_key` (e.g. the frame number) selects the sensor noise, the
    /// exposure gain and the vibration.
    pub fn render(&self, pose: &RobotPose, noise_key: u64) -> Result<GrayImage, VisionError> {
        let (w, h) = self.camera.image_size();
        let mut img = GrayImage::filled(w, h, 0);
        self.render_into(pose, noise_key, &mut img)?;
        Ok(img)
    }

    /// Renders into an existing image of the camera's size (no allocation but small scratch buffers).
    pub fn render_into(
        &self,
        pose: &RobotPose,
        noise_key: u64,
        img: &mut GrayImage,
    ) -> Result<(), VisionError> {
        let (w, h) = self.camera.image_size();
        if (img.width(), img.height()) != (w, h) {
            return Err(VisionError::SizeMismatch {
                got_w: img.width(),
                got_h: img.height(),
                want_w: w,
                want_h: h,
            });
        }
        let mut view = self.view(pose, noise_key, self.camera_jitter(pose, noise_key))?;
        view.noise_perm = self.noise_perm(&view);
        let threads = self.threads.clamp(1, h.max(1));
        let mut kinds = vec![0u8; w * h];
        let data = img.data_mut();
        // Two passes: shading (grey levels and material codes), then anti-aliasing (which reads the
        // neighbouring rows' materials). In each, the threads take blocks of ROWS_PER_BLOCK rows from
        // a shared queue until it is empty, so a thread slowed by another process takes fewer. Every
        // pixel is computed the same way whoever takes its block.
        const ROWS_PER_BLOCK: usize = 8;
        let run = |blocks: Vec<RowJob>, kinds: Option<&[u8]>| {
            let queue = std::sync::Mutex::new(blocks.into_iter());
            let work = || {
                let mut sc = RowScratch::default();
                let mut marks = Vec::new();
                loop {
                    let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
                    let Some((v0, px, mut k)) = next else { break };
                    for (i, row) in px.chunks_mut(w).enumerate() {
                        let v = v0 + i;
                        match (k.as_deref_mut(), kinds) {
                            (Some(k), _) => {
                                if let Some(krow) = k.get_mut(i * w..(i + 1) * w) {
                                    self.shade_row(&view, v, row, krow, &mut sc);
                                }
                            }
                            (None, Some(all)) => {
                                self.antialias_row(&view, v, all, row, &mut marks, &mut sc)
                            }
                            (None, None) => {}
                        }
                    }
                }
            };
            std::thread::scope(|s| {
                for _ in 1..threads {
                    s.spawn(work);
                }
                work();
            });
        };
        let block = ROWS_PER_BLOCK * w;
        let shade: Vec<RowJob> = data
            .chunks_mut(block)
            .zip(kinds.chunks_mut(block))
            .enumerate()
            .map(|(b, (px, k))| (b * ROWS_PER_BLOCK, px, Some(k)))
            .collect();
        run(shade, None);
        let aa: Vec<RowJob> = data
            .chunks_mut(block)
            .enumerate()
            .map(|(b, px)| (b * ROWS_PER_BLOCK, px, None))
            .collect();
        run(aa, Some(&kinds));
        Ok(())
    }

    /// Ground truth at pixel (u, v) (fractional pixels allowed) of a rendered frame without vibration
    /// (or with vibration at [`Jitter::default`]): the surface hit, the world point and its depth. With
    /// a distorting lens, (u, v) are coordinates in the rendered, distorted image (as
    /// [`Renderer::render`] draws it); the pinhole point is [`CameraModel::undistort_r`] of them.
    pub fn hit_at(&self, pose: &RobotPose, u: f64, v: f64) -> Result<Hit, VisionError> {
        self.hit_in_view(&self.view(pose, 0, Jitter::default())?, u, v)
    }

    /// [`Renderer::hit_at`] for frame `noise_key`: with the camera disturbed by its
    /// [`Renderer::camera_jitter`], as rendered.
    pub fn hit_at_frame(
        &self,
        pose: &RobotPose,
        noise_key: u64,
        u: f64,
        v: f64,
    ) -> Result<Hit, VisionError> {
        let view = self.view(pose, noise_key, self.camera_jitter(pose, noise_key))?;
        self.hit_in_view(&view, u, v)
    }

    fn hit_in_view(&self, view: &View, u: f64, v: f64) -> Result<Hit, VisionError> {
        let d = match (&self.lens, &view.rays) {
            // A pinhole camera without roll: exactly the old pinhole ray.
            (None, Rays::Rows(_)) => {
                let r = self.camera.r_from_pixel(u, v);
                ray_pitched(
                    self.camera.focal_px(),
                    self.camera.focal_y_px(),
                    r.x,
                    r.y,
                    view.sin_g,
                    view.cos_g,
                )
            }
            _ => {
                let rd = self.camera.r_from_pixel(u, v);
                let r = self.camera.undistort_r(rd).ok_or_else(|| {
                    VisionError::Invalid(format!("hit_at: pixel ({u}, {v}) outside the lens model"))
                })?;
                let l = &view.lin;
                [
                    l[0] * r.x + l[1] * r.y + l[2],
                    l[3] * r.x + l[4] * r.y + l[5],
                    l[6] * r.x + l[7] * r.y + l[8],
                ]
            }
        };
        let (mut kind, t, hit, _) = self.cast(&view.p, d[0] as f32, d[1] as f32, d[2] as f32);
        let point = Vector3::new(f64::from(hit[0]), f64::from(hit[1]), f64::from(hit[2]));
        let mut material = match kind {
            HitKind::Nothing => Material::Nothing,
            HitKind::Floor => Material::Floor,
            HitKind::Ceiling => Material::Ceiling,
            HitKind::EndWall => Material::EndWall,
            _ => Material::Wall,
        };
        if kind == HitKind::Ceiling
            && self
                .lights
                .as_ref()
                .is_some_and(|l| l.draw && l.covers(hit))
        {
            material = Material::CeilingLight;
        }
        let side = match kind {
            HitKind::LeftWall => Some(0),
            HitKind::RightWall => Some(1),
            _ => None,
        };
        if let Some(i) = side {
            material = match self.wall_maps[i].classify(point.y, point.z) {
                WallHit::Door => {
                    kind = HitKind::Door;
                    Material::DoorGap
                }
                WallHit::Frame => Material::DoorFrame,
                WallHit::Skirting => Material::Skirting,
                WallHit::Poster(_) => Material::Poster,
                WallHit::Wall(_) => Material::Wall,
            };
        }
        let surface = match kind {
            HitKind::LeftWall => Some(self.scene.surface_at(Side::Left, point.y)),
            HitKind::RightWall => Some(self.scene.surface_at(Side::Right, point.y)),
            _ => None,
        };
        Ok(Hit {
            kind,
            point,
            depth_m: f64::from(t) * self.camera.focal_px(),
            surface,
            material,
        })
    }

    /// Per-pixel depth along the optical axis Z, metres, row-major (infinite where nothing is hit), of
    /// a rendered frame without vibration. With a distorting lens the pixels are those of the rendered,
    /// distorted image.
    pub fn depth_map(&self, pose: &RobotPose) -> Result<Vec<f32>, VisionError> {
        self.depth_in_view(&self.view(pose, 0, Jitter::default())?)
    }

    /// [`Renderer::depth_map`] of frame `noise_key`, with the camera disturbed by its
    /// [`Renderer::camera_jitter`].
    pub fn depth_map_frame(
        &self,
        pose: &RobotPose,
        noise_key: u64,
    ) -> Result<Vec<f32>, VisionError> {
        self.depth_in_view(&self.view(pose, noise_key, self.camera_jitter(pose, noise_key))?)
    }

    fn depth_in_view(&self, view: &View) -> Result<Vec<f32>, VisionError> {
        let f = self.camera.focal_px() as f32;
        let w = self.col_rx.len();
        let mut out = Vec::with_capacity(w * self.row_ry.len());
        for v in 0..self.row_ry.len() {
            match &view.rays {
                Rays::Rows(rows) => {
                    let (fwd, up) = match rows {
                        Some((fw, u)) => (fw[v], u[v]),
                        None => (self.row_fwd[v], self.row_up[v]),
                    };
                    out.extend(
                        self.col_rx
                            .iter()
                            .map(|&rx| self.cast(&view.p, rx, fwd, up).1 * f),
                    );
                }
                Rays::General => {
                    let (mut la, mut lb) = (vec![0.0; w], vec![0.0; w]);
                    match &self.lens {
                        Some(lens) => lens.row(v, &mut la, &mut lb),
                        None => {
                            la.copy_from_slice(&self.col_rx);
                            lb.fill(self.row_ry[v]);
                        }
                    }
                    for (&a, &b) in la.iter().zip(&lb) {
                        let (rx, fwd, up) = Self::general_ray(&view.lin32, a, b);
                        out.push(self.cast(&view.p, rx, fwd, up).1 * f);
                    }
                }
            }
        }
        Ok(out)
    }
}

/// The blurred mirror image of the ceiling lights at a floor point seen along (dx, dy, up): the
/// mirrored ray meets the ceiling where the ray would meet the ceiling mirrored below the floor
/// (z = −H), a height `hh` = h + H down. Branch-free (vectorises).
#[inline(always)]
fn reflection(l: &Lights, hh: f32, p: &PoseF, dx: f32, dy: f32, up: f32) -> f32 {
    let tm = hh / -up;
    let (qx, qy) = (p.x + tm * dx, p.y + tm * dy);
    let sx = ((l.half_w + l.blur - (qx - l.centre_x).abs()) * l.inv_ramp).clamp(0.0, 1.0);
    let sy = ((l.half_l + l.blur - (qy - l.nearest(qy)).abs()) * l.inv_ramp).clamp(0.0, 1.0);
    l.reflect * sx * sy
}

/// `CameraModel::ray_robot` for a camera tilted by the angle of sine `sin_g` and cosine `cos_g`: the
/// same arithmetic, so that the nominal tilt gives the same bits.
#[inline]
fn ray_pitched(fx: f64, fy: f64, rx: f64, ry: f64, sin_g: f64, cos_g: f64) -> [f64; 3] {
    let ry = ry * fx / fy;
    let f = fx;
    [rx, ry * sin_g + f * cos_g, -ry * cos_g + f * sin_g]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn renderer(scene: &CorridorScene) -> Renderer {
        Renderer::new(scene, &CameraParams::default()).unwrap()
    }

    #[test]
    fn the_lens_grid_is_the_lens_to_a_fiftieth_of_a_pixel() {
        let cam = CameraModel::new(&CameraParams {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            ..CameraParams::default()
        })
        .unwrap();
        let grid = LensGrid::new(&cam);
        let (w, h) = cam.image_size();
        let (mut ra, mut rb) = (vec![0.0; w], vec![0.0; w]);
        let mut worst = 0.0f64;
        for v in (0..h).step_by(3) {
            grid.row(v, &mut ra, &mut rb);
            for u in (0..w).step_by(3) {
                let exact = cam
                    .undistort_r(cam.r_from_pixel(u as f64, v as f64))
                    .unwrap();
                let (a, b) = grid.at(u as f64 + 0.25, v as f64 - 0.25);
                let sub = cam
                    .undistort_r(cam.r_from_pixel(u as f64 + 0.25, v as f64 - 0.25))
                    .unwrap();
                worst = worst
                    .max((f64::from(ra[u]) - exact.x).abs())
                    .max((f64::from(rb[u]) - exact.y).abs())
                    .max((a - sub.x).abs())
                    .max((b - sub.y).abs());
            }
        }
        assert!(worst < 0.02, "{worst} px");
    }

    #[test]
    fn deterministic_and_seeded() {
        let r = renderer(&CorridorScene::default());
        let pose = RobotPose {
            x: 1.0,
            y: 5.0,
            theta: 0.05,
        };
        let a = r.render(&pose, 3).unwrap();
        assert_eq!(a, r.render(&pose, 3).unwrap());
        // Another noise key changes only the noise: the mean difference is small but nonzero.
        let b = r.render(&pose, 4).unwrap();
        assert_ne!(a, b);
        let mad: f64 = a
            .data()
            .iter()
            .zip(b.data())
            .map(|(&x, &y)| (f64::from(x) - f64::from(y)).abs())
            .sum::<f64>()
            / a.data().len() as f64;
        assert!(mad > 0.5 && mad < 4.0, "{mad}");
        let other = renderer(&CorridorScene {
            seed: 2,
            ..CorridorScene::default()
        })
        .render(&pose, 3)
        .unwrap();
        assert_ne!(a, other);
        assert!(r.render(&RobotPose { x: -0.1, ..pose }, 0).is_err());
    }

    #[test]
    fn ground_truth_matches_geometry() {
        let r = renderer(&CorridorScene::default());
        let cam = r.camera().clone();
        let pose = RobotPose {
            x: 0.8,
            y: 3.0,
            theta: -0.1,
        };
        // A floor point projected through the camera is hit at that point, at its camera depth.
        let p = Vector3::new(1.3, 7.0, 0.0);
        let px = cam.pixel_from_r(cam.project(&pose, &p).unwrap());
        let hit = r.hit_at(&pose, px.x, px.y).unwrap();
        assert_eq!(hit.kind, HitKind::Floor);
        assert!((hit.point - p).norm() < 1e-4, "{:?}", hit.point);
        assert!((hit.depth_m - cam.world_to_camera(&pose, &p).z).abs() < 1e-4);
        // A right-wall point.
        let q = Vector3::new(2.0, 9.0, 1.2);
        let px = cam.pixel_from_r(cam.project(&pose, &q).unwrap());
        let hit = r.hit_at(&pose, px.x, px.y).unwrap();
        assert_eq!(hit.kind, HitKind::RightWall);
        assert!((hit.point - q).norm() < 1e-4);
        let depth = r.depth_map(&pose).unwrap();
        let (u, v) = (px.x.round() as usize, px.y.round() as usize);
        let dz = depth[v * 640 + u] as f64 - r.hit_at(&pose, u as f64, v as f64).unwrap().depth_m;
        assert!(dz.abs() < 1e-3);
    }

    #[test]
    fn surfaces_look_as_configured() {
        let mut scene = CorridorScene::paper_experiment(40.0);
        scene.noise_sigma = 0.0;
        scene.light_variation = 0.0;
        let r = renderer(&scene);
        let cam = r.camera().clone();
        // Standing in the plain half, a patch of the left wall is uniform; in the textured half it is not.
        let spread = |y0: f64| {
            let pose = RobotPose {
                x: 1.0,
                y: y0,
                theta: 0.0,
            };
            let img = r.render(&pose, 0).unwrap();
            let vals: Vec<f64> = (0..20)
                .flat_map(|k| {
                    let px = cam.pixel_from_r(
                        cam.project(&pose, &Vector3::new(0.0, y0 + 4.0 + 0.01 * k as f64, 1.0))
                            .unwrap(),
                    );
                    img.get(px.x as usize, px.y as usize).map(f64::from)
                })
                .collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            (
                mean,
                vals.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max),
            )
        };
        let (plain_mean, plain_spread) = spread(25.0);
        assert!(
            (plain_mean - 170.0).abs() < 1.0 && plain_spread < 1.0,
            "{plain_mean} {plain_spread}"
        );
        assert!(spread(5.0).1 > 10.0);
        // The open door at y = 8 on the left is dark.
        let pose = RobotPose {
            x: 1.0,
            y: 2.0,
            theta: 0.0,
        };
        let px = cam.pixel_from_r(cam.project(&pose, &Vector3::new(0.0, 8.0, 0.5)).unwrap());
        assert_eq!(r.hit_at(&pose, px.x, px.y).unwrap().kind, HitKind::Door);
        assert!(
            r.render(&pose, 0)
                .unwrap()
                .get(px.x as usize, px.y as usize)
                .unwrap()
                < 30
        );
    }
}
