//! Every method through the one entry point `methods::calibrate`, on the
//! seeded simulator: accuracy, robustness, turn detection, the honesty of
//! the predicted heading error, and the typed refusals. Measured numbers
//! are in the assertion messages.

use magcal_core::methods::functional::FunctionalForm;
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, Simulation, simulate};
use magcal_core::{Axis, Error, Method};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn sim(seed: u64, sigma: f64) -> Simulation {
    let mut cfg = SimConfig::paper_protocol(seed);
    cfg.noise_sigma = sigma;
    simulate(&cfg).unwrap()
}

fn full_input(s: &Simulation) -> Input<'_> {
    Input::new(&s.mag)
        .with_turns(&s.turns)
        .with_accel(&s.accel)
        .with_gyro(&s.gyro)
}

fn err(s: &Simulation, m: Method, input: &Input<'_>) -> f64 {
    let cal = calibrate(m, input, &Options::default()).unwrap_or_else(|e| panic!("{m}: {e}"));
    s.truth.heading_error_deg(&cal.offset, &cal.matrix)
}

#[test]
fn every_method_runs_and_reports() {
    let s = sim(1, 5e-4);
    for m in Method::ALL {
        let cal = calibrate(m, &full_input(&s), &Options::default())
            .unwrap_or_else(|e| panic!("{m}: {e}"));
        let q = cal.quality.as_ref().expect("quality");
        assert!(q.residual_rms < 0.01, "{m}: residual {}", q.residual_rms);
        assert!(
            (q.field_strength - 0.5).abs() < 0.05,
            "{m}: field {}",
            q.field_strength
        );
        assert!(q.coverage.fraction > 0.0 && q.coverage.bins_total > 0);
        assert_eq!(q.rejected_outliers, 0, "{m}: rejected clean samples");
        assert!(!cal.steps.is_empty());
        let he = s.truth.heading_error_deg(&cal.offset, &cal.matrix);
        match cal.method {
            Method::Sphere | Method::Diag | Method::Sym => {
                assert!(
                    cal.warnings.iter().any(|w| w.contains("not observable")),
                    "{m}: {:?}",
                    cal.warnings
                );
                // The geometric refinement is iterative: it says how it
                // stopped.
                let step = &cal.steps[0];
                assert_eq!(step.name, "ellipsoid_model");
                assert!(
                    step.termination.is_some_and(|t| t.is_usable()) && step.iterations >= 1,
                    "{m}: {:?} after {}",
                    step.termination,
                    step.iterations
                );
            }
            Method::Paper => assert!(he < 1.0, "{m}: {he}"),
            _ => {
                assert!(he < 0.2, "{m}: heading error {he:.4} deg");
                let inc = q.inclination_deg.unwrap();
                assert!((inc - 71.0).abs() < 0.2, "{m}: inclination {inc}");
                let u = cal.uncertainty.as_ref().expect("uncertainty");
                assert!(u.predicted_heading_error_deg.unwrap() > 0.0);
            }
        }
    }
}

#[test]
fn default_beats_the_paper_twentyfold_at_2_mgauss() {
    let (mut paper, mut auto) = (0.0, 0.0);
    let n = 12;
    for seed in 0..n {
        let s = sim(200 + seed, 2e-3);
        let input = Input::new(&s.mag).with_turns(&s.turns);
        paper += err(&s, Method::Paper, &input) / n as f64;
        auto += err(&s, Method::Auto, &input) / n as f64;
    }
    assert!(
        paper >= 20.0 * auto,
        "sigma 2 mG, {n} seeds: paper {paper:.4} deg, auto {auto:.4} deg, ratio {:.1}",
        paper / auto
    );
}

#[test]
fn accel_handles_tilted_turns_free_motion_and_no_labels() {
    for tilt in [0.3, 3.0] {
        let mut cfg = SimConfig::paper_protocol(7);
        for t in &mut cfg.turns {
            t.tilt_deg = tilt;
        }
        cfg.tumble_samples = 1500;
        let s = simulate(&cfg).unwrap();
        let input = Input::new(&s.mag).with_accel(&s.accel).with_gyro(&s.gyro);
        let e_accel = err(&s, Method::Auto, &input);
        let e_turns = err(&s, Method::Mle, &Input::new(&s.mag).with_turns(&s.turns));
        assert!(
            e_accel < 0.05,
            "tilt {tilt}: accel (no labels) {e_accel:.4} deg"
        );
        if tilt >= 3.0 {
            assert!(
                e_turns > 5.0 * e_accel,
                "tilt {tilt}: turn-only mle {e_turns:.3} vs accel {e_accel:.4}"
            );
        }
    }
}

