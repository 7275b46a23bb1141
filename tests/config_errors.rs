//! The configuration loader: the shipped configs are valid, and every kind of bad config is rejected
//! with a message that names the key, the place and the rule.

use std::path::Path;

use agvd::config::{self, ConfigError, ControlMode, LinkKind, Origin};

fn load_text(text: &str, sets: &[&str]) -> Result<config::Config, Vec<ConfigError>> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::from_text(Path::new("test.toml"), text, &sets)
}

fn single_error(text: &str, sets: &[&str]) -> ConfigError {
    let errs = load_text(text, sets).expect_err("config must be rejected");
    assert_eq!(errs.len(), 1, "expected exactly one error, got {errs:?}");
    errs.into_iter().next().unwrap()
}

#[test]
fn shipped_sim_config_is_valid_and_is_the_embedded_default() {
    let from_file =
        config::load(Some(Path::new("config/sim.toml")), &[]).expect("config/sim.toml is valid");
    let embedded = config::load(None, &[]).expect("embedded default is valid");
    assert_eq!(from_file, embedded);
    assert_eq!(embedded.link.kind, LinkKind::Sim);
    assert!(embedded.uses_virtual_clock());
    assert_eq!(embedded.run.tick_ms, 200);
    assert_eq!(embedded.control.forward_speed_m_s, 0.2);
}

#[test]
fn robot_config_names_the_missing_serial_device() {
    // config/corridor.toml is for the robot: on a machine without /dev/ttyS0 it must say so.
    let text = std::fs::read_to_string("config/corridor.toml").unwrap();
    let text = text.replace("/dev/ttyS0", "/dev/agvd-no-such-tty");
    let errs = config::from_text(Path::new("config/corridor.toml"), &text, &[]).unwrap_err();
    let e = errs
        .iter()
        .find(|e| e.key() == Some("link.serial_port"))
        .expect("serial port error");
    let msg = e.to_string();
    assert!(msg.contains("config/corridor.toml:"), "{msg}");
    assert!(msg.contains("/dev/agvd-no-such-tty"), "{msg}");
    assert!(msg.contains("does not exist"), "{msg}");
}

#[test]
fn unknown_key_is_named_with_line_and_column() {
    let e = single_error("[run]\ntick_ms = 200\nbogus_key = 3\n", &[]);
    let msg = e.to_string();
    assert!(matches!(e, ConfigError::Parse { .. }), "{e:?}");
    assert!(msg.contains("bogus_key"), "{msg}");
    assert!(msg.starts_with("test.toml:3:"), "{msg}");
}

#[test]
fn unknown_section_is_rejected() {
    let e = single_error("[runn]\ntick_ms = 200\n", &[]);
    assert!(e.to_string().contains("runn"), "{e}");
}

#[test]
fn wrong_type_names_the_key() {
    let e = single_error("[run]\ntick_ms = \"fast\"\n", &[]);
    assert_eq!(e.key(), Some("run.tick_ms"), "{e}");
    assert!(e.to_string().starts_with("test.toml:2:"), "{e}");
}

