//! Closed loop on the plant alone: eq. (1) kinematics and eq. (2) dynamics integrated by RK4 at 2 ms,
//! the [`ControlLoop`] at the paper's 200 ms tick, odometry SIPs every 100 ms, measurements from the
//! plant's true state (sonar and vision postures; optical flow from the geometry of eq. 7 in a 2 m
//! corridor), exact or with seeded noise. The truth every assertion uses is the plant's state.
//!
//! Most tests here run the paper's own setting: its inner loop (inverse dynamics, eqs. 26–27,
//! `controllers.inner = "paper"`) on a plant that is exactly its model. The robust inner loop, the
//! default, is run at the end on plants that are not the model (gain ×0.5 to ×2.5, natural frequency
//! ×0.5 to ×2).
//!
//! Numbers quoted in the report come from `cargo test --test control_closed_loop -- --nocapture`.

use agvd::clock::Time;
use agvd::control::{
    ControlLoop, ControlMode, ControllerParams, FlowLaw, InnerMode, Measured, PostureGains,
    RobotDynamics, TickMeasurements, TickOutput, Weighting,
};
use agvd::fusion::{FusionParams, PostureMeasurement};
use agvd::sim::plant::{Plant, PlantState, corridor_flow};
use agvd::sim::random::{SimRng, seeded};
use rand::RngExt;
use rand_distr::StandardNormal;

/// `value` taken at `at`.
fn stamp<T>(at: Time, value: Option<T>) -> Option<Measured<T>> {
    value.map(|value| Measured { at, value })
}

/// The paper's setting: its inner loop, the inverse dynamics of eqs. (26)–(27).
fn paper() -> ControllerParams {
    ControllerParams {
        inner: InnerMode::Paper,
        ..ControllerParams::default()
    }
}

/// Half-width of the 2 m corridor, m.
const HALF_WIDTH: f64 = 1.0;
/// Half the Pioneer 2-DX's 425 mm width: the robot has left the corridor when |x̃| exceeds
/// `HALF_WIDTH − ROBOT_HALF_WIDTH`.
const ROBOT_HALF_WIDTH: f64 = 0.2125;
/// Flow windows at ±200 px from the principal point (α = 166000 px/m), and the paper's λ.
const WINDOW_R: f64 = 200.0 / 166_000.0;
const FOCAL: f64 = 0.0054;
const ALPHA: f64 = 166_000.0;
const V: f64 = 0.2;
const TICK_NS: u64 = 200_000_000;

/// Measurement noise (standard deviations); all zero for perfect measurements.
#[derive(Clone, Copy, Default)]
struct Noise {
    sonar_x: f64,
    sonar_theta: f64,
    vision_x: f64,
    vision_theta: f64,
    /// Flow noise per window, px/s.
    flow_px_s: f64,
    /// Odometric ω noise per SIP, rad/s.
    omega: f64,
}

struct Run {
    plant: Plant,
    ctl: ControlLoop,
    t_ns: u64,
    mode: ControlMode,
    noise: Noise,
    rng: SimRng,
    /// SIPs sent so far, and which to drop: SIP `i` is lost when `drop(i)`.
    sips: u64,
    drop: fn(u64) -> bool,
}

impl Run {
    fn new(params: &ControllerParams, x0: f64, theta0: f64, mode: ControlMode) -> Run {
        Run::on_plant(params, params.dynamics, x0, theta0, mode)
    }

    /// A run whose plant has its own dynamics `plant`, not the controller's model.
    fn on_plant(
        params: &ControllerParams,
        plant: RobotDynamics,
        x0: f64,
        theta0: f64,
        mode: ControlMode,
    ) -> Run {
        let initial = PlantState {
            x: x0,
            theta: theta0,
            ..PlantState::default()
        };
        Run {
            plant: Plant::new(plant, 2e-3, initial).unwrap(),
            ctl: ControlLoop::new(params, &FusionParams::default()).unwrap(),
            t_ns: 0,
            mode,
            noise: Noise::default(),
            rng: seeded(0),
            sips: 0,
            drop: |_| false,
        }
    }

    fn noisy(mut self, noise: Noise, seed: u64) -> Run {
        self.noise = noise;
        self.rng = seeded(seed);
        self
    }

    fn n(&mut self, sd: f64) -> f64 {
        if sd == 0.0 {
            0.0
        } else {
            sd * self.rng.sample::<f64, _>(StandardNormal)
        }
    }

    fn sip(&mut self) {
        let w = self.plant.state().omega + self.n(self.noise.omega);
        let i = self.sips;
        self.sips += 1;
        if (self.drop)(i) {
            return;
        }
        self.ctl
            .push_odometry(Time::from_nanos(self.t_ns), w, V)
            .unwrap();
    }

    /// One 200 ms tick: SIP, measurements, control step, 100 ms of plant, SIP, 100 ms of plant.
    fn tick(&mut self) -> TickOutput {
        self.tick_blended(None)
    }