#[test]
fn turns_are_detected_without_labels() {
    let s = sim(11, 5e-4);
    // Accelerometer only: auto picks accel, but the turn methods detect.
    let input = Input::new(&s.mag).with_accel(&s.accel);
    let cal = calibrate(Method::Mle, &input, &Options::default()).unwrap();
    assert!(
        cal.warnings.iter().any(|w| w.contains("detected 3 turn")),
        "{:?}",
        cal.warnings
    );
    let he = s.truth.heading_error_deg(&cal.offset, &cal.matrix);
    assert!(he < 0.05, "mle on detected turns: {he:.4} deg");
    // Gyro only.
    let input = Input::new(&s.mag).with_gyro(&s.gyro);
    let cal = calibrate(Method::Auto, &input, &Options::default()).unwrap();
    assert_eq!(cal.method, Method::Mle);
    let he = s.truth.heading_error_deg(&cal.offset, &cal.matrix);
    assert!(he < 0.05, "auto (gyro-detected turns): {he:.4} deg");
}

fn add_spikes(s: &mut Simulation, fraction: f64, seed: u64) -> usize {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut n = 0;
    for x in &mut s.mag {
        if rng.random::<f64>() < fraction {
            for v in x.iter_mut() {
                *v += rng.random_range(-0.6..0.6);
            }
            n += 1;
        }
    }
    n
}

#[test]
fn a_few_percent_of_spikes_do_not_move_the_result() {
    for m in [Method::Mle, Method::Accel, Method::Paper, Method::Sym] {
        // The ellipsoid-only models are for varied orientations (tumbling);
        // on the three turns alone a spike that lands on the shell in an
        // uncovered region has high leverage whatever the rejection.
        let cfg = |seed| {
            let mut c = SimConfig::paper_protocol(seed);
            if m == Method::Sym {
                c.turns.clear();
                c.tumble_samples = 3000;
            }
            c
        };
        let clean = simulate(&cfg(21)).unwrap();
        let mut dirty = simulate(&cfg(21)).unwrap();
        let spikes = add_spikes(&mut dirty, 0.03, 5);
        // The paper's range form stalls on a kink wherever the last 1e-12
        // of its input sends it (0.09 to 0.25 deg on this seed): the smooth
        // variance form isolates what this test is about, the spikes.
        let mut opts = Options::default();
        opts.paper.form = FunctionalForm::Variance;
        let cal_clean = calibrate(m, &full_input(&clean), &opts).unwrap();
        let e_clean = clean
            .truth
            .heading_error_deg(&cal_clean.offset, &cal_clean.matrix);
        let cal = calibrate(m, &full_input(&dirty), &opts).unwrap();
        let e_dirty = dirty.truth.heading_error_deg(&cal.offset, &cal.matrix);
        let rejected = cal.quality.as_ref().unwrap().rejected_outliers;
        let off = (cal.offset - cal_clean.offset).norm();
        assert!(
            rejected >= spikes * 9 / 10,
            "{m}: rejected {rejected} of {spikes} spikes"
        );
        assert!(
            off < 2e-4,
            "{m}: offset moved by {off:e} G ({rejected} rejected, {spikes} spikes)"
        );
        if m != Method::Sym {
            assert!(
                (e_dirty - e_clean).abs() < 0.3 * e_clean + 0.01,
                "{m}: clean {e_clean:.4} deg, with {spikes} spikes {e_dirty:.4} deg"
            );
        }
        let plain = Options {
            robust: false,
            ..opts.clone()
        };
        // Without rejection the spikes must visibly hurt: a much worse
        // result, or (where they break the method's assumptions) a typed
        // refusal — never the same answer, which would mean the comparison
        // shows nothing.
        // Measured (seed 21, 3 % spikes, seed 5): mle refuses (axes
        // inconsistent by 15°); paper is far off (its z turn, off-centre in
        // the spoiled ellipsoid, is complete in its own plane and no longer
        // refused as a 75° gap); accel is off by 102°, sym's offset moves
        // 1.2e-2 G.
        let refused = matches!(m, Method::Mle);
        match calibrate(m, &full_input(&dirty), &plain) {
            Ok(c) => {
                assert!(
                    !refused,
                    "{m}: the unprotected run was expected to be refused"
                );
                let e_plain = dirty.truth.heading_error_deg(&c.offset, &c.matrix);
                let off_plain = (c.offset - cal_clean.offset).norm();
                eprintln!("{m}: unprotected {e_plain:.4} deg, offset moved {off_plain:e}");
                if m == Method::Sym {
                    assert!(
                        off_plain > 5.0 * off,
                        "{m}: unprotected offset moved {off_plain:e} vs {off:e}"
                    );
                } else {
                    assert!(
                        e_plain > 3.0 * e_dirty,
                        "{m}: unprotected {e_plain:.3} vs robust {e_dirty:.4}"
                    );
                }
            }
            Err(e) => {
                eprintln!("{m}: unprotected: refused: {e}");
                assert!(refused, "{m}: unexpected refusal: {e}");
                assert!(
                    !matches!(e, Error::InvalidArgument(_)),
                    "{m}: unprotected run failed as a usage error: {e}"
                );
            }
        }
    }
}

