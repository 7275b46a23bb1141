//! The shading pass, one row at a time: each row's ray geometry (the candidate hits, the nearest, the
//! hit point, the lighting phase, the floor clutter) in branch-free loops the compiler vectorises, with
//! the very IEEE operations a single ray cast performs; then each pixel's grey level from its surface,
//! and the exposure, sensor noise and quantisation.

use super::exact::{TWO_23, floor_f32, to_u8_vec, trunc_f32};
use super::layout::WallHit;
use super::texture::Lights;
use super::truth::HitKind;
use super::view::{PoseF, Rays, View};
use super::{LIGHT_TABLE, NOISE_TABLE, Renderer};

/// Pixel material codes for the anti-aliasing pass (a pixel whose 4-neighbours differ is re-rendered);
/// 0–6 are [`HitKind`]'s.
pub(super) const M_SKIRTING: u8 = 7;
pub(super) const M_FRAME: u8 = 8;
pub(super) const M_POSTER: u8 = 9;
pub(super) const M_LIGHT: u8 = 10;

/// A block of rows for a thread: its first row, its pixels and, for the shading pass, its material
/// codes.
pub(super) type RowJob<'a> = (usize, &'a mut [u8], Option<&'a mut [u8]>);

/// One row's rays and their hits, for the vectorised geometry pass.
#[derive(Default)]
pub(super) struct RowScratch {
    pub(super) rx: Vec<f32>,
    pub(super) fwd: Vec<f32>,
    pub(super) up: Vec<f32>,
    pub(super) dx: Vec<f32>,
    pub(super) dy: Vec<f32>,
    pub(super) t: Vec<f32>,
    pub(super) kind: Vec<u32>,
    pub(super) hx: Vec<f32>,
    pub(super) hy: Vec<f32>,
    pub(super) hz: Vec<f32>,
    pub(super) light: Vec<u32>,
    pub(super) val: Vec<f32>,
    pub(super) noise: Vec<f32>,
    pub(super) cover: Vec<f32>,
    pub(super) refl: Vec<f32>,
    pub(super) wx: Vec<f32>,
    pub(super) wy: Vec<f32>,
    pub(super) cx: Vec<f32>,
    /// The anti-aliasing pass's marked columns.
    pub(super) marked: Vec<usize>,
}

impl RowScratch {
    pub(super) fn resize(&mut self, n: usize) {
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

impl Renderer {
    /// Casts a ray (robot-frame forward and up components `fwd`, `up`, lateral `rx`; camera-z component f)
    /// and returns (kind, t, hit point, world direction across and along); the depth is t·f. Never
    /// [`HitKind::Door`]: the wall's layout says that.
    #[inline(always)]
    pub(super) fn cast(
        &self,
        p: &PoseF,
        rx: f32,
        fwd: f32,
        up: f32,
    ) -> (HitKind, f32, [f32; 3], [f32; 2]) {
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
    pub(super) fn shade_hit(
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
    pub(super) fn noise(&self, view: &View, i: usize) -> f32 {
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
    pub(super) fn noise_perm(&self, view: &View) -> Vec<f32> {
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
    pub(super) fn general_ray(l: &[f32; 9], a: f32, b: f32) -> (f32, f32, f32) {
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
    pub(super) fn shade_row(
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
    pub(super) fn shade_one(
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
    pub(super) fn shade_scratch(
        &self,
        sc: &RowScratch,
        i: usize,
        hint: &mut [usize; 2],
    ) -> (f32, u8) {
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
    pub(super) fn floor_clutter_row(&self, view: &View, sc: &mut RowScratch) {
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
    pub(super) fn cast_row(&self, p: &PoseF, sc: &mut RowScratch) {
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
}

/// The blurred mirror image of the ceiling lights at a floor point seen along (dx, dy, up): the
/// mirrored ray meets the ceiling where the ray would meet the ceiling mirrored below the floor
/// (z = −H), a height `hh` = h + H down. Branch-free (vectorises).
#[inline(always)]
pub(super) fn reflection(l: &Lights, hh: f32, p: &PoseF, dx: f32, dy: f32, up: f32) -> f32 {
    let tm = hh / -up;
    let (qx, qy) = (p.x + tm * dx, p.y + tm * dy);
    let sx = ((l.half_w + l.blur - (qx - l.centre_x).abs()) * l.inv_ramp).clamp(0.0, 1.0);
    let sy = ((l.half_l + l.blur - (qy - l.nearest(qy)).abs()) * l.inv_ramp).clamp(0.0, 1.0);
    l.reflect * sx * sy
}
