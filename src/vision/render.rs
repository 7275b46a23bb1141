//! A deterministic ray-cast renderer of a [`CorridorScene`] through the pinhole [`CameraModel`], with ground
//! truth (the surface hit and its depth along the optical axis).
//!
//! Everything is a pure function of (scene, camera, pose, noise key): textures are hash-based value noise
//! precomputed on lattices fixed to the walls and floor (so image motion is real optical flow); sensor noise
//! is drawn from a seeded table. Per-row and per-column ray geometry is precomputed; pixels where the surface
//! changes (floor–wall boundary, door gaps, ceiling) are re-rendered with 2×2 supersampling, so edges are
//! anti-aliased as in a real camera.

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
    data: Vec<f32>,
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
        let mut data = Vec::with_capacity(nu * nv);
        for j in 0..nv {
            for i in 0..nu {
                let v = 0.45 * octave(1, i, j, 1)
                    + 0.35 * octave(2, i, j, 3)
                    + 0.30 * octave(3, i, j, 9);
                data.push(v.clamp(-1.0, 1.0));
            }
        }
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
        let k = iv * self.nu + iu;
        match (
            self.data.get(k..k + 2),
            self.data.get(k + self.nu..k + self.nu + 2),
        ) {
            (Some(r0), Some(r1)) => {
                let top = r0[0] + a * (r0[1] - r0[0]);
                let bot = r1[0] + a * (r1[1] - r1[0]);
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
}

/// Sine and cosine of the pose's heading and its position, in f32 for the pixel loop.
#[derive(Clone, Copy)]
struct PoseF {
    x: f32,
    y: f32,
    st: f32,
    ct: f32,
}

/// The renderer: a scene and a camera with precomputed ray geometry and textures.
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: CorridorScene,
    camera: CameraModel,
    col_rx: Vec<f32>,
    row_fwd: Vec<f32>,
    row_up: Vec<f32>,
    walls: [Lattice; 2],
    floor: Lattice,
    light: Vec<f32>,
    noise: Vec<f32>,
}

const LIGHT_TABLE: usize = 1024;
const NOISE_TABLE: usize = 1 << 16;

