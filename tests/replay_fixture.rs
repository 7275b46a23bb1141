//! The stored recording of a simulated run (fixtures/replay/sim-small.mcap, made by
//! scripts/record-fixture.sh) replays through today's pipeline to the telemetry it carries, byte for
//! byte. A change that alters the pipeline's output fails here until the fixture is re-recorded. A
//! recording that lacks a channel the replay needs is refused with exit 2, naming the channel.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const FIXTURE: &str = "fixtures/replay/sim-small.mcap";

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("agvd-replay-fixture-{}-{name}", std::process::id()))
}

fn agvd(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_agvd"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn the_stored_recording_replays_to_its_stored_telemetry() {
    let stored = tmp("stored.csv");
    let out = agvd(&[
        "recording".as_ref(),
        "telemetry".as_ref(),
        FIXTURE.as_ref(),
        stored.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out_csv = tmp("replayed.csv");
    let out = agvd(&[
        "replay".as_ref(),
        FIXTURE.as_ref(),
        "--telemetry".as_ref(),
        out_csv.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want = std::fs::read_to_string(&stored).unwrap();
    let got = std::fs::read_to_string(&out_csv).unwrap();
    assert_eq!(want.lines().count(), 22, "4 s at 200 ms, and the header");
    // Compare line by line first, for a readable failure.
    for (i, (w, g)) in want.lines().zip(got.lines()).enumerate() {
        assert_eq!(
            w,
            g,
            "telemetry line {} differs (re-record with scripts/record-fixture.sh if intended)",
            i + 1
        );
    }
    assert_eq!(want, got);
    let _ = std::fs::remove_file(stored);
    let _ = std::fs::remove_file(out_csv);
}

/// Copies the MCAP file `from` to `to` without the channel `topic` (read and written with the `mcap`
/// crate directly, not agvd's recording code).
fn without_channel(from: &Path, to: &Path, topic: &str) {
    let data = std::fs::read(from).unwrap();
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(std::fs::File::create(to).unwrap()))
        .unwrap();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    for m in mcap::MessageStream::new(&data).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == topic {
            continue;
        }
        let id = match channels.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let s = m.channel.schema.as_ref().unwrap();
                let schema = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
                let id = w
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .unwrap();
                channels.insert(m.channel.id, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).unwrap();
    }
    let summary = mcap::Summary::read(&data).unwrap().unwrap();
    for index in &summary.attachment_indexes {
        let a = mcap::read::attachment(&data, index).unwrap();
        w.attach(&mcap::Attachment {
            data: Cow::Owned(a.data.into_owned()),
            ..a
        })
        .unwrap();
    }
    for index in &summary.metadata_indexes {
        w.write_metadata(&mcap::read::metadata(&data, index).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn a_recording_without_a_channel_replay_needs_is_refused_naming_it() {
    for topic in ["/agvd/robot/rx", "/agvd/camera/image", "/agvd/sim/truth"] {
        let cut = tmp(&format!("without-{}.mcap", topic.replace('/', "_")));
        without_channel(Path::new(FIXTURE), &cut, topic);
        let out = agvd(&["replay".as_ref(), cut.as_os_str()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{topic}: {stderr}");
        assert!(
            stderr.contains(&format!("no channel `{topic}`")),
            "{topic}: {stderr}"
        );
        let _ = std::fs::remove_file(cut);
    }
    // The copy itself is sound: with every channel kept it replays.
    let whole = tmp("whole.mcap");
    without_channel(Path::new(FIXTURE), &whole, "/nothing");
    let csv = tmp("whole.csv");
    let out = agvd(&[
        "replay".as_ref(),
        whole.as_os_str(),
        "--telemetry".as_ref(),
        csv.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_file(whole);
    let _ = std::fs::remove_file(csv);
}

#[test]
fn two_recordings_of_the_same_simulated_run_are_byte_identical() {
    // The config names the telemetry file, and the config is in the recording: one path for both.
    let csv = tmp("same.csv");
    let files = [tmp("a.mcap"), tmp("b.mcap")];
    for f in &files {
        let out = agvd(&[
            "--config".as_ref(),
            "config/sim-fixture.toml".as_ref(),
            "--telemetry".as_ref(),
            csv.as_os_str(),
            "--record".as_ref(),
            f.as_os_str(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let a = std::fs::read(&files[0]).unwrap();
    assert!(a.len() > 100_000, "{} bytes", a.len());
    assert!(
        a == std::fs::read(&files[1]).unwrap(),
        "the two recordings differ"
    );
    for f in files.iter().chain([&csv]) {
        let _ = std::fs::remove_file(f);
    }
}
