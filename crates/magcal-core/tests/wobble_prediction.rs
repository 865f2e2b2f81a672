//! Hand wobble widens the predicted heading error (issue 11, item 6): a
//! residual larger than the noise explains (σ from successive
//! differences) widens the noise part, so the prediction with wobble is
//! wider than without, and with the default hand-held tilt allowance (1°)
//! it covers the actual error.
//!
//! Measured (seeds 0–9, paper protocol, wobble 1° rms with a correlation
//! time of 0.05 turn, turns only), predicted ÷ actual rms level-turn error:
//!
//! | method | default allowance 1° | allowance 0 | widening | prediction with ÷ without wobble (allowance 0) |
//! | --- | --- | --- | --- | --- |
//! | paper | 1.74 | 0.81 | 1.77–2.01 | 4.1 |
//! | full | 1.61 | 0.15 | 1.77–2.01 | 1.9 |
//! | mle | 2.03 | 0.19 | 1.59–1.93 | 17.7 |
//!
//! With no allowance (a turntable user's `--turn-tilt 0`) the widening
//! alone does NOT cover the wobble for `full` and `mle` (0.15, 0.19): the
//! residual scales the noise part only, while the wobble biases the
//! heading like a tilt. That case is not asserted; it is a known gap.

#![cfg(feature = "simulate")]

use magcal_core::Method;
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, WobbleSpec, simulate};

const SEEDS: u64 = 10;

const WOBBLE: WobbleSpec = WobbleSpec {
    rms_deg: 1.0,
    correlation_turns: 0.05,
};

/// (predicted level-turn error, actual, widening) for one seed.
fn run(seed: u64, method: Method, wobble: Option<WobbleSpec>, tilt: f64) -> (f64, f64, f64) {
    let sim = simulate(&SimConfig {
        wobble,
        ..SimConfig::paper_protocol(seed)
    })
    .unwrap();
    let input = Input::new(&sim.mag).with_turns(&sim.turns);
    let mut opts = Options::default();
    opts.prediction.turn_tilt_deg = tilt;
    let cal = calibrate(method, &input, &opts).unwrap();
    let h = cal.heading_error.as_ref().unwrap();
    (
        h.level_turn_deg.unwrap(),
        sim.truth.heading_error_deg(&cal.offset, &cal.matrix),
        h.widening,
    )
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn wobble_widens_the_prediction_and_the_default_allowance_covers_it() {
    let default_tilt = Options::default().prediction.turn_tilt_deg;
    assert_eq!(default_tilt, 1.0);
    for method in [Method::Paper, Method::Full, Method::Mle] {
        let (mut pw, mut p0, mut pd, mut ad) = (vec![], vec![], vec![], vec![]);
        for seed in 0..SEEDS {
            let (p, _, w) = run(seed, method, Some(WOBBLE), 0.0);
            assert!(w > 1.3, "{method} seed {seed}: widening {w}");
            pw.push(p);
            let (p, _, w0) = run(seed, method, None, 0.0);
            assert!(
                w0 < w,
                "{method} seed {seed}: widening {w0} without wobble, {w} with"
            );
            p0.push(p);
            let (p, a, _) = run(seed, method, Some(WOBBLE), default_tilt);
            pd.push(p);
            ad.push(a);
        }
        let wider = rms(&pw) / rms(&p0);
        assert!(wider > 1.5, "{method}: with ÷ without wobble {wider}");
        let ratio = rms(&pd) / rms(&ad);
        assert!(
            (0.33..=3.0).contains(&ratio),
            "{method}: predicted ÷ actual {ratio} ({pd:?} vs {ad:?})"
        );
        println!("{method}: wider {wider:.2}, predicted ÷ actual {ratio:.2}");
    }
}
