//! Each measurement is fused once, at the time it was taken: stage 1 behind the control stage equals a
//! central Kalman filter, written here, over the unique measurements, whatever the camera's rate.
//!
//! The control stage is fed as the stage graph feeds it: the newest sonar and vision samples on every
//! 200 ms tick for as long as they are younger than 600 ms (so at 2.5 fps each frame is handed on two
//! ticks), odometry every 100 ms. The robot turns in place at a constant rate (v = 0), so the model is
//! linear, the two components decouple and the filter below is two scalar Kalman filters; a late
//! measurement is brought to the tick by the turn since it was taken (θ + ω·age). Its recursive
//! variances see each unique sample once, as section III.C defines them.

use std::time::Duration;

use agvd::clock::Time;
use agvd::config::{Config, ControlMode};
use agvd::control::ControlLoop;
use agvd::daemon::adapters::ControlStage;
use agvd::fusion::PostureMeasurement;
use agvd::pipeline::TelemetryRow;
use agvd::pipeline::{Controller, PostureSample, RobotSample, TickInputs};

/// The constant turn rate, rad/s (paper convention).
const OMEGA: f64 = 0.05;
/// The true lateral offset, m.
const X: f64 = 0.1;
const TICK_MS: u64 = 200;
const SIP_MS: u64 = 100;
/// How long the graph hands a sample on (`run.max_estimate_age_ms`).
const MAX_AGE_MS: u64 = 600;

fn theta_at(t: Time) -> f64 {
    -0.02 + OMEGA * t.as_secs_f64()
}

