//! The tracking itself: each window's crop pyramid, pyramidal Lucas–Kanade with the forward–backward
//! check and the median flow, and the top-up with textured Shi–Tomasi corners.

use opencv::core::{Mat, Point2f, Size, TermCriteria, Vector};
use opencv::{imgproc, video};

use crate::vision::{GrayImage, VisionError};

use super::{FlowEstimate, FlowStatus, FlowTracker, Track, TrackWindow};

impl FlowTracker {
    /// Builds each window's crop pyramid of `img` (with derivatives, copied: no reference to `img` kept).
    pub(super) fn build_pyramids(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let mat = img.as_mat()?;
        for w in &mut self.windows {
            let crop = Mat::roi(&mat, w.crop).map_err(VisionError::cv("flow: crop"))?;
            video::build_optical_flow_pyramid(
                &crop,
                &mut w.cur_pyr,
                self.win,
                self.params.lk_levels as i32,
                true,
                opencv::core::BORDER_REFLECT_101,
                opencv::core::BORDER_CONSTANT,
                false,
            )
            .map_err(VisionError::cv("flow: pyramid"))?;
        }
        Ok(())
    }

    /// LK from the previous to the current pyramids in both windows; fills the windows' results.
    pub(super) fn track(
        &mut self,
        dt: f64,
        est: &mut FlowEstimate,
    ) -> Result<FlowStatus, VisionError> {
        let p = &self.params;
        let fb = p.max_fb_error_px * self.scale;
        let (win, criteria) = (self.win, self.criteria);
        let back_levels = p.lk_back_levels.min(p.lk_levels);
        let mut all_ok = true;
        let mut retracked = 0;
        for (w, out) in self.windows.iter_mut().zip(est.windows.iter_mut()) {
            w.flows.clear();
            if !w.pts.is_empty() {
                let (n, nt) = (w.pts.len(), w.tracked());
                // Features tracked over the last interval start from their own last displacement
                // (constant velocity), so a shallow pyramid finds them; new ones have only the
                // window's last median flow to start from (fast turns move tens of pixels) and
                // search the whole pyramid. A window whose tracked features mostly fail from their
                // prediction (a sudden turn) has them searched again with the whole pyramid.
                let shallow = p.lk_tracked_levels.min(p.lk_levels);
                w.initial_guesses(0..n, dt);
                w.forward(0..nt, (win, criteria, shallow))?;
                w.forward(nt..n, (win, criteria, p.lk_levels))?;
                let kept = w.backward_check((win, criteria, back_levels), dt, fb)?;
                if shallow < p.lk_levels && 2 * kept < nt {
                    retracked += 1;
                    w.initial_guesses(0..nt, dt);
                    w.forward(0..nt, (win, criteria, p.lk_levels))?;
                    w.backward_check((win, criteria, back_levels), dt, fb)?;
                }
                w.keep_good(dt);
            }
            out.tracks = w.flows.len() as u32;
            if w.flows.len() >= 3 {
                w.predicted_px_s = median(&mut w.flows);
            } else {
                w.predicted_px_s = 0.0;
            }
            if w.flows.len() >= p.min_tracks as usize {
                let med = median(&mut w.flows);
                for v in w.flows.iter_mut() {
                    *v = (*v - med).abs();
                }
                out.flow_px_s = Some(med);
                out.spread_px_s = median(&mut w.flows);
            } else {
                all_ok = false;
            }
        }
        self.retracked += retracked;
        Ok(if all_ok {
            FlowStatus::Valid
        } else {
            FlowStatus::TooFewTracks
        })
    }

    /// Tops each window up with textured Shi–Tomasi corners (all anew in the baseline mode).
    pub(super) fn detect(&mut self, img: &GrayImage) -> Result<(), VisionError> {
        let p = &self.params;
        let mat = img.as_mat()?;
        let max = p.max_features as usize;
        let min_d = p.min_feature_distance_px * self.scale;
        for w in &mut self.windows {
            if p.redetect_every_frame {
                w.clear_features();
            }
            if w.pts.len() as f64 >= p.redetect_fraction * max as f64 {
                continue;
            }
            let roi = Mat::roi(&mat, w.rect).map_err(VisionError::cv("flow: window"))?;
            imgproc::good_features_to_track(
                &roi,
                &mut w.corners,
                max as i32,
                p.corner_quality,
                min_d,
                &opencv::core::no_array(),
                3,
                false,
                0.04,
            )
            .map_err(VisionError::cv("flow: corners"))?;
            let (dx, dy) = ((w.rect.x - w.crop.x) as f32, (w.rect.y - w.crop.y) as f32);
            for c in w.corners.iter() {
                if w.pts.len() >= max {
                    break;
                }
                let (u, v) = (c.x + w.rect.x as f32, c.y + w.rect.y as f32);
                if patch_std(img, u, v) < p.min_patch_contrast {
                    continue;
                }
                let q = Point2f::new(c.x + dx, c.y + dy);
                let far = w
                    .pts
                    .iter()
                    .all(|o| f64::from((o.x - q.x).hypot(o.y - q.y)) >= min_d);
                if far {
                    w.pts.push(q);
                    self.detected += 1;
                }
            }
        }
        Ok(())
    }
}

