//! The ArduPilot DataFlash reader: the message parser to the end, then the
//! full compass read with the onboard correction undone, from memory and
//! streamed (which must agree).
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/dataflash.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    if let Ok(mut p) = magcal_io::dataflash::Parser::new(data) {
        while let Some(m) = p.next() {
            if let Ok(m) = m {
                let _ = m.name();
                for i in 0..8 {
                    let _ = (m.value(i), m.num(i), m.text(i));
                }
            }
        }
    }
    for compass in [None, Some(1)] {
        let o = magcal_io::ardupilot::ReadOptions { compass };
        let whole = magcal_io::ardupilot::read(data, &o);
        if let Ok(f) = &whole {
            assert!(f.samples.mag.iter().flatten().all(|v| v.is_finite()));
        }
        // The streamed read (short reads) gives the whole read, bit for bit.
        let src = magcal_io::input::ShortReads::new(data, &[7, 1, 300]);
        let streamed = magcal_io::ardupilot::read_from(src, &o).expect("a slice does not fail");
        assert_eq!(format!("{whole:?}"), format!("{streamed:?}"));
    }
}