    /// A tick; with `Some(w)` (fused mode) the plant gets `w ω_R1 + (1 − w) ω_R2` instead of the DIF's
    /// command.
    fn tick_blended(&mut self, flow_weight: Option<f64>) -> TickOutput {
        self.sip();
        let s = self.plant.state();
        let nz = self.noise;
        let sonar = Some(PostureMeasurement {
            x: Some(s.x + self.n(nz.sonar_x)),
            theta: s.theta + self.n(nz.sonar_theta),
        });
        let vision = Some(PostureMeasurement {
            x: Some(s.x + self.n(nz.vision_x)),
            theta: s.theta + self.n(nz.vision_theta),
        });
        let flow = corridor_flow(&s, V, HALF_WIDTH, WINDOW_R, FOCAL).map(|mut f| {
            f.rdot_x1 += self.n(nz.flow_px_s) / ALPHA;
            f.rdot_x2 += self.n(nz.flow_px_s) / ALPHA;
            f
        });
        let out = self.ctl.step(&TickMeasurements {
            now: Time::from_nanos(self.t_ns),
            sonar: stamp(Time::from_nanos(self.t_ns), sonar),
            vision: stamp(Time::from_nanos(self.t_ns), vision),
            flow: stamp(Time::from_nanos(self.t_ns), flow),
            mode: self.mode,
            forward_speed: V,
        });
        let omega = match flow_weight {
            None => out.omega_command,
            Some(w) => w * out.flow.command.unwrap() + (1.0 - w) * out.posture.command.unwrap(),
        };
        self.plant.step(out.forward_speed, omega, 0.1).unwrap();
        self.t_ns += TICK_NS / 2;
        self.sip();
        self.plant.step(out.forward_speed, omega, 0.1).unwrap();
        self.t_ns += TICK_NS / 2;
        out
    }
}

/// The first time (s) after which |x̃| stays below `tol` until the end of `xs` (sampled per tick);
/// `None` if it never settles.
fn settling_time(xs: &[f64], tol: f64) -> Option<f64> {
    let last_out = xs.iter().rposition(|x| x.abs() >= tol);
    match last_out {
        None => Some(0.0),
        Some(i) if i + 1 < xs.len() => Some((i + 1) as f64 * 0.2),
        Some(_) => None,
    }
}

struct Trace {
    x: Vec<f64>,
    v: Vec<f64>,
    outs: Vec<TickOutput>,
}

fn run(r: &mut Run, seconds: f64, gains: &PostureGains) -> Trace {
    let n = (seconds / 0.2).round() as usize;
    let mut t = Trace {
        x: Vec::with_capacity(n + 1),
        v: Vec::with_capacity(n + 1),
        outs: Vec::with_capacity(n),
    };
    for _ in 0..n {
        let s = r.plant.state();
        t.x.push(s.x);
        t.v.push(gains.lyapunov(s.x, s.theta));
        t.outs.push(r.tick());
    }
    let s = r.plant.state();
    t.x.push(s.x);
    t.v.push(gains.lyapunov(s.x, s.theta));
    t
}

/// Runs `mode` for 120 s with sensor noise, sonar and vision both absent for t ∈ [30, 50) s and the
/// flow absent (textureless walls) for t ∈ [70, 100) s.
fn run_with_outages(
    p: &ControllerParams,
    mode: ControlMode,
    seed: u64,
) -> (Vec<f64>, Vec<TickOutput>) {
    let mut r = Run::new(p, 0.1, 0.0, mode).noisy(sensor_noise(), seed);
    let (mut xs, mut outs) = (Vec::new(), Vec::new());
    for k in 0..600 {
        let t = k as f64 * 0.2;
        xs.push(r.plant.state().x);
        let blind = (30.0..50.0).contains(&t);
        let plain = (70.0..100.0).contains(&t);
        r.sip();
        let s = r.plant.state();
        let nz = r.noise;
        let sonar = (!blind).then(|| PostureMeasurement {
            x: Some(s.x + r.n(nz.sonar_x)),
            theta: s.theta + r.n(nz.sonar_theta),
        });
        let vision = (!blind).then(|| PostureMeasurement {
            x: Some(s.x + r.n(nz.vision_x)),
            theta: s.theta + r.n(nz.vision_theta),
        });
        let flow = corridor_flow(&s, V, HALF_WIDTH, WINDOW_R, FOCAL)
            .filter(|_| !plain)
            .map(|mut f| {
                f.rdot_x1 += r.n(nz.flow_px_s) / ALPHA;
                f.rdot_x2 += r.n(nz.flow_px_s) / ALPHA;
                f
            });
        let out = r.ctl.step(&TickMeasurements {
            now: Time::from_nanos(r.t_ns),
            sonar: stamp(Time::from_nanos(r.t_ns), sonar),
            vision: stamp(Time::from_nanos(r.t_ns), vision),
            flow: stamp(Time::from_nanos(r.t_ns), flow),
            mode,
            forward_speed: V,
        });
        r.plant
            .step(out.forward_speed, out.omega_command, 0.1)
            .unwrap();
        r.t_ns += TICK_NS / 2;
        r.sip();
        r.plant
            .step(out.forward_speed, out.omega_command, 0.1)
            .unwrap();
        r.t_ns += TICK_NS / 2;
        outs.push(out);
    }
    (xs, outs)
}

