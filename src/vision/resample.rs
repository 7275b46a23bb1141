//! Image reduction by area averaging: OpenCV's `INTER_AREA` for reductions, separable, with its
//! weight tables kept between frames.
//!
//! Each output pixel is the mean of the input over the rectangle it covers, input pixels cut by
//! the rectangle's edges counting by the fraction inside. That mean is separable (the overlap of a
//! rectangle with a pixel is the product of the overlaps of their sides), so the reduction is a
//! vertical pass (contiguous rows, vectorised by the compiler) then a horizontal one, each with a
//! table of a few taps per output; a reduction by exactly 4 : 3 both ways (640×480 → 480×360) is
//! the same sums in integers, bit for bit. Why not OpenCV's: at a non-integer factor (640 → 480, the
//! vanishing point's working width) its generic area path is several times slower for the same
//! pixels on this project's machines.

/// One output coordinate's inputs: the first, and where its weights start in the weight table.
#[derive(Debug, Clone, Copy, Default)]
struct Tap {
    first: usize,
    count: usize,
    at: usize,
}

/// The taps of reducing `n` inputs to `m` outputs (1 ≤ m ≤ n), and their weights (each output's
/// sum to 1).
fn taps(n: usize, m: usize, taps: &mut Vec<Tap>, weights: &mut Vec<f32>) {
    taps.clear();
    weights.clear();
    let f = n as f64 / m as f64;
    for o in 0..m {
        let (lo, hi) = (o as f64 * f, ((o + 1) as f64 * f).min(n as f64));
        let at = weights.len();
        let mut first = None;
        for i in (lo.floor() as usize)..(hi.ceil() as usize).min(n) {
            // Slivers of float rounding at the ends are no overlap.
            let overlap = hi.min((i + 1) as f64) - lo.max(i as f64);
            if overlap > 1e-9 {
                first.get_or_insert(i);
                weights.push((overlap / f) as f32);
            }
        }
        taps.push(Tap {
            first: first.unwrap_or(0),
            count: weights.len() - at,
            at,
        });
    }
}

/// The reduction by exactly 4 : 3 both ways (640×480 → 480×360: the vanishing point's working
/// size for the usual camera), in integers. Output k of every three reads inputs k and k + 1 of
/// every four, with weights (3, 1), (2, 2) or (1, 3) quarters, so every sum is a whole number of
/// sixteenths: exact both in u16 and in the general path's f32 (under 2¹² · 16 < 2²⁴), and
/// ⌊S/16 + ½⌋ = (S + 8) >> 4 gives its bits. Each pass is a fixed pattern with no tap table,
/// which the compiler vectorises.
fn reduce_4_3(src: &[u8], w: usize, row: &mut [u16], out: &mut [u8], ow: usize) {
    const QUARTERS: [(u16, u16); 3] = [(3, 1), (2, 2), (1, 3)];
    for (oy, o) in out.chunks_exact_mut(ow).enumerate() {
        let (q, k) = (oy / 3, oy % 3);
        let y0 = 4 * q + k;
        let (Some(r0), Some(r1)) = (
            src.get(y0 * w..(y0 + 1) * w),
            src.get((y0 + 1) * w..(y0 + 2) * w),
        ) else {
            return;
        };
        let (a, b) = QUARTERS[k];
        for ((v, &p), &n) in row.iter_mut().zip(r0).zip(r1) {
            *v = a * u16::from(p) + b * u16::from(n);
        }
        for (o3, v) in o.chunks_exact_mut(3).zip(row.chunks_exact(4)) {
            o3[0] = ((3 * v[0] + v[1] + 8) >> 4) as u8;
            o3[1] = ((2 * v[1] + 2 * v[2] + 8) >> 4) as u8;
            o3[2] = ((v[2] + 3 * v[3] + 8) >> 4) as u8;
        }
    }
}

/// A reducer that keeps its tables and buffers for the last size it was asked for.
#[derive(Debug, Default)]
pub struct AreaResampler {
    size: (usize, usize, usize, usize),
    xs: Vec<Tap>,
    xw: Vec<f32>,
    ys: Vec<Tap>,
    yw: Vec<f32>,
    /// The horizontal taps as four weights each, when no output needs more.
    x4: Vec<(u32, [f32; 4])>,
    /// The horizontal taps as two weights each, when no output needs more (a reduction by at most
    /// 2: 640 → 480 is one).
    x2: Vec<(u32, [f32; 2])>,
    row: Vec<f32>,
    /// One row's vertical sums in quarters (the 4 : 3 reduction).
    row16: Vec<u16>,
    out: Vec<u8>,
}

