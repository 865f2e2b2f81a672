//! Screening that cannot delete coverage, model choice by out-of-sample
//! evidence, observability holds and the refusal of still recordings
//! (issue 12, items 1 and 2).

use magcal_core::fit::EllipsoidModel;
use magcal_core::methods::{Input, Options, calibrate, rank_ellipsoid_models};
use magcal_core::{Error, Method};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// Deterministic noise in [−0.5, 0.5).
fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

/// Gaussian-ish noise (sum of 4 uniforms, σ = 1).
fn gauss(r: &mut impl FnMut() -> f64) -> f64 {
    (r() + r() + r() + r()) * 3f64.sqrt()
}

const DISTORTION: [f64; 9] = [1.08, 0.03, -0.02, 0.03, 0.95, 0.04, -0.02, 0.04, 1.02];
const OFFSET: [f64; 3] = [0.3, -0.2, 0.15];
const NOISE: f64 = 2e-3;

/// A copter-like recording at 50 Hz: level flight (roll and pitch within
/// `level_deg`, yaw turning), samples `inv.0..inv.1` lying inverted
/// (roll 180°), field of unit strength at 60° inclination. Returns the
/// raw samples and the time stamps.
fn flight(n: usize, inv: (usize, usize), level_deg: f64, seed: u64) -> (Vec<[f64; 3]>, Vec<f64>) {
    let mut r = rng(seed);
    let inc = 60f64.to_radians();
    let f = Vector3::new(inc.cos(), 0.0, inc.sin());
    let c = Matrix3::from_row_slice(&DISTORTION);
    let x0 = Vector3::from(OFFSET);
    let lvl = level_deg.to_radians();
    let mut mag = Vec::with_capacity(n);
    let mut time = Vec::with_capacity(n);
    for i in 0..n {
        let t = i as f64 / 50.0;
        let yaw = 0.35 * t;
        let roll = lvl * (0.7 * t).sin()
            + if (inv.0..inv.1).contains(&i) {
                std::f64::consts::PI
            } else {
                0.0
            };
        let pitch = lvl * (0.45 * t + 1.0).sin();
        let att = Rotation3::from_euler_angles(roll, pitch, yaw);
        let body = att.inverse() * f;
        let noise = Vector3::new(gauss(&mut r), gauss(&mut r), gauss(&mut r)) * NOISE;
        mag.push((c * body + x0 + noise).into());
        time.push(t);
    }
    (mag, time)
}

fn cv_rms(mag: &[[f64; 3]], cal: &magcal_core::Calibration) -> f64 {
    let m: Vec<f64> = mag
        .iter()
        .map(|x| Vector3::from(cal.apply(*x)).norm())
        .collect();
    let mean = m.iter().sum::<f64>() / m.len() as f64;
    (m.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / m.len() as f64).sqrt() / mean
}

#[test]
fn an_inverted_period_is_kept_and_isolated_spikes_are_rejected() {
    let (mut mag, time) = flight(4000, (2400, 2700), 12.0, 7);
    let clean = mag.clone();
    // 30 isolated spikes in the level part (every 97th sample from 100).
    let mut r = rng(99);
    let spikes: Vec<usize> = (0..30).map(|k| 100 + 71 * k).collect();
    for &i in &spikes {
        for v in mag[i].iter_mut() {
            *v += if r() > 0.0 { 0.6 } else { -0.6 } + 0.3 * r();
        }
    }
    let input = Input {
        mag: &mag,
        time: Some(&time),
        ..Input::default()
    };
    let cal = calibrate(Method::Sym, &input, &Options::default()).unwrap();
    let s = cal.screening.as_ref().unwrap();
    assert!(s.enabled);
    // Every spike rejected, as isolated samples …
    let rejected = |i: usize| s.ranges.iter().any(|g| (g.first..=g.last).contains(&i));
    for &i in &spikes {
        assert!(rejected(i), "spike {i} kept: {:?}", s.ranges);
    }
    // … and not one sample of the inverted period.
    assert!(
        !(2400..2700).any(rejected),
        "inverted samples rejected: {:?}",
        s.ranges
    );
    assert!(s.rejected <= spikes.len() + 5, "{} rejected", s.rejected);
    assert!(!s.loud);
    // The calibration is as good as without spikes: CV at noise level.
    let cv = cv_rms(&clean, &cal);
    assert!(cv < 2.0 * NOISE, "cv {cv}");
}

#[test]
fn a_second_environment_is_flagged_and_left_out() {
    // Level flight throughout; samples 1500..1800 with another offset (a
    // motor on): they cover the same directions as the rest, so no
    // ellipsoid explains both. (A shifted *inverted* period is explained
    // by a joint ellipsoid: two opposite caps cannot tell an offset from
    // a shape, and the group is rightly kept.)
    let (mut mag, time) = flight(4000, (0, 0), 25.0, 8);
    for x in &mut mag[1500..1800] {
        x[0] += 0.15;
        x[2] -= 0.1;
    }
    let input = Input {
        mag: &mag,
        time: Some(&time),
        ..Input::default()
    };
    let cal = calibrate(Method::Sym, &input, &Options::default()).unwrap();
    let s = cal.screening.as_ref().unwrap();
    let g = s
        .groups
        .iter()
        .find(|g| g.decision == "second_environment")
        .unwrap_or_else(|| panic!("no second environment: {:?}", s.groups));
    assert!(g.first >= 1490 && g.last <= 1810, "{g:?}");
    assert!(s.second_environment >= 250, "{}", s.second_environment);
    let d = g.offset_shift.unwrap();
    assert!(
        (d[0] - 0.15).abs() < 0.03 && (d[2] + 0.1).abs() < 0.03,
        "{d:?}"
    );
    assert!(s.loud, "7.5 % rejected must be loud");
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("second magnetic environment"))
    );
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.starts_with("SCREENING REJECTED"))
    );
}

