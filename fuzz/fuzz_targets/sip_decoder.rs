//! cargo-fuzz target: see `../checks/sip_decoder.rs` for what it checks.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/sip_decoder.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::run(data));
