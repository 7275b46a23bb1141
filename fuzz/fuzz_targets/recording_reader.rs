//! cargo-fuzz target: see `../checks/recording_reader.rs` for what it checks.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/recording_reader.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::run(data));
