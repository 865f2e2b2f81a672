//! cargo-fuzz target `dataflash`: see `fuzz/bodies/dataflash.rs`.
#![no_main]

#[path = "../bodies/dataflash.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
