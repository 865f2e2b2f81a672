//! cargo-fuzz target `json`: see `fuzz/bodies/json.rs`.
#![no_main]

#[path = "../bodies/json.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
