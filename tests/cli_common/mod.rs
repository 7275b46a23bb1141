//! What the tests that run the `agvd` binary share: a scratch directory per test, a run that must
//! succeed, and the counters of the end-of-run summary.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// A directory of this process's own for one test of `suite` (the tests of a binary run in
/// parallel, and so do binaries), created empty of nothing but what the test writes.
pub fn scratch(suite: &str, test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("agvd-{suite}-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `cmd` to its end and asserts it exited 0, showing its stderr when not.
pub fn succeed(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{:?} exited {:?}\n{}",
        cmd,
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A counter's value in the summary's counter table (lines `name value`); panics, showing the
/// summary, when the counter is not there.
pub fn summary_counter(stdout: &str, name: &str) -> u64 {
    stdout
        .lines()
        .find_map(|l| {
            let mut it = l.split_whitespace();
            (it.next() == Some(name)).then(|| it.next().unwrap().parse().unwrap())
        })
        .unwrap_or_else(|| panic!("no counter {name}: {stdout}"))
}
