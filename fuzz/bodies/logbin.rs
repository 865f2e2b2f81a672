//! The log.bin reader: the header, every record, the block reducer and the
//! turn detection on what was kept. Any input: `Ok` or a typed error.
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/logbin.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    // The raw record iterator, to the end.
    if let Ok(mut r) = magcal_io::logfile::LogReader::new(data) {
        let h = r.header().clone();
        for rec in r.by_ref() {
            let _ = (rec.mag(&h), rec.accel(&h), rec.gyro_rad_s(&h), rec.time_s());
        }
        let _ = r.stats().summary();
    }
    // For calibration, with a small block limit so the reducer merges.
    if let Ok(l) = magcal_io::log_input::read_reduced(data, 64) {
        assert!(!l.samples.mag.is_empty());
        assert!(l.samples.mag.iter().flatten().all(|v| v.is_finite()));
        let _ = l.summary();
    }
}
