//! `auto` is the same code path as the method it chooses: on simulated,
//! altered (swapped axes, spikes, no labels, no accelerometer) and real
//! inputs, `calibrate(Auto)` gives exactly what `calibrate(X)` gives for
//! the chosen X, warnings and the `auto` report aside, and every
//! candidate tried before X refused the data when asked by name.

use magcal_core::methods::{Input, Options, auto_candidates, calibrate};
use magcal_core::simulate::{SimConfig, simulate};
use magcal_core::{Axis, Calibration, Method};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An input: magnetometer, optional labels, optional accelerometer and
/// gyro.
struct Data {
    mag: Vec<[f64; 3]>,
    turns: Option<Vec<Option<Axis>>>,
    accel: Option<Vec<[f64; 3]>>,
    gyro: Option<Vec<[f64; 3]>>,
}

impl Data {
    fn input(&self) -> Input<'_> {
        Input {
            mag: &self.mag,
            turns: self.turns.as_deref(),
            accel: self.accel.as_deref(),
            gyro: self.gyro.as_deref(),
            time: None,
            ..Input::default()
        }
    }
}

/// A real recording of `tests/data/real/` (columns by header name).
fn real(name: &str) -> Data {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real")
        .join(name);
    let text = std::fs::read_to_string(path).expect("the recording exists");
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n);
    let (m, a) = (
        ["mx", "my", "mz"].map(|n| col(n).unwrap()),
        ["ax", "ay", "az"].map(col),
    );
    let (mut mag, mut accel) = (Vec::new(), Vec::new());
    for l in lines {
        let v: Vec<f64> = l.split(',').map(|f| f.parse().unwrap()).collect();
        mag.push(m.map(|k| v[k]));
        if a.iter().all(Option::is_some) {
            accel.push(a.map(|k| v[k.unwrap()]));
        }
    }
    Data {
        mag,
        turns: None,
        accel: (!accel.is_empty()).then_some(accel),
        gyro: None,
    }
}

/// A simulated input with the alterations asked.
fn simulated(seed: u64, swap: bool, spikes: bool, labels: bool, imu: bool) -> Data {
    let mut sim = simulate(&SimConfig::paper_protocol(seed)).unwrap();
    if swap {
        for x in &mut sim.mag {
            x.swap(0, 1);
        }
    }
    if spikes {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for x in &mut sim.mag {
            if rng.random::<f64>() < 0.02 {
                for v in x.iter_mut() {
                    *v += rng.random_range(-0.6..0.6);
                }
            }
        }
    }
    Data {
        mag: sim.mag,
        turns: labels.then_some(sim.turns),
        accel: imu.then_some(sim.accel),
        gyro: imu.then_some(sim.gyro),
    }
}

/// The calibration without what `auto` adds (its warnings and report).
fn essence(mut c: Calibration) -> Calibration {
    c.warnings.clear();
    c.auto = None;
    // `auto`'s ranking of the ellipsoid models is part of its report.
    if let Some(ms) = &mut c.model_selection {
        ms.ranking = None;
        ms.ranking_cv = None;
    }
    c
}

fn check(data: &Data, opts: &Options) -> Result<(), TestCaseError> {
    let input = data.input();
    let auto = calibrate(Method::Auto, &input, opts);
    let candidates = auto_candidates(&input, opts);
    match auto {
        Ok(cal) => {
            let report = cal.auto.clone().expect("auto reports its candidates");
            let got: Vec<Method> = report.candidates.iter().map(|c| c.method).collect();
            prop_assert_eq!(&got, &candidates);
            for c in &report.candidates {
                if c.method == cal.method {
                    prop_assert_eq!(c.outcome.as_str(), "chosen");
                    break;
                }
                // `mle` passed over for its hand wobble: it runs by name,
                // weighted by the wobble.
                if c.outcome == "passed_over" {
                    prop_assert_eq!(c.method, Method::Mle);
                    let by_name = calibrate(c.method, &input, opts);
                    prop_assert!(
                        by_name.is_ok_and(|m| m.wobble.is_some_and(|w| w.weighted)),
                        "mle passed over without wobble"
                    );
                    continue;
                }
                // Every other candidate before the chosen one refuses by
                // name.
                prop_assert_eq!(c.outcome.as_str(), "refused");
                let by_name = calibrate(c.method, &input, opts);
                prop_assert!(by_name.is_err(), "{} refused in auto only", c.method);
                prop_assert_eq!(by_name.unwrap_err().to_string(), c.reason.clone().unwrap());
            }
            let direct = calibrate(cal.method, &input, opts).expect("the chosen method runs");
            prop_assert!(direct.auto.is_none());
            prop_assert_eq!(essence(cal), essence(direct));
        }
        Err(e) => {
            // Unsettled signs stop auto (every method would be as wrong):
            // the candidate that found them refuses by name the same way.
            if matches!(e, magcal_core::Error::Conventions(_)) {
                let same = candidates.iter().any(|m| {
                    calibrate(*m, &input, opts).err().map(|x| x.to_string()) == Some(e.to_string())
                });
                prop_assert!(same, "auto refused on signs no candidate refuses on: {}", e);
                return Ok(());
            }
            // auto refuses only when every candidate refuses by name.
            for m in candidates {
                prop_assert!(
                    calibrate(m, &input, opts).is_err(),
                    "{m} runs but auto refused: {e}"
                );
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn auto_gives_what_its_chosen_method_gives(
        seed in 0u64..10_000,
        swap in any::<bool>(),
        spikes in any::<bool>(),
        labels in any::<bool>(),
        imu in any::<bool>(),
    ) {
        let opts = Options { bootstrap_runs: 4, ..Options::default() };
        check(&simulated(seed, swap, spikes, labels, imu), &opts)?;
    }

    #[test]
    fn auto_on_real_windows_gives_what_its_chosen_method_gives(
        which in 0usize..2,
        start in 0.0f64..0.5,
        len in 0.3f64..0.5,
    ) {
        let full = real(["qmc5883l_hand_sphere.csv", "accmag_hand_sphere.csv"][which]);
        let n = full.mag.len();
        let (a, b) = ((start * n as f64) as usize, ((start + len) * n as f64) as usize);
        let data = Data {
            mag: full.mag[a..b].to_vec(),
            turns: None,
            accel: full.accel.as_ref().map(|v| v[a..b].to_vec()),
            gyro: None,
        };
        let opts = Options { bootstrap_runs: 4, ..Options::default() };
        check(&data, &opts)?;
    }
}

/// The first half of the QMC5883L recording, where the sym fit of the
/// whole robust loop is refused: auto must not report `sym` unless
/// `--method sym` runs.
#[test]
fn auto_on_the_first_half_of_a_real_recording() {
    let full = real("qmc5883l_hand_sphere.csv");
    let data = Data {
        mag: full.mag[..full.mag.len() / 2].to_vec(),
        turns: None,
        accel: None,
        gyro: None,
    };
    check(&data, &Options::default()).unwrap();
}
