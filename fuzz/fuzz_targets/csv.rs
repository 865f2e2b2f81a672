//! cargo-fuzz target `csv`: see `fuzz/bodies/csv.rs`.
#![no_main]

#[path = "../bodies/csv.rs"]
mod body;

libfuzzer_sys::fuzz_target!(|data: &[u8]| body::run(data));
