//! Refining an earlier calibration (methods.md, "Refining an earlier
//! calibration"): the MAP estimate with a prior, its limits (a vague prior
//! gives the plain fit, a sharp one the prior) and a recording with poor
//! coverage that updates the offset and keeps the prior's shape.

#![cfg(feature = "simulate")]

use magcal_core::methods::prior::Prior;
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{Distortion, SimConfig, Simulation, TurnSpec, WobbleSpec, simulate};
use magcal_core::{Axis, Calibration, Method};
use nalgebra::{Matrix3, Vector3};

fn with_prior(p: Prior) -> Options {
    let mut o = Options::default();
    o.prior.prior = Some(p);
    o
}

fn scaled(cal: &Calibration, k: f64) -> Prior {
    let mut p = Prior::from_calibration(cal, "test");
    for row in p.covariance.as_mut().unwrap() {
        for v in row.iter_mut() {
            *v *= k;
        }
    }
    p
}

fn diff(a: &Calibration, b: &Calibration) -> (f64, f64) {
    ((a.offset - b.offset).amax(), (a.matrix - b.matrix).amax())
}

/// σ_p → ∞ reproduces the plain fit to 1e-9, σ_p → 0 the prior, for a
/// method with its own covariance (`mle`) and one with a bootstrap's
/// (`sym`).
#[test]
fn vague_prior_is_the_plain_fit_sharp_prior_is_the_prior() {
    let sim = simulate(&SimConfig::paper_protocol(3)).unwrap();
    let input = Input::new(&sim.mag).with_turns(&sim.turns);
    let other = calibrate(Method::Full, &input, &Options::default()).unwrap();
    for method in [Method::Mle, Method::Sym] {
        let plain = calibrate(method, &input, &Options::default()).unwrap();
        let vague = calibrate(method, &input, &with_prior(scaled(&other, 1e16))).unwrap();
        let (d_off, d_mat) = diff(&vague, &plain);
        assert!(
            d_off < 1e-9 && d_mat < 1e-9,
            "{method}: {d_off:e} {d_mat:e}"
        );
        let sharp = calibrate(method, &input, &with_prior(scaled(&other, 1e-16))).unwrap();
        // The prior rescaled to the fit's volume (both are |det| = 1 here).
        let (d_off, d_mat) = diff(&sharp, &other);
        assert!(
            d_off < 1e-7 && d_mat < 1e-7,
            "{method}: {d_off:e} {d_mat:e}"
        );
        let r = sharp.prior.as_ref().unwrap();
        assert_eq!(r.covariance, "prior");
        // Many prior σ for the data alone, a few rounding-level ones left.
        for g in &r.groups {
            assert!(g.from_prior_sigma < 1e-6 * g.data_from_prior_sigma, "{r:?}");
        }
        // The posterior is tighter than the data alone.
        let (u_post, u_data) = (
            sharp.uncertainty.as_ref().unwrap(),
            plain.uncertainty.as_ref().unwrap(),
        );
        assert!(u_post.offset_std[0] < u_data.offset_std[0]);
    }
}

/// A sphere of the sensor, then a recording with one level turn only (a
/// new hard iron: the offset moved): alone it cannot see the vertical
/// scale; with the sphere's calibration as the prior the offset follows the
/// new data and the shape stays the sphere's.
/// The offset error of the refined calibration, seeds 21–23 (measured;
/// the plain fit: 5e-3; cv 0.00023 refined against 0.0056 plain).
const MEASURED_OFFSET_ERROR: f64 = 1.3e-4;

