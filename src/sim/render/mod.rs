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
//! Clutter ([`crate::sim::scene::Clutter`]), exposure drift ([`crate::sim::scene::Exposure`]), vibration
//! ([`crate::sim::scene::Vibration`], [`Renderer::with_vibration`]) and lens distortion
//! ([`CameraParams::k1`] …) are all off by default; off, the frames are bit for bit those of the
//! renderer before they existed.
//!
//! Speed: each row's ray geometry (the three candidate hits, the nearest, the hit point, the lighting
//! phase, the floor clutter, the quantisation) is computed in branch-free loops the compiler vectorises,
//! with the very IEEE operations a ray cast alone performs (no libm calls: rounding and truncation by
//! the exact 1.5·2²³ trick), then each pixel is shaded (texture lookups, wall layout through a span
//! table); the threads take blocks of rows from a shared queue, in two passes (shading, then
//! anti-aliasing). A pixel is computed the same way whatever the number of threads: the frames are
//! byte-identical.
//!
//! Ground truth ([`Renderer::hit_at`], [`Renderer::depth_map`], and their `_frame` forms for a
//! vibrating camera) takes pixel coordinates of the rendered image: with a distorting lens, the
//! distorted image.
//!
//! This module owns the [`Renderer`] (its precomputation and the two-pass frame loop); the pieces are
//! `texture` (value-noise lattices, ceiling lights, floor tiles), `layout` (what covers each point of a
//! wall), `lens` (the distorting lens's inverse on a grid), `view` (the per-frame constants: pose,
//! exposure, noise selection, jitter, rays), `rows` (the shading pass), `antialias` (the supersampling
//! pass), `truth` ([`Hit`], [`Renderer::hit_at`], [`Renderer::depth_map`]) and `exact` (libm-free
//! rounding).

mod antialias;
mod exact;
mod layout;
mod lens;
mod rows;
mod texture;
mod truth;
mod view;

use std::f32::consts::TAU;

use rand::RngExt;
use rand_distr::StandardNormal;

use crate::sim::random::{mix64, seeded};
use crate::sim::scene::{CorridorScene, Side, Vibration};
use crate::vision::camera::{CameraModel, CameraParams, RobotPose};
use crate::vision::{GrayImage, VisionError};

use layout::WallMap;
use lens::LensGrid;
use rows::{RowJob, RowScratch};
use texture::{Lattice, Lights, TilesF};
pub use truth::{Hit, HitKind, Material};
pub use view::Jitter;

/// The renderer: a scene and a camera with precomputed ray geometry and textures.
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: CorridorScene,
    camera: CameraModel,
    vibration: Vibration,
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
        let mut rng = seeded(seed ^ 0x006E_6F69_7365);
        let noise = (0..NOISE_TABLE)
            .map(|_| (rng.sample::<f64, _>(StandardNormal) * scene.noise_sigma) as f32)
            .collect();
        let cl = &scene.clutter;
        let wall_maps = [Side::Left, Side::Right].map(|side| WallMap::for_side(scene, side));
        let lights = Lights::new(scene);
        let tiles = TilesF::new(scene);
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 4);
        Ok(Renderer {
            scene: scene.clone(),
            vibration: Vibration::default(),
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
    pub fn with_vibration(mut self, vibration: &Vibration) -> Result<Renderer, VisionError> {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn renderer(scene: &CorridorScene) -> Renderer {
        Renderer::new(scene, &CameraParams::default()).unwrap()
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
