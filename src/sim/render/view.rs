//! What is the same for every pixel of one frame: the pose (checked inside the corridor), the exposure
//! gain, the sensor-noise selection, the camera's jitter and the rays that follow from it.

use rand::RngExt;
use rand_distr::StandardNormal;

use crate::sim::random::{mix64, seeded};
use crate::vision::VisionError;
use crate::vision::camera::RobotPose;

use super::{NOISE_TABLE, Renderer};

/// The camera's attitude disturbance in one frame (see [`crate::sim::scene::Vibration`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Jitter {
    /// Pitch added to the camera's tilt γ, radians (positive up).
    pub pitch_rad: f64,
    /// Roll about the optical axis, radians (positive: the camera's right side down).
    pub roll_rad: f64,
}

/// Sine and cosine of the pose's heading and its position, in f32 for the pixel loop.
#[derive(Clone, Copy)]
pub(super) struct PoseF {
    pub(super) x: f32,
    pub(super) y: f32,
    pub(super) st: f32,
    pub(super) ct: f32,
}

/// How one frame's rays are made.
#[derive(Clone)]
pub(super) enum Rays {
    /// Pinhole, no roll: per-row forward/up components (the renderer's own tables when `None`: the
    /// nominal pitch) and per-column right components.
    Rows(Option<(Vec<f32>, Vec<f32>)>),
    /// Per pixel: undistorted image point (a, b) in pixels from the principal point (from the lens
    /// table, or the pixel itself for a pinhole), mapped linearly to (right, forward, up).
    General,
}

/// Everything about one frame that is the same for all its pixels.
#[derive(Clone)]
pub(super) struct View {
    pub(super) p: PoseF,
    pub(super) gain: f32,
    pub(super) noise_offset: usize,
    pub(super) noise_stride: usize,
    /// The noise of pixel i is `noise_perm[i mod 2¹⁶]` (the table read with the frame's offset and
    /// stride, once; empty for a view that draws nothing).
    pub(super) noise_perm: Vec<f32>,
    pub(super) sin_g: f64,
    pub(super) cos_g: f64,
    pub(super) rays: Rays,
    /// (right, forward, up) = lin·(a, b, 1), rows of 3 (general rays; f64 for subsamples and truth).
    pub(super) lin: [f64; 9],
    pub(super) lin32: [f32; 9],
    /// World ray change per pixel step right and down: for the tiles' footprint on the floor.
    pub(super) du: [f32; 3],
    pub(super) dv: [f32; 3],
}