/// How V behaves along a run that may start by rising: sampled once per step.
struct Rise {
    /// Largest rise of V above its running minimum, relative to V at the start.
    total: f64,
    /// Steps until V is back at or below its starting value (`len` if never).
    back_after: usize,
    /// Largest growth of V in one step after that, relative to V at the start.
    later_step: f64,
    /// Largest growth of V in any one step, relative to V before that step.
    largest_step: f64,
}

fn lyapunov_rise(v: &[f64]) -> Rise {
    let mut min = v[0];
    let mut total = 0.0f64;
    for &x in v {
        total = total.max(x - min);
        min = min.min(x);
    }
    let back_after = v
        .iter()
        .skip(1)
        .position(|&x| x <= v[0])
        .map_or(v.len(), |i| i + 1);
    let later_step = v[back_after.min(v.len())..]
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(0.0f64, f64::max);
    let largest_step = v
        .windows(2)
        .map(|w| (w[1] - w[0]) / w[0])
        .fold(0.0f64, f64::max);
    Rise {
        total: total / v[0],
        back_after,
        later_step: later_step / v[0],
        largest_step,
    }
}

/// Eq. (30) written out from `method.md` with the paper's gains (K_s1 = 0.24, a₁ = 0.2, K_s2 = 0.48,
/// a₂ = 0.1), independently of `PostureGains`: the desired rotation at (x̃, θ) and speed `V`.
fn eq30_omega_d(x: f64, theta: f64) -> f64 {
    let k_theta = 0.24 / (0.2 + theta.abs());
    let k_x = 0.48 / (0.1 + x.abs());
    let sinc = if theta.abs() < 1e-9 {
        1.0
    } else {
        theta.sin() / theta
    };
    -k_theta * theta - k_x * x * V * sinc
}

/// `V = θ²/2 + K_s2 (|x̃| − a₂ ln(1 + |x̃|/a₂))`, the closed form of `∫₀^x̃ K_x(s) s ds`.
fn eq30_lyapunov(x: f64, theta: f64) -> f64 {
    let ax = x.abs();
    0.5 * theta * theta + 0.48 * (ax - 0.1 * (ax / 0.1).ln_1p())
}

