//! Stage 1 of the paper's fusion: the sonar posture (x̃₁, θ₁) and the vision posture (x̃₂, θ₂) fused by
//! the decentralized information filter into (x̂, θ̂) and its 2×2 covariance, for the posture controller.
//!
//! State `s = (x̃, θ)`: lateral offset (m, positive right of centre) and heading (rad, positive toward
//! the right wall), the conventions of `method.md`. Model over one tick of length `dt`, from the
//! kinematics of eq. (1) with the odometry's angular velocity `ω` (positive clockwise):
//!
//! ```text
//! x̃(k) = x̃(k−1) + v dt sin θ(k−1)        θ(k) = θ(k−1) + ω dt
//! Φ = ∂f/∂s = [[1, v dt cos θ̂], [0, 1]]    Q = diag(q_x, q_θ) · dt
//! ```
//!
//! The mean is propagated through the nonlinear model and the information through `Φ` (an extended
//! information filter). Both sensors observe the state directly (`H = I₂`); each sensor's `R` is
//! diagonal, `R = diag(σ²_x̃ + floor_x, σ²_θ + floor_θ)`, with `σ²` the recursive variance (section III.C)
//! of that sensor's own signal, updated with the current sample *before* it is used. A door makes the
//! sonar's x̃ jump, its variance rise and its weight fall; lost lines (no vision) leave the sonar alone;
//! with neither, the state is only predicted, its covariance grows and [`StateFusionOutput`] counts the
//! ticks without a fresh measurement.

use nalgebra::{Matrix1, Matrix2, RowVector2, Vector1, Vector2};
use serde::{Deserialize, Serialize};

use crate::check::Checker;

use super::info::{Estimate, FusionError, Information, Observation, combine};
use super::variance::RecursiveVariance;

/// Parameters of the stage 1 (sonar + vision → posture) fusion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionParams {
    /// Damping factor λ of the recursive variance of every measured signal (section III.C); in (0, 1].
    /// Paper: 0.1.
    pub variance_damping: f64,
    /// Process-noise density of the lateral offset x̃, m²/s (`Q_x = q_x · dt`); > 0. Default 1e-4:
    /// about 4.5 mm of unmodelled lateral motion (wheel slip, speed error) per 200 ms tick.
    pub process_noise_x: f64,
    /// Process-noise density of the heading θ, rad²/s (`Q_θ = q_θ · dt`); > 0. Default 1e-4: about
    /// 0.26° of odometric heading error per 200 ms tick.
    pub process_noise_theta: f64,
    /// Floor added to the sonar x̃ variance, m²; > 0. Default 2.5e-5 (σ = 5 mm: two averaged
    /// transducers of about 1 cm accuracy each side).
    pub sonar_floor_x: f64,
    /// Floor added to the sonar θ variance, rad²; > 0. Default 1e-3 (σ ≈ 0.03 rad: 7 mm of
    /// front/rear difference over the 226 mm baseline).
    pub sonar_floor_theta: f64,
    /// Floor added to the vision x̃ variance, m²; > 0. Default 6.4e-5 (σ = 8 mm: 2 px of δ_x at
    /// |K₂| ≈ 250 px/m).
    pub vision_floor_x: f64,
    /// Floor added to the vision θ variance, rad²; > 0. Default 1e-5 (σ ≈ 3 mrad: 3 px of x_v at
    /// |K₁| ≈ 900 px).
    pub vision_floor_theta: f64,
    /// Initial standard deviation of x̃, m; > 0. Default 1.0 (half a 2 m corridor).
    pub initial_std_x: f64,
    /// Initial standard deviation of θ, rad; > 0. Default 0.5.
    pub initial_std_theta: f64,
    /// Ticks without any fresh measurement after which the state counts as stale and the posture
    /// controller is switched off; in [1, 10000]. Default 10 (2 s at 200 ms ticks, 0.4 m of travel at 0.2 m/s).
    pub max_stale_ticks: u32,
}

impl Default for FusionParams {
    fn default() -> Self {
        FusionParams {
            variance_damping: 0.1,
            process_noise_x: 1e-4,
            process_noise_theta: 1e-4,
            sonar_floor_x: 2.5e-5,
            sonar_floor_theta: 1e-3,
            vision_floor_x: 6.4e-5,
            vision_floor_theta: 1e-5,
            initial_std_x: 1.0,
            initial_std_theta: 0.5,
            max_stale_ticks: 10,
        }
    }
}

