//! cargo-fuzz target: see `../checks/config_loader.rs` for what it checks.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/config_loader.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::run(data));