/// The continuous-time reference for the start of a run: the kinematics (ẋ̃ = v sin θ, θ̇ = ω) with the
/// inner loop a perfect model gives (method.md: ω̃̈ + k_dω ω̃̇ + k_pω ω̃ = 0, ω̃ = ω_d − ω, k_pω = 10,
/// k_dω = 6), from rest (ω = ω̇ = 0), by RK4 at 1 ms. No tick, no zero-order hold, no estimation: the rise
/// of V it shows is the least the paper's gains allow. Returns V every 1 ms.
fn ideal_inner_loop_v(x0: f64, theta0: f64, seconds: f64) -> Vec<f64> {
    let (k_p, k_d, dt) = (10.0, 6.0, 1e-3);
    let h = 1e-6;
    let dwd_dx = (eq30_omega_d(x0 + h, theta0) - eq30_omega_d(x0 - h, theta0)) / (2.0 * h);
    // State (x̃, θ, ω̃, ω̃̇); at rest ω̃ = ω_d and ω̃̇ = ω̇_d = ∂ω_d/∂x̃ · v sin θ (the θ term has ω = 0).
    let mut s = [
        x0,
        theta0,
        eq30_omega_d(x0, theta0),
        dwd_dx * V * theta0.sin(),
    ];
    let f = |s: [f64; 4]| {
        let omega = eq30_omega_d(s[0], s[1]) - s[2];
        [V * s[1].sin(), omega, s[3], -k_d * s[3] - k_p * s[2]]
    };
    let n = (seconds / dt).round() as usize;
    let mut v = Vec::with_capacity(n + 1);
    v.push(eq30_lyapunov(s[0], s[1]));
    for _ in 0..n {
        let at = |k: [f64; 4], c: f64| std::array::from_fn(|j| s[j] + c * k[j]);
        let k1 = f(s);
        let k2 = f(at(k1, dt / 2.0));
        let k3 = f(at(k2, dt / 2.0));
        let k4 = f(at(k3, dt));
        for j in 0..4 {
            s[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        v.push(eq30_lyapunov(s[0], s[1]));
    }
    v
}

#[test]
fn posture_controller_centres_from_0_3_m_and_v_never_grows() {
    let p = paper();
    let mut r = Run::new(&p, 0.3, 0.0, ControlMode::Posture);
    let t = run(&mut r, 80.0, &p.posture);
    assert!(t.outs.iter().all(|o| o.stop.is_none() && !o.saturated));
    assert!(t.outs.iter().all(|o| o.forward_speed == V));
    let settle = settling_time(&t.x, 0.02).expect("never settled within 2 cm");
    // V never grows along the run (to rounding).
    let mut worst = 0.0f64;
    for w in t.v.windows(2) {
        worst = worst.max(w[1] - w[0]);
    }
    let overshoot = t.x.iter().cloned().fold(0.0f64, |m, x| m.max(-x));
    eprintln!(
        "posture from 0.3 m: |x̃| < 2 cm from {settle:.1} s on; largest V increase per tick {worst:e} \
         (V0 = {:.5}); overshoot {:.4} m; |x̃| at 80 s {:.2e} m",
        t.v[0],
        overshoot,
        t.x.last().unwrap().abs()
    );
    assert!(settle <= 40.0, "settled at {settle} s");
    assert!(worst <= 1e-12 * t.v[0], "V grew by {worst:e}");
}

#[test]
fn posture_control_rides_out_dropped_sips() {
    // Two SIPs of every five lost (gaps up to 300 ms), with sensor noise: the rate estimator bridges
    // them and the posture controller still centres from 0.3 m within 40 s, never stopping.
    let p = paper();
    let mut r = Run::new(&p, 0.3, 0.0, ControlMode::Posture).noisy(sensor_noise(), 5);
    r.drop = |i| i % 5 == 1 || i % 5 == 2;
    let t = run(&mut r, 80.0, &p.posture);
    assert!(t.outs.iter().all(|o| o.stop.is_none() && o.rates.is_some()));
    let settle = settling_time(&t.x, 0.02).expect("never settled");
    eprintln!("posture with 40 % of SIPs dropped and noise: |x̃| < 2 cm from {settle:.1} s on");
    assert!(settle <= 40.0);
}

#[test]
fn posture_controller_from_the_corners_stays_in_the_corridor() {
    let p = paper();
    let th = 15f64.to_radians();
    for (x0, th0) in [(0.4, th), (0.4, -th), (-0.4, th), (-0.4, -th)] {
        let mut r = Run::new(&p, x0, th0, ControlMode::Posture);
        let t = run(&mut r, 80.0, &p.posture);
        let max_abs = t.x.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let rise = lyapunov_rise(&t.v);
        let settle = settling_time(&t.x, 0.02);
        // The test's V is the same function as the reference's, computed independently.
        assert!((t.v[0] - eq30_lyapunov(x0, th0)).abs() < 1e-12 * t.v[0]);
        let ideal = lyapunov_rise(&ideal_inner_loop_v(x0, th0, 20.0));
        eprintln!(
            "posture from x̃ = {x0:+} m, θ = {:+.0}°: max |x̃| {max_abs:.4} m, V rise {:.2} % of V0 \
             (largest single tick {:.2} %; back below V0 after {} ticks, then at most {:.1e} V0 per \
             tick); continuous perfect inner loop: {:.2} %, back after {:.3} s; |x̃| < 2 cm from \
             {settle:?} s",
            th0.to_degrees(),
            rise.total * 100.0,
            rise.largest_step * 100.0,
            rise.back_after,
            rise.later_step,
            ideal.total * 100.0,
            ideal.back_after as f64 * 1e-3,
        );
        assert!(
            max_abs < HALF_WIDTH - ROBOT_HALF_WIDTH,
            "left the corridor: {max_abs}"
        );
        assert!(t.outs.iter().all(|o| o.stop.is_none()));
        if x0 * th0 > 0.0 {
            // Heading toward the near wall (x̃ θ > 0), V̇ = −K_θ θ² − θ ω̃ (ω̃ = ω_d − ω): ω starts at
            // 0 while eq. (30) asks −0.21 rad/s, so V rises until the inner loop has caught up. Even a
            // perfect, continuous inner loop with the paper's k_pω = 10, k_dω = 6 (time constant
            // ≈ 0.5 s) lets it rise 3.14 % and takes 0.9 s to bring it back below V0: that is the
            // floor the paper's gains set, above the "about 2 %". The 200 ms tick's zero-order
            // hold and the 100 ms SIPs add 1.9 points (measured 5.03 %, 2.4 % in the largest tick,
            // back below V0 after 13 ticks). Bounds: at most 2.5 points above the reference, 3 % in
            // one tick, back below V0 within 3 s, and from then on no tick adds more than 0.1 % of V0.
            assert!(
                (0.025..0.04).contains(&ideal.total),
                "reference rise {:.3} %",
                ideal.total * 100.0
            );
            assert!(
                rise.total < ideal.total + 0.025,
                "V rose by {:.2} % against the reference's {:.2} %",
                rise.total * 100.0,
                ideal.total * 100.0
            );
            assert!(
                rise.largest_step < 0.03,
                "V rose by {:.2} % in one tick",
                rise.largest_step * 100.0
            );
            assert!(
                rise.back_after <= 15,
                "V above V0 for {} ticks",
                rise.back_after
            );
            assert!(rise.later_step < 1e-3, "later rise {:e}", rise.later_step);
        } else {
            // Heading away: V never rises, in the reference or at the tick.
            assert!(ideal.total < 1e-9, "reference rose by {:e}", ideal.total);
            assert!(rise.total < 1e-9, "V rose by {:e}", rise.total);
        }
        assert!(settle.is_some_and(|s| s <= 60.0));
    }
}

fn flow_params(law: FlowLaw) -> ControllerParams {
    let mut p = paper();
    p.flow.law = law;
    p
}

#[test]
fn flow_controller_centres_and_the_literal_law_does_not() {
    for x0 in [0.3, -0.3] {
        let p = flow_params(FlowLaw::Centering);
        let mut r = Run::new(&p, x0, 0.0, ControlMode::Flow);
        let t = run(&mut r, 180.0, &p.posture);
        assert!(t.outs.iter().all(|o| o.stop.is_none() && o.flow.valid));
        let settle = settling_time(&t.x, 0.05).expect("flow controller never settled");
        let max_abs = t.x.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        eprintln!(
            "flow (centring) from {x0:+} m: |x̃| < 5 cm from {settle:.1} s on; max |x̃| {max_abs:.3} m; \
             |x̃| at 180 s {:.2e} m",
            t.x.last().unwrap().abs()
        );
        assert!(settle <= 120.0, "settled at {settle} s");
        assert!(max_abs <= x0.abs() + 1e-9);

        let p = flow_params(FlowLaw::Literal);
        let mut r = Run::new(&p, x0, 0.0, ControlMode::Flow);
        let t = run(&mut r, 120.0, &p.posture);
        // The literal law turns toward the nearer wall: |x̃| grows until the windows lose a wall.
        let reached = t.x.iter().position(|x| x.abs() > 0.7);
        eprintln!(
            "flow (literal) from {x0:+} m: |x̃| > 0.7 m at {:?} s",
            reached.map(|i| i as f64 * 0.2)
        );
        assert!(reached.is_some_and(|i| i as f64 * 0.2 < 120.0));
        assert!(
            t.x[reached.unwrap()] * x0 > 0.0,
            "it went to the nearer wall"
        );
    }
}

/// The measurement noise of the fused-control comparison: sonar x̃ 1 cm and θ 0.03 rad (7 mm over
/// the 226 mm baseline), vision x̃ 1 cm (2.5 px of δ_x) and θ 5 mrad (4.5 px of x_v), flow 0.25 px/s per
/// window (0.05 px per 200 ms frame), odometric ω 3 mrad/s per SIP. The last is pessimistic: it is the
/// P2DX's wheel-speed quantum (1 mm/s per wheel, × DiffConvFactor/2 = 2.8 mrad/s) taken as a standard
/// deviation, where rounding both wheels alone would give 2.8 mrad/s × √2/√12 = 1.14 mrad/s.
fn sensor_noise() -> Noise {
    Noise {
        sonar_x: 0.01,
        sonar_theta: 0.03,
        vision_x: 0.01,
        vision_theta: 0.005,
        flow_px_s: 0.25,
        omega: 0.003,
    }
}

/// Steady-state lateral error of the fused, posture-alone and flow-alone controllers, each mode
/// driven by the same noise sequence per seed.
struct Comparison {
    /// Pooled RMS of x̃ over the last 90 s of each 150 s run from 0.1 m off centre, m: fused, posture,
    /// flow.
    rms: [f64; 3],
    /// Per seed, fused RMS / posture RMS.
    fused_over_posture: Vec<f64>,
    /// Mean weight of the flow controller in the fused command over the steady state.
    flow_weight: f64,
}

const MODES: [ControlMode; 3] = [ControlMode::Fused, ControlMode::Posture, ControlMode::Flow];

fn compare(noise: Noise, seeds: u64, modes: &[ControlMode]) -> Comparison {
    compare_with(&paper(), noise, seeds, modes)
}

fn compare_with(
    p: &ControllerParams,
    noise: Noise,
    seeds: u64,
    modes: &[ControlMode],
) -> Comparison {
    let p = p.clone();
    let mut sum_sq = [0.0f64; 3];
    let mut count = 0usize;
    let mut fused_over_posture = Vec::new();
    let mut w_sum = 0.0f64;
    for seed in 0..seeds {
        let mut ss = [0.0f64; 3];
        for (m, &mode) in MODES.iter().enumerate() {
            if !modes.contains(&mode) {
                continue;
            }
            let mut r = Run::new(&p, 0.1, 0.0, mode).noisy(noise, 1000 + seed);
            let t = run(&mut r, 150.0, &p.posture);
            assert!(t.outs.iter().all(|o| o.stop.is_none()));
            let tail = &t.x[t.x.len() - 450..];
            ss[m] = tail.iter().map(|x| x * x).sum();
            sum_sq[m] += ss[m];
            if m == 0 {
                count += tail.len();
                for o in &t.outs[t.outs.len() - 450..] {
                    w_sum += o.flow.weight;
                }
            }
        }
        fused_over_posture.push((ss[0] / ss[1]).sqrt());
    }
    Comparison {
        rms: sum_sq.map(|s| (s / count as f64).sqrt()),
        fused_over_posture,
        flow_weight: w_sum / count as f64,
    }
}

#[test]
fn fused_control_beats_both_single_controllers_when_the_sensors_limit() {
    // The paper's claim where its premise holds: the controllers' errors come from their own
    // measurements (sonar, vision, flow noise as in `sensor_noise`), odometry is exact. 20 seeds.
    let c = compare(
        Noise {
            omega: 0.0,
            ..sensor_noise()
        },
        20,
        &MODES,
    );
    let worst = c.fused_over_posture.iter().cloned().fold(0.0f64, f64::max);
    eprintln!(
        "exact odometry, 20 seeds: steady-state lateral RMS fused {:.3} mm, posture {:.3} mm, flow \
         {:.3} mm; fused / posture {:.4} (worst seed {worst:.4}); mean flow weight {:.3}",
        c.rms[0] * 1e3,
        c.rms[1] * 1e3,
        c.rms[2] * 1e3,
        c.rms[0] / c.rms[1],
        c.flow_weight
    );
    // Measured: 1.249 mm against posture 1.290 mm and flow 1.468 mm (0.968×), worst seed 1.006×
    // posture, flow weight 0.119.
    assert!(c.rms[0] < 0.98 * c.rms[1].min(c.rms[2]));
    // Seed by seed, a 90 s tail of a loop whose error decorrelates in a few seconds holds only a few
    // dozen independent samples, so one seed can land either way by chance. The claim per seed is a
    // sign test: were fused no better than posture (a median ratio ≥ 1), 15 or more of 20 seeds
    // below 1 would happen with probability 2.1 % (binomial, p = 1/2).
    let below = c.fused_over_posture.iter().filter(|&&r| r < 1.0).count();
    assert!(
        below >= 15,
        "fused below posture on only {below} of 20 seeds (worst {worst})"
    );
    assert!(
        c.flow_weight > 0.05,
        "flow barely took part: {}",
        c.flow_weight
    );
}

#[test]
fn fused_control_matches_the_posture_controller_when_odometry_limits() {
    // With the pessimistic 3 mrad/s of odometric noise (`sensor_noise`), over 20 seeds.
    let c = compare(sensor_noise(), 20, &MODES);
    let ratio = c.rms[0] / c.rms[1].min(c.rms[2]);
    let worst = c.fused_over_posture.iter().cloned().fold(0.0f64, f64::max);
    eprintln!(
        "3 mrad/s odometric noise, 20 seeds: steady-state lateral RMS fused {:.3} mm, posture \
         {:.3} mm, flow {:.3} mm; fused / better single = {ratio:.5} (worst seed {worst:.5}); mean \
         flow weight {:.2e}",
        c.rms[0] * 1e3,
        c.rms[1] * 1e3,
        c.rms[2] * 1e3,
        c.flow_weight
    );
    // Here the odometric noise dominates (3.9 of the posture controller's 4.5 mm): it enters both
    // commands through the shared inverse-dynamics compensation, so neither controller's variance
    // sees it, and a controller that corrects x̃ 24× more weakly lets it drift further. The best
    // blend is then no flow at all (`any_fixed_flow_weight_adds_lateral_error`); the DIF gives flow
    // about 0.1 % and the fused error is the posture controller's to within 0.5 % (measured
    // +0.03 % pooled, +0.06 % on the worst seed). `the_flow_share_pays_off_below_an_odometric_noise`
    // shows where the regime changes.
    assert!(
        ratio <= 1.005,
        "fused is {ratio} × the better single controller"
    );
    assert!(worst <= 1.01);
    assert!(c.rms[0] < 0.5 * c.rms[2]);
}

#[test]
fn the_flow_share_pays_off_below_an_odometric_noise() {
    // Fused / posture over 20 seeds as the odometric noise grows: the DIF lowers the flow weight as
    // the flow command's own variance grows, fused stays below posture up to about 0.5 mrad/s and
    // never goes more than 0.5 % above it. Measured: 0.968, 0.995, 1.0003, 1.0003 at 0, 0.4, 1.14,
    // 3 mrad/s; flow weight 0.119, 0.027, 0.0047, 0.0011.
    let mut last_weight = f64::INFINITY;
    let mut ratios = Vec::new();
    for omega in [0.0, 0.0004, 0.00114, 0.003] {
        let c = compare(
            Noise {
                omega,
                ..sensor_noise()
            },
            20,
            &[ControlMode::Fused, ControlMode::Posture],
        );
        let ratio = c.rms[0] / c.rms[1];
        eprintln!(
            "odometric noise {:.2} mrad/s: fused / posture {ratio:.4}, flow weight {:.2e}",
            omega * 1e3,
            c.flow_weight
        );
        assert!(c.flow_weight < last_weight);
        last_weight = c.flow_weight;
        ratios.push(ratio);
    }
    assert!(ratios[0] < 0.98 && ratios[1] < 1.0, "{ratios:?}");
    assert!(ratios.iter().all(|&r| r <= 1.005), "{ratios:?}");
}

#[test]
fn fused_control_survives_what_stops_each_single_controller() {
    // The paper's experiment in miniature (section VI, Figs. 9–13): blind stretch (no sonar, no lines)
    // and a textureless stretch (no flow). Each single controller must stop in the stretch it cannot
    // see; the fused one keeps driving on the other and stays near the centreline.
    use agvd::control::StopCause;
    let p = paper();
    let in_range = |k: usize, a: f64, b: f64| (a..b).contains(&(k as f64 * 0.2));
    for seed in 0..5u64 {
        let (xs, outs) = run_with_outages(&p, ControlMode::Fused, 7 + seed);
        assert!(
            outs.iter()
                .all(|o| o.stop.is_none() && o.forward_speed > 0.0)
        );
        let max_abs = xs.iter().skip(150).fold(0.0f64, |m, x| m.max(x.abs()));
        for (k, o) in outs.iter().enumerate() {
            if in_range(k, 32.0, 50.0) {
                assert!(!o.posture.valid && o.flow.weight == 1.0, "tick {k}");
            }
            if in_range(k, 70.0, 100.0) {
                assert!(!o.flow.valid && o.posture.weight == 1.0, "tick {k}");
            }
        }
        let (_, posture) = run_with_outages(&p, ControlMode::Posture, 7 + seed);
        let (_, flow) = run_with_outages(&p, ControlMode::Flow, 7 + seed);
        let stops = |outs: &[TickOutput], why| outs.iter().filter(|o| o.stop == Some(why)).count();
        let posture_stops = stops(&posture, StopCause::StaleState);
        let flow_stops = stops(&flow, StopCause::NoFlow);
        if seed == 0 {
            eprintln!(
                "outages: fused never stops, max |x̃| after 30 s {max_abs:.4} m; posture alone stops \
                 {posture_stops} ticks (stale state), flow alone {flow_stops} ticks (no flow)"
            );
        }
        assert!(max_abs < 0.1, "fused strayed {max_abs} m");
        // Posture: stale from the 10th blind tick (31.8 s, max_stale_ticks = 10) through the last
        // blind tick (49.8 s): 91 ticks. Flow: every tick of the 30 s textureless stretch, 150.
        assert_eq!(posture_stops, 91);
        assert_eq!(flow_stops, 150);
    }
}

#[test]
fn the_papers_variance_weighting_against_the_authority_weighting() {
    // Stage 2 weighted as the paper does (the controllers' own running variances) and as agvd does by
    // default (the variance of the lateral correction each command stands for), fused vs posture
    // alone, 20 seeds, sensor noise, exact and noisy odometry (1.14 mrad/s: the P2DX's 1 mm/s wheel-speed
    // quantisation alone). Measured: exact, fused 0.793 mm (variance) vs 1.249 mm (authority), posture
    // 1.290 mm; at 3 mrad/s, 4.913 mm vs 4.408 mm, posture 4.407 mm.
    for omega in [0.0, 0.00114, 0.003] {
        let noise = Noise {
            omega,
            ..sensor_noise()
        };
        let mut row = Vec::new();
        for w in [Weighting::Authority, Weighting::Variance] {
            let mut p = paper();
            p.command.weighting = w;
            let c = compare_with(&p, noise, 20, &[ControlMode::Fused, ControlMode::Posture]);
            eprintln!(
                "odometric noise {:.1} mrad/s, {} weighting: fused {:.3} mm, posture {:.3} mm, \
                 fused / posture {:.4}, flow weight {:.4}",
                omega * 1e3,
                w.as_str(),
                c.rms[0] * 1e3,
                c.rms[1] * 1e3,
                c.rms[0] / c.rms[1],
                c.flow_weight
            );
            row.push(c);
        }
        // The paper's weighting hands flow more of the command: its variance is smaller than its
        // weak authority makes it count for.
        assert!(row[1].flow_weight > 5.0 * row[0].flow_weight);
        let (authority, variance) = (row[0].rms[0], row[1].rms[0]);
        if omega == 0.0 {
            // Errors from the controllers' own sensors only: flow's independent error averages out,
            // and more of it helps.
            assert!(variance < authority && authority < row[0].rms[1]);
        } else if omega >= 0.003 {
            // Odometric noise enters both commands through the shared compensation, which neither
            // variance sees: the weak flow law turns its share into lateral error.
            assert!(variance > authority && authority <= 1.005 * row[0].rms[1]);
        }
    }
}

#[test]
fn any_fixed_flow_weight_adds_lateral_error() {
    // Why stage 2 weights by lateral authority: blending a fixed share w of the flow command into the
    // posture command only adds steady-state lateral error under sensor noise, because the flow law
    // corrects x̃ about 24× more weakly.
    let p = paper();
    let ws = [0.0, 0.05, 0.2, 0.5];
    let mut rms = [0.0f64; 4];
    for (i, &w) in ws.iter().enumerate() {
        let mut ss = 0.0;
        let mut n = 0usize;
        for seed in 0..8u64 {
            let mut r =
                Run::new(&p, 0.1, 0.0, ControlMode::Fused).noisy(sensor_noise(), 1000 + seed);
            for k in 0..750 {
                let x = r.plant.state().x;
                if k >= 300 {
                    ss += x * x;
                    n += 1;
                }
                r.tick_blended(Some(w));
            }
        }
        rms[i] = (ss / n as f64).sqrt();
    }
    eprintln!("fixed flow weight {ws:?}: steady-state lateral RMS {rms:.5?} m");
    // The claim is the ordering: every share of flow adds error, more share more error.
    for pair in rms.windows(2) {
        assert!(pair[1] > pair[0], "{rms:?}");
    }
}

/// The robust inner loop (the default) on plants that are not its model: static gain ×0.5 to ×2.5 and
/// natural frequency ×0.5 to ×2 of the model (same damping), from 0.3 m off centre and from the
/// corners (±0.4 m, ±15°), exact measurements. It must stay in the corridor, never stop and settle
/// within 2 cm. With `ω = g ω_d` (`g` the plant's gain over `c k`, the loop's design gain) the
/// posture law's Lyapunov function becomes `V_g = θ²/2 + g ∫ K_x(s) s ds`, `V̇_g = −g K_θ θ² ≤ 0`: its
/// rise (from the plant's lag and the tick) is reported.
#[test]
fn the_robust_loop_holds_on_plants_that_are_not_its_model() {
    let p = ControllerParams::default();
    assert_eq!(p.inner, InnerMode::Robust);
    let m = p.dynamics;
    let c = p.robust.max_gain_ratio;
    let mut worst_settle: f64 = 0.0;
    let mut worst_x: f64 = 0.0;
    for gain in [0.5, 1.0, 2.5] {
        for wn in [0.5, 1.0, 2.0] {
            let plant = RobotDynamics {
                k: m.k * gain,
                a: m.a * wn * wn,
                b: m.b * wn,
            };
            let th = 15f64.to_radians();
            for (x0, th0) in [(0.3, 0.0), (0.4, th), (0.4, -th), (-0.4, th), (-0.4, -th)] {
                let mut r = Run::on_plant(&p, plant, x0, th0, ControlMode::Posture);
                let t = run(&mut r, 90.0, &p.posture);
                let g = gain / c;
                let vg: Vec<f64> =
                    t.x.iter()
                        .zip(&t.v)
                        .map(|(x, v)| {
                            // V = θ²/2 + W(x̃): V_g = V − (1 − g) W.
                            let w = p.posture.lyapunov(*x, 0.0);
                            v - (1.0 - g) * w
                        })
                        .collect();
                let rise = lyapunov_rise(&vg);
                let max_abs = t.x.iter().fold(0.0f64, |a, x| a.max(x.abs()));
                let settle = settling_time(&t.x, 0.02);
                eprintln!(
                    "robust, gain ×{gain}, ω_n ×{wn}, from ({x0:+}, {:+.0}°): max |x̃| {max_abs:.3} m, \
                     |x̃| < 2 cm from {settle:?} s, V_g rise {:.2} %",
                    th0.to_degrees(),
                    rise.total * 100.0
                );
                assert!(t.outs.iter().all(|o| o.stop.is_none()));
                assert!(
                    max_abs < HALF_WIDTH - ROBOT_HALF_WIDTH,
                    "gain ×{gain}, ω_n ×{wn}: left the corridor ({max_abs} m)"
                );
                let s = settle.unwrap_or(f64::INFINITY);
                // The slowest corner (gain ×0.5: the law at 0.2 of its design gain) settles within 60 s.
                assert!(s <= 60.0, "gain ×{gain}, ω_n ×{wn}: settled at {s} s");
                worst_settle = worst_settle.max(s);
                if x0.abs() == 0.3 {
                    worst_x = worst_x.max(max_abs - 0.3);
                }
            }
        }
    }
    eprintln!(
        "robust loop: worst settling {worst_settle:.1} s, worst overshoot beyond the start {worst_x:.4} m"
    );
}
