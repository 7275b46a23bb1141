//! Line segments by gradient-orientation region growing: the core of the Line Segment Detector
//! (von Gioi et al., PAMI 2010) without its a-contrario validation, in one pass over the image.
//!
//! The candidate pixels are edge pixels: 3×3 Sobel derivatives (OpenCV, SIMD), a gradient of at
//! least `min_gradient`, and a maximum across the edge (Canny's non-maximum suppression), so regions
//! are one-pixel chains. The pixels of at least `seed_gradient` are visited from the strongest
//! down; each unvisited one seeds a region that grows over 8-connected edge pixels, weak ones
//! included, whose level-line orientation is within `angle_tolerance` of the region's mean
//! orientation. That growth is Canny's hysteresis with orientation as the connectivity: a weak
//! pixel counts only on a straight chain from a strong one. A region becomes a segment when it is
//! long enough and fills enough of its bounding rectangle (a curved edge or a texture blob does
//! not); its line is the principal axis of its pixels' sub-pixel edge positions (where the gradient
//! magnitude across the edge peaks), weighted by gradient magnitude, and its direction's standard
//! error comes from those positions' scatter about it ([`SegmentDetector::angle_sigmas`]).
//!
//! Why not OpenCV's LSD: its NFA validation and rectangle refinement alone cost more per photograph
//! than the whole per-frame vision budget (3 ms at 640×480, the target `cargo bench --bench vision`
//! is read against). Nor OpenCV's Canny: its hysteresis is a large share of that budget, and the
//! region growing does the same work anyway. The vanishing point is a consensus of many segments, so one spurious
//! segment costs little; a missing budget costs the control loop. The density test does the job of
//! LSD's validation for the segments that matter here (long, straight edges).

/// What counts as a segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentParams {
    /// Smallest gradient magnitude of an edge pixel (Canny's low threshold), grey levels per pixel.
    pub min_gradient: f32,
    /// Smallest gradient magnitude of an edge that starts a chain (Canny's high threshold: chains
    /// continue into weaker pixels down to `min_gradient`), grey levels per pixel.
    pub seed_gradient: f32,
    /// Largest difference between a pixel's orientation and its region's, radians.
    pub angle_tolerance: f32,
    /// Shortest segment, pixels: shorter regions are dropped before any fitting, so a caller that
    /// only wants long segments should say so here.
    pub min_length: f32,
    /// Smallest fraction of the region's rectangle (length × width) its pixels fill.
    pub min_density: f32,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams {
            // LSD's quantisation threshold: 2 grey levels of error over sin(22.5°).
            min_gradient: 5.2,
            // A seed twice as strong: faint texture grows onto edges but does not start regions.
            seed_gradient: 10.4,
            angle_tolerance: 22.5f32.to_radians(),
            min_length: 8.0,
            min_density: 0.7,
        }
    }
}

use opencv::core::{BORDER_REPLICATE, Mat, ToInputArray};
use opencv::imgproc;
use opencv::prelude::*;

use crate::vision::VisionError;

/// A segment detector that keeps its buffers between frames.
#[derive(Debug, Default)]
pub struct SegmentDetector {
    params: SegmentParams,
    dx: Mat,
    dy: Mat,
    /// Squared gradient magnitudes of three consecutive rows (Sobel units).
    m2: Vec<i32>,
    /// An edge pixel not yet in a region.
    free: Vec<bool>,
    /// Seed pixels, in raster order.
    seeds: Vec<u32>,
    /// Whether each pixel of the current row is a seed (0 or 1).
    seed_row: Vec<u8>,
    /// The seeds' gradient magnitudes, grey levels per pixel.
    seed_mag: Vec<f32>,
    /// The seeds, strongest first.
    order: Vec<u32>,
    bins: Vec<u32>,
    /// The region: pixel index and coordinates (kept to avoid a division per pixel).
    region: Vec<(u32, u16, u16)>,
    first: Vec<(u32, u16, u16)>,
    /// The region's pixels as fitted: gradient magnitude and sub-pixel position.
    fit: Vec<(f32, f32, f32)>,
    /// Each segment's direction error, radians, in `detect`'s output order.
    angle_sigmas: Vec<f32>,
}

/// The image's Sobel derivatives (3×3, so 8 times the derivative).
struct Gradient<'a> {
    gx: &'a [i16],
    gy: &'a [i16],
}