impl Renderer {
    /// The exposure gain of frame `noise_key` (see [`crate::sim::scene::Exposure`]): 1 without drift.
    pub fn exposure_gain(&self, noise_key: u64) -> f64 {
        let e = &self.scene.exposure;
        if e.drift_stops == 0.0 {
            return 1.0;
        }
        let s = mix64(self.scene.seed ^ 0x6578_706F_7375_7265);
        let level =
            |i: i64| (mix64(s ^ mix64(i as u64)) >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0;
        let x = noise_key as f64 / e.period_frames;
        let i = x.floor();
        let f = x - i;
        let sm = f * f * (3.0 - 2.0 * f);
        let n = level(i as i64) * (1.0 - sm) + level(i as i64 + 1) * sm;
        (e.drift_stops * n).exp2()
    }

    /// The camera's pitch and roll disturbance in frame `noise_key` at `pose` (see
    /// [`crate::sim::scene::Vibration`]): white jitter drawn from the key, plus the pitching and rolling
    /// on floor bumps at `pose.y`. Zero without vibration.
    pub fn camera_jitter(&self, pose: &RobotPose, noise_key: u64) -> Jitter {
        let vib = &self.vibration;
        if !vib.any() {
            return Jitter::default();
        }
        let seed = mix64(self.scene.seed ^ 0x7669_6272_6174_696F);
        let mut rng = seeded(mix64(seed ^ mix64(noise_key.wrapping_add(7))));
        let white_pitch = rng.sample::<f64, _>(StandardNormal) * vib.pitch_rms_deg;
        let white_roll = rng.sample::<f64, _>(StandardNormal) * vib.roll_rms_deg;
        // Four sinusoids of wavelengths λ·2^(k/2 − 1), k = 0..4, seeded phases; each has RMS
        // 1/√2, so the sum scaled by √(2/4) has RMS 1 over a long drive.
        let bumps = |which: u64, rms: f64| {
            if rms == 0.0 {
                return 0.0;
            }
            let mut ph = seeded(mix64(seed ^ which));
            let sum: f64 = (0..4)
                .map(|k| {
                    let lambda = vib.bump_wavelength_m * 2f64.powf(f64::from(k) / 2.0 - 1.0);
                    (std::f64::consts::TAU * (pose.y / lambda + ph.random::<f64>())).sin()
                })
                .sum();
            rms * (0.5f64).sqrt() * sum
        };
        Jitter {
            pitch_rad: (white_pitch + bumps(1, vib.bump_pitch_rms_deg)).to_radians(),
            roll_rad: (white_roll + bumps(2, vib.bump_roll_rms_deg)).to_radians(),
        }
    }

    pub(super) fn check_pose(&self, pose: &RobotPose) -> Result<PoseF, VisionError> {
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

    /// The per-frame constants: pose, exposure, noise selection and the rays of the camera disturbed
    /// by `jitter`.
    pub(super) fn view(
        &self,
        pose: &RobotPose,
        noise_key: u64,
        jitter: Jitter,
    ) -> Result<View, VisionError> {
        let p = self.check_pose(pose)?;
        let key = mix64(self.scene.seed ^ mix64(noise_key.wrapping_add(1)));
        let (mut sin_g, mut cos_g) = self.camera.tilt_sin_cos();
        if jitter.pitch_rad != 0.0 {
            let g = self.camera.params().gamma_deg.to_radians() + jitter.pitch_rad;
            (sin_g, cos_g) = g.sin_cos();
        }
        let (sr, cr) = jitter.roll_rad.sin_cos();
        let f = self.camera.focal_px();
        let s = f / self.camera.focal_y_px();
        // (a, b·s) rolled by the roll, then pitched as `CameraModel::ray_robot` does.
        let lin = [
            cr,
            -sr * s,
            0.0,
            sr * sin_g,
            cr * s * sin_g,
            f * cos_g,
            -sr * cos_g,
            -cr * s * cos_g,
            f * sin_g,
        ];
        let general = self.lens.is_some() || jitter.roll_rad != 0.0;
        let rays = if general {
            Rays::General
        } else if jitter.pitch_rad != 0.0 {
            let (fwd, up) = self
                .row_ry
                .iter()
                .enumerate()
                .map(|(v, _)| {
                    let ry = v as f64 - self.camera.principal_point().y;
                    let d = ray_pitched(f, self.camera.focal_y_px(), 0.0, ry, sin_g, cos_g);
                    (d[1] as f32, d[2] as f32)
                })
                .unzip();
            Rays::Rows(Some((fwd, up)))
        } else {
            Rays::Rows(None)
        };
        let world = |r: f64, fw: f64, u: f64| {
            let (st, ct) = (f64::from(p.st), f64::from(p.ct));
            [
                (r * ct + fw * st) as f32,
                (-r * st + fw * ct) as f32,
                u as f32,
            ]
        };
        Ok(View {
            p,
            gain: self.exposure_gain(noise_key) as f32,
            noise_offset: (key as usize) & (NOISE_TABLE - 1),
            noise_stride: ((key >> 32) as usize | 1) & (NOISE_TABLE - 1),
            noise_perm: Vec::new(),
            sin_g,
            cos_g,
            rays,
            lin32: lin.map(|c| c as f32),
            du: world(lin[0], lin[3], lin[6]),
            dv: world(lin[1], lin[4], lin[7]),
            lin,
        })
    }
}

/// `CameraModel::ray_robot` for a camera tilted by the angle of sine `sin_g` and cosine `cos_g`: the
/// same arithmetic, so that the nominal tilt gives the same bits.
#[inline]
pub(super) fn ray_pitched(fx: f64, fy: f64, rx: f64, ry: f64, sin_g: f64, cos_g: f64) -> [f64; 3] {
    let ry = ry * fx / fy;
    let f = fx;
    [rx, ry * sin_g + f * cos_g, -ry * cos_g + f * sin_g]
}
