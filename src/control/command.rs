//! Stage 2 of the paper's fusion (section V): the two controllers' angular-velocity commands fused by
//! the decentralized information filter, with a time-varying variance per controller, then saturated to
//! the robot's limit.
//!
//! Both controllers are inverse-dynamics laws `ω_Ri = (η_i + b ω̇ + a ω)/(k a)` (section V.A): they share
//! the compensation term `(b ω̇ + a ω)/(k a)` and differ in their own part `u_i = η_i/(k a)`, which is
//! driven by each controller's desired rotation `ω_d,i`. The paper's stability argument is about the
//! fused `η̂`, so the fusion combines the `u_i`, each weighted by the uncertainty of what it says about the
//! robot's lateral error:
//!
//! ```text
//! σ²_i  recursive variance (section III.C, λ) of ω_d,i                  (rad/s)²
//! A_i   lateral authority ∂ω_d,i/∂x̃ at the centreline, per unit speed    1/m²
//! R_i = σ²_i / A_i² + floor_i                                           (m·m/s)²: the variance of
//!       the lateral correction the command stands for
//! û   = DIF(u_i, R_i)     flat prior Y(k|k−1) = 0, H = 1, i_i = u_i/R_i, I_i = 1/R_i
//! ω̂_R = û + (b ω̇ + a ω)/(k a)
//! ```
//!
//! Why the authority: a controller's command noise matters in proportion to how weakly it corrects the
//! lateral error. The posture controller's authority is `K_s2/a₂` (eq. 30 at x̃ = 0), the centring flow
//! controller's `g ρ²/(D² (1 + ρ²))` (see [`FlowGains::lateral_authority`](super::FlowGains::lateral_authority)):
//! with the paper's gains and 2 m corridor the flow law corrects about 24× more weakly, so the same rad/s
//! of command noise counts 24² times more against it.
//!
//! What stage 2 can and cannot buy (measured in `tests/control_closed_loop.rs`; the figures are the
//! README's stage-2 table): when the controllers' errors come from their own measurements (exact
//! odometry), the flow controller gets a share of the weight and the fused steady-state lateral error
//! is below the posture controller's alone. Odometric ω noise enters both commands through the shared
//! compensation `(b ω̇ + a ω)/(k a)`, which neither variance sees, and the weaker law lets it drift
//! further; above a crossover of a fraction of a mrad/s per SIP the best blend is no flow at all, the
//! weights here give flow a fraction of a percent, and the fused error stays at the posture
//! controller's.
//!
//! `controllers.command.weighting = "variance"` selects the paper's own weighting instead,
//! `R_i = σ²_i + omega_floor`: the two commands' running variances, whatever their authority. It is
//! kept to compare against (the README's sweep shows both).
//!
//! The prior carries no information because every tick's commands are recomputed from fresh
//! measurements; the appendix's global combination then reduces to inverse-variance weighting. A
//! controller whose inputs are invalid contributes nothing and its variance estimator is left untouched
//! (it resumes where it was); with no valid controller the result is a stop request.

use nalgebra::{Matrix1, Vector1};
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::fusion::{FusionError, Information, Observation, RecursiveVariance, combine};

/// How stage 2 weighs the two controllers (`controllers.command.weighting`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weighting {
    /// By the variance of the lateral correction each command stands for, `σ²_i / A_i² + floor_i`
    /// (see the module doc): not in the paper.
    #[default]
    Authority,
    /// The paper's plain inverse-variance weighting of the controllers' running variances,
    /// `σ²_i + omega_floor`.
    Variance,
}

impl Weighting {
    /// The name as in the configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            Weighting::Authority => "authority",
            Weighting::Variance => "variance",
        }
    }
}

/// Parameters of the stage 2 command fusion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandFusionParams {
    /// `authority` (default) or `variance` (the paper's).
    pub weighting: Weighting,
    /// Floor added to either controller's variance under `variance` weighting, (rad/s)²; > 0. Default
    /// 1e-6 (1 mrad/s).
    pub omega_floor: f64,
    /// Damping factor λ of each controller's recursive variance (section III.C), dimensionless; in
    /// (0, 1]. Paper: 0.1.
    pub variance_damping: f64,
    /// Floor added to the flow controller's variance `R_1`, (m·m/s)²; > 0. Default 1e-6 (1 mm of
    /// lateral correction per m/s): keeps a steady command from claiming unbounded confidence.
    pub flow_floor: f64,
    /// Floor added to the posture controller's variance `R_2`, (m·m/s)²; > 0. Default 1e-6.
    pub posture_floor: f64,
}