impl AreaResampler {
    /// The `w`×`h` 8-bit image `src` (row-major, no padding) reduced to `ow`×`oh`, row-major.
    /// Sizes are clamped: the output is at least 1×1 and at most the input's size, and an input of
    /// the wrong length (or empty) gives an empty output.
    pub fn reduce(&mut self, src: &[u8], w: usize, h: usize, ow: usize, oh: usize) -> &[u8] {
        if w == 0 || h == 0 || src.len() != w * h {
            self.out.clear();
            return &self.out;
        }
        let (ow, oh) = (ow.clamp(1, w), oh.clamp(1, h));
        // Exactly 4 : 3 needs no tap tables.
        if w.is_multiple_of(4) && h.is_multiple_of(4) && (ow, oh) == (w / 4 * 3, h / 4 * 3) {
            self.out.clear();
            self.out.resize(ow * oh, 0);
            self.row16.clear();
            self.row16.resize(w, 0);
            reduce_4_3(src, w, &mut self.row16, &mut self.out, ow);
            return &self.out;
        }
        if self.size != (w, h, ow, oh) {
            taps(w, ow, &mut self.xs, &mut self.xw);
            taps(h, oh, &mut self.ys, &mut self.yw);
            self.size = (w, h, ow, oh);
            self.x4.clear();
            self.x2.clear();
            if self.xs.iter().all(|t| t.count <= 2) {
                for t in &self.xs {
                    let mut ws = [0.0f32; 2];
                    ws[..t.count].copy_from_slice(&self.xw[t.at..t.at + t.count]);
                    self.x2.push((t.first as u32, ws));
                }
            }
            if self.xs.iter().all(|t| t.count <= 4) {
                for t in &self.xs {
                    let mut ws = [0.0f32; 4];
                    ws[..t.count].copy_from_slice(&self.xw[t.at..t.at + t.count]);
                    self.x4.push((t.first as u32, ws));
                }
            }
        }
        self.row.clear();
        self.row.resize(w + 4, 0.0);
        self.out.clear();
        self.out.resize(ow * oh, 0);
        for (oy, t) in self.ys.iter().enumerate() {
            // Vertical: the output row's band of input rows, weighted. A band of one or two rows
            // is one pass (0 + a = a exactly, so the same bits as accumulating from zero).
            let row = |k: usize| &src[(t.first + k) * w..(t.first + k + 1) * w];
            match t.count {
                1 => {
                    let (w0, r0) = (self.yw[t.at], row(0));
                    for (acc, &p) in self.row[..w].iter_mut().zip(r0) {
                        *acc = w0 * f32::from(p);
                    }
                }
                2 => {
                    let (w0, w1, r0, r1) = (self.yw[t.at], self.yw[t.at + 1], row(0), row(1));
                    for ((acc, &p), &q) in self.row[..w].iter_mut().zip(r0).zip(r1) {
                        *acc = w0 * f32::from(p) + w1 * f32::from(q);
                    }
                }
                _ => {
                    self.row.iter_mut().for_each(|v| *v = 0.0);
                    for k in 0..t.count {
                        let wy = self.yw[t.at + k];
                        for (acc, &p) in self.row[..w].iter_mut().zip(row(k)) {
                            *acc += wy * f32::from(p);
                        }
                    }
                }
            }
            // Horizontal: each output pixel's few columns (a fixed four when that suffices, so
            // the inner loop unrolls; the row is padded for it).
            let out = &mut self.out[oy * ow..(oy + 1) * ow];
            if self.x2.len() == ow {
                // Two taps: the four-tap sum's last two products are +0, which change nothing.
                let row = &self.row[..];
                for (o, &(first, ws)) in out.iter_mut().zip(&self.x2) {
                    let Some(vs) = row.get(first as usize..first as usize + 2) else {
                        continue;
                    };
                    *o = (ws[0] * vs[0] + ws[1] * vs[1] + 0.5) as u8;
                }
            } else if self.x4.len() == ow {
                let row = &self.row[..];
                for (o, &(first, ws)) in out.iter_mut().zip(&self.x4) {
                    let Some(vs) = row.get(first as usize..first as usize + 4) else {
                        continue;
                    };
                    let v = ws[0] * vs[0] + ws[1] * vs[1] + ws[2] * vs[2] + ws[3] * vs[3];
                    // v ≥ 0; `as` saturates at 255.
                    *o = (v + 0.5) as u8;
                }
            } else {
                for (o, tx) in out.iter_mut().zip(&self.xs) {
                    let ws = &self.xw[tx.at..tx.at + tx.count];
                    let vs = &self.row[tx.first..tx.first + tx.count];
                    let v: f32 = ws.iter().zip(vs).map(|(a, b)| a * b).sum();
                    *o = (v + 0.5) as u8;
                }
            }
        }
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Mat, Size};
    use opencv::imgproc;
    use opencv::prelude::*;

