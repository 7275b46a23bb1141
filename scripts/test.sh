#!/usr/bin/env bash
# The whole test suite, from a fresh clone: set-up (the build's and the tests' own), formatting, lints,
# then every test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/setup-tests.sh
cargo fmt --check
cargo clippy --locked --all-targets -- -D warnings
cargo test --locked
