//! Fuzz target: the recording reader (`agvd replay`'s and `agvd recording`'s view of an MCAP file)
//! over arbitrary bytes. It must never panic and never read past the input; every refusal has a
//! message; what it accepts yields its frames within the pixel limit it was given; and whatever
//! `agvd recording recover` makes of the input is a complete MCAP file whose every record reads.
//!
//! The target's body, shared by the cargo-fuzz target (`fuzz_targets/recording_reader.rs`) and the
//! normal suite's replay of the committed corpus (`tests/fuzz_corpus.rs`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use agvd::telemetry::recording::reader::walk;
use agvd::telemetry::recording::{Recording, recover};

/// The pixel limit the frames are decoded under (a fuzzed header may claim any size).
const MAX_PIXELS: u64 = 1 << 16;

/// A scratch file of this process (tmpfs when there is one): the recovery works on files.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new("/dev/shm");
    let dir = if dir.is_dir() {
        dir.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    dir.join(format!("agvd-fuzz-{}-{name}", std::process::id()))
}

/// Runs the target's checks on one input; panics on a finding.
pub fn run(data: &[u8]) {
    let walked = walk(data, |_, _| Ok::<(), ()>(())).expect("the callback never fails");
    assert_eq!(walked.len, data.len() as u64);
    assert!(walked.good_end <= walked.len, "{walked:?}");
    if let Some((at, why)) = &walked.cut {
        assert!(*at <= walked.len && !why.is_empty(), "{walked:?}");
    }
    match Recording::parse(Arc::from(data), Path::new("fuzz.mcap")) {
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(mut rec) => {
            if let Some(frames) = rec.frames.as_mut() {
                frames.set_max_image_pixels(MAX_PIXELS);
                let announced = frames.remaining();
                let mut got = 0u64;
                loop {
                    match frames.next_frame() {
                        Ok(Some(f)) => {
                            got += 1;
                            let px = f.image.width() as u64 * f.image.height() as u64;
                            assert!(px <= MAX_PIXELS, "a {px}-pixel frame passed the limit");
                        }
                        Ok(None) => break,
                        Err(e) => {
                            assert!(!e.to_string().is_empty());
                            break;
                        }
                    }
                }
                assert!(got <= announced, "{got} frames of {announced} announced");
            }
        }
    }
    let (input, output) = (scratch("in.mcap"), scratch("out.mcap"));
    if std::fs::write(&input, data).is_err() {
        return;
    }
    match recover(&input, &output) {
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(r) => {
            assert!(r.kept_bytes <= r.input_bytes, "{r:?}");
            let out = std::fs::read(&output).expect("the recovered file");
            let again = walk(&out, |_, _| Ok::<(), ()>(())).expect("the callback never fails");
            assert!(
                again.complete && again.cut.is_none(),
                "the recovered file is not a complete MCAP file: {again:?}"
            );
        }
    }
    let _ = std::fs::remove_file(&input);
    let _ = std::fs::remove_file(&output);
}