impl Default for CommandFusionParams {
    fn default() -> Self {
        CommandFusionParams {
            weighting: Weighting::Authority,
            omega_floor: 1e-6,
            variance_damping: 0.1,
            flow_floor: 1e-6,
            posture_floor: 1e-6,
        }
    }
}

impl CommandFusionParams {
    /// Pushes a violation for every out-of-range field, keys `{prefix}.field`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        c.check(
            self.variance_damping.is_finite()
                && self.variance_damping > 0.0
                && self.variance_damping <= 1.0,
            &format!("{prefix}.variance_damping"),
            self.variance_damping,
            "must be within (0, 1]",
        );
        c.positive(&format!("{prefix}.omega_floor"), self.omega_floor);
        c.positive(&format!("{prefix}.flow_floor"), self.flow_floor);
        c.positive(&format!("{prefix}.posture_floor"), self.posture_floor);
    }
}

/// The two controllers, in the order the fusion reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerId {
    /// The optical-flow controller (eq. 29, centring form), command `ω_R1`.
    Flow,
    /// The posture controller (eq. 30), command `ω_R2`.
    Posture,
}

/// What one controller contributed in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ControllerReport {
    /// The controller's inputs were valid and its command took part in the fusion.
    pub valid: bool,
    /// Its command `ω_Ri`, rad/s (paper convention); `None` when not valid.
    pub command: Option<f64>,
    /// Its own part `u_i = η_i/(k a)`, rad/s; `None` when not valid.
    pub own_part: Option<f64>,
    /// The running variance `σ²_i` of its desired rotation (section III.C), (rad/s)². Reported even
    /// when the controller is not valid (it is then the value it will resume with).
    pub variance: f64,
    /// The variance `R_i = σ²_i/A_i² + floor_i` it was fused with, (m·m/s)²; `None` when not valid.
    pub fusion_variance: Option<f64>,
    /// Its weight in the fused command, `I_i / Σ I_j` (0 when not valid).
    pub weight: f64,
}

/// The fused command of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedCommand {
    /// The command sent, after saturation, rad/s (paper convention); 0 on a stop request.
    pub command: f64,
    /// The fused command before saturation, rad/s; `None` on a stop request.
    pub unsaturated: Option<f64>,
    /// Variance of the fused lateral correction, `1/Σ I_i`, (m·m/s)²; `None` on a stop request.
    pub variance: Option<f64>,
    /// The fused command exceeded the limit and was clipped to it.
    pub saturated: bool,
    /// No controller was valid (or the fusion failed numerically): the robot must stop.
    pub stop: bool,
    /// The flow controller's part.
    pub flow: ControllerReport,
    /// The posture controller's part.
    pub posture: ControllerReport,
    /// A numerical failure of the fusion (then `stop` is set).
    pub error: Option<FusionError>,
}

/// One controller's command offered to the fusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerCommand {
    /// Its command `ω_Ri`, rad/s.
    pub command: f64,
    /// The desired rotation `ω_d,i` behind it, rad/s: the signal whose recursive variance is `σ²_i`.
    pub desired: f64,
    /// Its lateral authority `A_i = ∂ω_d,i/∂x̃` at the centreline per unit forward speed, 1/m² (> 0).
    pub authority: f64,
}

/// The stage 2 fusion: one recursive variance per controller, and the DIF combination.
#[derive(Debug, Clone)]
pub struct CommandFusion {
    params: CommandFusionParams,
    variance: [RecursiveVariance; 2],
}

const FLOW: usize = 0;
const POSTURE: usize = 1;

impl CommandFusion {
    /// A fusion with fresh variance estimators; fails on a bad damping or floor.
    pub fn new(params: &CommandFusionParams) -> Result<Self, FusionError> {
        if !(params.flow_floor.is_finite() && params.flow_floor > 0.0) {
            return Err(FusionError::BadParameter("flow_floor"));
        }
        if !(params.posture_floor.is_finite() && params.posture_floor > 0.0) {
            return Err(FusionError::BadParameter("posture_floor"));
        }
        if !(params.omega_floor.is_finite() && params.omega_floor > 0.0) {
            return Err(FusionError::BadParameter("omega_floor"));
        }
        let v = RecursiveVariance::new(params.variance_damping)?;
        Ok(CommandFusion {
            params: params.clone(),
            variance: [v; 2],
        })
    }

    /// Clears both variance estimators.
    pub fn reset(&mut self) {
        self.variance.iter_mut().for_each(RecursiveVariance::reset);
    }

    /// The running variance of one controller's desired rotation, (rad/s)².
    pub fn variance(&self, which: ControllerId) -> f64 {
        self.variance[index(which)].variance()
    }

