//! The anti-aliasing pass: every pixel whose material differs from a 4-neighbour's is re-rendered with
//! 2×2 supersampling, as a real camera's pixel integrates the edge it straddles.

use super::Renderer;
use super::exact::to_u8;
use super::rows::RowScratch;
use super::view::{Rays, View, ray_pitched};

/// The anti-aliasing's 2×2 supersampling offsets, pixels, in the order their shades are summed.
pub(super) const SUBSAMPLES: [(f64, f64); 4] =
    [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)];

impl Renderer {
    /// The ray of fractional pixel (u, v) of the rendered image (for supersampling and ground truth),
    /// in f64.
    pub(super) fn sub_ray(&self, view: &View, u: f64, v: f64) -> [f64; 3] {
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
    pub(super) fn antialias_row(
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
}