#[test]
fn poor_coverage_updates_the_offset_and_keeps_the_shape() {
    let c = Matrix3::new(1.08, 0.04, 0.01, -0.03, 0.93, 0.05, 0.02, 0.06, 1.02);
    let sphere = simulate(&SimConfig {
        tumble_samples: 3000,
        turns: vec![],
        distortion: Distortion::Matrix(c),
        ..SimConfig::paper_protocol(21)
    })
    .unwrap();
    let sym = |sim: &Simulation, o: &Options| calibrate(Method::Sym, &Input::new(&sim.mag), o);
    let earlier = sym(&sphere, &Options::default()).unwrap();
    let new_offset = [0.15, -0.02, 0.09];
    // One level turn, rocked by 12° rms (a hand, a boat): a band about the
    // horizontal circle, nothing near the vertical.
    let level = simulate(&SimConfig {
        turns: vec![TurnSpec::new(Axis::Z, 1500)],
        wobble: Some(WobbleSpec {
            rms_deg: 12.0,
            correlation_turns: 0.02,
        }),
        distortion: Distortion::Matrix(c),
        offset: new_offset,
        ..SimConfig::paper_protocol(22)
    })
    .unwrap();
    // The truth's sphere at the new offset, to score the shape.
    let check = simulate(&SimConfig {
        tumble_samples: 3000,
        turns: vec![],
        distortion: Distortion::Matrix(c),
        offset: new_offset,
        noise_sigma: 0.0,
        quantization: None,
        ..SimConfig::paper_protocol(23)
    })
    .unwrap();
    let cv = |cal: &Calibration| {
        let r: Vec<f64> = check
            .mag
            .iter()
            .map(|x| Vector3::from(cal.apply(*x)).norm())
            .collect();
        let m = r.iter().sum::<f64>() / r.len() as f64;
        (r.iter().map(|v| (v - m).powi(2)).sum::<f64>() / r.len() as f64).sqrt() / m
    };
    // The earlier calibration's covariance is its estimation error, a few
    // µG on the offset: a new hard iron is not in it. Loosen the offset
    // block to the default σ (5 % of the field) — the hard iron may have
    // changed, the soft iron not.
    let mut prior = Prior::from_calibration(&earlier, "sphere");
    let cov = prior.covariance.as_mut().unwrap();
    for (i, row) in cov.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            if i < 3 || j < 3 {
                *v = if i == j { (0.05f64 * 0.5).powi(2) } else { 0.0 };
            }
        }
    }
    let refined = sym(&level, &with_prior(prior)).unwrap();
    let off_err = (refined.offset - Vector3::from(new_offset)).amax();
    let plain = sym(&level, &Options::default());
    let plain_cv = plain.as_ref().map(cv).unwrap_or(f64::NAN);
    println!(
        "shape of the earlier (at the new offset): cv {:.5}; refined: cv {:.5}, offset error {off_err:.5}; plain: cv {plain_cv:.5} ({:?})",
        cv(&{
            let mut e = earlier.clone();
            e.offset = Vector3::from(new_offset);
            e
        }),
        cv(&refined),
        plain.as_ref().map(|c| c.offset).map_err(|e| e.to_string())
    );
    let r = refined.prior.as_ref().unwrap();
    println!("{r:#?}");
    // The shape of the earlier sphere, with the offset moved to the new one.
    let mut shifted = earlier.clone();
    shifted.offset = Vector3::from(new_offset);
    let (plain_cv, best_cv) = (plain_cv, cv(&shifted));
    assert!(off_err < MEASURED_OFFSET_ERROR * 3.0, "{off_err}");
    assert!(
        cv(&refined) < 0.5 * plain_cv,
        "{} vs {plain_cv}",
        cv(&refined)
    );
    assert!(
        cv(&refined) < 3.0 * best_cv + 1e-4,
        "{} vs {best_cv}",
        cv(&refined)
    );
    // The offset moved several (loosened) prior σ, the shape far less.
    assert!(r.groups[0].from_prior_sigma > 1.0, "{r:?}");
}

#[test]
fn a_prior_is_refused_when_the_fit_has_no_covariance() {
    let sim = simulate(&SimConfig::paper_protocol(3)).unwrap();
    let input = Input::new(&sim.mag).with_turns(&sim.turns);
    let other = calibrate(Method::Full, &input, &Options::default()).unwrap();
    let mut o = with_prior(Prior::from_calibration(&other, "x"));
    o.bootstrap_runs = 0;
    let e = calibrate(Method::Sym, &input, &o).unwrap_err();
    assert!(e.to_string().contains("no covariance"), "{e}");
    // The mle has its own.
    assert!(calibrate(Method::Mle, &input, &o).is_ok());
}
