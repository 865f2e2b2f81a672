//! cargo-fuzz target `logbin`: see `fuzz/bodies/logbin.rs`.
#![no_main]

#[path = "../bodies/logbin.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
