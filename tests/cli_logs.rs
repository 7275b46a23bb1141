//! Logs carry colour only to a terminal: piped or written to a file they are plain text, and `NO_COLOR`
//! turns colour off on a terminal too. The terminal is a real pseudo-terminal (openpty), so the check
//! for colour is the same one that sees it there.

use std::io::Read;
use std::os::fd::{FromRawFd, OwnedFd};
use std::process::{Command, Stdio};

const ESC: u8 = 0x1B;

fn agvd() -> Command {
    let csv = std::env::temp_dir().join(format!("agvd-cli-logs-{}.csv", std::process::id()));
    let mut c = Command::new(env!("CARGO_BIN_EXE_agvd"));
    c.args(["--config", "config/sim.toml", "--duration", "1"])
        .arg("--telemetry")
        .arg(csv)
        .args(["--set", "telemetry.figures=\"\""])
        .env_remove("NO_COLOR")
        .stdout(Stdio::null());
    c
}

/// Runs `cmd` with its stderr on a new pseudo-terminal; returns what it wrote there.
fn stderr_on_a_terminal(mut cmd: Command) -> Vec<u8> {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two descriptors into the given integers; the null pointers ask for no
    // name, termios or window size.
    let r = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(r, 0, "openpty failed");
    // SAFETY: both descriptors were just opened by openpty and are owned by nobody else.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    let mut child = cmd.stderr(Stdio::from(slave)).spawn().unwrap();
    // The child holds the only slave descriptor now (the Command kept and dropped ours): the master
    // reads until it exits.
    drop(cmd);
    let mut master = std::fs::File::from(master);
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match master.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => out.extend_from_slice(&buf[..n]),
            // EIO once the slave side is closed.
            Err(_) => break,
        }
    }
    assert!(child.wait().unwrap().success());
    out
}

#[test]
fn piped_logs_are_plain_text() {
    let out = agvd().stderr(Stdio::piped()).output().unwrap();
    assert!(out.status.success());
    assert!(out.stderr.len() > 100, "no logs?");
    assert!(!out.stderr.contains(&ESC), "colour codes in piped logs");
}

#[test]
fn a_terminal_gets_colour_unless_no_color_is_set() {
    let coloured = stderr_on_a_terminal(agvd());
    assert!(coloured.len() > 100, "no logs?");
    assert!(coloured.contains(&ESC), "no colour on a terminal");
    let mut plain = agvd();
    plain.env("NO_COLOR", "1");
    let plain = stderr_on_a_terminal(plain);
    assert!(plain.len() > 100, "no logs?");
    assert!(!plain.contains(&ESC), "colour despite NO_COLOR");
}