impl TrackWindow {
    /// The backward search of every feature from where the forward one ended, started from the
    /// forward tracks' median displacement, and in `good` which features passed both and came back
    /// within `fb` pixels. Returns how many of the tracked ones passed.
    fn backward_check(
        &mut self,
        lk_params: (Size, TermCriteria, u32),
        dt: f64,
        fb: f64,
    ) -> Result<usize, VisionError> {
        let n = self.pts.len();
        // The backward check starts from the forward tracks' median displacement, so a shallow
        // pyramid suffices for it.
        self.flows.clear();
        for i in 0..n {
            if let (Ok(1), Ok(a), Ok(b)) = (self.status.get(i), self.pts.get(i), self.next.get(i)) {
                self.flows.push(f64::from(b.x - a.x));
            }
        }
        let back_shift = if self.flows.is_empty() {
            (self.predicted_px_s * dt) as f32
        } else {
            median(&mut self.flows) as f32
        };
        self.flows.clear();
        self.back.clear();
        for q in self.next.iter() {
            self.back.push(Point2f::new(q.x - back_shift, q.y));
        }
        lk_pass(
            (&self.cur_pyr, &self.prev_pyr),
            &self.next,
            &mut self.back,
            &mut self.back_status,
            &mut self.err,
            lk_params,
            "flow: LK backward",
        )?;
        self.good.clear();
        for i in 0..n {
            let ok = match (
                self.pts.get(i),
                self.back.get(i),
                self.status.get(i),
                self.back_status.get(i),
            ) {
                (Ok(p0), Ok(pb), Ok(s1), Ok(s2)) => {
                    let fb_err = f64::from((pb.x - p0.x).hypot(pb.y - p0.y));
                    s1 != 0 && s2 != 0 && fb_err <= fb
                }
                _ => false,
            };
            self.good.push(ok);
        }
        Ok(self
            .good
            .iter()
            .take(self.tracked())
            .filter(|&&g| g)
            .count())
    }

    /// The good tracks of the last [`Self::backward_check`] into `flows` (pixels per second) and
    /// `tracks`; those still inside the window stay as the tracked features, with their displacement
    /// per second to start the next search from.
    fn keep_good(&mut self, dt: f64) {
        let (ox, oy) = (self.crop.x as f32, self.crop.y as f32);
        let (rx0, ry0) = (
            (self.rect.x - self.crop.x) as f32,
            (self.rect.y - self.crop.y) as f32,
        );
        let (rx1, ry1) = (rx0 + self.rect.width as f32, ry0 + self.rect.height as f32);
        let dtf = dt as f32;
        let mut kept = 0usize;
        self.flows.clear();
        self.next_velocity.clear();
        for i in 0..self.pts.len() {
            let (Some(true), Ok(p0), Ok(p1)) =
                (self.good.get(i).copied(), self.pts.get(i), self.next.get(i))
            else {
                continue;
            };
            self.flows.push(f64::from(p1.x - p0.x) / dt);
            self.tracks.push(Track {
                from: [p0.x + ox, p0.y + oy],
                to: [p1.x + ox, p1.y + oy],
            });
            if p1.x >= rx0 && p1.x < rx1 && p1.y >= ry0 && p1.y < ry1 {
                // `kept` ≤ i: this overwrites a feature already read.
                let _ = self.pts.set(kept, p1);
                self.next_velocity
                    .push([(p1.x - p0.x) / dtf, (p1.y - p0.y) / dtf]);
                kept += 1;
            }
        }
        while self.pts.len() > kept {
            let _ = self.pts.remove(self.pts.len() - 1);
        }
        std::mem::swap(&mut self.velocity, &mut self.next_velocity);
    }

