//! Replays the committed cargo-fuzz corpora (`fuzz/corpus/<target>/`) through the same checks as the
//! fuzz targets (`fuzz/checks/<target>.rs`, shared with `fuzz/fuzz_targets/`), without libFuzzer, so
//! that every input a fuzzing run kept (and every crash it found, once fixed and added) stays checked
//! in the normal suite.

use std::path::{Path, PathBuf};

#[path = "../fuzz/checks/config_loader.rs"]
mod config_loader;
#[path = "../fuzz/checks/recording_reader.rs"]
mod recording_reader;
#[path = "../fuzz/checks/sip_decoder.rs"]
mod sip_decoder;
#[path = "../fuzz/checks/stream_decoder.rs"]
mod stream_decoder;

/// The corpus files of `target`, sorted; at least one (a missing corpus is a failure, not a pass).
fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{} is empty", dir.display());
    files
}

fn replay(target: &str, check: fn(&[u8])) -> usize {
    let files = corpus(target);
    for f in &files {
        let data = std::fs::read(f).unwrap();
        if let Err(e) = std::panic::catch_unwind(|| check(&data)) {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("{target}: {} fails the target's checks: {msg}", f.display());
        }
    }
    files.len()
}

#[test]
fn the_stream_decoder_corpus_passes_the_targets_checks() {
    replay("stream_decoder", stream_decoder::run);
}

#[test]
fn the_sip_decoder_corpus_passes_the_targets_checks() {
    replay("sip_decoder", sip_decoder::run);
}

#[test]
fn the_config_loader_corpus_passes_the_targets_checks() {
    replay("config_loader", config_loader::run);
}

#[test]
fn the_recording_reader_corpus_passes_the_targets_checks() {
    replay("recording_reader", recording_reader::run);
}