#[test]
fn predicted_heading_error_is_honest() {
    for (label, with_accel) in [("turns (mle)", false), ("accelerometer", true)] {
        let n = 50;
        let (mut obs, mut pred) = (0.0, 0.0);
        for seed in 0..n {
            let s = sim(1000 + seed, 5e-4);
            let input = if with_accel {
                Input::new(&s.mag).with_accel(&s.accel).with_gyro(&s.gyro)
            } else {
                Input::new(&s.mag).with_turns(&s.turns)
            };
            let cal = calibrate(Method::Auto, &input, &Options::default()).unwrap();
            obs += s.truth.heading_error_deg(&cal.offset, &cal.matrix) / n as f64;
            pred += cal
                .uncertainty
                .unwrap()
                .predicted_heading_error_deg
                .unwrap()
                / n as f64;
        }
        let ratio = obs / pred;
        assert!(
            (0.8..=1.25).contains(&ratio),
            "{label}, {n} seeds: observed {obs:.4} deg, predicted {pred:.4} deg, ratio {ratio:.3}"
        );
    }
}

#[test]
fn degenerate_data_are_refused_with_typed_errors() {
    let s = sim(3, 5e-4);
    let opts = Options::default();
    // One turn only: planar.
    let z: Vec<[f64; 3]> = s
        .mag
        .iter()
        .zip(&s.turns)
        .filter(|(_, t)| **t == Some(Axis::Z))
        .map(|(x, _)| *x)
        .collect();
    let e = calibrate(Method::Auto, &Input::new(&z), &opts).unwrap_err();
    assert!(matches!(e, Error::PlanarData { .. }), "{e}");
    assert!(
        e.to_string().contains("add turns about the other two"),
        "{e}"
    );
    // Too few samples.
    let e = calibrate(Method::Auto, &Input::new(&s.mag[..5]), &opts).unwrap_err();
    assert!(matches!(e, Error::TooFewSamples { got: 5, .. }), "{e}");
    // Non-finite, with its index.
    let mut bad = s.mag.clone();
    bad[123][1] = f64::NAN;
    let e = calibrate(Method::Auto, &Input::new(&bad), &opts).unwrap_err();
    assert!(
        matches!(e, Error::NonFiniteSample { index: 123, .. }),
        "{e}"
    );
    // Clipped.
    let mut clipped = s.mag.clone();
    let top = 0.35;
    for x in &mut clipped {
        x[0] = x[0].min(top);
    }
    let e = calibrate(Method::Auto, &Input::new(&clipped), &opts).unwrap_err();
    assert!(
        matches!(
            e,
            Error::Saturated {
                component: Axis::X,
                ..
            }
        ),
        "{e}"
    );
    // A missing turn for the turn methods.
    let no_y: Vec<Option<Axis>> = s
        .turns
        .iter()
        .map(|t| if *t == Some(Axis::Y) { None } else { *t })
        .collect();
    for m in [Method::Paper, Method::Full, Method::Mle] {
        let e = calibrate(m, &Input::new(&s.mag).with_turns(&no_y), &opts).unwrap_err();
        assert!(
            matches!(e, Error::MissingTurn { axis: Axis::Y }),
            "{m}: {e}"
        );
    }
    // A turn shorter than a revolution.
    let mut half = s.turns.clone();
    let xs: Vec<usize> = (0..half.len())
        .filter(|&i| half[i] == Some(Axis::X))
        .collect();
    for &i in &xs[xs.len() / 2..] {
        half[i] = None;
    }
    let e = calibrate(Method::Full, &Input::new(&s.mag).with_turns(&half), &opts).unwrap_err();
    assert!(
        matches!(e, Error::IncompleteTurn { axis: Axis::X, .. }),
        "{e}"
    );
    // A left-handed sensor (one axis sign flipped) is indistinguishable
    // from a right-handed one in the other hemisphere turned over: with
    // nothing stated it is refused, the readings named; with the hemisphere
    // stated it is calibrated as mirrored (det T < 0), with a warning.
    let flipped: Vec<[f64; 3]> = s.mag.iter().map(|x| [x[0], -x[1], x[2]]).collect();
    let input = Input::new(&flipped).with_turns(&s.turns);
    let e = calibrate(Method::Full, &input, &opts).unwrap_err();
    assert!(matches!(e, Error::Conventions(_)), "{e}");
    assert!(e.to_string().contains("my looks negated"), "{e}");
    let mut north = opts.clone();
    north.conventions.hemisphere = Some(magcal_core::conventions::Hemisphere::North);
    let cal = calibrate(Method::Full, &input, &north).unwrap();
    assert!(cal.matrix.determinant() < 0.0);
    assert!(
        cal.warnings.iter().any(|w| w.contains("left-handed")),
        "{:?}",
        cal.warnings
    );
    // Turn planes that no rotation maps onto the body axes: a turn about y
    // made 25 degrees off vertical (a low dip keeps the turn complete).
    let mut cfg = SimConfig::paper_protocol(3);
    cfg.field.inclination_deg = 20.0;
    cfg.turns[1].tilt_deg = 25.0;
    let skew = simulate(&cfg).unwrap();
    let e = calibrate(
        Method::Full,
        &Input::new(&skew.mag).with_turns(&skew.turns),
        &opts,
    )
    .unwrap_err();
    assert!(matches!(e, Error::AxesInconsistent { .. }), "{e}");
    assert!(e.to_string().contains("mislabelled"), "{e}");
    // A device that is never static: the gyro always reads 5 rad/s.
    // Its unit declared: without time stamps it would be undetermined and
    // its rate not tested.
    let spinning: Vec<[f64; 3]> = s.gyro.iter().map(|_| [3.0, 4.0, 0.0]).collect();
    let input = Input::new(&s.mag).with_accel(&s.accel).with_gyro(&spinning);
    let declared = Options {
        gyro: magcal_core::methods::gyro::GyroOptions {
            unit: Some(magcal_core::methods::gyro::GyroUnit::RadPerS),
            declared_by: None,
        },
        ..opts.clone()
    };
    let e = calibrate(Method::Accel, &input, &declared).unwrap_err();
    assert!(matches!(e, Error::NotStatic { got: 0, .. }), "{e}");
    assert!(e.to_string().contains("hold the device still"), "{e}");
    // Mismatched channel lengths.
    let e = calibrate(
        Method::Accel,
        &Input::new(&s.mag).with_accel(&s.accel[..10]),
        &opts,
    )
    .unwrap_err();
    assert!(matches!(e, Error::LengthMismatch { .. }), "{e}");
}