/// Deterministic noise in [−a, a].
fn noise(i: u64, a: f64) -> f64 {
    let h = i
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .rotate_left(29)
        .wrapping_mul(0xBF58_476D_1CE4_E5B9);
    a * ((h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0)
}

fn sample(seq: u64, at: Time, salt: u64, ax: f64, at_: f64) -> PostureSample {
    PostureSample {
        stamp: at,
        seq,
        posture: Some(PostureMeasurement {
            x: Some(X + noise(seq * 7 + salt, ax)),
            theta: theta_at(at) + noise(seq * 7 + salt + 3, at_),
        }),
        quality: 1.0,
        pitch_rad: None,
    }
}

/// One scalar Kalman filter per component, with the recursive variance of each source's signal.
struct Central {
    x: [f64; 2],
    p: [f64; 2],
    /// (mean, variance) of sonar x, sonar θ, vision x, vision θ.
    mv: [(f64, f64); 4],
}

impl Central {
    fn update(&mut self, source: usize, z: [f64; 2], floors: [f64; 2], lambda: f64) {
        for c in 0..2 {
            let (m0, s0) = self.mv[2 * source + c];
            let m1 = m0 + lambda * (z[c] - m0);
            let s1 = s0 + lambda * ((z[c] - m1).powi(2) - s0);
            self.mv[2 * source + c] = (m1, s1);
            let r = s1 + floors[c];
            let k = self.p[c] / (self.p[c] + r);
            self.x[c] += k * (z[c] - self.x[c]);
            self.p[c] *= 1.0 - k;
        }
    }
}

/// Runs 30 s at `fps`; returns the ticks whose vision sample was new, and the worst differences.
fn run(fps: f64) -> (usize, usize, f64, f64) {
    let cfg = Config::default();
    let f = &cfg.fusion;
    let ctl = ControlLoop::new(&cfg.controllers, f).unwrap();
    let mut stage = ControlStage::new(ctl, ControlMode::Posture, 0.0);
    let mut kf = Central {
        x: [0.0, 0.0],
        p: [f.initial_std_x.powi(2), f.initial_std_theta.powi(2)],
        mv: [(0.0, 0.0); 4],
    };
    let frame_period = Duration::from_secs_f64(1.0 / fps);
    // Frames are captured 13 ms into each period and ready 60 ms later (exposure, line detection).
    let capture = |n: u64| Time::from_millis(13) + frame_period * n as u32;
    let ready = |n: u64| capture(n) + Duration::from_millis(60);
    // Sonar estimates change every 300 ms, taken 50 ms before the SIP that brings them.
    let sonar_at = |n: u64| Time::from_millis(250 + 300 * n);
    let (mut sip, mut frame, mut sonar_seq) = (0u64, None::<u64>, None::<u64>);
    let mut latest_robot: Option<RobotSample> = None;
    let mut last_tick: Option<Time> = None;
    let (mut fused_sonar, mut fused_vision) = (
        std::collections::HashSet::new(),
        std::collections::HashSet::new(),
    );
    let (mut worst_x, mut worst_p) = (0.0f64, 0.0f64);
    for tick in 0..150u64 {
        let now = Time::from_millis(TICK_MS * (tick + 1));
        // Odometry (and the sonar estimate it carries) up to now.
        while Time::from_millis(SIP_MS * sip) <= now {
            let t = Time::from_millis(SIP_MS * sip);
            while sonar_at(sonar_seq.map_or(0, |s| s + 1)) + Duration::from_millis(50) <= t {
                sonar_seq = Some(sonar_seq.map_or(0, |s| s + 1));
            }
            let sonar = match sonar_seq {
                Some(s) => sample(s, sonar_at(s), 1, 0.02, 0.03),
                None => PostureSample {
                    stamp: t,
                    seq: 0,
                    posture: None,
                    quality: 0.0,
                    pitch_rad: None,
                },
            };
            let r = RobotSample {
                stamp: t,
                seq: sip,
                sonar,
                omega_rad_s: OMEGA,
                speed_m_s: 0.0,
                motors_enabled: true,
            };
            stage.on_robot(&r);
            latest_robot = Some(r);
            sip += 1;
        }
        // The newest frame processed by now, as the graph's latest-value slot holds it.
        while ready(frame.map_or(0, |n| n + 1)) <= now {
            frame = Some(frame.map_or(0, |n| n + 1));
        }
        let fresh = |stamp: Time| now.saturating_since(stamp) <= Duration::from_millis(MAX_AGE_MS);
        let vision = frame
            .map(|n| sample(n, capture(n), 2, 0.01, 0.004))
            .filter(|v| fresh(v.stamp));
        let robot = latest_robot.filter(|r| fresh(r.stamp));
        let mut row = TelemetryRow::default();
        stage.tick(
            &TickInputs {
                now,
                tick,
                flow: None,
                vision,
                robot,
            },
            &mut row,
        );

        // The central filter: predict over the tick, then every measurement not fused before.
        let dt = last_tick.map_or(0.0, |l| (now - l).as_secs_f64());
        last_tick = Some(now);
        if dt > 0.0 {
            kf.x[1] += OMEGA * dt;
            kf.p[0] += f.process_noise_x * dt;
            kf.p[1] += f.process_noise_theta * dt;
        }
        let forward = |s: &PostureSample| {
            let m = s.posture.unwrap();
            [
                m.x.unwrap_or(f64::NAN),
                m.theta + OMEGA * (now - s.stamp).as_secs_f64(),
            ]
        };
        if let Some(r) = robot.filter(|r| r.sonar.posture.is_some())
            && fused_sonar.insert(r.sonar.seq)
        {
            kf.update(
                0,
                forward(&r.sonar),
                [f.sonar_floor_x, f.sonar_floor_theta],
                f.variance_damping,
            );
        }
        if let Some(v) = vision
            && fused_vision.insert(v.seq)
        {
            kf.update(
                1,
                forward(&v),
                [f.vision_floor_x, f.vision_floor_theta],
                f.variance_damping,
            );
        }
        let (Some(x), Some(th), Some(px), Some(pt)) = (
            row.fused_lateral_m,
            row.fused_heading_rad,
            row.fused_lateral_var_m2,
            row.fused_heading_var_rad2,
        ) else {
            continue;
        };
        worst_x = worst_x.max((x - kf.x[0]).abs()).max((th - kf.x[1]).abs());
        worst_p = worst_p
            .max((px / kf.p[0] - 1.0).abs())
            .max((pt / kf.p[1] - 1.0).abs());
        // Each source's running variance is the one over its unique samples.
        if row.vision_new {
            let want = kf.mv[2].1;
            let got = row.vision_lateral_var_m2.unwrap();
            assert!(
                (got - want).abs() <= 1e-12 * want.max(1e-12),
                "{got} {want}"
            );
        }
    }
    (fused_vision.len(), fused_sonar.len(), worst_x, worst_p)
}

#[test]
fn stage_one_equals_a_central_kalman_filter_over_the_unique_measurements() {
    for fps in [2.5, 5.0, 10.0] {
        let (frames, sonars, dx, dp) = run(fps);
        eprintln!(
            "camera.fps {fps}: {frames} unique frames and {sonars} sonar estimates fused; \
             worst |state − KF| {dx:.2e}, worst relative covariance difference {dp:.2e}"
        );
        // 30 s of ticks: about 30·fps frames handed (at 10 fps every other one is never handed, since
        // the tick takes only the newest), 100 sonar estimates.
        let expected_frames = (30.0 * fps.min(5.0)) as usize;
        assert!(
            frames.abs_diff(expected_frames) <= 1,
            "{frames} vs {expected_frames}"
        );
        assert!(sonars.abs_diff(100) <= 1, "{sonars}");
        // Round-off of a few hundred scalar updates: the information form and the covariance form agree
        // to well within 1e-9 (a double fusion shifts the state by millimetres).
        assert!(dx < 1e-9, "state differs from the central filter by {dx}");
        assert!(
            dp < 1e-9,
            "covariance differs from the central filter by {dp}"
        );
    }
}

/// The whole daemon in simulation at camera.fps 2.5, 5 and 10: a tick whose vision sample is not new
/// leaves the vision variances where they were, and each fused frame is new once.
#[test]
fn in_the_daemon_a_frame_moves_the_variances_once() {
    use agvd::telemetry::plot::TelemetryTable;
    let dir = std::env::temp_dir().join(format!("agvd-fusion-once-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for fps in [2.5f64, 5.0, 10.0] {
        let csv = dir.join(format!("fps{fps}.csv"));
        let sets = [
            format!("camera.fps={fps:?}"),
            "run.duration_s=20.0".to_string(),
            format!("telemetry.csv={:?}", csv.display().to_string()),
            "telemetry.figures=\"\"".to_string(),
        ];
        let cfg = agvd::config::load(Some("config/paper-experiment.toml".as_ref()), &sets).unwrap();
        agvd::daemon::run(&cfg, agvd::daemon::Inputs::Live).unwrap();
        let t = TelemetryTable::read(&csv).unwrap();
        let col = |n: &str| t.column(n).unwrap().unwrap();
        let (new, var, age) = (
            col("vision_new"),
            col("vision_lateral_var_m2"),
            col("vision_age_ms"),
        );
        let (mut fused, mut repeats) = (0, 0);
        for k in 1..new.len() {
            let (Some(v0), Some(v1)) = (var[k - 1], var[k]) else {
                continue;
            };
            if new[k] == Some(1.0) {
                fused += 1;
            } else {
                repeats += 1;
                assert_eq!(
                    v0, v1,
                    "fps {fps}, tick {k}: the variance moved without a new frame"
                );
                // A sample handed again is at least a tick old.
                assert!(
                    age[k].unwrap() >= 200.0 - 1e-6,
                    "fps {fps}, tick {k}: {:?}",
                    age[k]
                );
            }
        }
        eprintln!("camera.fps {fps}: {fused} ticks fused a new frame, {repeats} had none new");
        // 20 s = 100 ticks: at 2.5 fps every other tick brings a new frame; at 5 and 10 fps every one.
        let ticks = (fused + repeats) as f64;
        let want = ticks * (fps / 5.0).min(1.0);
        assert!(
            (fused as f64 - want).abs() <= 0.05 * ticks,
            "fps {fps}: {fused} of {ticks}"
        );
    }
}