    /// Where the forward search of the features in `range` starts, into their places in `next` (and
    /// `next`, `status` sized to the features first): each tracked feature moved on by its own last
    /// velocity over `dt`, the others by the window's last median flow.
    fn initial_guesses(&mut self, range: std::ops::Range<usize>, dt: f64) {
        let shift = (self.predicted_px_s * dt) as f32;
        let dtf = dt as f32;
        let n = self.pts.len();
        if self.next.len() != n || self.status.len() != n {
            self.next.clear();
            self.status.clear();
            for _ in 0..n {
                self.next.push(Point2f::default());
                self.status.push(0);
            }
        }
        for i in range {
            let Ok(q) = self.pts.get(i) else {
                break;
            };
            let g = match self.velocity.get(i) {
                Some(&[vx, vy]) => Point2f::new(q.x + vx * dtf, q.y + vy * dtf),
                None => Point2f::new(q.x + shift, q.y),
            };
            let _ = self.next.set(i, g);
        }
    }

    /// The forward search of the features in `range` at its own pyramid depth (`lk_params`), from
    /// [`Self::initial_guesses`]; the results go to their places in `next` and `status`.
    fn forward(
        &mut self,
        range: std::ops::Range<usize>,
        lk_params: (Size, TermCriteria, u32),
    ) -> Result<(), VisionError> {
        if range.is_empty() {
            return Ok(());
        }
        if range.start == 0 && range.end >= self.pts.len() {
            return lk_pass(
                (&self.prev_pyr, &self.cur_pyr),
                &self.pts,
                &mut self.next,
                &mut self.status,
                &mut self.err,
                lk_params,
                "flow: LK forward",
            );
        }
        self.sub_pts.clear();
        self.sub_next.clear();
        for i in range.clone() {
            let (Ok(a), Ok(b)) = (self.pts.get(i), self.next.get(i)) else {
                return Err(VisionError::Invalid("flow: feature buffers differ".into()));
            };
            self.sub_pts.push(a);
            self.sub_next.push(b);
        }
        lk_pass(
            (&self.prev_pyr, &self.cur_pyr),
            &self.sub_pts,
            &mut self.sub_next,
            &mut self.sub_status,
            &mut self.err,
            lk_params,
            "flow: LK forward",
        )?;
        for (j, i) in range.enumerate() {
            if let (Ok(b), Ok(st)) = (self.sub_next.get(j), self.sub_status.get(j)) {
                let _ = self.next.set(i, b);
                let _ = self.status.set(i, st);
            }
        }
        Ok(())
    }
}

/// One pyramidal Lucas–Kanade pass from `pyr.0` to `pyr.1`, starting from `next`, with `levels`
/// pyramid levels above the base.
fn lk_pass(
    pyr: (&Vector<Mat>, &Vector<Mat>),
    pts: &Vector<Point2f>,
    next: &mut Vector<Point2f>,
    status: &mut Vector<u8>,
    err: &mut Vector<f32>,
    (win, criteria, levels): (Size, TermCriteria, u32),
    what: &'static str,
) -> Result<(), VisionError> {
    video::calc_optical_flow_pyr_lk(
        pyr.0,
        pyr.1,
        pts,
        next,
        status,
        err,
        win,
        levels as i32,
        criteria,
        video::OPTFLOW_USE_INITIAL_FLOW,
        1e-4,
    )
    .map_err(VisionError::cv(what))
}

/// Standard deviation of the 7×7 patch around (u, v); 0 outside the image.
fn patch_std(img: &GrayImage, u: f32, v: f32) -> f64 {
    let (uc, vc) = (u.round() as isize, v.round() as isize);
    let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
    for dv in -3..=3 {
        for du in -3..=3 {
            let (x, y) = (uc + du, vc + dv);
            if x < 0 || y < 0 {
                continue;
            }
            if let Some(g) = img.get(x as usize, y as usize) {
                let g = f64::from(g);
                s += g;
                s2 += g * g;
                n += 1.0;
            }
        }
    }
    if n < 2.0 {
        return 0.0;
    }
    let mean = s / n;
    (s2 / n - mean * mean).max(0.0).sqrt()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_contrast_separates_texture_from_flat() {
        let flat = GrayImage::filled(20, 20, 100);
        assert_eq!(patch_std(&flat, 10.0, 10.0), 0.0);
        let checker = GrayImage::new(
            20,
            20,
            (0..400)
                .map(|i| if (i % 20 + i / 20) % 2 == 0 { 0 } else { 200 })
                .collect(),
        )
        .unwrap();
        assert!((patch_std(&checker, 10.0, 10.0) - 100.0).abs() < 2.1);
    }
}