#[test]
fn southern_hemisphere_and_axes_up_are_refused_unless_stated() {
    use magcal_core::conventions::Hemisphere;
    for (inc, pointing) in [
        (-60.0, magcal_core::simulate::Pointing::Down),
        (65.0, magcal_core::simulate::Pointing::Up),
    ] {
        let mut cfg = SimConfig::paper_protocol(9);
        cfg.field.inclination_deg = inc;
        for t in &mut cfg.turns {
            t.pointing = pointing;
        }
        let s = simulate(&cfg).unwrap();
        // What settles it: the hemisphere, or the held axes' pointing.
        let mut stated = Options::default();
        if inc < 0.0 {
            stated.conventions.hemisphere = Some(Hemisphere::South);
        } else {
            stated.conventions.held_axes_up = Some(Axis::ALL.to_vec());
        }
        for m in [Method::Full, Method::Mle] {
            let input = Input::new(&s.mag).with_turns(&s.turns);
            let e = calibrate(m, &input, &Options::default()).unwrap_err();
            assert!(matches!(e, Error::Conventions(_)), "{m}: {e}");
            let cal = calibrate(m, &input, &stated).unwrap();
            let e = s.truth.heading_error_deg(&cal.offset, &cal.matrix);
            assert!(e < 0.3, "I = {inc}, {pointing:?}, {m}: {e:.4} deg");
            assert!(cal.matrix.determinant() > 0.0);
        }
        let input = Input::new(&s.mag).with_accel(&s.accel);
        if inc < 0.0 {
            let e = calibrate(Method::Accel, &input, &Options::default()).unwrap_err();
            assert!(matches!(e, Error::Conventions(_)), "accel: {e}");
        }
        let cal = calibrate(Method::Accel, &input, &stated).unwrap();
        let e = s.truth.heading_error_deg(&cal.offset, &cal.matrix);
        assert!(e < 0.05, "I = {inc}, {pointing:?}, accel: {e:.4} deg");
    }
}