    /// Fuses the commands of the valid controllers (`None`: invalid, contributes nothing), whose part
    /// shared through the inner loop is `offset` (rad/s; [`InnerLoop::shared_part`] of the rates both
    /// were computed with), and saturates the result to `±max_command` (rad/s, > 0).
    ///
    /// [`InnerLoop::shared_part`]: super::InnerLoop::shared_part
    pub fn fuse(
        &mut self,
        offset: f64,
        flow: Option<ControllerCommand>,
        posture: Option<ControllerCommand>,
        max_command: f64,
    ) -> FusedCommand {
        let floors = [self.params.flow_floor, self.params.posture_floor];
        let mut reports = [ControllerReport::default(); 2];
        let mut locals: [Option<Information<1>>; 2] = [None, None];
        let mut info = [0.0f64; 2];
        let mut error = None;
        let prior = Information::<1>::zero();
        for (idx, cmd) in [(FLOW, flow), (POSTURE, posture)] {
            let rep = &mut reports[idx];
            if let Some(c) = cmd {
                let u = c.command - offset;
                if c.command.is_finite()
                    && u.is_finite()
                    && c.authority.is_finite()
                    && c.authority > 0.0
                    && let Ok(var) = self.variance[idx].update(c.desired)
                {
                    let r = match self.params.weighting {
                        Weighting::Authority => var / (c.authority * c.authority) + floors[idx],
                        Weighting::Variance => var + self.params.omega_floor,
                    };
                    rep.fusion_variance = Some(r);
                    let obs = Observation::<1, 1> {
                        h: Matrix1::new(1.0),
                        r: Matrix1::new(r),
                        z: Vector1::new(u),
                    };
                    match obs.local_update(&prior) {
                        Ok(l) => {
                            info[idx] = l.matrix[(0, 0)];
                            locals[idx] = Some(l);
                            rep.valid = true;
                            rep.command = Some(c.command);
                            rep.own_part = Some(u);
                        }
                        Err(e) => {
                            rep.fusion_variance = None;
                            error = Some(e);
                        }
                    }
                }
            }
            rep.variance = self.variance[idx].variance();
        }
        let fused = if locals.iter().any(Option::is_some) {
            match combine(&prior, &locals).and_then(|c| c.information.estimate()) {
                Ok(e) => Some((e.state[0], e.covariance[(0, 0)])),
                Err(e) => {
                    error = Some(e);
                    None
                }
            }
        } else {
            None
        };
        let Some((u_hat, var)) = fused else {
            reports.iter_mut().for_each(|r| r.weight = 0.0);
            return FusedCommand {
                command: 0.0,
                unsaturated: None,
                variance: None,
                saturated: false,
                stop: true,
                flow: reports[FLOW],
                posture: reports[POSTURE],
                error,
            };
        };
        let total: f64 = info.iter().sum();
        for (rep, i) in reports.iter_mut().zip(info) {
            rep.weight = if rep.valid { i / total } else { 0.0 };
        }
        let unsaturated = u_hat + offset;
        let limit = if max_command.is_finite() && max_command > 0.0 {
            max_command
        } else {
            0.0
        };
        let command = unsaturated.clamp(-limit, limit);
        FusedCommand {
            command,
            unsaturated: Some(unsaturated),
            variance: Some(var),
            saturated: command != unsaturated,
            stop: false,
            flow: reports[FLOW],
            posture: reports[POSTURE],
            error,
        }
    }
}