fn positive(v: f64, what: &'static str) -> Result<(), FusionError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FusionError::BadParameter(what))
    }
}

impl FusionParams {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let key = |f: &str| format!("{prefix}.{f}");
        c.check(
            self.variance_damping.is_finite()
                && self.variance_damping > 0.0
                && self.variance_damping <= 1.0,
            &key("variance_damping"),
            self.variance_damping,
            "must be within (0, 1]",
        );
        c.positive(&key("process_noise_x"), self.process_noise_x);
        c.positive(&key("process_noise_theta"), self.process_noise_theta);
        c.positive(&key("sonar_floor_x"), self.sonar_floor_x);
        c.positive(&key("sonar_floor_theta"), self.sonar_floor_theta);
        c.positive(&key("vision_floor_x"), self.vision_floor_x);
        c.positive(&key("vision_floor_theta"), self.vision_floor_theta);
        c.positive(&key("initial_std_x"), self.initial_std_x);
        c.positive(&key("initial_std_theta"), self.initial_std_theta);
        c.within_u64(
            &key("max_stale_ticks"),
            u64::from(self.max_stale_ticks),
            1,
            10_000,
        );
    }

    fn validate(&self) -> Result<(), FusionError> {
        positive(self.process_noise_x, "process_noise_x")?;
        positive(self.process_noise_theta, "process_noise_theta")?;
        positive(self.sonar_floor_x, "sonar_floor_x")?;
        positive(self.sonar_floor_theta, "sonar_floor_theta")?;
        positive(self.vision_floor_x, "vision_floor_x")?;
        positive(self.vision_floor_theta, "vision_floor_theta")?;
        positive(self.initial_std_x, "initial_std_x")?;
        positive(self.initial_std_theta, "initial_std_theta")?;
        if self.max_stale_ticks == 0 {
            return Err(FusionError::BadParameter("max_stale_ticks"));
        }
        RecursiveVariance::new(self.variance_damping).map(|_| ())
    }
}

/// One sensor's posture estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PostureMeasurement {
    /// Lateral offset x̃, m, positive right of the centreline; `None` when the source measured the
    /// heading alone (a vanishing point without floor–wall lines).
    pub x: Option<f64>,
    /// Heading θ, rad, positive toward the right wall.
    pub theta: f64,
}

impl PostureMeasurement {
    /// Both components (the heading alone, when that is all) finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_none_or(f64::is_finite) && self.theta.is_finite()
    }
}

/// What happened to one sensor in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SourceReport {
    /// A measurement was offered this tick.
    pub present: bool,
    /// It was refused as non-finite (counted, never used).
    pub rejected: bool,
    /// It was fused.
    pub used: bool,
    /// It was fused as a heading alone (the source had no lateral offset this tick).
    pub heading_only: bool,
    /// Running variance of (x̃, θ) from section III.C, m² and rad² (without the floor).
    pub variance: Vector2<f64>,
    /// The weight of this source in the fused (x̃, θ): the diagonal of `P(k) R⁻¹` (0 when not used).
    pub weight: Vector2<f64>,
}

/// The result of one stage 1 tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateFusionOutput {
    /// Fused state (x̂, θ̂), m and rad.
    pub state: Vector2<f64>,
    /// Its covariance, m², m·rad, rad².
    pub covariance: Matrix2<f64>,
    /// The sonar's report.
    pub sonar: SourceReport,
    /// The vision's report.
    pub vision: SourceReport,
    /// At least one measurement was fused this tick.
    pub fresh: bool,
    /// Ticks since the last fused measurement (0 when fresh; counts from the start until the first).
    pub ticks_since_fresh: u32,
    /// `ticks_since_fresh` has reached `max_stale_ticks` (or no measurement was ever fused).
    pub stale: bool,
    /// A numerical failure this tick (the filter then kept its prediction, or restarted from the
    /// initial covariance if even the prediction failed).
    pub error: Option<FusionError>,
}

/// The stage 1 decentralized information filter with one recursive variance per signal.
#[derive(Debug, Clone)]
pub struct StateFusion {
    params: FusionParams,
    info: Information<2>,
    sonar_var: [RecursiveVariance; 2],
    vision_var: [RecursiveVariance; 2],
    ticks_since_fresh: u32,
    ever_fresh: bool,
    rejected: u64,
}

const SONAR: usize = 0;
const VISION: usize = 1;