#[test]
fn options_are_validated_before_any_work() {
    let s = sim(3, 5e-4);
    let input = full_input(&s);
    // A typical_x of 2 (or 3) values cannot fit step 3's 6 parameters: a
    // typed refusal, not an index out of bounds.
    for k in [2, 3, 6] {
        let mut opts = Options::default();
        opts.paper.newton.typical_x = vec![1.0; k];
        let e = calibrate(Method::Paper, &input, &opts).unwrap_err();
        assert!(
            matches!(&e, Error::InvalidArgument(m) if m.contains("typical_x")),
            "{k}: {e}"
        );
    }
    let opts = Options {
        bootstrap_runs: usize::MAX,
        ..Options::default()
    };
    let e = calibrate(Method::Sym, &input, &opts).unwrap_err();
    assert!(
        matches!(&e, Error::InvalidArgument(m) if m.contains("bootstrap_runs")),
        "{e}"
    );
    // The paper's steps called directly validate too (step 3 has n = 6).
    let s1 = magcal_core::methods::paper::step1(&s.mag, magcal_core::fit::Solver::Auto).unwrap();
    let d = nalgebra::Matrix3::from_diagonal(&s1.diag_u);
    let turns =
        magcal_core::methods::functional::TurnSamples::new(&s.mag, &s.turns, &s1.fit.offset, &d)
            .unwrap();
    let mut po = magcal_core::methods::paper::PaperOptions::default();
    po.newton.typical_x = vec![1.0, 2.0, 3.0];
    assert!(magcal_core::methods::paper::step2(&turns, &po).is_ok());
    let e = magcal_core::methods::paper::step3(&turns, [0.0; 3], &po).unwrap_err();
    assert!(matches!(e, Error::InvalidArgument(_)), "{e}");
}

#[test]
fn identical_and_overflowing_samples_name_the_real_problem() {
    let opts = Options::default();
    let same = vec![[0.1, 0.2, 0.3]; 20];
    let e = calibrate(Method::Auto, &Input::new(&same), &opts).unwrap_err();
    assert!(
        matches!(&e, Error::DataCondition(m) if m.contains("all 20 samples are the same reading")),
        "{e}"
    );
    let s = sim(3, 5e-4);
    let huge: Vec<[f64; 3]> = s.mag.iter().map(|x| x.map(|v| v * 1e160)).collect();
    let e = calibrate(Method::Auto, &Input::new(&huge), &opts).unwrap_err();
    assert!(
        matches!(&e, Error::DataCondition(m) if m.contains("too large to fit")),
        "{e}"
    );
}
