//! A recording survives the ways a run can end badly.
//!
//! - SIGKILL mid-run: the file ends in a torn chunk without a footer. `agvd replay` refuses it (exit 2)
//!   and names the recovery command; `agvd recording recover` keeps exactly the messages of every
//!   complete chunk, counted here by walking the cut file's records with the `mcap` crate itself, and
//!   the recovered file replays up to its end (exit 0).
//! - A full disk (a 1 MiB tmpfs; needs root to mount, skipped with the reason otherwise): the write
//!   failure is counted, warned about and shown in the summary, the run ends degraded (exit 3) with its
//!   telemetry complete and the robot stopped as usual, and what was written before is recoverable.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use mcap::records::Record;

mod cli_common;
use cli_common::{scratch, succeed, summary_counter};

/// `name` in a directory of the test's own (`test`), so that the tests can clean up in parallel.
fn tmp(test: &str, name: &str) -> PathBuf {
    scratch("recording-faults", test).join(name)
}

/// Messages per topic in every complete chunk of `data`, walking the top-level records with the
/// `mcap` crate's parser (not agvd's reader); the walk stops at the first record that does not parse
/// whole.
fn messages_in_complete_chunks(data: &[u8]) -> (u64, std::collections::BTreeMap<String, u64>) {
    let mut at = 8;
    let mut chunks = 0;
    let mut topics = std::collections::BTreeMap::new();
    let mut names = std::collections::BTreeMap::new();
    while let Some(head) = data.get(at..at + 9) {
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap()) as usize;
        let Some(body) = data.get(at + 9..at + 9 + len) else {
            break;
        };
        let Ok(record) = mcap::parse_record(head[0], body) else {
            break;
        };
        if let Record::Chunk { header, data } = record {
            let Ok(inner) = mcap::read::ChunkReader::new(header, &data)
                .and_then(|r| r.collect::<Result<Vec<_>, _>>())
            else {
                break;
            };
            chunks += 1;
            for r in inner {
                match r {
                    Record::Channel(c) => {
                        names.insert(c.id, c.topic);
                    }
                    Record::Message { header, .. } => {
                        *topics
                            .entry(names[&header.channel_id].clone())
                            .or_insert(0u64) += 1;
                    }
                    _ => {}
                }
            }
        }
        at += 9 + len;
    }
    (chunks, topics)
}

/// Messages per topic of a complete MCAP file, read with the `mcap` crate.
fn messages(path: &Path) -> std::collections::BTreeMap<String, u64> {
    let data = std::fs::read(path).unwrap();
    let mut topics = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&data).unwrap() {
        *topics
            .entry(m.unwrap().channel.topic.clone())
            .or_insert(0u64) += 1;
    }
    topics
}

#[test]
fn a_recording_cut_by_sigkill_keeps_every_complete_chunk() {
    let file = tmp("kill", "killed.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args([
            "--config",
            "config/sim-small.toml",
            "--duration",
            "60",
            "--realtime",
        ])
        .arg("--telemetry")
        .arg(tmp("kill", "killed.csv"))
        .arg("--record")
        .arg(&file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(4500));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let cut = std::fs::read(&file).unwrap();
    assert!(!cut.ends_with(b"\x89MCAP0\r\n"), "the file was finished");
    let (chunks, want) = messages_in_complete_chunks(&cut);
    // Chunks close every second of log time: about 4 s were run.
    assert!(chunks >= 3, "{chunks} complete chunks");
    assert!(want["/agvd/telemetry"] >= 10, "{want:?}");

    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("replay")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("agvd recording recover"), "{stderr}");

    let fixed = tmp("kill", "recovered.mcap");
    let out = succeed(
        Command::new(env!("CARGO_BIN_EXE_agvd"))
            .args(["recording", "recover"])
            .arg(&file)
            .arg(&fixed),
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("cut at byte"));
    // Exactly the complete chunks' messages, in a file any MCAP reader opens whole.
    assert_eq!(messages(&fixed), want);
    // And it replays, up to its last recorded read (not on into a silent robot): exit 0.
    let csv = tmp("kill", "recovered-replay.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .arg("replay")
        .arg(&fixed)
        .arg("--telemetry")
        .arg(&csv)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("replaying up to its last recorded read"),
        "{stderr}"
    );
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count() as u64 - 1;
    assert!(
        rows >= want["/agvd/telemetry"] - 2,
        "{rows} rows replayed: {want:?}"
    );
    let _ = std::fs::remove_dir_all(file.parent().unwrap());
}

/// A tmpfs of `size` mounted at a fresh directory, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(size: &str) -> Result<Tmpfs, String> {
        let dir = tmp("full", "tmpfs");
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(Tmpfs(dir))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_is_counted_warned_and_summarised_and_the_run_stops_safely() {
    let fs = match Tmpfs::mount("1m") {
        Ok(fs) => fs,
        Err(why) => {
            eprintln!("SKIPPED: cannot mount a 1 MiB tmpfs to fill ({why}); run as root");
            return;
        }
    };
    let file = fs.0.join("run.mcap");
    let csv = tmp("full", "full.csv");
    // 10 s of 320x240 frames is about 2.5 MB: the disk fills a few seconds in.
    let out = Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(["--config", "config/sim-small.toml"])
        .arg("--telemetry")
        .arg(&csv)
        .arg("--record")
        .arg(&file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stdout}\n{stderr}");
    // Warned when it happened, and at the end.
    assert!(stderr.contains("recording failed"), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    // In the summary: the recording line and the counters.
    let line = stdout
        .lines()
        .find(|l| l.starts_with("  recording:"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        line.contains("INCOMPLETE") && line.contains("No space left"),
        "{line}"
    );
    let counter = |name: &str| summary_counter(&stdout, name);
    assert_eq!(counter("faults.record.write_errors"), 1);
    assert!(counter("faults.record.lost") > 0);
    // The run itself went on: every tick's telemetry, the safe stop at the end.
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 52);
    assert!(
        stderr.contains("robot stopped, disabled and link closed"),
        "{stderr}"
    );
    // What was written before the disk filled is recoverable.
    let fixed = tmp("full", "full-recovered.mcap");
    succeed(
        Command::new(env!("CARGO_BIN_EXE_agvd"))
            .args(["recording", "recover"])
            .arg(&file)
            .arg(&fixed),
    );
    let kept = messages(&fixed);
    assert!(
        kept.get("/agvd/telemetry").copied().unwrap_or(0) >= 5,
        "{kept:?}"
    );
    drop(fs);
    let _ = std::fs::remove_dir_all(csv.parent().unwrap());
}
