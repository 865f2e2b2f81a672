//! cargo-fuzz target `device`: see `fuzz/bodies/device.rs`.
#![no_main]

#[path = "../bodies/device.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
