//! Tests added because a deliberate mutant (tests/mutants, `scripts/mutants`,
//! docs/reliability.md "Tests that can fail (mutants)") survived the rest
//! of the suite: each names the mutant it catches.

use magcal_core::methods::detect::detect_turns;
use magcal_core::simulate::{SimConfig, simulate};
use magcal_core::{Calibration, Method};
use nalgebra::{Matrix3, Vector3};

/// Mutant `apply-transposed-t`: `apply` must use `T`, not `Tᵀ`. The
/// property test of `apply` and its inverse draws symmetric matrices, for
/// which the two are the same; here `T` is far from symmetric.
#[test]
fn apply_is_t_times_x_minus_offset_for_a_non_symmetric_t() {
    let t = Matrix3::new(1.1, 0.2, -0.3, 0.0, 0.9, 0.4, 0.05, 0.0, 1.2);
    let off = Vector3::new(0.5, -0.25, 2.0);
    let cal = Calibration::new(Method::Paper, off, t);
    let x = [1.0, 2.0, -1.5];
    let want = t * (Vector3::from(x) - off);
    let got = Vector3::from(cal.apply(x));
    assert!(
        (got - want).norm() <= 1e-15 * want.norm(),
        "{got:?} {want:?}"
    );
    assert_eq!(cal.apply_all(&[x]), vec![cal.apply(x)]);
    let mut out = [[0.0; 3]];
    cal.apply_into(&[x], &mut out).unwrap();
    assert_eq!(out[0], cal.apply(x));
}

/// Mutant `turn-one-sample-short`: a detected turn's labels cover its
/// samples `start..end` exactly, and no sample outside a turn is labelled.
#[test]
fn detected_labels_cover_each_turn_exactly() {
    let mut cfg = SimConfig::paper_protocol(11);
    cfg.noise_sigma = 5e-4;
    let s = simulate(&cfg).unwrap();
    let d = detect_turns(&s.mag, Some(&s.accel), None).unwrap();
    assert_eq!(d.turns.len(), 3, "{:?}", d.turns);
    assert_eq!(d.labels.len(), s.mag.len());
    let mut covered = 0;
    for t in &d.turns {
        assert!(t.end > t.start + 1, "{t:?}");
        assert!(
            d.labels[t.start..t.end].iter().all(|l| *l == Some(t.axis)),
            "turn {:?} {}..{} not labelled throughout",
            t.axis,
            t.start,
            t.end
        );
        covered += t.end - t.start;
    }
    assert_eq!(d.labels.iter().filter(|l| l.is_some()).count(), covered);
}

/// Mutant `cv-folds-leak-neighbours`: cross-validation holds a stretch of
/// consecutive samples out together (block `b` in fold `b mod 5`), so a
/// disturbed stretch lands in one fold. Dealt out sample by sample, its
/// neighbours would train every fold and the disturbance would be spread
/// evenly over all of them.
#[test]
fn cross_validation_holds_a_stretch_out_together() {
    use magcal_core::fit::EllipsoidModel;
    use magcal_core::fit::cv::{FOLDS, cross_validate};
    let n = 3000;
    let mut pts: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let (t, r) = (i as f64 * 0.05, (1.0 - z * z).sqrt());
            [r * t.cos(), r * t.sin(), z]
        })
        .collect();
    let cv = cross_validate(&pts, None);
    let len = cv.block_samples.unwrap();
    assert_eq!(len, n / (FOLDS * 20));
    // Block 52 (fold 2) pushed 5 % outwards.
    let b = 52;
    for x in &mut pts[b * len..(b + 1) * len] {
        *x = x.map(|v| v * 1.05);
    }
    let cv = cross_validate(&pts, None);
    let f: Vec<f64> = cv
        .score(EllipsoidModel::Sphere)
        .unwrap()
        .fold_rms
        .iter()
        .map(|v| v.unwrap())
        .collect();
    let hit = b % FOLDS;
    for (k, v) in f.iter().enumerate() {
        if k != hit {
            assert!(f[hit] > 5.0 * v, "fold rms {f:?}");
        }
    }
}

/// Mutant `hemisphere-sign`: in the northern hemisphere (the simulation's
/// default, the field pointing down) a turn method reports a positive
/// inclination and the northern hemisphere, with or without the statement,
/// and stating it still gives a proper (det > 0) correction.
#[test]
fn the_northern_hemisphere_reads_as_north_stated_or_not() {
    use magcal_core::conventions::Hemisphere;
    use magcal_core::methods::{Input, Options, calibrate};
    let mut cfg = SimConfig::paper_protocol(9);
    cfg.noise_sigma = 5e-4;
    let inc = cfg.field.inclination_deg;
    assert!(inc > 30.0, "{inc}");
    let s = simulate(&cfg).unwrap();
    let input = Input::new(&s.mag).with_turns(&s.turns);
    let mut stated = Options::default();
    stated.conventions.hemisphere = Some(Hemisphere::North);
    for opts in [Options::default(), stated] {
        for m in [Method::Full, Method::Mle] {
            let cal = calibrate(m, &input, &opts).unwrap();
            let rep = cal.conventions.as_ref().unwrap();
            assert_eq!(rep.hemisphere, Hemisphere::North, "{m}");
            let got = cal.quality.as_ref().unwrap().inclination_deg.unwrap();
            assert!((got - inc).abs() < 0.5, "{m}: inclination {got} for {inc}");
            assert!(cal.matrix.determinant() > 0.0, "{m}");
            // The tolerances of methods.rs's southern-hemisphere test.
            let e = s.truth.heading_error_deg(&cal.offset, &cal.matrix);
            assert!(e < 0.3, "{m}: {e:.4} deg");
        }
    }
}

/// Mutant `irls-weight-dropped`: the robust fit weights its normal
/// equations. A tenth of the samples (every tenth, all round the sphere)
/// read 4.5 σ long: Huber and Tukey down-weight them but do not reject
/// them (Tukey rejects beyond 4.685 σ̂, and σ̂ from the median absolute
/// residual is about 1.3 σ for this uniform noise), so only the weights
/// keep them from stretching the fitted radius by 0.1 · 4.5 σ as they
/// stretch the plain fit's.
#[test]
fn the_robust_fit_down_weights_moderate_outliers() {
    use magcal_core::fit::fit_ellipsoid;
    use magcal_core::methods::screening::robust_fit;
    let n = 4000;
    let sigma = 1e-3;
    let pts: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let (t, r) = (i as f64 * 2.399_963, (1.0 - z * z).sqrt());
            // Deterministic noise of rms about sigma.
            let e = sigma * 1.7 * (((i * 7919) % 1000) as f64 / 500.0 - 1.0);
            let long = if i % 10 == 0 { 4.5 * sigma } else { 0.0 };
            let k = 1.0 + e + long;
            [k * r * t.cos(), k * r * t.sin(), k * z]
        })
        .collect();
    let plain = fit_ellipsoid(&pts).unwrap();
    let plain_bias = 1.0 / plain.s.determinant().sqrt().cbrt() - 1.0;
    assert!(
        (plain_bias - 0.45 * sigma).abs() < 0.1 * sigma,
        "{plain_bias:.3e}"
    );
    let ((_, t), s, _) = robust_fit(&pts).unwrap();
    assert!(s < 2.0 * sigma, "sigma {s}");
    let bias = 1.0 / t.determinant().cbrt() - 1.0;
    assert!(
        bias.abs() < 0.5 * plain_bias,
        "robust radius off by {bias:.3e}, plain by {plain_bias:.3e}"
    );
}
