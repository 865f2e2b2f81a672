//! cargo-fuzz target `ulog`: see `fuzz/bodies/ulog.rs`.
#![no_main]

#[path = "../bodies/ulog.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
