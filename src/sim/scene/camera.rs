//! What happens to the camera rather than the corridor: its exposure drift ([`Exposure`]) and its
//! vibration on the robot ([`Vibration`]), both off by default.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// The camera's exposure drift (`[world.corridor.exposure]`): a global gain on every pixel of a frame
/// before the sensor noise, like an auto-exposure wandering. Frame k (the renderer's noise key) has
/// gain g(k) = 2^(drift_stops · n(k / period_frames)), where n is smooth seeded value noise in [−1, 1]:
/// uniform values at the integers, blended by smoothstep between them. A pure function of the seed
/// and k ([`crate::sim::render::Renderer::exposure_gain`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Exposure {
    /// Largest excursion of the gain, in stops (factors of 2): the gain stays within
    /// [2^−drift_stops, 2^drift_stops]. 0 turns the drift off. In [0, 2]. Default 0.
    pub drift_stops: f64,
    /// Correlation length of the drift, frames (a new random level every this many frames). In
    /// [1, 100000]. Default 25 (5 s at 5 frames/s).
    pub period_frames: f64,
}

impl Default for Exposure {
    fn default() -> Self {
        Exposure {
            drift_stops: 0.0,
            period_frames: 25.0,
        }
    }
}

impl Exposure {
    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.within(&format!("{prefix}.drift_stops"), self.drift_stops, 0.0, 2.0);
        c.within(
            &format!("{prefix}.period_frames"),
            self.period_frames,
            1.0,
            100_000.0,
        );
    }
}

/// The camera's vibration on the robot (`[world.vibration]`): per-frame pitch and roll jitter (white,
/// Gaussian, from the frame's noise key) plus a low-frequency pitching and rolling as the robot drives
/// over floor bumps (a function of the distance along the corridor: four sinusoids of wavelengths
/// `bump_wavelength_m` × 2^−1, 2^−½, 1 and 2^½ with seeded phases, scaled so that their RMS over a
/// long drive is the configured one). Pitch is positive up (adds to `vision.camera.gamma_deg`); roll is
/// about the optical axis, positive with the camera's right side down (a horizontal world line then
/// rises to the right in the image). All default 0 (off). See
/// [`crate::sim::render::Renderer::camera_jitter`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vibration {
    /// RMS of the per-frame (white) pitch jitter, degrees. In [0, 5]. Default 0.
    pub pitch_rms_deg: f64,
    /// RMS of the per-frame (white) roll jitter, degrees. In [0, 5]. Default 0.
    pub roll_rms_deg: f64,
    /// RMS of the low-frequency pitching on floor bumps, degrees. In [0, 5]. Default 0.
    pub bump_pitch_rms_deg: f64,
    /// RMS of the low-frequency rolling on floor bumps, degrees. In [0, 5]. Default 0.
    pub bump_roll_rms_deg: f64,
    /// Central wavelength of the floor bumps along the corridor, metres. In [0.05, 100]. Default 1.5.
    pub bump_wavelength_m: f64,
}

impl Default for Vibration {
    fn default() -> Self {
        Vibration {
            pitch_rms_deg: 0.0,
            roll_rms_deg: 0.0,
            bump_pitch_rms_deg: 0.0,
            bump_roll_rms_deg: 0.0,
            bump_wavelength_m: 1.5,
        }
    }
}

impl Vibration {
    /// True when any amplitude is nonzero.
    pub fn any(&self) -> bool {
        self.pitch_rms_deg != 0.0
            || self.roll_rms_deg != 0.0
            || self.bump_pitch_rms_deg != 0.0
            || self.bump_roll_rms_deg != 0.0
    }

    /// Pushes a violation for every field out of its range (keys `{prefix}.field`).
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within(&k("pitch_rms_deg"), self.pitch_rms_deg, 0.0, 5.0);
        c.within(&k("roll_rms_deg"), self.roll_rms_deg, 0.0, 5.0);
        c.within(&k("bump_pitch_rms_deg"), self.bump_pitch_rms_deg, 0.0, 5.0);
        c.within(&k("bump_roll_rms_deg"), self.bump_roll_rms_deg, 0.0, 5.0);
        c.within(&k("bump_wavelength_m"), self.bump_wavelength_m, 0.05, 100.0);
    }
}