impl Renderer {
    /// Validates the scene and camera and precomputes rays, textures, lighting and the noise table.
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
        let (mut row_fwd, mut row_up) = (Vec::with_capacity(h), Vec::with_capacity(h));
        for v in 0..h {
            let d = cam.ray_robot(0.0, v as f64 - pp.y);
            row_fwd.push(d.y as f32);
            row_up.push(d.z as f32);
        }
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
        Ok(Renderer {
            scene: scene.clone(),
            camera: cam,
            col_rx,
            row_fwd,
            row_up,
            walls,
            floor,
            light,
            noise,
        })
    }

    /// The scene drawn.
    pub fn scene(&self) -> &CorridorScene {
        &self.scene
    }

    /// The camera model used.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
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

    /// Casts a ray (robot-frame forward and up components `fwd`, `up`, lateral `rx`; camera-z component f)
    /// and returns (kind, t, hit point); the depth is t·f.
    #[inline]
    fn cast(&self, p: PoseF, rx: f32, fwd: f32, up: f32) -> (HitKind, f32, [f32; 3]) {
        let s = &self.scene;
        let h = self.camera.params().mount_height_m as f32;
        let dx = rx * p.ct + fwd * p.st;
        let dy = -rx * p.st + fwd * p.ct;
        let (mut kind, mut t) = if up < 0.0 {
            (HitKind::Floor, h / -up)
        } else if up > 0.0 {
            (HitKind::Ceiling, (s.ceiling_height_m as f32 - h) / up)
        } else {
            (HitKind::Nothing, f32::INFINITY)
        };
        if dx < 0.0 {
            let tw = p.x / -dx;
            if tw < t {
                (kind, t) = (HitKind::LeftWall, tw);
            }
        } else if dx > 0.0 {
            let tw = (s.width_m as f32 - p.x) / dx;
            if tw < t {
                (kind, t) = (HitKind::RightWall, tw);
            }
        }
        let te = if dy > 0.0 {
            (s.length_m as f32 - p.y) / dy
        } else if dy < 0.0 {
            p.y / -dy
        } else {
            f32::INFINITY
        };
        if te < t {
            (kind, t) = (HitKind::EndWall, te);
        }
        let hit = [p.x + t * dx, p.y + t * dy, h + t * up];
        if matches!(kind, HitKind::LeftWall | HitKind::RightWall) {
            let side = if kind == HitKind::LeftWall {
                Side::Left
            } else {
                Side::Right
            };
            if !s.doors.is_empty() && s.door_at(side, f64::from(hit[1]), f64::from(hit[2])) {
                kind = HitKind::Door;
            }
        }
        (kind, t, hit)
    }

    #[inline]
    fn light_at(&self, y: f32) -> f32 {
        let phase = (y / self.scene.light_spacing_m as f32).rem_euclid(1.0);
        self.light
            .get((phase * LIGHT_TABLE as f32) as usize)
            .copied()
            .unwrap_or(1.0)
    }

    /// The noise-free grey level seen along a ray.
    #[inline]
    fn shade(&self, p: PoseF, rx: f32, fwd: f32, up: f32) -> (f32, HitKind) {
        let s = &self.scene;
        let (kind, _, hit) = self.cast(p, rx, fwd, up);
        let v = match kind {
            HitKind::Nothing => 0.0,
            HitKind::Floor => {
                let tex = self.floor.sample(hit[0], hit[1]);
                s.floor_albedo as f32
                    * (1.0 + s.floor_texture_contrast as f32 * tex)
                    * self.light_at(hit[1])
            }
            HitKind::Ceiling => s.ceiling_albedo as f32 * self.light_at(hit[1]),
            HitKind::LeftWall | HitKind::RightWall => {
                let (side, lat) = if kind == HitKind::LeftWall {
                    (Side::Left, &self.walls[0])
                } else {
                    (Side::Right, &self.walls[1])
                };
                let tex = match s.surface_at(side, f64::from(hit[1])) {
                    Surface::Textured => s.texture_contrast as f32 * lat.sample(hit[1], hit[2]),
                    Surface::Plain => 0.0,
                };
                s.wall_albedo as f32 * (1.0 + tex) * self.light_at(hit[1])
            }
            HitKind::Door => s.door_albedo as f32,
            HitKind::EndWall => s.end_albedo as f32 * self.light_at(hit[1]),
        };
        (v, kind)
    }

    /// Renders the view from `pose`; `noise_key` (e.g. the frame number) selects the sensor noise.
    pub fn render(&self, pose: &RobotPose, noise_key: u64) -> Result<GrayImage, VisionError> {
        let (w, h) = self.camera.image_size();
        let mut img = GrayImage::filled(w, h, 0);
        self.render_into(pose, noise_key, &mut img)?;
        Ok(img)
    }

    /// Renders into an existing image of the camera's size (no allocation but a small scratch buffer).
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
        let p = self.check_pose(pose)?;
        let key = mix64(self.scene.seed ^ mix64(noise_key.wrapping_add(1)));
        let offset = (key as usize) & (NOISE_TABLE - 1);
        let stride = ((key >> 32) as usize | 1) & (NOISE_TABLE - 1);
        let noise = |i: usize| {
            self.noise
                .get((offset + i.wrapping_mul(stride)) & (NOISE_TABLE - 1))
                .copied()
                .unwrap_or(0.0)
        };
        let mut kinds = vec![0u8; w * h];
        let data = img.data_mut();
        for (v, (&fwd, &up)) in self.row_fwd.iter().zip(&self.row_up).enumerate() {
            let row = v * w;
            for (u, &rx) in self.col_rx.iter().enumerate() {
                let (val, kind) = self.shade(p, rx, fwd, up);
                let i = row + u;
                if let (Some(px), Some(k)) = (data.get_mut(i), kinds.get_mut(i)) {
                    *px = (val + noise(i)).round().clamp(0.0, 255.0) as u8;
                    *k = kind as u8;
                }
            }
        }
        // Anti-alias where the surface changes between neighbours: 2×2 supersampling of both pixels.
        let pp = self.camera.principal_point();
        let redo = |i: usize, data: &mut [u8]| {
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let mut acc = 0.0f32;
            for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                let d = self.camera.ray_robot(u + du - pp.x, v + dv - pp.y);
                acc += self.shade(p, d.x as f32, d.y as f32, d.z as f32).0;
            }
            if let Some(px) = data.get_mut(i) {
                *px = (acc * 0.25 + noise(i)).round().clamp(0.0, 255.0) as u8;
            }
        };
        let mut marked = vec![false; w * h];
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let k = kinds.get(i).copied();
                let right = if u + 1 < w {
                    kinds.get(i + 1).copied()
                } else {
                    k
                };
                let below = if v + 1 < h {
                    kinds.get(i + w).copied()
                } else {
                    k
                };
                if right != k {
                    marked[i] = true;
                    marked[i + 1] = true;
                }
                if below != k {
                    marked[i] = true;
                    marked[i + w] = true;
                }
            }
        }
        for (i, &m) in marked.iter().enumerate() {
            if m {
                redo(i, data);
            }
        }
        Ok(())
    }

    /// Ground truth at pixel (u, v) (fractional pixels allowed): the surface hit, the world point and its depth.
    pub fn hit_at(&self, pose: &RobotPose, u: f64, v: f64) -> Result<Hit, VisionError> {
        let p = self.check_pose(pose)?;
        let r = self.camera.r_from_pixel(u, v);
        let d = self.camera.ray_robot(r.x, r.y);
        let (kind, t, hit) = self.cast(p, d.x as f32, d.y as f32, d.z as f32);
        let point = Vector3::new(f64::from(hit[0]), f64::from(hit[1]), f64::from(hit[2]));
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
        })
    }

    /// Per-pixel depth along the optical axis Z, metres, row-major (infinite where nothing is hit).
    pub fn depth_map(&self, pose: &RobotPose) -> Result<Vec<f32>, VisionError> {
        let p = self.check_pose(pose)?;
        let f = self.camera.focal_px() as f32;
        let mut out = Vec::with_capacity(self.col_rx.len() * self.row_fwd.len());
        for (&fwd, &up) in self.row_fwd.iter().zip(&self.row_up) {
            out.extend(
                self.col_rx
                    .iter()
                    .map(|&rx| self.cast(p, rx, fwd, up).1 * f),
            );
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
