//! The PX4 ULog reader: the parser, then the compass read with the CAL_MAGn
//! correction undone, from memory and streamed (which must agree).
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/ulog.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    if let Ok(u) = magcal_io::ulog::parse(data) {
        for t in u.instances("sensor_mag") {
            let _ = (t.column("x"), t.timestamps());
        }
        let _ = u.param("CAL_MAG0_ID");
    }
    for compass in [None, Some(1)] {
        let o = magcal_io::px4::ReadOptions { compass };
        let whole = magcal_io::px4::read(data, &o);
        if let Ok(f) = &whole {
            assert!(f.samples.mag.iter().flatten().all(|v| v.is_finite()));
        }
        // The streamed read (short reads) gives the whole read, bit for bit.
        let src = magcal_io::input::ShortReads::new(data, &[7, 1, 300]);
        let streamed = magcal_io::px4::read_from(src, &o).expect("a slice does not fail");
        assert_eq!(format!("{whole:?}"), format!("{streamed:?}"));
    }
}
