//! The CSV reader (delimiter detection, header, every cell): `Ok` holding
//! finite magnetometer samples, or a typed error.
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/csv.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    let whole = magcal_io::csv_input::read(data);
    if let Ok(s) = &whole {
        assert!(s.mag.iter().flatten().all(|v| v.is_finite()), "{s:?}");
        assert_eq!(s.lines.len(), s.mag.len());
        let _ = s.input();
    }
    // Streamed in small chunks (whole lines of at least a sixteenth of the
    // input, at least 7 bytes: every chunk boundary the fuzzer can place):
    // the same samples and the same error as the whole read while nothing
    // is condensed (quoted fields may hold a newline, which a chunk
    // boundary splits: not compared).
    let chunk = (data.len() / 16).max(7);
    let streamed = magcal_io::csv_stream::read_reduced_with(data, 1 << 20, chunk);
    if !data.contains(&b'"') && !data.contains(&b'\r') {
        match (&whole, &streamed) {
            (Ok(a), Ok(b)) => assert_eq!(a, b),
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            _ => panic!("whole {whole:?} but streamed {streamed:?}"),
        }
    }
    if let Ok(s) = magcal_io::csv_stream::read_reduced_with(data, 4, chunk) {
        assert!(s.mag.iter().flatten().all(|v| v.is_finite()), "{s:?}");
        assert!(s.mag.len() <= 4);
    }
    // The content-detected reader, as `magcal calibrate -` sees a pipe.
    let _ = magcal_io::input::read_stream(data, &magcal_io::input::ReadOptions::default());
}
