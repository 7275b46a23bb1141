#!/usr/bin/env bash
# Re-records the replay fixture that tests/replay_fixture.rs replays: 10 s of the simulated mission
# with a 320×240 camera. Run it after any change that alters the pipeline's output.
set -euo pipefail
cd "$(dirname "$0")/.."
dir=fixtures/replay/sim-small
rm -rf "$dir"
cargo run --release --locked -- --config config/sim-small.toml --record "$dir" --telemetry "$dir/recorded-telemetry.csv"
rm -f "$dir/recorded-telemetry.csv"
du -sh "$dir"