#[test]
fn negative_speed_names_key_value_and_rule() {
    let e = single_error("[control]\nforward_speed_m_s = -0.2\n", &[]);
    match &e {
        ConfigError::Invalid {
            origin,
            key,
            value,
            rule,
        } => {
            assert_eq!(key, "control.forward_speed_m_s");
            assert_eq!(value, "-0.2");
            assert!(rule.contains("within"), "{rule}");
            assert_eq!(
                origin,
                &Origin::File {
                    path: "test.toml".into(),
                    line: Some(2),
                    column: Some(21)
                }
            );
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn relation_between_keys_is_checked() {
    let e = single_error("[run]\ntick_ms = 200\nmax_estimate_age_ms = 100\n", &[]);
    assert_eq!(e.key(), Some("run.max_estimate_age_ms"));
    assert!(e.to_string().contains("run.tick_ms = 200"), "{e}");
}

#[test]
fn zero_tick_is_rejected() {
    let e = single_error("[run]\ntick_ms = 0\nmax_estimate_age_ms = 600\n", &[]);
    assert_eq!(e.key(), Some("run.tick_ms"));
}

#[test]
fn bad_baud_and_bad_tcp_address_are_both_reported() {
    let errs = load_text("[link]\nkind = \"tcp\"\nbaud = 1234\ntcp_address = \"nohost\"\n[camera]\nsource = \"v4l2\"\n", &[]).unwrap_err();
    let keys: Vec<_> = errs.iter().filter_map(|e| e.key()).collect();
    assert_eq!(keys, ["link.baud", "link.tcp_address"]);
}

#[test]
fn unknown_enum_value_is_rejected() {
    let e = single_error("[control]\nmode = \"autopilot\"\n", &[]);
    assert_eq!(e.key(), Some("control.mode"));
    assert!(
        e.to_string().contains("fused"),
        "lists what is allowed: {e}"
    );
}

#[test]
fn overrides_apply_and_are_validated_like_the_file() {
    let c = load_text("", &["control.mode=flow", "run.seed=7"]).unwrap();
    assert_eq!(c.control.mode, ControlMode::Flow);
    assert_eq!(c.run.seed, 7);
    let e = single_error("", &["run.tick_ms=5"]);
    assert_eq!(e.key(), Some("run.tick_ms"));
    assert!(
        matches!(
            e,
            ConfigError::Invalid {
                origin: Origin::CommandLine,
                ..
            }
        ),
        "{e:?}"
    );
    let e = single_error("", &["run.nope=1"]);
    assert!(e.to_string().contains("nope"), "{e}");
    let e = single_error("", &["no-equals-sign"]);
    assert!(matches!(e, ConfigError::BadOverride { .. }), "{e:?}");
}

#[test]
fn malformed_toml_points_at_the_line() {
    let e = single_error("[run]\ntick_ms = = 3\n", &[]);
    assert!(e.to_string().starts_with("test.toml:2:"), "{e}");
}

#[test]
fn missing_file_is_a_read_error_naming_the_path() {
    let errs = config::load(Some(Path::new("config/does-not-exist.toml")), &[]).unwrap_err();
    assert!(matches!(errs[0], ConfigError::Read { .. }));
    assert!(errs[0].to_string().contains("config/does-not-exist.toml"));
}

#[test]
fn resolved_config_round_trips_through_toml() {
    let c = config::load(None, &[]).unwrap();
    let text = c.to_toml();
    let again = load_text(&text, &[]).unwrap();
    assert_eq!(c, again);
}

#[test]
fn a_7_m_focal_length_is_rejected_with_its_range_from_the_file_and_the_command_line() {
    let e = single_error("[vision.camera]\nlambda_m = 7\n", &[]);
    match &e {
        ConfigError::Invalid {
            key, value, rule, ..
        } => {
            assert_eq!(key, "vision.camera.lambda_m");
            assert_eq!(value, "7");
            assert!(rule.contains("[0.001, 0.05] m"), "{rule}");
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
    assert!(e.to_string().starts_with("test.toml:2:12"), "{e}");
    let e = single_error("", &["vision.camera.lambda_m=7"]);
    assert_eq!(e.key(), Some("vision.camera.lambda_m"));
    // The paper's 5.4 mm and the ends of the range pass.
    for ok in ["0.0054", "0.001", "0.05"] {
        load_text("", &[&format!("vision.camera.lambda_m={ok}")]).unwrap();
    }
}

#[test]
fn implausible_fusion_variances_and_world_keys_are_named_with_their_range() {
    // From the file: the line and column of the value, the key and the range with its unit.
    let e = single_error("[fusion]\nsonar_floor_x = 4\n", &[]);
    assert_eq!(e.key(), Some("fusion.sonar_floor_x"));
    let text = e.to_string();
    assert!(text.starts_with("test.toml:2:17"), "{text}");
    assert!(text.contains("[0.00000001, 0.25] m²"), "{text}");
    // From the command line, one key of each new kind.
    for (set, key, range) in [
        (
            "fusion.process_noise_theta=3",
            "fusion.process_noise_theta",
            "[0.00000001, 1] rad²/s",
        ),
        (
            "fusion.initial_std_x=50",
            "fusion.initial_std_x",
            "[0.01, 5] m",
        ),
        (
            "controllers.command.flow_floor=2",
            "controllers.command.flow_floor",
            "(m·m/s)²",
        ),
        (
            "world.sonar.noise_mm=900",
            "world.sonar.noise_mm",
            "[0, 500] mm",
        ),
    ] {
        let e = single_error("", &[set]);
        assert_eq!(e.key(), Some(key), "{set}");
        assert!(e.to_string().contains(range), "{set}: {e}");
    }
    // A 25 m corridor is also not the sonar's 2 m one: both are said, the range among them.
    let errors = load_text("", &["world.corridor.width_m=25"]).unwrap_err();
    let e = errors
        .iter()
        .find(|e| e.key() == Some("world.corridor.width_m"))
        .unwrap_or_else(|| panic!("{errors:?}"));
    assert!(e.to_string().contains("[0.5, 10] m"), "{e}");
    // The ends of a range pass.
    for ok in ["fusion.sonar_floor_x=0.25", "world.corridor.length_m=2"] {
        load_text("", &[ok]).unwrap_or_else(|e| panic!("{ok}: {e:?}"));
    }
}

#[test]
fn a_rotation_limit_that_would_clamp_every_command_to_0_is_rejected() {
    // 0.001 rad/s (0.06 °/s) is positive, but RVEL rounds every command it allows to 0 °/s.
    let e = single_error("", &["controllers.max_omega=0.001"]);
    assert_eq!(e.key(), Some("controllers.max_omega"));
    assert!(e.to_string().contains("10 °/s"), "{e}");
    // Above the P2DX's ~300 °/s (5.236 rad/s) is not a Pioneer either.
    let e = single_error("", &["controllers.max_omega=6"]);
    assert_eq!(e.key(), Some("controllers.max_omega"));
    load_text("", &["controllers.max_omega=0.2"]).unwrap();
}

#[test]
fn flow_windows_too_small_for_the_image_are_refused_by_the_check_not_at_start() {
    // Sized for 640 px, a 20 px window is 5 px at 160 px: the tracker refuses it at start, so the
    // check must too (it once passed `agvd check` and failed when the run began).
    let small = [
        "vision.camera.image_width_px=160",
        "vision.camera.image_height_px=120",
        "vision.camera.principal_x_px=80",
        "vision.camera.principal_y_px=60",
        "vision.flow.window_offset_px=40",
        "vision.flow.window_width_px=20",
        "vision.flow.window_center_y_px=30",
        "vision.flow.window_height_px=40",
    ];
    let e = single_error("", &small);
    assert_eq!(e.key(), Some("vision.flow.window_width_px"));
    assert!(e.to_string().contains("at least 8 px wide"), "{e}");
    // Wide enough (32 px → 8 px), the same config loads, and the tracker accepts its windows.
    let mut ok = small;
    ok[5] = "vision.flow.window_width_px=32";
    let cfg = load_text("", &ok).unwrap();
    let cam = agvd::vision::CameraModel::new(&cfg.vision.camera).unwrap();
    agvd::vision::FlowTracker::new(&cfg.vision.flow, &cam).unwrap();
}

#[test]
fn implausible_pixel_density_height_gains_and_limits_are_each_named() {
    for (set, key) in [
        (
            "vision.camera.alpha_x_px_per_m=166",
            "vision.camera.alpha_x_px_per_m",
        ),
        (
            "vision.camera.alpha_y_px_per_m=1e9",
            "vision.camera.alpha_y_px_per_m",
        ),
        (
            "vision.camera.mount_height_m=31",
            "vision.camera.mount_height_m",
        ),
        ("controllers.posture.k_p=1e5", "controllers.posture.k_p"),
        ("controllers.posture.k_s1=24", "controllers.posture.k_s1"),
        ("controllers.flow.k_d=1e-4", "controllers.flow.k_d"),
        (
            "controllers.flow.nominal_half_width=100",
            "controllers.flow.nominal_half_width",
        ),
        ("controllers.dynamics.k=45", "controllers.dynamics.k"),
        ("controllers.dynamics.a=1e6", "controllers.dynamics.a"),
        ("controllers.rate.max_age=500", "controllers.rate.max_age"),
        ("robot.max_velocity_mm_s=15000", "robot.max_velocity_mm_s"),
        (
            "robot.max_rot_velocity_deg_s=5000",
            "robot.max_rot_velocity_deg_s",
        ),
    ] {
        let e = single_error("", &[set]);
        assert_eq!(e.key(), Some(key), "{set}: {e}");
        let msg = e.to_string();
        assert!(
            msg.contains("must be within [") && msg.contains("]"),
            "{set}: {msg}"
        );
    }
}

#[test]
fn every_shipped_config_is_plausible() {
    for name in [
        "config/sim.toml",
        "config/sim-small.toml",
        "config/paper-experiment.toml",
    ] {
        config::load(Some(Path::new(name)), &[]).unwrap_or_else(|e| panic!("{name}: {e:?}"));
    }
    // The robot's config needs its serial device; everything else in it must pass.
    let text = std::fs::read_to_string("config/corridor.toml").unwrap();
    let errs = config::from_text(Path::new("config/corridor.toml"), &text, &[])
        .err()
        .unwrap_or_default();
    assert!(
        errs.iter().all(|e| e.key() == Some("link.serial_port")),
        "{errs:?}"
    );
}

#[test]
fn a_long_run_of_quotes_in_an_override_loads_or_is_refused_without_a_panic() {
    // The cargo-fuzz target config_loader's first crash: a backtick and 370 double quotes as an
    // override value overflowed toml_write 0.1.2's quote counter (a u8) when the merged document
    // was printed. Kept as the fuzzer found it (key `~-\x01`), and on a real string key.
    let value = format!("`e{}", "\"".repeat(370));
    let found = format!("~-\u{1}={value}");
    let errs = load_text("", &[found.as_str()]).unwrap_err();
    assert!(errs.iter().all(|e| !e.to_string().is_empty()), "{errs:?}");
    let cfg = load_text("", &[&format!("link.tcp_address={value}")]).unwrap();
    assert_eq!(cfg.link.tcp_address, value);
    // Printed and loaded back, it is the same string.
    let again = config::from_text(Path::new("printed.toml"), &cfg.to_toml(), &[]).unwrap();
    assert_eq!(again.link.tcp_address, value);
}