impl StateFusion {
    /// A filter at x̂ = 0, θ̂ = 0 with the initial covariance of `params`; fails on out-of-range params.
    pub fn new(params: &FusionParams) -> Result<Self, FusionError> {
        params.validate()?;
        let v = RecursiveVariance::new(params.variance_damping)?;
        Ok(StateFusion {
            info: Self::initial(params)?,
            params: params.clone(),
            sonar_var: [v; 2],
            vision_var: [v; 2],
            ticks_since_fresh: 0,
            ever_fresh: false,
            rejected: 0,
        })
    }

    fn initial(params: &FusionParams) -> Result<Information<2>, FusionError> {
        let p0 = Matrix2::new(
            params.initial_std_x * params.initial_std_x,
            0.0,
            0.0,
            params.initial_std_theta * params.initial_std_theta,
        );
        Information::from_estimate(&Vector2::zeros(), &p0)
    }

    /// Back to the initial state and covariance, variances cleared.
    pub fn reset(&mut self) {
        // `initial` succeeded in `new` with the same parameters.
        if let Ok(i) = Self::initial(&self.params) {
            self.info = i;
        }
        for v in self.sonar_var.iter_mut().chain(self.vision_var.iter_mut()) {
            v.reset();
        }
        self.ticks_since_fresh = 0;
        self.ever_fresh = false;
    }

    /// The current estimate in covariance form.
    pub fn estimate(&self) -> Result<Estimate<2>, FusionError> {
        self.info.estimate()
    }

    /// Measurements refused as non-finite so far.
    pub fn rejected_count(&self) -> u64 {
        self.rejected
    }

    /// The parameters in use.
    pub fn params(&self) -> &FusionParams {
        &self.params
    }

    /// One tick: predict over `dt` (s, ≥ 0) with forward speed `v` (m/s) and odometric angular velocity
    /// `omega` (rad/s, clockwise positive), then fuse whichever measurements are present and finite.
    /// A negative or non-finite `dt`, or a non-finite `v` or `omega`, skips the prediction and is
    /// reported as an error.
    pub fn step(
        &mut self,
        dt: f64,
        v: f64,
        omega: f64,
        sonar: Option<PostureMeasurement>,
        vision: Option<PostureMeasurement>,
    ) -> StateFusionOutput {
        let mut error = None;
        let prior = match self.predict(dt, v, omega) {
            Ok(p) => p,
            Err(e) => {
                error = Some(e);
                match self.info.estimate() {
                    Ok(_) => self.info,
                    Err(_) => Self::initial(&self.params).unwrap_or(self.info),
                }
            }
        };

        let mut reports = [SourceReport::default(); 2];
        let mut locals: [Option<Information<2>>; 2] = [None, None];
        let mut r_inv = [Matrix2::zeros(); 2];
        let floors = [
            (self.params.sonar_floor_x, self.params.sonar_floor_theta),
            (self.params.vision_floor_x, self.params.vision_floor_theta),
        ];
        for (idx, meas) in [(SONAR, sonar), (VISION, vision)] {
            let vars = if idx == SONAR {
                &mut self.sonar_var
            } else {
                &mut self.vision_var
            };
            let rep = &mut reports[idx];
            if let Some(m) = meas {
                rep.present = true;
                if !m.is_finite() {
                    rep.rejected = true;
                    self.rejected += 1;
                } else if let Some(x) = m.x
                    && let (Ok(vx), Ok(vt)) = (vars[0].update(x), vars[1].update(m.theta))
                {
                    let r = Matrix2::new(vx + floors[idx].0, 0.0, 0.0, vt + floors[idx].1);
                    let obs = Observation::<2, 2> {
                        h: Matrix2::identity(),
                        r,
                        z: Vector2::new(x, m.theta),
                    };
                    match obs.local_update(&prior) {
                        Ok(l) => {
                            locals[idx] = Some(l);
                            rep.used = true;
                            r_inv[idx] = Matrix2::new(1.0 / r[(0, 0)], 0.0, 0.0, 1.0 / r[(1, 1)]);
                        }
                        Err(e) => {
                            error = Some(e);
                        }
                    }
                } else if m.x.is_none()
                    && let Ok(vt) = vars[1].update(m.theta)
                {
                    // The heading alone: H = [0 1], a scalar observation of θ.
                    let r = vt + floors[idx].1;
                    let obs = Observation::<2, 1> {
                        h: RowVector2::new(0.0, 1.0),
                        r: Matrix1::new(r),
                        z: Vector1::new(m.theta),
                    };
                    match obs.local_update(&prior) {
                        Ok(l) => {
                            locals[idx] = Some(l);
                            rep.used = true;
                            rep.heading_only = true;
                            r_inv[idx] = Matrix2::new(0.0, 0.0, 0.0, 1.0 / r);
                        }
                        Err(e) => {
                            error = Some(e);
                        }
                    }
                } else {
                    // Unreachable for finite samples; counted as a rejection if it ever happens.
                    rep.rejected = true;
                    self.rejected += 1;
                }
            }
            rep.variance = Vector2::new(vars[0].variance(), vars[1].variance());
        }

        let fused = match combine(&prior, &locals) {
            Ok(c) => match c.information.estimate() {
                Ok(_) => c.information,
                Err(e) => {
                    error = Some(e);
                    reports.iter_mut().for_each(|r| r.used = false);
                    prior
                }
            },
            Err(e) => {
                error = Some(e);
                reports.iter_mut().for_each(|r| r.used = false);
                prior
            }
        };
        self.info = fused;
        let est = match fused.estimate() {
            Ok(e) => e,
            Err(e) => {
                // The prior itself was unusable: restart from the initial covariance.
                error = Some(e);
                if let Ok(i) = Self::initial(&self.params) {
                    self.info = i;
                }
                Estimate {
                    state: Vector2::zeros(),
                    covariance: Matrix2::new(
                        self.params.initial_std_x.powi(2),
                        0.0,
                        0.0,
                        self.params.initial_std_theta.powi(2),
                    ),
                }
            }
        };
        for (rep, ri) in reports.iter_mut().zip(r_inv.iter()) {
            if rep.used {
                let w = est.covariance * ri;
                rep.weight = Vector2::new(w[(0, 0)], w[(1, 1)]);
            }
        }

        let fresh = reports.iter().any(|r| r.used);
        if fresh {
            self.ticks_since_fresh = 0;
            self.ever_fresh = true;
        } else {
            self.ticks_since_fresh = self.ticks_since_fresh.saturating_add(1);
        }
        StateFusionOutput {
            state: est.state,
            covariance: est.covariance,
            sonar: reports[SONAR],
            vision: reports[VISION],
            fresh,
            ticks_since_fresh: self.ticks_since_fresh,
            stale: !self.ever_fresh || self.ticks_since_fresh >= self.params.max_stale_ticks,
            error,
        }
    }

