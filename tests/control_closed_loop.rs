//! Closed loop on the plant alone: eq. (1) kinematics and eq. (2) dynamics integrated by RK4 at 2 ms,
//! the [`ControlLoop`] at the paper's 200 ms tick, odometry SIPs every 100 ms, measurements from the
//! plant's true state (sonar and vision postures; optical flow from the geometry of eq. 7 in a 2 m
//! corridor), exact or with seeded noise. The truth every assertion uses is the plant's state.
//!
//! Numbers quoted in the report come from `cargo test --test control_closed_loop -- --nocapture`.

use agvd::clock::Time;
use agvd::control::{
    ControlLoop, ControlMode, ControllerParams, FlowLaw, PostureGains, TickInputs, TickOutput,
};
use agvd::fusion::{FusionParams, PostureMeasurement};
use agvd::sim::plant::{Plant, PlantState, corridor_flow};
use agvd::vision::render::SplitMix64;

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
    rng: SplitMix64,
    /// SIPs sent so far, and which to drop: SIP `i` is lost when `drop(i)`.
    sips: u64,
    drop: fn(u64) -> bool,
}

impl Run {
    fn new(params: &ControllerParams, x0: f64, theta0: f64, mode: ControlMode) -> Run {
        let initial = PlantState {
            x: x0,
            theta: theta0,
            ..PlantState::default()
        };
        Run {
            plant: Plant::new(params.dynamics.clone(), 2e-3, initial).unwrap(),
            ctl: ControlLoop::new(params, &FusionParams::default()).unwrap(),
            t_ns: 0,
            mode,
            noise: Noise::default(),
            rng: SplitMix64::new(0),
            sips: 0,
            drop: |_| false,
        }
    }

    fn noisy(mut self, noise: Noise, seed: u64) -> Run {
        self.noise = noise;
        self.rng = SplitMix64::new(seed);
        self
    }

