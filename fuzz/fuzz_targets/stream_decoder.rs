//! cargo-fuzz target: see `../checks/stream_decoder.rs` for what it checks.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/stream_decoder.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::run(data));
