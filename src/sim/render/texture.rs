//! What the surfaces look like: multi-octave value noise precomputed on lattices fixed to the walls
//! and floor ([`Lattice`], hashed from the scene's seed so that image motion is real optical flow), the
//! ceiling lights (also the floor reflections' source) and the floor tiles, in f32 for the pixel loop.

use crate::sim::random::mix64;
use crate::sim::scene::CorridorScene;
use crate::vision::VisionError;

use super::exact::floor_f32;

/// A value in [−1, 1] hashed from a seed and two lattice indices.
pub(super) fn hash2(seed: u64, i: i64, j: i64) -> f32 {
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
pub(super) struct Lattice {
    nu: usize,
    nv: usize,
    inv_cell: f32,
    /// Node (i, j) and the node above it, (i, j + 1), side by side at `j * nu + i`: a bilinear
    /// sample reads two neighbouring pairs, one cache line, instead of two rows apart (the
    /// renderer's texture lookups were bound by those misses).
    data: Vec<[f32; 2]>,
}

impl Lattice {
    pub(super) const MAX_NODES: usize = 40_000_000;

    pub(super) fn new(
        seed: u64,
        u_len: f64,
        v_len: f64,
        cell: f64,
    ) -> Result<Lattice, VisionError> {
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
    pub(super) fn sample(&self, u: f32, v: f32) -> f32 {
        let fu = (u * self.inv_cell).clamp(0.0, (self.nu - 2) as f32);
        let fv = (v * self.inv_cell).clamp(0.0, (self.nv - 2) as f32);
        let (iu, iv) = (fu as usize, fv as usize);
        let (a, b) = (fu - iu as f32, fv - iv as f32);
        self.sample_cell(iu, iv, a, b)
    }

    /// The texture in lattice cell (iu, iv) at fractions (a, b) across it.
    #[inline(always)]
    pub(super) fn sample_cell(&self, iu: usize, iv: usize, a: f32, b: f32) -> f32 {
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

/// Ceiling lights in f32 for the pixel loop (also the reflections' source).
#[derive(Debug, Clone, Copy)]
pub(super) struct Lights {
    pub(super) draw: bool,
    pub(super) centre_x: f32,
    pub(super) half_w: f32,
    pub(super) half_l: f32,
    pub(super) spacing: f32,
    pub(super) inv_spacing: f32,
    pub(super) last: f32,
    pub(super) albedo: f32,
    /// Reflections: strength × albedo (0 when off) and the blur half-width.
    pub(super) reflect: f32,
    pub(super) blur: f32,
    pub(super) inv_ramp: f32,
}

impl Lights {
    /// The scene's ceiling lights, when they are drawn or reflected on the floor.
    pub(super) fn new(scene: &CorridorScene) -> Option<Lights> {
        let cl = &scene.clutter;
        (cl.ceiling_lights.enabled || cl.reflections.enabled).then(|| {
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
        })
    }

    /// Whether ceiling point `hit` is on a light.
    #[inline]
    pub(super) fn covers(&self, hit: [f32; 3]) -> bool {
        (hit[0] - self.centre_x).abs() <= self.half_w
            && (hit[1] - self.nearest(hit[1])).abs() <= self.half_l
    }

    /// The centre of the light nearest to y along the corridor.
    #[inline]
    pub(super) fn nearest(&self, y: f32) -> f32 {
        floor_f32(y * self.inv_spacing + 0.5).clamp(0.0, self.last) * self.spacing
    }
}

/// Floor tiles in f32 for the pixel loop.
#[derive(Debug, Clone, Copy)]
pub(super) struct TilesF {
    pub(super) period: f32,
    pub(super) inv_period: f32,
    pub(super) grout: f32,
    pub(super) albedo: f32,
    pub(super) origin_x: f32,
    pub(super) origin_y: f32,
}

impl TilesF {
    /// The scene's floor tiles, when they are drawn.
    pub(super) fn new(scene: &CorridorScene) -> Option<TilesF> {
        let cl = &scene.clutter;
        cl.tiles.enabled.then(|| {
            let t = &cl.tiles;
            TilesF {
                period: t.size_m as f32,
                inv_period: (1.0 / t.size_m) as f32,
                grout: t.grout_width_m as f32,
                albedo: t.grout_albedo as f32,
                origin_x: (t.origin_x_m + scene.width_m / 2.0) as f32,
                origin_y: t.origin_y_m as f32,
            }
        })
    }

    /// The fraction of [x − w/2, x + w/2] covered by the grout lines centred on origin + k·period.
    #[inline]
    pub(super) fn coverage(&self, x: f32, w: f32, origin: f32) -> f32 {
        let w = w.max(1e-4);
        let s = x - origin + 0.5 * self.grout;
        let integral = |s: f32| {
            let n = floor_f32(s * self.inv_period);
            n * self.grout + (s - n * self.period).clamp(0.0, self.grout)
        };
        ((integral(s + 0.5 * w) - integral(s - 0.5 * w)) / w).clamp(0.0, 1.0)
    }
}