    fn n(&mut self, sd: f64) -> f64 {
        if sd == 0.0 {
            0.0
        } else {
            sd * self.rng.next_gaussian()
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
            .push_odometry(Time::from_nanos(self.t_ns), w)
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
            x: s.x + self.n(nz.sonar_x),
            theta: s.theta + self.n(nz.sonar_theta),
        });
        let vision = Some(PostureMeasurement {
            x: s.x + self.n(nz.vision_x),
            theta: s.theta + self.n(nz.vision_theta),
        });
        let flow = corridor_flow(&s, V, HALF_WIDTH, WINDOW_R, FOCAL).map(|mut f| {
            f.rdot_x1 += self.n(nz.flow_px_s) / ALPHA;
            f.rdot_x2 += self.n(nz.flow_px_s) / ALPHA;
            f
        });
        let out = self.ctl.step(&TickInputs {
            now: Time::from_nanos(self.t_ns),
            sonar,
            vision,
            flow,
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
            x: s.x + r.n(nz.sonar_x),
            theta: s.theta + r.n(nz.sonar_theta),
        });
        let vision = (!blind).then(|| PostureMeasurement {
            x: s.x + r.n(nz.vision_x),
            theta: s.theta + r.n(nz.vision_theta),
        });
        let flow = corridor_flow(&s, V, HALF_WIDTH, WINDOW_R, FOCAL)
            .filter(|_| !plain)
            .map(|mut f| {
                f.rdot_x1 += r.n(nz.flow_px_s) / ALPHA;
                f.rdot_x2 += r.n(nz.flow_px_s) / ALPHA;
                f
            });
        let out = r.ctl.step(&TickInputs {
            now: Time::from_nanos(r.t_ns),
            sonar,
            vision,
            flow,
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

/// Largest rise of V above its running minimum, relative to V at the start.
fn lyapunov_rise(v: &[f64]) -> f64 {
    let mut min = v[0];
    let mut rise = 0.0f64;
    for &x in v {
        rise = rise.max(x - min);
        min = min.min(x);
    }
    rise / v[0]
}

#[test]
fn posture_controller_centres_from_0_3_m_and_v_never_grows() {
    let p = ControllerParams::default();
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
    let p = ControllerParams::default();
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
    let p = ControllerParams::default();
    let th = 15f64.to_radians();
    for (x0, th0) in [(0.4, th), (0.4, -th), (-0.4, th), (-0.4, -th)] {
        let mut r = Run::new(&p, x0, th0, ControlMode::Posture);
        let t = run(&mut r, 80.0, &p.posture);
        let max_abs = t.x.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let rise = lyapunov_rise(&t.v);
        let per_tick =
            t.v.windows(2)
                .map(|w| (w[1] - w[0]) / w[0])
                .fold(0.0f64, f64::max);
        let settle = settling_time(&t.x, 0.02);
        eprintln!(
            "posture from x̃ = {x0:+} m, θ = {:+.0}°: max |x̃| {max_abs:.4} m, V rise {:.2} % of V0 \
             (largest single tick {:.2} %), |x̃| < 2 cm from {settle:?} s",
            th0.to_degrees(),
            rise * 100.0,
            per_tick * 100.0
        );
        assert!(
            max_abs < HALF_WIDTH - ROBOT_HALF_WIDTH,
            "left the corridor: {max_abs}"
        );
        assert!(t.outs.iter().all(|o| o.stop.is_none()));
        // Heading toward the near wall (x̃ θ > 0), the inner loop's lag lets V rise briefly: ω starts
        // at 0 while eq. (30) asks −0.21 rad/s, and V̇ = θ ω + K_x x̃ v sin θ is +0.020/s until ω catches
        // up. Measured: 5.0 % of V0 in all (2.4 % in the first, largest, tick); 5.1 % with the plant's
        // exact ω, ω̇ at the 200 ms tick, and still 3.2 % at a 10 ms tick (the continuous-time lag of
        // k_pω = 10, k_dω = 6), so the "about 2 %" holds per tick, not in total, with the
        // paper's gains. Bounds: 6 % in total, 3 % per tick. Heading away, V never rises.
        if x0 * th0 > 0.0 {
            assert!(rise < 0.06, "V rose by {:.2} %", rise * 100.0);
            assert!(
                per_tick < 0.03,
                "V rose by {:.2} % in one tick",
                per_tick * 100.0
            );
        } else {
            assert!(rise < 1e-9, "V rose by {rise:e}");
        }
        assert!(settle.is_some_and(|s| s <= 60.0));
    }
}

fn flow_params(law: FlowLaw) -> ControllerParams {
    let mut p = ControllerParams::default();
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
/// window (0.05 px per 200 ms frame), odometric ω 3 mrad/s per SIP (the wheel-speed quantum).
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

#[test]
fn fused_control_is_no_worse_than_the_better_single_controller() {
    // 20 seeds × 3 modes, 150 s each from 0.1 m off centre; steady state = the last 90 s. The same
    // seed gives every mode the same noise sequence.
    let p = ControllerParams::default();
    let modes = [ControlMode::Fused, ControlMode::Posture, ControlMode::Flow];
    let mut sum_sq = [0.0f64; 3];
    let mut count = 0usize;
    let mut worst_ratio = 0.0f64;
    let (mut w_sum, mut w_n) = (0.0f64, 0usize);
    for seed in 0..20u64 {
        let mut std = [0.0f64; 3];
        for (m, mode) in modes.into_iter().enumerate() {
            let mut r = Run::new(&p, 0.1, 0.0, mode).noisy(sensor_noise(), 1000 + seed);
            let t = run(&mut r, 150.0, &p.posture);
            assert!(t.outs.iter().all(|o| o.stop.is_none()));
            let tail = &t.x[t.x.len() - 450..];
            let ss: f64 = tail.iter().map(|x| x * x).sum();
            sum_sq[m] += ss;
            std[m] = (ss / tail.len() as f64).sqrt();
            if m == 0 {
                count += tail.len();
                for o in &t.outs[t.outs.len() - 450..] {
                    w_sum += o.flow.weight;
                    w_n += 1;
                }
            }
        }
        worst_ratio = worst_ratio.max(std[0] / std[1].min(std[2]));
    }
    let rms: Vec<f64> = sum_sq.iter().map(|s| (s / count as f64).sqrt()).collect();
    let ratio = rms[0] / rms[1].min(rms[2]);
    eprintln!(
        "steady-state lateral RMS over 20 seeds: fused {:.6} m, posture {:.6} m, flow {:.6} m; \
         fused / better single = {ratio:.5} (worst seed {worst_ratio:.5}); mean flow weight {:.2e}",
        rms[0],
        rms[1],
        rms[2],
        w_sum / w_n as f64
    );
    // The flow law centres about 24× more weakly than the posture law, so in steady state the DIF
    // gives it almost no weight (about 0.1 %) and the fused error equals the posture controller's to
    // within 0.5 % (measured: +0.05 % pooled, +0.11 % on the worst seed). Strictly below it is not:
    // any flow share adds lateral error here (`any_fixed_flow_weight_adds_lateral_error`).
    assert!(
        ratio <= 1.005,
        "fused is {ratio} × the better single controller"
    );
    assert!(worst_ratio <= 1.01);
    assert!(rms[0] < 0.5 * rms[2]);
}

#[test]
fn fused_control_survives_what_stops_each_single_controller() {
    // The paper's experiment in miniature (section VI, Figs. 9–13): blind stretch (no sonar, no lines)
    // and a textureless stretch (no flow). Each single controller must stop in the stretch it cannot
    // see; the fused one keeps driving on the other and stays near the centreline.
    use agvd::control::StopReason;
    let p = ControllerParams::default();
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
        let posture_stops = stops(&posture, StopReason::StaleState);
        let flow_stops = stops(&flow, StopReason::NoFlow);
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
fn any_fixed_flow_weight_adds_lateral_error() {
    // Why stage 2 weights by lateral authority: blending a fixed share w of the flow command into the
    // posture command only adds steady-state lateral error under sensor noise, because the flow law
    // corrects x̃ about 24× more weakly.
    let p = ControllerParams::default();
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
    for pair in rms.windows(2) {
        assert!(pair[1] > pair[0], "{rms:?}");
    }
    assert!(rms[3] > 1.2 * rms[0]);
}
