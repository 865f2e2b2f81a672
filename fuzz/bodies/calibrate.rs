//! The calibration entry point fed arbitrary samples, labels, accelerometer
//! and gyro channels and options: it returns a calibration holding only
//! finite numbers, or a typed error — never a panic.
//!
//! The body of a cargo-fuzz target (`fuzz/fuzz_targets/calibrate.rs`), also run on
//! the committed corpus and crash inputs by `cargo test`
//! (`crates/magcal-cli/tests/fuzz_regressions.rs`).

use magcal_core::geometry::Axis;
use magcal_core::methods::{self, Input, Options};
use magcal_core::{Error, Method};

/// A value from two bytes: mostly a moderate number (a field in gauss
/// with noise), sometimes an extreme or a non-finite one.
fn value(b: [u8; 2]) -> f64 {
    let v = i16::from_le_bytes(b);
    match v {
        i16::MIN => f64::NAN,
        i16::MAX => f64::INFINITY,
        -32767 => 1e160,
        32766 => 1e-300,
        _ => f64::from(v) / 8192.0,
    }
}

fn vectors(d: &[u8], n: usize) -> Vec<[f64; 3]> {
    d.chunks_exact(6)
        .take(n)
        .map(|c| {
            [
                value([c[0], c[1]]),
                value([c[2], c[3]]),
                value([c[4], c[5]]),
            ]
        })
        .collect()
}

/// Runs one input: returns normally, or panics on a bug.
pub fn run(data: &[u8]) {
    if data.len() < 4 {
        return;
    }
    let (ctl, rest) = data.split_at(4);
    let method = Method::ALL[usize::from(ctl[0]) % Method::ALL.len()];
    // A sample is 6 bytes of field, 1 of label, 6 of accel, 6 of gyro.
    let per = 19;
    let n = (rest.len() / per).min(400);
    let (mag_b, rest) = rest.split_at(6 * n);
    let (lab_b, rest) = rest.split_at(n);
    let (acc_b, gyr_b) = rest.split_at(6 * n);
    let mag = vectors(mag_b, n);
    let accel = vectors(acc_b, n);
    let gyro = vectors(gyr_b, n);
    let turns: Vec<Option<Axis>> = lab_b
        .iter()
        .map(|b| match b % 4 {
            0 => Some(Axis::X),
            1 => Some(Axis::Y),
            2 => Some(Axis::Z),
            _ => None,
        })
        .collect();
    let time: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
    let mut input = Input::new(&mag);
    if ctl[1] & 1 != 0 {
        input = input.with_turns(&turns);
    }
    if ctl[1] & 2 != 0 {
        input = input.with_accel(&accel);
    }
    if ctl[1] & 4 != 0 {
        input.gyro = Some(gyro.as_slice());
    }
    if ctl[1] & 8 != 0 {
        input.time = Some(time.as_slice());
    }
    let mut opts = Options {
        robust: ctl[1] & 16 != 0,
        bootstrap_runs: usize::from(ctl[2] % 4),
        ..Options::default()
    };
    opts.mle.max_iterations = usize::from(ctl[3]) + 1;
    if ctl[1] & 32 != 0 {
        opts.paper.newton.typical_x = vec![1.0; usize::from(ctl[3] % 8)];
    }
    if ctl[1] & 64 != 0 {
        opts.paper.newton.max_iterations = usize::from(ctl[2]);
    }
    match methods::calibrate(method, &input, &opts) {
        Ok(cal) => {
            // No NaN or infinity anywhere in the calibration (its Debug
            // form prints every number it holds).
            let text = format!("{cal:?}");
            assert!(
                !text
                    .split(|c: char| !c.is_ascii_alphanumeric())
                    .any(|w| w == "NaN" || w == "inf"),
                "an Ok calibration holds a non-finite number: {text}"
            );
            let y = cal.apply([0.1, 0.2, 0.3]);
            assert!(y.iter().all(|v| v.is_finite()));
        }
        Err(Error::Interrupted) => panic!("nobody asked to stop"),
        Err(e) => {
            let _ = e.to_string();
        }
    }
}