fn index(which: ControllerId) -> usize {
    match which {
        ControllerId::Flow => FLOW,
        ControllerId::Posture => POSTURE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{AngularRates, RobotDynamics};

    fn rates() -> AngularRates {
        AngularRates {
            omega: 0.1,
            omega_dot: -0.2,
        }
    }

    fn cmd(command: f64, desired: f64, authority: f64) -> ControllerCommand {
        ControllerCommand {
            command,
            desired,
            authority,
        }
    }

    #[test]
    fn fuses_own_parts_by_inverse_lateral_variance() {
        let model = RobotDynamics::default();
        let r = rates();
        let offset = (model.b * r.omega_dot + model.a * r.omega) / (model.k * model.a);
        let mut f = CommandFusion::new(&CommandFusionParams::default()).unwrap();
        // First samples by hand (λ = 0.1, m(0) = 0): ω_d,flow = 0.05 → σ² = 0.1·0.045² = 2.025e-4,
        // A = 0.2 → R₁ = 2.025e-4/0.04 + 1e-6 = 5.072e-3; ω_d,posture = 0.02 → σ² = 0.1·0.018² =
        // 3.24e-5, A = 4.8 → R₂ = 3.24e-5/23.04 + 1e-6 = 2.40625e-6.
        let flow = cmd(offset + 0.5, 0.05, 0.2);
        let posture = cmd(offset + 0.1, 0.02, 4.8);
        let out = f.fuse(offset, Some(flow), Some(posture), 10.0);
        let (r1, r2) = (2.025e-4 / 0.04 + 1e-6, 3.24e-5 / 23.04 + 1e-6);
        let u = (0.5 / r1 + 0.1 / r2) / (1.0 / r1 + 1.0 / r2);
        assert!((out.command - (offset + u)).abs() < 1e-12);
        assert!((out.variance.unwrap() - 1.0 / (1.0 / r1 + 1.0 / r2)).abs() < 1e-15);
        assert!((out.flow.weight - (1.0 / r1) / (1.0 / r1 + 1.0 / r2)).abs() < 1e-12);
        assert!((out.flow.weight + out.posture.weight - 1.0).abs() < 1e-15);
        assert!((out.flow.variance - 2.025e-4).abs() < 1e-18);
        assert!((out.flow.fusion_variance.unwrap() - r1).abs() < 1e-15);
        assert_eq!(out.posture.own_part, Some(0.1 + offset - offset));
        assert!(!out.stop && !out.saturated && out.error.is_none());
    }

    #[test]
    fn variance_weighting_ignores_authority() {
        let params = CommandFusionParams {
            weighting: Weighting::Variance,
            ..CommandFusionParams::default()
        };
        let mut f = CommandFusion::new(&params).unwrap();
        // Same samples as above: σ²_flow = 2.025e-4, σ²_posture = 3.24e-5; the paper's weights are
        // R₁ = 2.025e-4 + 1e-6 = 2.035e-4 and R₂ = 3.24e-5 + 1e-6 = 3.34e-5, whatever the authorities.
        let out = f.fuse(
            0.0,
            Some(cmd(0.5, 0.05, 0.2)),
            Some(cmd(0.1, 0.02, 4.8)),
            10.0,
        );
        let (r1, r2): (f64, f64) = (2.035e-4, 3.34e-5);
        let w1 = (1.0 / r1) / (1.0 / r1 + 1.0 / r2);
        assert!(
            (w1 - 0.14099).abs() < 1e-5,
            "hand value of the flow weight: {w1}"
        );
        assert!((out.flow.weight - w1).abs() < 1e-12);
        assert!((out.command - (w1 * 0.5 + (1.0 - w1) * 0.1)).abs() < 1e-12);
        assert!((out.flow.fusion_variance.unwrap() - r1).abs() < 1e-15);
        assert!((out.posture.fusion_variance.unwrap() - r2).abs() < 1e-15);
        // A zero floor is refused rather than dividing by a zero variance later.
        let bad = CommandFusionParams {
            omega_floor: 0.0,
            ..params
        };
        assert!(CommandFusion::new(&bad).is_err());
    }

    #[test]
    fn invalid_controllers_contribute_nothing_and_none_means_stop() {
        let model = RobotDynamics::default();
        let r = rates();
        let offset = (model.b * r.omega_dot + model.a * r.omega) / (model.k * model.a);
        let mut f = CommandFusion::new(&CommandFusionParams::default()).unwrap();
        let posture = cmd(0.3, 0.01, 4.8);
        let only = f.fuse(offset, None, Some(posture), 10.0);
        assert!((only.command - 0.3).abs() < 1e-12);
        assert_eq!(only.posture.weight, 1.0);
        assert!(!only.flow.valid && only.flow.command.is_none());
        // A non-finite command, or no authority, is invalid too.
        let o = f.fuse(offset, Some(cmd(f64::NAN, 0.0, 1.0)), Some(posture), 10.0);
        assert!(!o.flow.valid && o.posture.valid && o.command.is_finite());
        let o = f.fuse(offset, Some(cmd(0.1, 0.0, 0.0)), Some(posture), 10.0);
        assert!(!o.flow.valid && (o.command - 0.3).abs() < 1e-12);
        let none = f.fuse(offset, None, None, 10.0);
        assert!(none.stop && none.command == 0.0 && none.unsaturated.is_none());
        // Saturation is reported.
        let s = f.fuse(offset, None, Some(cmd(3.0, 0.0, 4.8)), 1.0);
        assert!(s.saturated && s.command == 1.0 && s.unsaturated == Some(3.0));
        let s = f.fuse(offset, Some(cmd(-4.0, 0.0, 0.2)), None, 1.0);
        assert!(s.saturated && s.command == -1.0);
    }
}
