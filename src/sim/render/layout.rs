//! One wall's layout: what covers each point of it (an open door, a door frame, the skirting, a poster,
//! a textured or plain section), found through spans between every feature edge and a coarse grid
//! along the corridor, so that the pixel loop classifies a wall hit in a few comparisons.

use crate::sim::scene::{CorridorScene, Side, Surface};

/// A wall's surface at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum WallHit {
    Door,
    Frame,
    Skirting,
    Poster(f32),
    Wall(bool),
}

/// Something on a wall over a stretch of y.
#[derive(Debug, Clone, Copy)]
pub(super) enum Feature {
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
    pub(super) fn bounds(&self) -> (f64, f64) {
        match *self {
            Feature::Door { c, half, .. } | Feature::Frame { c, half, .. } => (c - half, c + half),
            Feature::Poster { y0, y1, .. } | Feature::Section { y0, y1, .. } => (y0, y1),
        }
    }
    pub(super) fn rank(&self) -> u8 {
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
pub(super) struct Span {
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
pub(super) struct WallMap {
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
    pub(super) const EPS: f64 = 1e-6;
    pub(super) const CELL: f64 = 0.25;

    pub(super) fn new(mut feats: Vec<Feature>, length: f64, skirting_top: f64) -> WallMap {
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

    /// The layout of wall `side` of `scene`: its sections, doors (and their frames), posters and
    /// skirting.
    pub(super) fn for_side(scene: &CorridorScene, side: Side) -> WallMap {
        let cl = &scene.clutter;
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
    }

    #[inline]
    pub(super) fn classify(&self, y: f64, z: f64) -> WallHit {
        let mut hint = usize::MAX;
        self.classify_near(y, z, &mut hint)
    }

    /// [`WallMap::classify`] starting from span `hint` (the previous pixel's), which it updates.
    #[inline(always)]
    pub(super) fn classify_near(&self, y: f64, z: f64, hint: &mut usize) -> WallHit {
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