    fn predict(&self, dt: f64, v: f64, omega: f64) -> Result<Information<2>, FusionError> {
        if !(dt.is_finite() && dt >= 0.0 && v.is_finite() && omega.is_finite()) {
            return Err(FusionError::NonFinite("prediction input (dt, v, ω)"));
        }
        if dt == 0.0 {
            return Ok(self.info);
        }
        let e = self.info.estimate()?;
        let (x, th) = (e.state[0], e.state[1]);
        let x_pred = Vector2::new(x + v * dt * th.sin(), th + omega * dt);
        let phi = Matrix2::new(1.0, v * dt * th.cos(), 0.0, 1.0);
        let q = Matrix2::new(
            self.params.process_noise_x * dt,
            0.0,
            0.0,
            self.params.process_noise_theta * dt,
        );
        self.info.predict_to(&x_pred, &phi, &q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_check_names_every_bad_key_and_toml_is_strict() {
        let mut c = Checker::default();
        FusionParams::default().check("fusion", &mut c);
        assert!(c.violations.is_empty());
        let bad = FusionParams {
            variance_damping: 0.0,
            process_noise_theta: -1.0,
            vision_floor_theta: f64::NAN,
            max_stale_ticks: 0,
            ..FusionParams::default()
        };
        let mut c = Checker::default();
        bad.check("fusion", &mut c);
        let keys: Vec<&str> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "fusion.variance_damping",
                "fusion.process_noise_theta",
                "fusion.vision_floor_theta",
                "fusion.max_stale_ticks",
            ]
        );
        assert!(StateFusion::new(&bad).is_err());
        let p: FusionParams = toml::from_str("sonar_floor_x = 1e-4").unwrap();
        assert_eq!(p.sonar_floor_x, 1e-4);
        assert_eq!(p.variance_damping, 0.1);
        assert!(toml::from_str::<FusionParams>("sonar_floor = 1e-4").is_err());
    }
}
