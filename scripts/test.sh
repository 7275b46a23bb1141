#!/usr/bin/env bash
# The whole test suite, from a fresh clone: set-up (the build's and the tests' own), formatting, lints,
# the API docs without a warning, then every test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/setup-tests.sh
cargo fmt --check
cargo clippy --locked --all-targets -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --locked --no-deps
cargo test --locked
