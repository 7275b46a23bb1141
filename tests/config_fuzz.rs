//! A bounded property test of the config loader (the normal suite's companion of the cargo-fuzz target
//! `config_loader`): over mutations of the shipped configs and arbitrary `--set` overrides it never
//! panics, every error names what is wrong, and an accepted config prints as TOML that loads back to
//! itself.

use std::path::Path;

use agvd::config::{self, ConfigError};
use proptest::prelude::*;

const SHIPPED: [&str; 2] = [
    include_str!("../config/sim.toml"),
    include_str!("../config/paper-experiment.toml"),
];

fn check(text: &str, sets: &[String]) {
    match config::from_text(Path::new("prop.toml"), text, sets) {
        Ok(cfg) => {
            let printed = cfg.to_toml();
            let again = config::from_text(Path::new("printed.toml"), &printed, &[]);
            assert_eq!(again.as_ref().ok(), Some(&cfg), "{again:?}\n{printed}");
        }
        Err(errors) => {
            assert!(!errors.is_empty());
            for e in &errors {
                let msg = e.to_string();
                assert!(!msg.is_empty());
                if let ConfigError::Invalid { key, .. } = e {
                    assert!(msg.contains(key.as_str()), "{msg}");
                }
            }
        }
    }
}

/// A key that exists, a value of a plausible or wrong type.
fn override_strategy() -> impl Strategy<Value = String> {
    let keys = prop::sample::select(vec![
        "run.tick_ms",
        "run.max_estimate_age_ms",
        "run.duration_s",
        "control.mode",
        "control.forward_speed_m_s",
        "link.kind",
        "link.baud",
        "link.tcp_address",
        "camera.fps",
        "vision.camera.lambda_m",
        "vision.camera.image_width_px",
        "controllers.posture.k_p",
        "controllers.dynamics.k",
        "fusion.variance_damping",
        "world.start_lateral_m",
        "world.corridor.width_m",
        "sonar.corridor_width_m",
        "no.such.key",
        "run",
    ]);
    let values = prop::sample::select(vec![
        "0",
        "-1",
        "1e9",
        "200",
        "0.2",
        "nan",
        "inf",
        "\"fused\"",
        "\"flow\"",
        "\"x\"",
        "true",
        "[1, 2]",
        "{a = 1}",
        "",
        "\"tcp://h:1\"",
        "9600",
    ]);
    (keys, values).prop_map(|(k, v)| format!("{k}={v}"))
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 3000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0xC0F1),
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_shipped_configs_never_panic(
        which in 0usize..2,
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 0..6),
    ) {
        let mut bytes = SHIPPED[which].as_bytes().to_vec();
        for (at, b, op) in edits {
            let n = bytes.len();
            let i = at.index(n.max(1));
            match op {
                0 if n > 0 => bytes[i.min(n - 1)] = b,
                1 => bytes.insert(i.min(n), b),
                _ if n > 0 => {
                    bytes.remove(i.min(n - 1));
                }
                _ => {}
            }
        }
        if let Ok(text) = String::from_utf8(bytes) {
            check(&text, &[]);
        }
    }

    #[test]
    fn arbitrary_overrides_never_panic(sets in prop::collection::vec(override_strategy(), 0..4)) {
        check(SHIPPED[0], &sets);
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        check(&text, &[]);
    }
}
