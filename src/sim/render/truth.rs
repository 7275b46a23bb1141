//! Ground truth: what a pixel of a rendered frame shows ([`Hit`]: the surface, the world point, its depth
//! along the optical axis, the material) and the per-pixel depth map.

use nalgebra::Vector3;

use crate::sim::scene::{Side, Surface};
use crate::vision::VisionError;
use crate::vision::camera::RobotPose;

use super::Renderer;
use super::layout::WallHit;
use super::view::{Jitter, Rays, View, ray_pitched};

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

/// What a pixel shows, finer than [`HitKind`]: the clutter a surface carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Nothing hit.
    Nothing,
    /// The floor (tiles, grout and reflections included).
    Floor,
    /// The ceiling between lights.
    Ceiling,
    /// A ceiling light.
    CeilingLight,
    /// A side wall's own surface (textured or plain).
    Wall,
    /// A skirting board.
    Skirting,
    /// A door frame.
    DoorFrame,
    /// A poster.
    Poster,
    /// An open door's gap.
    DoorGap,
    /// An end wall.
    EndWall,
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
    /// What the pixel shows there (the clutter included).
    pub material: Material,
}

impl Renderer {
    /// Ground truth at pixel (u, v) (fractional pixels allowed) of a rendered frame without vibration
    /// (or with vibration at [`Jitter::default`]): the surface hit, the world point and its depth. With
    /// a distorting lens, (u, v) are coordinates in the rendered, distorted image (as
    /// [`Renderer::render`] draws it); the pinhole point is
    /// [`crate::vision::CameraModel::undistort_r`] of them.
    pub fn hit_at(&self, pose: &RobotPose, u: f64, v: f64) -> Result<Hit, VisionError> {
        self.hit_in_view(&self.view(pose, 0, Jitter::default())?, u, v)
    }

    /// [`Renderer::hit_at`] for frame `noise_key`: with the camera disturbed by its
    /// [`Renderer::camera_jitter`], as rendered.
    pub fn hit_at_frame(
        &self,
        pose: &RobotPose,
        noise_key: u64,
        u: f64,
        v: f64,
    ) -> Result<Hit, VisionError> {
        let view = self.view(pose, noise_key, self.camera_jitter(pose, noise_key))?;
        self.hit_in_view(&view, u, v)
    }

    pub(super) fn hit_in_view(&self, view: &View, u: f64, v: f64) -> Result<Hit, VisionError> {
        let d = match (&self.lens, &view.rays) {
            // A pinhole camera without roll: exactly the old pinhole ray.
            (None, Rays::Rows(_)) => {
                let r = self.camera.r_from_pixel(u, v);
                ray_pitched(
                    self.camera.focal_px(),
                    self.camera.focal_y_px(),
                    r.x,
                    r.y,
                    view.sin_g,
                    view.cos_g,
                )
            }
            _ => {
                let rd = self.camera.r_from_pixel(u, v);
                let r = self.camera.undistort_r(rd).ok_or_else(|| {
                    VisionError::Invalid(format!("hit_at: pixel ({u}, {v}) outside the lens model"))
                })?;
                let l = &view.lin;
                [
                    l[0] * r.x + l[1] * r.y + l[2],
                    l[3] * r.x + l[4] * r.y + l[5],
                    l[6] * r.x + l[7] * r.y + l[8],
                ]
            }
        };
        let (mut kind, t, hit, _) = self.cast(&view.p, d[0] as f32, d[1] as f32, d[2] as f32);
        let point = Vector3::new(f64::from(hit[0]), f64::from(hit[1]), f64::from(hit[2]));
        let mut material = match kind {
            HitKind::Nothing => Material::Nothing,
            HitKind::Floor => Material::Floor,
            HitKind::Ceiling => Material::Ceiling,
            HitKind::EndWall => Material::EndWall,
            _ => Material::Wall,
        };
        if kind == HitKind::Ceiling
            && self
                .lights
                .as_ref()
                .is_some_and(|l| l.draw && l.covers(hit))
        {
            material = Material::CeilingLight;
        }
        let side = match kind {
            HitKind::LeftWall => Some(0),
            HitKind::RightWall => Some(1),
            _ => None,
        };
        if let Some(i) = side {
            material = match self.wall_maps[i].classify(point.y, point.z) {
                WallHit::Door => {
                    kind = HitKind::Door;
                    Material::DoorGap
                }
                WallHit::Frame => Material::DoorFrame,
                WallHit::Skirting => Material::Skirting,
                WallHit::Poster(_) => Material::Poster,
                WallHit::Wall(_) => Material::Wall,
            };
        }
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
            material,
        })
    }

    /// Per-pixel depth along the optical axis Z, metres, row-major (infinite where nothing is hit), of
    /// a rendered frame without vibration. With a distorting lens the pixels are those of the rendered,
    /// distorted image.
    pub fn depth_map(&self, pose: &RobotPose) -> Result<Vec<f32>, VisionError> {
        self.depth_in_view(&self.view(pose, 0, Jitter::default())?)
    }

    /// [`Renderer::depth_map`] of frame `noise_key`, with the camera disturbed by its
    /// [`Renderer::camera_jitter`].
    pub fn depth_map_frame(
        &self,
        pose: &RobotPose,
        noise_key: u64,
    ) -> Result<Vec<f32>, VisionError> {
        self.depth_in_view(&self.view(pose, noise_key, self.camera_jitter(pose, noise_key))?)
    }

    pub(super) fn depth_in_view(&self, view: &View) -> Result<Vec<f32>, VisionError> {
        let f = self.camera.focal_px() as f32;
        let w = self.col_rx.len();
        let mut out = Vec::with_capacity(w * self.row_ry.len());
        for v in 0..self.row_ry.len() {
            match &view.rays {
                Rays::Rows(rows) => {
                    let (fwd, up) = match rows {
                        Some((fw, u)) => (fw[v], u[v]),
                        None => (self.row_fwd[v], self.row_up[v]),
                    };
                    out.extend(
                        self.col_rx
                            .iter()
                            .map(|&rx| self.cast(&view.p, rx, fwd, up).1 * f),
                    );
                }
                Rays::General => {
                    let (mut la, mut lb) = (vec![0.0; w], vec![0.0; w]);
                    match &self.lens {
                        Some(lens) => lens.row(v, &mut la, &mut lb),
                        None => {
                            la.copy_from_slice(&self.col_rx);
                            lb.fill(self.row_ry[v]);
                        }
                    }
                    for (&a, &b) in la.iter().zip(&lb) {
                        let (rx, fwd, up) = Self::general_ray(&view.lin32, a, b);
                        out.push(self.cast(&view.p, rx, fwd, up).1 * f);
                    }
                }
            }
        }
        Ok(out)
    }
}
