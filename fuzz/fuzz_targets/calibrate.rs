//! cargo-fuzz target `calibrate`: see `fuzz/bodies/calibrate.rs`.
#![no_main]

#[path = "../bodies/calibrate.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
