//! `agvd check`: the shipped configs are valid (exit 0, resolved config on stdout); bad ones exit 2
//! with a message naming the key, the line and the rule.

use std::path::PathBuf;
use std::process::Command;

fn agvd(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(args)
        .output()
        .expect("agvd runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn write_config(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("agvd-cli-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn check_file(name: &str, text: &str) -> (i32, String, String) {
    let p = write_config(name, text);
    agvd(&["check", "--config", p.to_str().unwrap()])
}

#[test]
fn the_shipped_sim_config_is_valid_and_printed_resolved() {
    let (code, out, err) = agvd(&["check", "--config", "config/sim.toml"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("tick_ms = 200"), "{out}");
    // Resolved: the paper's constants appear although sim.toml does not set them.
    assert!(out.contains("lambda_m = 0.0054"), "{out}");
    assert!(out.contains("a = 104.6"), "{out}");
    // The printed config is itself a valid config.
    let p = write_config("resolved.toml", out.split_once('\n').unwrap().1);
    let (code, _, err) = agvd(&["check", "--config", p.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn the_robot_config_names_its_missing_serial_device() {
    // No serial port at /dev/ttyS0 in CI containers... or there is: use a path that cannot exist.
    let (code, _, err) = agvd(&[
        "check",
        "--config",
        "config/corridor.toml",
        "--set",
        "link.serial_port=\"/dev/agvd-no-such-tty\"",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("link.serial_port"), "{err}");
    assert!(err.contains("/dev/agvd-no-such-tty"), "{err}");
    assert!(err.contains("does not exist"), "{err}");
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let (code, _, err) = check_file("unknown.toml", "[run]\ntick_ms = 200\ntick_rate = 5\n");
    assert_eq!(code, 2);
    assert!(err.contains("tick_rate"), "{err}");
    assert!(err.contains("unknown.toml:3:1"), "{err}");
}

#[test]
fn a_negative_gain_is_named_with_the_rule() {
    let (code, _, err) = check_file("gain.toml", "[controllers.posture]\nk_p = -10.0\n");
    assert_eq!(code, 2);
    assert!(err.contains("controllers.posture.k_p"), "{err}");
    assert!(err.contains("-10"), "{err}");
    assert!(err.contains("gain.toml:2:7"), "{err}");
}

#[test]
fn a_wrong_type_a_bad_enum_and_a_bad_relation_each_exit_2() {
    for (name, text, key) in [
        ("type.toml", "[run]\ntick_ms = \"fast\"\n", "tick_ms"),
        ("enum.toml", "[control]\nmode = \"autopilot\"\n", "mode"),
        (
            "age.toml",
            "[run]\ntick_ms = 200\nmax_estimate_age_ms = 100\n",
            "run.max_estimate_age_ms",
        ),
        (
            "pp.toml",
            "[vision.camera]\nprincipal_x_px = 900.0\n",
            "vision.camera.principal_x_px",
        ),
        (
            "width.toml",
            "[sonar]\ncorridor_width_m = 3.0\n",
            "sonar.corridor_width_m",
        ),
    ] {
        let (code, _, err) = check_file(name, text);
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(key), "{name}: {err}");
    }
}

#[test]
fn a_missing_file_and_a_malformed_override_exit_2() {
    let (code, _, err) = agvd(&["check", "--config", "/nonexistent/agvd.toml"]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/agvd.toml"), "{err}");
    let (code, _, err) = agvd(&["check", "--set", "no-equals-sign"]);
    assert_eq!(code, 2);
    assert!(err.contains("KEY=VALUE"), "{err}");
}

#[test]
fn help_and_version() {
    let (code, out, _) = agvd(&["--help"]);
    assert_eq!(code, 0);
    for word in [
        "check",
        "--config",
        "--duration",
        "--telemetry",
        "--set",
        "--log-level",
    ] {
        assert!(out.contains(word), "--help lacks {word}: {out}");
    }
    let (code, out, _) = agvd(&["--version"]);
    assert_eq!(code, 0);
    assert!(out.contains(env!("CARGO_PKG_VERSION")));
}

#[test]
fn zero_seeds_is_an_error_exit_2() {
    let (code, out, err) = agvd(&["experiment", "--seeds", "0"]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(err.contains("--seeds"), "{err}");
    assert!(err.contains("0 is not in 1.."), "{err}");
    assert!(out.is_empty(), "nothing ran: {out}");
}

#[test]
fn a_7_m_focal_length_exits_2_naming_the_key_and_the_range() {
    let (code, _, err) = agvd(&["check", "--set", "vision.camera.lambda_m=7"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("vision.camera.lambda_m"), "{err}");
    assert!(err.contains("[0.001, 0.05] m"), "{err}");
}

/// Standard output closed before `agvd check` writes (`agvd check | head -0`): the process ends by
/// SIGPIPE, as `grep` does, never by the Rust runtime's panic in `println!` (exit 101, "failed
/// printing to stdout"). The pipe's read end is closed before the process starts, so every write
/// fails: no race.
#[test]
fn a_closed_stdout_ends_check_by_sigpipe_not_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("check")
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("agvd runs")
        .wait_with_output()
        .expect("agvd ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "{:?} {stderr}",
        out.status
    );
}