    /// A deterministic pseudo-random image with edges and texture.
    fn image(w: usize, h: usize, seed: u32) -> Vec<u8> {
        let mut s = seed.wrapping_mul(2_654_435_761).max(1);
        (0..w * h)
            .map(|i| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                let (x, y) = (i % w, i / w);
                let base = if (x / 7 + y / 5) % 2 == 0 { 60 } else { 190 };
                (base + (s % 50) as i32 - 25).clamp(0, 255) as u8
            })
            .collect()
    }

    #[test]
    fn it_matches_opencv_area_averaging() {
        let mut r = AreaResampler::default();
        for (w, h, ow, oh, seed) in [
            (640, 480, 480, 360, 1),
            (640, 480, 320, 240, 2),
            (333, 201, 100, 77, 3),
            (97, 61, 96, 60, 4),
            (50, 40, 50, 40, 5),
            (1000, 10, 7, 3, 6),
        ] {
            let src = image(w, h, seed);
            let got = r.reduce(&src, w, h, ow, oh).to_vec();
            let m = Mat::new_rows_cols_with_data(h as i32, w as i32, &src).unwrap();
            let mut want = Mat::default();
            imgproc::resize(
                &m,
                &mut want,
                Size::new(ow as i32, oh as i32),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )
            .unwrap();
            let want = want.data_bytes().unwrap();
            assert_eq!(got.len(), want.len());
            // Both round the same mean; float summation order may move a value at .5 by one.
            let worst = got
                .iter()
                .zip(want)
                .map(|(a, b)| (i32::from(*a) - i32::from(*b)).abs())
                .max()
                .unwrap();
            assert!(worst <= 1, "{w}×{h} → {ow}×{oh}: off by {worst}");
        }
    }

    /// The reduction written out plainly: every output the sum, from zero, of its inputs' weighted
    /// vertical sums, each also from zero, in tap order.
    fn plain(src: &[u8], w: usize, h: usize, ow: usize, oh: usize) -> Vec<u8> {
        let (mut xs, mut xw, mut ys, mut yw) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        taps(w, ow, &mut xs, &mut xw);
        taps(h, oh, &mut ys, &mut yw);
        let mut out = Vec::new();
        for ty in &ys {
            let mut row = vec![0.0f32; w];
            for k in 0..ty.count {
                for (x, acc) in row.iter_mut().enumerate() {
                    *acc += yw[ty.at + k] * f32::from(src[(ty.first + k) * w + x]);
                }
            }
            for tx in &xs {
                let mut v = 0.0f32;
                for k in 0..tx.count {
                    v += xw[tx.at + k] * row[tx.first + k];
                }
                out.push((v + 0.5) as u8);
            }
        }
        out
    }

    #[test]
    fn every_path_gives_the_bits_of_the_plain_sum() {
        let mut r = AreaResampler::default();
        // Exactly 4 : 3 both ways (640 → 480, 16 → 12: the integer path), 4 : 3 across only
        // (12 → 9 by 10 → 7), two taps a side (100 → 51), four (640 → 200: three taps), and more
        // (1000 → 7).
        for (w, h, ow, oh, seed) in [
            (640, 480, 480, 360, 7),
            (16, 12, 12, 9, 11),
            (12, 10, 9, 7, 12),
            (100, 90, 51, 46, 8),
            (640, 480, 200, 150, 9),
            (1000, 10, 7, 3, 10),
        ] {
            let src = image(w, h, seed);
            assert_eq!(
                r.reduce(&src, w, h, ow, oh),
                &plain(&src, w, h, ow, oh)[..],
                "{w}×{h} → {ow}×{oh}"
            );
        }
    }

    #[test]
    fn a_uniform_image_stays_uniform_and_bad_input_gives_nothing() {
        let mut r = AreaResampler::default();
        let out = r.reduce(&[77u8; 640 * 480], 640, 480, 480, 360).to_vec();
        assert!(out.iter().all(|&v| v == 77));
        assert!(r.reduce(&[1, 2, 3], 2, 2, 1, 1).is_empty());
        assert!(r.reduce(&[], 0, 0, 1, 1).is_empty());
        // Upscaling is clamped to the input's size: a copy.
        assert_eq!(r.reduce(&[5, 6, 7, 8], 2, 2, 4, 4), &[5, 6, 7, 8]);
    }
}
