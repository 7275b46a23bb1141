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
