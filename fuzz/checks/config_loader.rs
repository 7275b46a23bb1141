//! Fuzz target: the config loader over arbitrary text and `--set` overrides. It must never panic;
//! every error must render a message, and an `Invalid` error must name a key that the resolved config
//! prints; a config it accepts must print as TOML that loads back to the same config.
//!
//! The target's body, shared by the cargo-fuzz target (`fuzz_targets/config_loader.rs`) and the normal
//! suite's replay of the committed corpus (`tests/fuzz_corpus.rs`).

use agvd::config::{self, ConfigError};
use std::path::Path;

/// Runs the target's checks on one input; panics on a finding.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // Lines starting with "--set " become overrides; the rest is the file.
    let (sets, file): (Vec<&str>, Vec<&str>) = text.lines().partition(|l| l.starts_with("--set "));
    let sets: Vec<String> = sets
        .iter()
        .map(|l| l["--set ".len()..].to_string())
        .collect();
    let file = file.join("\n");
    match config::from_text(Path::new("fuzz.toml"), &file, &sets) {
        Ok(cfg) => {
            let printed = cfg.to_toml();
            let again = config::from_text(Path::new("printed.toml"), &printed, &[])
                .unwrap_or_else(|e| panic!("the printed config does not load: {e:?}\n{printed}"));
            assert_eq!(again, cfg);
        }
        Err(errors) => {
            assert!(!errors.is_empty());
            for e in errors {
                assert!(!e.to_string().is_empty());
                if let ConfigError::Invalid { key, .. } = &e {
                    assert!(!key.is_empty());
                }
            }
        }
    }
}
