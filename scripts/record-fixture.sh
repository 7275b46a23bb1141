#!/usr/bin/env bash
# Re-records the replay fixture that tests/replay_fixture.rs replays: 4 s of the simulated mission
# with a 160×120 camera, one MCAP file that carries its own telemetry CSV. Run it after any change
# that alters the pipeline's output.
set -euo pipefail
cd "$(dirname "$0")/.."
file=fixtures/replay/sim-small.mcap
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cargo run --release --locked -- --config config/sim-fixture.toml --record "$file" --telemetry "$tmp/telemetry.csv"
du -h "$file"