impl Gradient<'_> {
    /// The unit level-line direction at pixel `i` (the gradient turned by 90°) and the gradient's
    /// magnitude, grey levels per pixel. Computed where needed rather than stored: the growth
    /// visits a fraction of the edge pixels, and a stored direction per pixel cost more in memory
    /// traffic than the square root does.
    #[inline]
    fn unit(&self, i: usize) -> ([f32; 2], f32) {
        let (fx, fy) = (f32::from(self.gx[i]) * 0.125, f32::from(self.gy[i]) * 0.125);
        let m = (fx * fx + fy * fy).sqrt();
        ([-fy / m, fx / m], m)
    }

    /// Whether the level-line direction at pixel `i` is within the angle of cosine `√cos2` (≥ 0)
    /// of the direction of (`sx`, `sy`): d·s ≥ cos·|d| |s|, squared, with d the gradient turned
    /// by 90° (unnormalised), so nothing here waits for a square root or a division.
    #[inline]
    fn aligned(&self, i: usize, sx: f32, sy: f32, cos2: f32) -> bool {
        let (fx, fy) = (f32::from(self.gx[i]), f32::from(self.gy[i]));
        let dot = fx * sy - fy * sx;
        dot >= 0.0 && dot * dot >= cos2 * (fx * fx + fy * fy) * (sx * sx + sy * sy)
    }

    /// The gradient magnitude at pixel `i` (grey levels per pixel); 0 outside the derivatives.
    #[inline]
    fn magnitude(&self, i: usize) -> f32 {
        let (a, b) = (self.gx.get(i), self.gy.get(i));
        let (fx, fy) = (
            f32::from(a.copied().unwrap_or(0)) * 0.125,
            f32::from(b.copied().unwrap_or(0)) * 0.125,
        );
        (fx * fx + fy * fy).sqrt()
    }

    /// Where across the edge the gradient peaks relative to the centre of the edge pixel `i` (of
    /// magnitude `m`) of a `w`-wide image, pixels: the vertex of the parabola through
    /// the magnitudes at the pixel and its two neighbours across the edge, in the same four
    /// sectors as the non-maximum suppression (Devernay, INRIA RR-2724, 1995). The suppression keeps
    /// one pixel of a chain; the true edge lies anywhere within half a step of it, and ties (an edge
    /// exactly between two pixels) are always kept on the same side: rounded positions would bias
    /// every line up or left by up to half a pixel, and the lines of a vanishing point with them.
    #[inline]
    fn peak(&self, i: usize, w: usize, m: f32) -> [f32; 2] {
        let (a, b) = (
            i32::from(self.gx.get(i).copied().unwrap_or(0)),
            i32::from(self.gy.get(i).copied().unwrap_or(0)),
        );
        // The step from the pixel to its neighbour `q` across the edge.
        let (horizontal, vertical, same_sign) = sector(a, b);
        let (sx, sy): (isize, isize) = if horizontal {
            (1, 0)
        } else if vertical {
            (0, 1)
        } else if same_sign {
            (1, 1)
        } else {
            (-1, 1)
        };
        let step = sy * w as isize + sx;
        let mq = self.magnitude(i.wrapping_add_signed(step));
        let mp = self.magnitude(i.wrapping_add_signed(-step));
        let den = mp - 2.0 * m + mq;
        // A maximum (m > mp, m ≥ mq) has den < 0 and its vertex within half a step.
        let t = if den < 0.0 {
            (0.5 * (mp - mq) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        [t * sx as f32, t * sy as f32]
    }
}

/// The sector of the gradient (`a`, `b`) (Sobel units) across which an edge pixel is compared with
/// its two neighbours, shared by the suppression and [`Gradient::peak`]: (horizontal: within 22.5°
/// of the x axis; vertical: within 22.5° of the y axis; otherwise a diagonal, through the
/// upper-left and lower-right neighbours when `a` and `b` have the same sign). Integer and
/// branch-free, so that the suppression's row loop vectorises.
#[inline(always)]
fn sector(a: i32, b: i32) -> (bool, bool, bool) {
    let (aa, ab) = (a.abs(), b.abs());
    // tan 22.5° = 0.41421, tan 67.5° = 2.41421, in 15-bit fixed point.
    let (t22, by) = (aa * 13573, ab << 15);
    (by < t22, by > t22 + (aa << 16), (a ^ b) >= 0)
}

/// Bins of the magnitude ordering (pseudo-sort, as LSD).
const BINS: usize = 1024;

impl SegmentDetector {
    /// A detector with `params`.
    pub fn new(params: SegmentParams) -> SegmentDetector {
        SegmentDetector {
            params,
            ..SegmentDetector::default()
        }
    }

    /// The direction error of each segment of the last `detect` (radians, in its output order):
    /// the least-squares line's, from the spread of its sub-pixel edge positions about it.
    pub fn angle_sigmas(&self) -> &[f32] {
        &self.angle_sigmas
    }

    /// Sets the shortest segment, pixels (at least 2).
    pub fn set_min_length(&mut self, px: f32) {
        self.params.min_length = px.max(2.0);
    }

    /// The segments of the 8-bit grey image `img`, as (x₁, y₁, x₂, y₂) in pixel coordinates (pixel
    /// centres at integers), into `out` (cleared first). Images under 3 pixels or over 65535 pixels
    /// a side give none.
    pub fn detect(
        &mut self,
        img: &(impl MatTraitConst + ToInputArray),
        out: &mut Vec<[f32; 4]>,
    ) -> Result<(), VisionError> {
        out.clear();
        self.angle_sigmas.clear();
        let (w, h) = (img.cols().max(0) as usize, img.rows().max(0) as usize);
        if w < 3 || h < 3 || w > usize::from(u16::MAX) || h > usize::from(u16::MAX) {
            return Ok(());
        }
        let cv = VisionError::cv;
        imgproc::spatial_gradient(img, &mut self.dx, &mut self.dy, 3, BORDER_REPLICATE)
            .map_err(cv("segments: gradient"))?;
        // The derivatives are lent to the growth while `self` changes: taken out, then put back.
        let (dx, dy) = (std::mem::take(&mut self.dx), std::mem::take(&mut self.dy));
        let r = self.regions(&dx, &dy, w, h, out);
        (self.dx, self.dy) = (dx, dy);
        r
    }

    /// The edge pixels of the derivatives `dx`, `dy` of a `w`×`h` image, grown into segments.
    fn regions(
        &mut self,
        dx: &Mat,
        dy: &Mat,
        w: usize,
        h: usize,
        out: &mut Vec<[f32; 4]>,
    ) -> Result<(), VisionError> {
        let cv = VisionError::cv;
        let n = w * h;
        let gx = dx.data_typed::<i16>().map_err(cv("segments: dx"))?;
        let gy = dy.data_typed::<i16>().map_err(cv("segments: dy"))?;
        if gx.len() < n || gy.len() < n {
            return Err(VisionError::Invalid(
                "segments: image not continuous".into(),
            ));
        }
        self.free.clear();
        self.free.resize(n, false);
        self.seeds.clear();
        self.order.clear();
        // The 3×3 Sobel kernel is 8 times the derivative; thresholds in Sobel units, squared.
        let lo = 8.0 * f64::from(self.params.min_gradient.max(0.0));
        let hi = 8.0 * f64::from(self.params.seed_gradient.max(self.params.min_gradient));
        let (lo2, hi2) = ((lo * lo).ceil() as i32, (hi * hi) as i32);
        // Squared magnitudes, one row at a time (a loop the compiler vectorises), three rows kept
        // for the suppression in one buffer: the rows above, at and below start at `at[0..3]`.
        self.m2.clear();
        self.m2.resize(3 * w, 0);
        let square = |m2: &mut [i32], y: usize| {
            let (rx, ry) = (&gx[y * w..(y + 1) * w], &gy[y * w..(y + 1) * w]);
            for ((m, &a), &b) in m2.iter_mut().zip(rx).zip(ry) {
                let (a, b) = (i32::from(a), i32::from(b));
                *m = a * a + b * b;
            }
        };
        let mut at = [2 * w, 0, w];
        square(&mut self.m2[at[1]..at[1] + w], 0);
        square(&mut self.m2[at[2]..at[2] + w], 1);
        self.seed_row.clear();
        self.seed_row.resize((w - 2).div_ceil(64) * 64, 0);
        // Edge pixels off the border: magnitude at least `min_gradient`, and a maximum across the
        // edge (Canny's non-maximum suppression: the gradient direction in four sectors, ties
        // kept on one side only). Every pixel of a row takes the same steps, with every neighbour
        // loaded and the sector's pair chosen by selects, so the compiler vectorises the row: on a
        // photograph a third of the pixels pass the threshold and which of them survive is
        // unpredictable, so a branch per pixel mispredicts.
        let nx = w - 2;
        for y in 1..h - 1 {
            at = [at[1], at[2], at[0]];
            square(&mut self.m2[at[2]..at[2] + w], y + 1);
            let m2 = &self.m2;
            let (up, mid, dn) = (
                &m2[at[0]..at[0] + w],
                &m2[at[1]..at[1] + w],
                &m2[at[2]..at[2] + w],
            );
            let row = y * w;
            // Column x of the interior is index x − 1 of each of these, all `nx` long.
            let (ul, u, ur) = (&up[..nx], &up[1..=nx], &up[2..nx + 2]);
            let (l, c, r) = (&mid[..nx], &mid[1..=nx], &mid[2..nx + 2]);
            let (dl, d, dr) = (&dn[..nx], &dn[1..=nx], &dn[2..nx + 2]);
            let (rx, ry) = (&gx[row + 1..row + 1 + nx], &gy[row + 1..row + 1 + nx]);
            let free = &mut self.free[row + 1..row + 1 + nx];
            for k in 0..nx {
                let (a, b) = (i32::from(rx[k]), i32::from(ry[k]));
                let (horizontal, vertical, same_sign) = sector(a, b);
                // The two neighbours across the edge: left and right, above and below, or a
                // diagonal pair.
                let (n_ul, n_u, n_ur) = (ul[k], u[k], ur[k]);
                let (n_l, m, n_r) = (l[k], c[k], r[k]);
                let (n_dl, n_d, n_dr) = (dl[k], d[k], dr[k]);
                let (pd, qd) = if same_sign {
                    (n_ul, n_dr)
                } else {
                    (n_ur, n_dl)
                };
                let (pv, qv) = if vertical { (n_u, n_d) } else { (pd, qd) };
                let (p, q) = if horizontal { (n_l, n_r) } else { (pv, qv) };
                free[k] = (m >= lo2) & (m > p) & (m >= q);
            }
            // Only strong pixels seed regions (Canny's hysteresis, with the region growing's
            // orientation test as the connectivity). Which pixels of the row seed, as bytes (a
            // loop that vectorises), then as one bit mask per 64 pixels whose set bits are the
            // seeds in raster order: the work is per 64 pixels and per seed, not per pixel.
            // `seed_row` is `nx` rounded up to 64 long, its tail always zero: whole words only.
            let flags = &mut self.seed_row[..nx];
            for ((f, &e), &m) in flags.iter_mut().zip(free.iter()).zip(c) {
                *f = u8::from(e & (m >= hi2));
            }
            for (k64, chunk) in self.seed_row.chunks_exact(64).enumerate() {
                let mut mask = 0u64;
                for (b, bytes) in chunk.chunks_exact(8).enumerate() {
                    let Ok(word) = <[u8; 8]>::try_from(bytes) else {
                        continue;
                    };
                    // Bytes of 0 or 1: the product puts byte i at bit 56 + i, with no carries.
                    let bits = u64::from_le_bytes(word).wrapping_mul(0x0102_0408_1020_4080) >> 56;
                    mask |= bits << (8 * b);
                }
                let base = row + 1 + 64 * k64;
                while mask != 0 {
                    self.seeds
                        .push((base + mask.trailing_zeros() as usize) as u32);
                    mask &= mask - 1;
                }
            }
        }
        if self.seeds.is_empty() {
            return Ok(());
        }
        let g = Gradient { gx, gy };
        self.seed_mag.clear();
        self.seed_mag
            .extend(self.seeds.iter().map(|&i| g.unit(i as usize).1));
        let max = self.seed_mag.iter().copied().fold(0.0f32, f32::max);
        // Pseudo-sort of the seeds by magnitude, strongest first (stable: ties keep the
        // raster order, so the result is deterministic).
        self.bins.clear();
        self.bins.resize(BINS + 1, 0);
        let scale = (BINS - 1) as f32 / max;
        let bin_of = |m: f32| BINS - 1 - ((m * scale) as usize).min(BINS - 1);
        for &m in &self.seed_mag {
            self.bins[bin_of(m) + 1] += 1;
        }
        for i in 1..=BINS {
            self.bins[i] += self.bins[i - 1];
        }
        self.order.resize(self.seeds.len(), 0);
        for (&i, &m) in self.seeds.iter().zip(&self.seed_mag) {
            let b = bin_of(m);
            let slot = self.bins[b] as usize;
            self.bins[b] += 1;
            if let Some(o) = self.order.get_mut(slot) {
                *o = i;
            }
        }
        for k in 0..self.order.len() {
            let seed = self.order[k] as usize;
            if !self.free[seed] {
                continue;
            }
            if let Some((s, sigma)) = self.grow(seed, w, &g) {
                out.push(s);
                self.angle_sigmas.push(sigma);
            }
        }
        Ok(())
    }

    /// Fewest pixels of a chain `min_length` long: a one-pixel chain at angle θ has length ×
    /// max(|cos θ|, |sin θ|) ≥ length / √2 pixels.
    fn min_pixels(&self) -> f32 {
        self.params.min_length * std::f32::consts::FRAC_1_SQRT_2
    }

    /// Grows the region of `seed` and turns it into a segment when it passes. A region that fails
    /// the density test (an edge merged with texture, or a curve) is grown again at half the angle
    /// tolerance, then cut to a shrinking radius around the seed, as LSD refines its rectangles;
    /// the pixels the first growth took but the refined region does not are freed for other seeds.
    /// The segment comes with its direction error, as [`Self::segment_of_region`] gives them.
    fn grow(&mut self, seed: usize, w: usize, g: &Gradient) -> Option<([f32; 4], f32)> {
        let tol = self.params.angle_tolerance;
        self.grow_region(seed, w, tol, g);
        if let Some(s) = self.segment_of_region(w, g) {
            return Some(s);
        }
        if (self.region.len() as f32) < self.min_pixels() {
            return None;
        }
        for &(i, _, _) in &self.region {
            self.free[i as usize] = true;
        }
        std::mem::swap(&mut self.region, &mut self.first);
        self.grow_region(seed, w, 0.5 * tol, g);
        if let Some(s) = self.segment_of_region(w, g) {
            return Some(s);
        }
        let (sx, sy) = ((seed % w) as f32, (seed / w) as f32);
        let dist2 = |&(_, x, y): &(u32, u16, u16)| {
            (f32::from(x) - sx).powi(2) + (f32::from(y) - sy).powi(2)
        };
        let mut r2 = self.region.iter().map(dist2).fold(0.0f32, f32::max);
        for _ in 0..4 {
            r2 *= 0.5;
            self.region.retain(|p| dist2(p) <= r2);
            if (self.region.len() as f32) < self.min_pixels() {
                return None;
            }
            if let Some(s) = self.segment_of_region(w, g) {
                return Some(s);
            }
        }
        // No segment here: the whole first region is spent, so no later seed grows it again.
        for &(i, _, _) in &self.first {
            self.free[i as usize] = false;
        }
        None
    }

    /// The 8-connected region of pixels aligned with `seed`'s orientation within `tol` (at most
    /// 90°), marked used. The region's mean direction is the sum `s` of its pixels' unit
    /// directions, tested against without normalising it ([`Gradient::aligned`]): a square root
    /// and a division per pixel taken would lie on the growth's critical path.
    fn grow_region(&mut self, seed: usize, w: usize, tol: f32, g: &Gradient) {
        let cos_tol = tol.cos().max(0.0);
        let cos2 = cos_tol * cos_tol;
        self.region.clear();
        // `detect` refuses images over 65535 pixels a side: coordinates fit u16.
        self.region
            .push((seed as u32, (seed % w) as u16, (seed / w) as u16));
        self.free[seed] = false;
        let [mut sx, mut sy] = g.unit(seed).0;
        // Only interior pixels are ever free (`detect` leaves the border out), so every neighbour
        // of a region pixel is inside the image: no bounds to test per neighbour.
        let wi = w as isize;
        let offsets = [
            (-wi - 1, -1i16, -1i16),
            (-wi, 0, -1),
            (-wi + 1, 1, -1),
            (-1, -1, 0),
            (1, 1, 0),
            (wi - 1, -1, 1),
            (wi, 0, 1),
            (wi + 1, 1, 1),
        ];
        let mut k = 0;
        while k < self.region.len() {
            let (i, x, y) = self.region[k];
            k += 1;
            // The free neighbours as a bit mask in `offsets` order, gathered without a branch per
            // neighbour (which neighbours of a chain are free is unpredictable).
            let mut free = 0u32;
            for (bit, &(off, _, _)) in offsets.iter().enumerate() {
                let j = (i as isize + off) as usize;
                free |= u32::from(self.free.get(j).copied().unwrap_or(false)) << bit;
            }
            // Visited in `offsets` order as before; taking one neighbour frees no other.
            while free != 0 {
                let (off, dx, dy) = offsets[free.trailing_zeros() as usize & 7];
                free &= free - 1;
                let j = (i as isize + off) as usize;
                if g.aligned(j, sx, sy, cos2) {
                    self.free[j] = false;
                    self.region
                        .push((j as u32, (x as i16 + dx) as u16, (y as i16 + dy) as u16));
                    let [ddx, ddy] = g.unit(j).0;
                    sx += ddx;
                    sy += ddy;
                }
            }
        }
    }

    /// The region's rectangle, if long and dense enough. Whether the region is a segment (its
    /// length, width and density) is a property of its pixel chain, measured on the pixels
    /// themselves; the line of one that is, is then fitted to its sub-pixel edge positions
    /// ([`Gradient::peak`]), which only segments pay for, with that fit's direction error
    /// ([`direction_sigma`], radians).
    fn segment_of_region(&mut self, w: usize, g: &Gradient) -> Option<([f32; 4], f32)> {
        let p = self.params;
        if (self.region.len() as f32) < self.min_pixels() {
            return None;
        }
        self.fit.clear();
        self.fit.extend(
            self.region
                .iter()
                .map(|&(i, x, y)| (g.magnitude(i as usize), f32::from(x), f32::from(y))),
        );
        let (cx, cy, ux, uy) = principal_axis(&self.fit)?;
        // The chain: the pixels' extent along the axis and spread across it.
        let (mut lo, mut hi, mut s1, mut s2) = (f64::MAX, f64::MIN, 0.0f64, 0.0f64);
        for &(_, x, y) in &self.fit {
            let (dx, dy) = (f64::from(x) - cx, f64::from(y) - cy);
            let along = dx * ux + dy * uy;
            let across = -dx * uy + dy * ux;
            lo = lo.min(along);
            hi = hi.max(along);
            s1 += across;
            s2 += across * across;
        }
        let length = hi - lo + 1.0;
        // The width of the uniform band with the pixels' spread across the line (√12 σ): a few
        // stray pixels widen a region's extremes but hardly its spread.
        let nr = self.region.len() as f64;
        let var = (s2 / nr - (s1 / nr).powi(2)).max(0.0);
        let width = (12.0 * var).sqrt().max(1.0);
        if (length as f32) < p.min_length {
            return None;
        }
        // A one-pixel chain at angle θ has length × max(|cos θ|, |sin θ|) pixels.
        let density = self.region.len() as f64 / (length * ux.abs().max(uy.abs()) * width);
        if (density as f32) < p.min_density {
            return None;
        }
        // A segment: its line through the edge positions, its ends their extent along it.
        for (f, &(i, _, _)) in self.fit.iter_mut().zip(&self.region) {
            let [ox, oy] = g.peak(i as usize, w, f.0);
            f.1 += ox;
            f.2 += oy;
        }
        let (cx, cy, ux, uy) = principal_axis(&self.fit)?;
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for &(_, x, y) in &self.fit {
            let along = (f64::from(x) - cx) * ux + (f64::from(y) - cy) * uy;
            lo = lo.min(along);
            hi = hi.max(along);
        }
        let sigma = direction_sigma(&self.fit, (cx, cy, ux, uy)) as f32;
        Some((
            [
                (cx + lo * ux) as f32,
                (cy + lo * uy) as f32,
                (cx + hi * ux) as f32,
                (cy + hi * uy) as f32,
            ],
            sigma,
        ))
    }
}

/// The standard error of the direction (radians) of the line `axis` (a point and a unit direction)
/// fitted to `pts` (weight, x, y), from the points' own scatter about it: σ_e / √Σ(t − t̄)², with
/// t the positions along the line and σ_e² the residuals' variance across it on n − 2 degrees of
/// freedom (the slope's standard error of least squares). A segment's edge positions scatter by
/// its contrast, noise and straightness, so each segment says how well it knows its direction.
fn direction_sigma(pts: &[(f32, f32, f32)], axis: (f64, f64, f64, f64)) -> f64 {
    let (cx, cy, ux, uy) = axis;
    let (mut st, mut stt, mut se, mut see) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for &(_, x, y) in pts {
        let (dx, dy) = (f64::from(x) - cx, f64::from(y) - cy);
        let (along, across) = (dx * ux + dy * uy, -dx * uy + dy * ux);
        st += along;
        stt += along * along;
        se += across;
        see += across * across;
    }
    let n = pts.len() as f64;
    let spread = (stt - st * st / n).max(1e-12);
    let var_e = (see - se * se / n).max(0.0) / (n - 2.0).max(1.0);
    (var_e / spread).sqrt()
}

/// The centroid and unit principal axis of weighted points (weight, x, y): the eigenvector of the
/// larger eigenvalue of their inertia matrix. `None` without weight.
fn principal_axis(pts: &[(f32, f32, f32)]) -> Option<(f64, f64, f64, f64)> {
    let (mut sw, mut cx, mut cy) = (0.0f64, 0.0f64, 0.0f64);
    for &(m, x, y) in pts {
        let m = f64::from(m);
        sw += m;
        cx += m * f64::from(x);
        cy += m * f64::from(y);
    }
    if sw <= 0.0 {
        return None;
    }
    let (cx, cy) = (cx / sw, cy / sw);
    let (mut ixx, mut iyy, mut ixy) = (0.0f64, 0.0f64, 0.0f64);
    for &(m, x, y) in pts {
        let m = f64::from(m);
        let (dx, dy) = (f64::from(x) - cx, f64::from(y) - cy);
        ixx += m * dx * dx;
        iyy += m * dy * dy;
        ixy += m * dx * dy;
    }
    let half_angle = 0.5 * (2.0 * ixy).atan2(ixx - iyy);
    Some((cx, cy, half_angle.cos(), half_angle.sin()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat(img: &[u8], w: usize, h: usize) -> Mat {
        Mat::new_rows_cols_with_data(h as i32, w as i32, img)
            .unwrap()
            .try_clone()
            .unwrap()
    }

    /// A dark image with a bright half-plane on one side of the line through (x0, y0) at `angle`.
    fn edge(w: usize, h: usize, x0: f64, y0: f64, angle: f64) -> Vec<u8> {
        let (c, s) = (angle.cos(), angle.sin());
        let mut img = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                // Signed distance to the line, with a one-pixel ramp (anti-aliased edge).
                let d = -(x as f64 - x0) * s + (y as f64 - y0) * c;
                let v = (0.5 + d).clamp(0.0, 1.0);
                img[y * w + x] = (40.0 + 160.0 * v).round() as u8;
            }
        }
        img
    }

    #[test]
    fn direction_error_is_the_least_squares_slope_error() {
        // Five points at t = −2..2 along x with residuals +d, −d, 0, +d, −d across: Σ(t − t̄)² = 10,
        // σ_e² = 4d² / 3, so σ = √(4d² / 30) = d √(2/15). Turned by 30°, the same.
        let d = 0.3f64;
        let want = d * (2.0f64 / 15.0).sqrt();
        let res = [d, -d, 0.0, d, -d];
        for deg in [0.0f64, 30.0] {
            let (s, c) = deg.to_radians().sin_cos();
            let pts: Vec<(f32, f32, f32)> = (0..5)
                .map(|i| {
                    let (t, e) = (f64::from(i) - 2.0, res[i as usize]);
                    (1.0, (t * c - e * s) as f32, (t * s + e * c) as f32)
                })
                .collect();
            let got = direction_sigma(&pts, (0.0, 0.0, c, s));
            assert!((got - want).abs() < 1e-6, "{deg}°: {got} vs {want}");
        }
        // Points exactly on the line: no scatter, no error.
        let on: Vec<(f32, f32, f32)> = (0..5).map(|i| (1.0, i as f32, 0.0)).collect();
        assert!(direction_sigma(&on, (2.0, 0.0, 1.0, 0.0)) < 1e-12);
    }

    #[test]
    fn alignment_is_the_angle_between_level_line_and_mean_direction() {
        // A gradient (gx, gy) = (0, 8·10) has the level line (−1, 0); against a sum of unit
        // directions 3·(cos φ, sin φ) pointing back along it, the angle is |φ − 180°|.
        let (gx, gy) = ([0i16], [80i16]);
        let g = Gradient { gx: &gx, gy: &gy };
        let cos2 = 22.5f32.to_radians().cos().powi(2);
        for (deg, inside) in [
            (180.0f32, true),
            (202.4, true),
            (157.6, true),
            (202.6, false),
        ]
        .into_iter()
        .chain([(157.4, false), (0.0, false), (90.0, false), (270.0, false)])
        {
            let (s, c) = deg.to_radians().sin_cos();
            assert_eq!(g.aligned(0, 3.0 * c, 3.0 * s, cos2), inside, "{deg}°");
        }
        // At 90° of tolerance, everything on the level line's side.
        assert!(g.aligned(0, -1.0, 5.0, 0.0) && !g.aligned(0, 1.0, 5.0, 0.0));
    }

    #[test]
    fn a_straight_edge_is_one_segment_along_it() {
        let (w, h) = (160, 120);
        for deg in [0.0f64, 17.0, 45.0, 80.0, 120.0] {
            let a = deg.to_radians();
            let img = edge(w, h, 80.0, 60.0, a);
            let mut det = SegmentDetector::new(SegmentParams::default());
            let mut out = Vec::new();
            det.detect(&mat(&img, w, h), &mut out).unwrap();
            let long: Vec<_> = out
                .iter()
                .filter(|s| (s[2] - s[0]).hypot(s[3] - s[1]) > 40.0)
                .collect();
            assert_eq!(long.len(), 1, "{deg}°: {out:?}");
            let s = long[0];
            let got = f64::from(s[3] - s[1]).atan2(f64::from(s[2] - s[0]));
            // Undirected angle difference.
            let mut d = (got - a).rem_euclid(std::f64::consts::PI);
            if d > std::f64::consts::FRAC_PI_2 {
                d = std::f64::consts::PI - d;
            }
            assert!(d.to_degrees() < 0.5, "{deg}°: got {:.2}°", got.to_degrees());
            // The midpoint lies on the edge (the ramp's centre, within half a pixel).
            let (mx, my) = (0.5 * f64::from(s[0] + s[2]), 0.5 * f64::from(s[1] + s[3]));
            let dist = -(mx - 80.0) * a.sin() + (my - 60.0) * a.cos();
            assert!(
                dist.abs() < 0.75,
                "{deg}°: midpoint {dist:.2} px off the edge"
            );
        }
    }

    #[test]
    fn an_axis_aligned_edge_is_located_to_a_fraction_of_a_pixel() {
        // A one-pixel ramp centred at e = k + δ has samples 0, ½ − δ, 1, 1 (δ ≤ ½) around it; their
        // central differences (the Sobel derivative across an axis-aligned edge) are (½ − δ)/2, ½
        // and (½ + δ)/2, and the parabola through those three peaks at k + δ exactly. What is
        // left is the 8-bit rounding of the ramp: half a grey level of the 160-level step moves a
        // sample by 1/320 of the step, and so the vertex by less than 0.01 px.
        let (w, h) = (160, 120);
        let mut det = SegmentDetector::new(SegmentParams::default());
        let mut out = Vec::new();
        for frac in [0.0f64, 0.2, 0.5, 0.7] {
            for vertical in [false, true] {
                let (x0, y0) = (80.0 + frac, 60.0 + frac);
                let angle = if vertical {
                    std::f64::consts::FRAC_PI_2
                } else {
                    0.0
                };
                let img = edge(w, h, x0, y0, angle);
                det.detect(&mat(&img, w, h), &mut out).unwrap();
                let s = out
                    .iter()
                    .find(|s| (s[2] - s[0]).hypot(s[3] - s[1]) > 40.0)
                    .unwrap_or_else(|| panic!("no segment: {out:?}"));
                let (got, want) = if vertical {
                    (0.5 * f64::from(s[0] + s[2]), x0)
                } else {
                    (0.5 * f64::from(s[1] + s[3]), y0)
                };
                assert!(
                    (got - want).abs() < 0.01,
                    "edge at {want} ({}): segment at {got:.4}",
                    if vertical { "vertical" } else { "horizontal" }
                );
            }
        }
    }

    #[test]
    fn a_flat_or_noisy_image_has_no_long_segment() {
        let (w, h) = (64, 48);
        let mut det = SegmentDetector::new(SegmentParams::default());
        let mut out = Vec::new();
        det.detect(&mat(&vec![128u8; w * h], w, h), &mut out)
            .unwrap();
        assert!(out.is_empty());
        // A checkerboard of single pixels: every orientation, no straight region.
        let img: Vec<u8> = (0..w * h)
            .map(|i| if (i % w + i / w) % 2 == 0 { 0 } else { 255 })
            .collect();
        det.detect(&mat(&img, w, h), &mut out).unwrap();
        assert!(
            out.iter().all(|s| (s[2] - s[0]).hypot(s[3] - s[1]) < 16.0),
            "{out:?}"
        );
        // Too small an image: nothing, no panic.
        det.detect(&mat(&[0u8; 4], 2, 2), &mut out).unwrap();
        assert!(out.is_empty());
    }
}
