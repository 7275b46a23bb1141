#!/usr/bin/env bash
# The simulated corridor mission, from a fresh clone: set-up, a release build, then the run.
# Extra arguments go to agvd (e.g. --duration 60, --seed 7, --realtime).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo run --release --locked -- --config config/sim.toml "$@"