#[test]
fn no_robust_turns_screening_off() {
    let (mut mag, time) = flight(3000, (0, 0), 30.0, 9);
    mag[500][0] += 1.0;
    let input = Input {
        mag: &mag,
        time: Some(&time),
        ..Input::default()
    };
    let opts = Options {
        robust: false,
        ..Options::default()
    };
    let cal = calibrate(Method::Sym, &input, &opts).unwrap();
    let s = cal.screening.as_ref().unwrap();
    assert!(!s.enabled && s.rejected == 0 && s.ranges.is_empty());
    assert_eq!(cal.quality.as_ref().unwrap().rejected_outliers, 0);
    let on = calibrate(Method::Sym, &input, &Options::default()).unwrap();
    assert_eq!(on.screening.as_ref().unwrap().rejected, 1);
}

#[test]
fn low_coverage_holds_the_vertical_and_ranks_the_held_fits() {
    // Level flight, ±4° of roll and pitch, no inverted period: the
    // vertical is seen only through the few degrees of tilt.
    let (mag, time) = flight(6000, (0, 0), 4.0, 10);
    let input = Input {
        mag: &mag,
        time: Some(&time),
        ..Input::default()
    };
    let cal = calibrate(Method::Sym, &input, &Options::default()).unwrap();
    let ms = cal.model_selection.as_ref().unwrap();
    assert!(ms.held.iter().any(|h| h == "T_zz"), "{:?}", ms.parameters);
    assert!(!ms.held.iter().any(|h| h == "T_xx"), "{:?}", ms.parameters);
    assert!(cal.warnings.iter().any(|w| w.contains("do not determine")));
    // `auto` ranks the models as they are fitted, with T_zz held
    // (`fit::cv_held`), not the unheld algebraic ones (whose sym fits the
    // noise along the vertical): held, sym determines the horizontal
    // shear the distortion has and predicts best. On an independent
    // flight (seed 77) measured: field-magnitude rms 0.155 % for sym,
    // 0.454 % diag, 0.846 % sphere; heading spread 1.05°, 3.2°, 5.3°.
    let rank = rank_ellipsoid_models(&mag, true);
    assert_eq!(rank[0], Method::Sym, "{:?} {:?}", rank, ms.cv);
    let (other, _) = flight(6000, (0, 0), 4.0, 77);
    let out = |m| cv_rms(&other, &calibrate(m, &input, &Options::default()).unwrap());
    let (sym, diag, sphere) = (out(Method::Sym), out(Method::Diag), out(Method::Sphere));
    assert!(sym < 0.5 * diag && diag < sphere, "{sym} {diag} {sphere}");
    // With the whole sphere covered nothing is held and sym is chosen
    // (the distortion has cross terms).
    let (full, t2) = flight(6000, (0, 0), 80.0, 11);
    let input = Input {
        mag: &full,
        time: Some(&t2),
        ..Input::default()
    };
    let cal = calibrate(Method::Sym, &input, &Options::default()).unwrap();
    let ms = cal.model_selection.as_ref().unwrap();
    assert!(ms.held.is_empty(), "{:?}", ms.parameters);
    for p in &ms.parameters {
        assert!(p.cr_sigma.unwrap() < 2e-3, "{p:?}");
    }
    assert_eq!(
        rank_ellipsoid_models(&full, true)[0],
        Method::Sym,
        "{:?}",
        ms.cv
    );
    let cv = &ms.cv;
    let s = |m| cv.score(m).unwrap().cv_rms.unwrap();
    assert!(s(EllipsoidModel::Sym) < 1.3 * NOISE, "{cv:?}");
    assert!(
        s(EllipsoidModel::Sphere) > 5.0 * s(EllipsoidModel::Sym),
        "{cv:?}"
    );
    assert_eq!(cv.block_seconds, Some(1.5));
}

#[test]
fn a_still_recording_is_refused() {
    let mut r = rng(12);
    let mag: Vec<[f64; 3]> = (0..3000)
        .map(|i| {
            let drift = 1e-5 * i as f64 / 3000.0;
            [
                0.18 + 2e-3 * gauss(&mut r) + drift,
                -0.11 + 2e-3 * gauss(&mut r),
                -0.34 + 2e-3 * gauss(&mut r),
            ]
        })
        .collect();
    for m in [Method::Auto, Method::Sym, Method::Sphere] {
        let e = calibrate(m, &Input::new(&mag), &Options::default()).unwrap_err();
        assert!(
            matches!(&e, Error::DataCondition(s) if s.contains("too few directions")),
            "{m}: {e}"
        );
    }
}
