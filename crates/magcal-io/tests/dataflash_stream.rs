//! The streaming DataFlash reader (`magcal_io::dataflash_stream`) against
//! the in-memory one: the same messages (offsets, bodies, statistics),
//! whatever the buffer and read sizes, on the real fixture
//! (tests/data/real/logs/ardupilot_test.BIN), on it damaged and cut, and on
//! a simulated log; and `ardupilot::read_from` (a stream) gives the
//! `FlightLog` `ardupilot::read` (the bytes in memory) gives, bit for bit.

use std::io::Read;
use std::path::PathBuf;

use magcal_io::ardupilot::{self, CompassParams, ReadOptions};
use magcal_io::dataflash::{DataFlashError, Parser};
use magcal_io::dataflash_stream::StreamParser;
use magcal_io::input::ShortReads;

fn fixture() -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/logs/ardupilot_test.BIN");
    std::fs::read(p).expect("fixture")
}

/// A message as (offset, type, body), or the error.
type Msg = Result<(usize, u8, Vec<u8>), DataFlashError>;

fn in_memory(data: &[u8]) -> (Vec<Msg>, String) {
    let mut p = match Parser::new(data) {
        Ok(p) => p,
        Err(e) => return (vec![Err(e)], String::new()),
    };
    let mut out = Vec::new();
    while let Some(m) = p.next() {
        out.push(m.map(|m| (m.offset, m.format.type_id, m.body.to_vec())));
    }
    (out, format!("{:?}", p.stats()))
}

fn streamed(data: &[u8], buffer: usize, read_size: usize) -> (Vec<Msg>, String) {
    let mut p = StreamParser::with_buffer(data, buffer, read_size);
    let mut out = Vec::new();
    while let Some(m) = p.next() {
        out.push(m.map(|m| (m.offset, m.format.type_id, m.body.to_vec())));
    }
    assert!(p.take_io_error().is_none());
    let stats = if out.first().is_some_and(|m| m.is_err()) && out.len() == 1 {
        String::new()
    } else {
        format!("{:?}", p.stats())
    };
    (out, stats)
}

fn damaged_variants(data: &[u8]) -> Vec<Vec<u8>> {
    let mut v = vec![data.to_vec()];
    // Cut inside a message, inside a header, after the first FMT.
    for cut in [89, 90, 91, 1000, data.len() / 2 + 1, data.len() - 1] {
        v.push(data[..cut.min(data.len())].to_vec());
    }
    // Garbage in the middle (skipped byte by byte), a false header.
    let mut g = data.to_vec();
    let at = data.len() / 3;
    g.splice(at..at, [0xA3, 0x95, 0xA3, 0x00, 0x11, 0xA3].iter().copied());
    v.push(g);
    // A malformed FMT after the start.
    let mut b = data.to_vec();
    b[89 + 5 + 4 + 2] = b'!';
    v.push(b);
    // Not a DataFlash log at all.
    v.push(b"t,mx,my,mz\n".to_vec());
    v
}

#[test]
fn the_stream_parser_yields_the_in_memory_parsers_messages() {
    let data = fixture();
    let mut sim = Vec::new();
    let s = magcal_core::simulate::simulate(&magcal_core::simulate::SimConfig::paper_protocol(3))
        .unwrap();
    ardupilot::write_simulated(&mut sim, &s, &CompassParams::default(), 50.0).unwrap();
    let mut inputs = damaged_variants(&data);
    inputs.push(sim);
    for (k, d) in inputs.iter().enumerate() {
        let want = in_memory(d);
        assert!(!want.0.is_empty(), "input {k}");
        for (buffer, read_size) in [
            (256, 1),
            (256, 7),
            (300, 255),
            (4096, 1000),
            (1 << 16, 1 << 16),
        ] {
            let got = streamed(d, buffer, read_size);
            assert_eq!(
                got.0.len(),
                want.0.len(),
                "input {k}, buffer {buffer}, reads of {read_size}"
            );
            assert!(
                got == want,
                "input {k}, buffer {buffer}, reads of {read_size}"
            );
        }
    }
}

#[test]
fn read_from_a_stream_is_read_of_the_bytes_bit_for_bit() {
    let data = fixture();
    for compass in [None, Some(0), Some(1), Some(2)] {
        let opts = ReadOptions { compass };
        let want = format!("{:?}", ardupilot::read(&data, &opts).unwrap());
        for chunk in [1, 13, 4096] {
            let got = ardupilot::read_from(ShortReads::new(&data, &[chunk]), &opts).unwrap();
            assert_eq!(format!("{:?}", got.unwrap()), want, "compass {compass:?}");
        }
    }
    // The errors too: a missing compass, a cut log.
    let opts = ReadOptions { compass: Some(7) };
    let want = ardupilot::read(&data, &opts).unwrap_err().to_string();
    let got = ardupilot::read_from(&data[..], &opts).unwrap().unwrap_err();
    assert_eq!(got.to_string(), want);
    for cut in [89, 3000, data.len() / 2] {
        let want = format!(
            "{:?}",
            ardupilot::read(&data[..cut], &ReadOptions::default())
        );
        let got = ardupilot::read_from(&data[..cut], &ReadOptions::default()).unwrap();
        assert_eq!(format!("{got:?}"), want, "cut at {cut}");
    }
}

/// A simulated log through `input::read_stream` (the CLI's and Python's
/// path for files, pipes and standard input) is the in-memory result.
#[test]
fn the_calibration_input_of_a_simulated_log_is_the_in_memory_read() {
    let s = magcal_core::simulate::simulate(&magcal_core::simulate::SimConfig::paper_protocol(5))
        .unwrap();
    let params = CompassParams {
        offset: [-120.5, 64.25, 210.0],
        diagonals: [1.04, 0.97, 1.08],
        offdiagonals: [0.015, -0.02, 0.01],
        scale: Some(1.1),
    };
    let mut buf = Vec::new();
    ardupilot::write_simulated(&mut buf, &s, &params, 50.0).unwrap();
    let want = ardupilot::read(&buf, &ReadOptions::default()).unwrap();
    let got = magcal_io::input::read_stream(
        ShortReads::new(&buf, &[333]),
        &magcal_io::input::ReadOptions::default(),
    )
    .unwrap();
    let magcal_io::input::CalibrationInput::Flight(f) = got else {
        panic!("not read as a flight log");
    };
    assert_eq!(format!("{f:?}"), format!("{want:?}"));
}

/// A read error of the stream is reported as one, not as a truncated log.
#[test]
fn a_read_error_of_the_stream_is_an_io_error() {
    struct Broken<'a>(&'a [u8]);
    impl Read for Broken<'_> {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.0.is_empty() {
                return Err(std::io::Error::other("the disk went away"));
            }
            let n = buf.len().min(self.0.len());
            buf[..n].copy_from_slice(&self.0[..n]);
            self.0 = &self.0[n..];
            Ok(n)
        }
    }
    let data = fixture();
    let e = ardupilot::read_from(Broken(&data[..5000]), &ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("the disk went away"), "{e}");
}
