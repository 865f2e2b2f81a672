//! The calibration-JSON and truth-JSON readers: `Ok` or a typed error.
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/json.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(doc) = magcal_io::json::CalibrationDoc::from_json(text) {
        if let Ok(cal) = doc.to_calibration() {
            let _ = cal.apply([0.1, 0.2, 0.3]);
        }
        let _ = doc.to_json_pretty();
    }
    if let Ok(t) = magcal_io::json::TruthDoc::from_json(text) {
        let _ = (t.distortion_matrix(), t.field_ned());
    }
}
