//! The device-reply parser: a Bus Pirate whose serial line answers with
//! the fuzz input (the handshake, then the ADIS16480 frames), driven
//! through connect, identify, a sample read with its unit conversions and
//! the correction registers. The line ends when the input does (end of
//! file: the Bus Pirate is gone), so no deadline is ever waited for.
//! Also the register conversion of arbitrary corrections.
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/device.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

use std::io::{self, Read, Write};
use std::time::Duration;

use magcal_cli::device::adis16480::Adis16480;
use magcal_cli::device::buspirate::{BusPirate, BusPirateConfig, Link};

struct FuzzLink<'a> {
    input: &'a [u8],
    /// The bytes each read returns at most (the line's chunking).
    chunk: usize,
}

impl Read for FuzzLink<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = buf.len().min(self.input.len()).min(self.chunk);
        buf[..n].copy_from_slice(&self.input[..n]);
        self.input = &self.input[n..];
        Ok(n)
    }
}

impl Write for FuzzLink<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Link for FuzzLink<'_> {
    fn set_read_timeout(&mut self, _: Duration) -> io::Result<()> {
        Ok(())
    }
    fn clear_input(&mut self) -> io::Result<()> {
        Ok(())
    }
}

fn f64_at(d: &[u8], i: usize) -> f64 {
    let mut b = [0u8; 8];
    for (k, x) in b.iter_mut().enumerate() {
        *x = d.get(i * 8 + k).copied().unwrap_or(0);
    }
    f64::from_le_bytes(b)
}

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    let Some((&ctl, rest)) = data.split_first() else {
        return;
    };
    let link = FuzzLink {
        input: rest,
        chunk: usize::from(ctl & 0x0F) + 1,
    };
    let cfg = BusPirateConfig {
        timeout: Duration::from_millis(1),
        frames_per_write: usize::from(ctl >> 4) + 1,
        ..BusPirateConfig::default()
    };
    if let Ok(bp) = BusPirate::connect(link, cfg) {
        let mut dev = Adis16480::new(bp);
        let _ = dev.identify();
        if let Ok(w) = dev.read_sample() {
            let _ = (w.is_fresh(), w.mag_to_gauss(), w.accel_to_g());
            let _ = (w.gyro_to_rad_per_s(), w.temp_to_celsius());
        }
        if let Ok(c) = dev.read_correction() {
            let _ = c.apply(&nalgebra::Vector3::new(0.1, 0.2, 0.3));
        }
        let _ = dev.flash_count();
    }
    // The register conversion of an arbitrary correction: codes or a
    // typed error, never a wrapped or saturated code.
    use magcal_io::adis16480::correction::{Normalization, device_correction};
    let x0 = nalgebra::Vector3::new(f64_at(rest, 0), f64_at(rest, 1), f64_at(rest, 2));
    let t = nalgebra::Matrix3::from_fn(|i, j| f64_at(rest, 3 + 3 * i + j));
    for n in [
        Normalization::S33,
        Normalization::Det,
        Normalization::FieldStrength(0.5),
    ] {
        if let Ok(d) = device_correction(&x0, &t, n, f64_at(rest, 12)) {
            assert!(d.scale.is_finite() && d.scale > 0.0);
        }
    }
}
