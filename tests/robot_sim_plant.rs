//! `agvd robot-sim`'s robot is its own robot: the rotational response of `[world.plant]` (eq. 2's form,
//! ω̈ + b ω̇ + a ω = k a ω_R, whose steady state under a constant RVEL is k × RVEL), the forward speed it
//! is told, and the conversion factors of the sub-model it emulates, all read back from its SIPs as a
//! client reads them (speed = (L + R)/2 × VelConvFactor; ω = (R − L)/2 × DiffConvFactor; x = units ×
//! DistConvFactor).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use agvd::clock::Time;
use agvd::control::RobotDynamics;
use agvd::p2os::ClientCommand;
use agvd::p2os::emulator::Emulator;
use agvd::p2os::packet::StreamDecoder;
use agvd::p2os::robot::RobotParams;
use agvd::p2os::sip::Sip;
use agvd::sim::emulated::EmulatedCorridor;
use agvd::sim::plant::PlantConfig;
use agvd::sim::world::{World, WorldConfig};

struct Run {
    /// The last SIP.
    sip: Sip,
    /// The emulated model's factors.
    robot: RobotParams,
    /// Distance along the corridor driven, m (the world's truth).
    along_m: f64,
}

impl Run {
    fn speed_mm_s(&self) -> f64 {
        (f64::from(self.sip.left_vel_raw) + f64::from(self.sip.right_vel_raw)) / 2.0
            * self.robot.vel_conv_factor
    }

    fn turn_deg_s(&self) -> f64 {
        ((f64::from(self.sip.right_vel_raw) - f64::from(self.sip.left_vel_raw)) / 2.0
            * self.robot.diff_conv_factor)
            .to_degrees()
    }
}

/// Drives a robot-sim robot (plant `plant`, sub-model `model`, exact odometry) at VEL `vel`, RVEL
/// `rvel` for 4 s, the client's keep-alive every 400 ms.
fn drive(plant: RobotDynamics, model: &str, vel: i16, rvel: i16) -> Run {
    let cfg = WorldConfig {
        odometry_noise: 0.0,
        plant: PlantConfig::ideal(&plant),
        robot_model: model.to_string(),
        start_lateral_m: 0.0,
        start_along_m: 5.0,
        ..WorldConfig::default()
    };
    let world = Arc::new(Mutex::new(World::new(&cfg, 1).unwrap()));
    let params = cfg.emulator_params();
    let robot = params.robot;
    let mut emu = Emulator::new(EmulatedCorridor::new(world.clone()), params, Time::ZERO);
    let bytes = |cmds: &[ClientCommand]| -> Vec<u8> {
        cmds.iter()
            .flat_map(|c| c.encode().as_bytes().to_vec())
            .collect()
    };
    let mut out = Vec::new();
    emu.handle(
        Time::ZERO,
        &bytes(&[
            ClientCommand::Sync0,
            ClientCommand::Sync1,
            ClientCommand::Sync2,
            ClientCommand::Open,
            ClientCommand::Enable(1),
            ClientCommand::Vel(vel),
            ClientCommand::RVel(rvel),
        ]),
        &mut out,
    );
    let mut t = Time::ZERO;
    for i in 1..=400 {
        t += Duration::from_millis(10);
        let input = if i % 40 == 0 {
            bytes(&[ClientCommand::Pulse])
        } else {
            Vec::new()
        };
        emu.handle(t, &input, &mut out);
    }
    let sip = StreamDecoder::default()
        .decode(t, &out)
        .filter_map(|p| Sip::decode(&p).ok())
        .last()
        .expect("no SIP");
    let along_m = world.lock().unwrap().truth().pose.y - 5.0;
    Run {
        sip,
        robot,
        along_m,
    }
}

/// One wheel-speed unit (1 mm/s) on each wheel moves (R − L)/2 by 0.5 mm/s: 0.5 × 0.0056 rad/s = 0.16 °/s.
const TURN_RESOLUTION_DEG_S: f64 = 0.5 * 0.0056 * 57.2958;

#[test]
fn the_plant_turns_at_its_own_static_gain() {
    // The paper's identified plant: 10 °/s commanded reaches 4.5 °/s.
    let paper = drive(RobotDynamics::default(), "p2dx", 100, 10);
    assert!(
        (paper.turn_deg_s() - 4.5).abs() <= TURN_RESOLUTION_DEG_S,
        "{} °/s",
        paper.turn_deg_s()
    );
    // A robot that tracks RVEL at gain 1 (AMRISim, a P2DX firmware velocity loop).
    let unity = RobotDynamics {
        k: 1.0,
        ..RobotDynamics::default()
    };
    let r = drive(unity, "p2dx", 100, 10);
    assert!(
        (r.turn_deg_s() - 10.0).abs() <= TURN_RESOLUTION_DEG_S,
        "{} °/s",
        r.turn_deg_s()
    );
    // Clockwise the same.
    let r = drive(
        RobotDynamics {
            k: 1.0,
            ..RobotDynamics::default()
        },
        "p2dx",
        100,
        -20,
    );
    assert!(
        (r.turn_deg_s() + 20.0).abs() <= TURN_RESOLUTION_DEG_S,
        "{} °/s",
        r.turn_deg_s()
    );
}

#[test]
fn vel_200_reads_200_mm_s_and_the_odometry_is_in_the_models_units() {
    for model in ["p2dx", "p2de", "p3dx"] {
        let r = drive(RobotDynamics::default(), model, 200, 0);
        // Both wheels at 200 mm/s: the VEL it was given, once the 300 mm/s² ramp is done (0.67 s).
        assert_eq!(
            (r.sip.left_vel_raw, r.sip.right_vel_raw),
            (200, 200),
            "{model}"
        );
        assert_eq!(r.speed_mm_s(), 200.0, "{model}");
        // x in the model's distance units: units × DistConvFactor is the distance driven (the world's
        // truth), to the one unit of the last rounding and the ≤ 100 ms since the SIP (20 mm at 200 mm/s).
        let x_mm = f64::from(r.sip.x_raw) * r.robot.dist_conv_factor;
        let truth_mm = r.along_m * 1000.0;
        assert!(
            truth_mm - x_mm >= -r.robot.dist_conv_factor && truth_mm - x_mm <= 20.0 + 1.0,
            "{model}: SIP {x_mm} mm, driven {truth_mm} mm"
        );
    }
}
