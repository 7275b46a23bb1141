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
        let mut all_ok = true;
        let mut retracked = 0;
        for (w, out) in self.windows.iter_mut().zip(est.windows.iter_mut()) {
            w.flows.clear();
            if !w.pts.is_empty() {
                let n = w.pts.len();
                let nt = w.tracked.min(n).min(w.velocity.len());
                // Features tracked over the last interval start from their own last displacement
                // (constant velocity), so a shallow pyramid finds them; new ones have only the
                // window's last median flow to start from (fast turns move tens of pixels) and
                // search the whole pyramid. A window whose tracked features mostly fail from their
                // prediction (a sudden turn) is tracked again with the whole pyramid.
                let shallow = nt > 0 && p.lk_tracked_levels < p.lk_levels;
                for attempt in 0..2 {
                    let tracked_levels = if attempt == 0 && shallow {
                        p.lk_tracked_levels
                    } else {
                        p.lk_levels
                    };
                    w.initial_guesses(nt, dt);
                    w.status.clear();
                    for _ in 0..n {
                        w.status.push(0);
                    }
                    if tracked_levels == p.lk_levels {
                        lk(
                            (&w.prev_pyr, &w.cur_pyr),
                            &w.pts,
                            &mut w.next,
                            &mut w.status,
                            &mut w.err,
                            (win, criteria, p.lk_levels),
                            "flow: LK forward",
                        )?;
                    } else {
                        for (range, levels) in [(0..nt, tracked_levels), (nt..n, p.lk_levels)] {
                            w.forward_group(range, (win, criteria, levels))?;
                        }
                    }
                    // The backward check starts from the forward tracks' median displacement, so a
                    // shallow pyramid suffices for it.
                    w.flows.clear();
                    for i in 0..n {
                        if let (Ok(1), Ok(a), Ok(b)) =
                            (w.status.get(i), w.pts.get(i), w.next.get(i))
                        {
                            w.flows.push(f64::from(b.x - a.x));
                        }
                    }
                    let back_shift = if w.flows.is_empty() {
                        (w.predicted_px_s * dt) as f32
                    } else {
                        median(&mut w.flows) as f32
                    };
                    w.flows.clear();
                    w.back.clear();
                    for q in w.next.iter() {
                        w.back.push(Point2f::new(q.x - back_shift, q.y));
                    }
                    lk(
                        (&w.cur_pyr, &w.prev_pyr),
                        &w.next,
                        &mut w.back,
                        &mut w.back_status,
                        &mut w.err,
                        (win, criteria, p.lk_back_levels.min(p.lk_levels)),
                        "flow: LK backward",
                    )?;
                    w.good.clear();
                    for i in 0..n {
                        let (Ok(p0), Ok(pb), Ok(s1), Ok(s2)) = (
                            w.pts.get(i),
                            w.back.get(i),
                            w.status.get(i),
                            w.back_status.get(i),
                        ) else {
                            w.good.push(false);
                            continue;
                        };
                        let fb_err = f64::from((pb.x - p0.x).hypot(pb.y - p0.y));
                        w.good.push(s1 != 0 && s2 != 0 && fb_err <= fb);
                    }
                    let kept_tracked = w.good[..nt].iter().filter(|&&g| g).count();
                    if !(attempt == 0 && shallow && 2 * kept_tracked < nt) {
                        break;
                    }
                    retracked += 1;
                }
                let (ox, oy) = (w.crop.x as f32, w.crop.y as f32);
                let (rx0, ry0) = ((w.rect.x - w.crop.x) as f32, (w.rect.y - w.crop.y) as f32);
                let (rx1, ry1) = (rx0 + w.rect.width as f32, ry0 + w.rect.height as f32);
                let dtf = dt as f32;
                let mut kept = 0usize;
                w.next_velocity.clear();
                for i in 0..n {
                    let (Some(true), Ok(p0), Ok(p1)) =
                        (w.good.get(i).copied(), w.pts.get(i), w.next.get(i))
                    else {
                        continue;
                    };
                    w.flows.push(f64::from(p1.x - p0.x) / dt);
                    w.tracks.push(Track {
                        from: [p0.x + ox, p0.y + oy],
                        to: [p1.x + ox, p1.y + oy],
                    });
                    // Keep features still inside the window for the next frame, with their
                    // displacement to start from.
                    if p1.x >= rx0 && p1.x < rx1 && p1.y >= ry0 && p1.y < ry1 {
                        let _ = w.pts.set(kept, p1);
                        w.next_velocity
                            .push([(p1.x - p0.x) / dtf, (p1.y - p0.y) / dtf]);
                        kept += 1;
                    }
                }
                while w.pts.len() > kept {
                    let _ = w.pts.remove(w.pts.len() - 1);
                }
                std::mem::swap(&mut w.velocity, &mut w.next_velocity);
                w.tracked = kept;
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
    /// Where the forward search starts: each of the first `tracked` features moved on by its own
    /// last velocity over `dt`, the others by the window's last median flow.
    fn initial_guesses(&mut self, tracked: usize, dt: f64) {
        let shift = (self.predicted_px_s * dt) as f32;
        let dtf = dt as f32;
        self.next.clear();
        for (i, q) in self.pts.iter().enumerate() {
            let g = match self.velocity.get(i) {
                Some(&[vx, vy]) if i < tracked => Point2f::new(q.x + vx * dtf, q.y + vy * dtf),
                _ => Point2f::new(q.x + shift, q.y),
            };
            self.next.push(g);
        }
    }

    /// The forward pass of the features in `range` alone, at its own pyramid depth; their results
    /// go to their places in `next` and `status`.
    fn forward_group(
        &mut self,
        range: std::ops::Range<usize>,
        lk_params: (Size, TermCriteria, u32),
    ) -> Result<(), VisionError> {
        if range.is_empty() {
            return Ok(());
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
        lk(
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
fn lk(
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
