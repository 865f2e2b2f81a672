//! Turn-only ML with hand wobble (methods.md, "Turn-only ML with wobble"):
//! the simulator's Ornstein–Uhlenbeck tilt ([`WobbleSpec`]), the per-turn
//! `σ_w` that `mle` estimates, and its heading error against `full` and
//! the unweighted `mle`. The
//! table of docs/accuracy.md ("Hand wobble") is printed by
//! `cargo test -p magcal-core --test wobble -- --nocapture`.

#![cfg(feature = "simulate")]

use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, Simulation, WobbleSpec, simulate};
use magcal_core::{Axis, Method};

fn wobbly(seed: u64, rms_deg: f64, correlation_turns: f64) -> Simulation {
    simulate(&SimConfig {
        wobble: Some(WobbleSpec {
            rms_deg,
            correlation_turns,
        }),
        ..SimConfig::paper_protocol(seed)
    })
    .unwrap()
}

/// The realised wobble of each turn (x, y, z), degrees: the tilt about the
/// east axis (the axis perpendicular to the horizontal field at
/// declination 0, the one that moves the held component) less its
/// least-squares fit by `a + b cos φ + c sin φ` over the turn's heading φ —
/// less what a constant tilt of the turn would give (a tilt fixed in the
/// body turns with it: the first harmonic), and the turn's mean. This is
/// the time-varying part, the one the turn can reveal.
fn true_sigma_w(sim: &Simulation) -> [f64; 3] {
    Axis::ALL.map(|axis| {
        let k = axis.index();
        let mut u = nalgebra::Vector3::zeros();
        u[(k + 1) % 3] = 1.0;
        let rows: Vec<([f64; 3], f64)> = sim
            .turns
            .iter()
            .zip(&sim.wobble_tilt)
            .zip(&sim.truth.attitude)
            .filter(|((l, _), _)| **l == Some(axis))
            .map(|((_, t), r)| {
                let h = r * u;
                let phi = h.y.atan2(h.x);
                ([1.0, phi.cos(), phi.sin()], t[1])
            })
            .collect();
        let a = nalgebra::DMatrix::from_fn(rows.len(), 3, |i, j| rows[i].0[j]);
        let y = nalgebra::DVector::from_fn(rows.len(), |i, _| rows[i].1);
        let coef = (a.transpose() * &a).try_inverse().expect("a full turn") * (a.transpose() * &y);
        let r = y - a * coef;
        (r.norm_squared() / (rows.len() - 3) as f64)
            .sqrt()
            .to_degrees()
    })
}

fn heading(sim: &Simulation, method: Method) -> (f64, Option<magcal_core::methods::mle::Wobble>) {
    let input = Input::new(&sim.mag).with_turns(&sim.turns);
    let cal = calibrate(method, &input, &Options::default()).unwrap();
    (
        sim.truth.heading_error_deg(&cal.offset, &cal.matrix),
        cal.wobble,
    )
}

const SEEDS: u64 = 4;

/// Every case of docs/accuracy.md: σ_w within ±30 % of the simulated one
/// for every turn (measured 0.95–1.06); the weighting lowers the mean
/// heading error of `mle` to below 0.7 of the unweighted one (measured
/// 0.45–0.56); against `full` it is at most 1.4 times `full` (measured
/// 0.95–1.24 with the long-run weighting of correlated wobble, 1.00–1.70
/// with the white-noise weighting before it; docs/accuracy.md).
#[test]
fn wobble_is_estimated_within_30_percent_and_weighting_it_helps() {
    println!(
        "| rms (deg) | correlation (turns) | true sigma_w (deg) | estimated (deg) | worst ratio | mle (deg) | mle unweighted (deg) | full (deg) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for rms in [0.5, 1.0, 2.0] {
        for corr in [0.05, 0.2] {
            let (mut e_mle, mut e_plain, mut e_full) = (0.0, 0.0, 0.0);
            let (mut t_sum, mut s_sum, mut worst) = (0.0, 0.0, 1.0f64);
            for seed in 0..SEEDS {
                let sim = wobbly(100 + seed, rms, corr);
                let truth = true_sigma_w(&sim);
                let input = Input::new(&sim.mag).with_turns(&sim.turns);
                let (m, w) = heading(&sim, Method::Mle);
                let (f, _) = heading(&sim, Method::Full);
                let mut off = Options::default();
                off.mle.wobble = false;
                let p = calibrate(Method::Mle, &input, &off).unwrap();
                e_plain += sim.truth.heading_error_deg(&p.offset, &p.matrix) / SEEDS as f64;
                e_mle += m / SEEDS as f64;
                e_full += f / SEEDS as f64;
                let w = w.expect("mle reports the wobble");
                assert!(w.weighted, "rms {rms} corr {corr} seed {seed}: {w:?}");
                for t in &w.turns {
                    let tr = truth[t.axis.index()];
                    let ratio = t.sigma_w_deg / tr;
                    if (ratio - 1.0).abs() > (worst - 1.0).abs() {
                        worst = ratio;
                    }
                    t_sum += tr / (3 * SEEDS) as f64;
                    s_sum += t.sigma_w_deg / (3 * SEEDS) as f64;
                    assert!(
                        (ratio - 1.0).abs() < 0.3,
                        "rms {rms} corr {corr} seed {seed} turn {}: estimated {:.3} deg, true {tr:.3} deg",
                        t.axis,
                        t.sigma_w_deg
                    );
                }
            }
            println!(
                "| {rms} | {corr} | {t_sum:.3} | {s_sum:.3} | {worst:.2} | {e_mle:.3} | {e_plain:.3} | {e_full:.3} |"
            );
            assert!(
                e_mle < 0.7 * e_plain,
                "rms {rms} corr {corr}: mle {e_mle:.4} deg, unweighted {e_plain:.4} deg"
            );
            assert!(
                e_mle < 1.4 * e_full,
                "rms {rms} corr {corr}: mle {e_mle:.4} deg, full {e_full:.4} deg"
            );
        }
    }
}

/// Clean turns: no significant wobble, the estimate exactly the
/// unweighted one.
#[test]
fn clean_turns_are_not_weighted() {
    for seed in 0..3 {
        let sim = simulate(&SimConfig::paper_protocol(seed)).unwrap();
        let input = Input::new(&sim.mag).with_turns(&sim.turns);
        let cal = calibrate(Method::Mle, &input, &Options::default()).unwrap();
        let w = cal.wobble.unwrap();
        assert!(!w.weighted, "seed {seed}: {w:?}");
        assert_eq!(w.turns.len(), 3);
        for t in &w.turns {
            assert!(!t.significant && t.sigma_w_deg == 0.0, "{t:?}");
            assert!((t.variance_ratio - 1.0).abs() < 0.3, "{t:?}");
        }
        // The noise from the sphere normal: σ 5e-4 G plus the quantisation.
        let s = (5e-4f64.powi(2) + 1e-8 / 12.0).sqrt();
        assert!((w.noise_sigma / s - 1.0).abs() < 0.08, "{}", w.noise_sigma);
        let mut off = Options::default();
        off.mle.wobble = false;
        let plain = calibrate(Method::Mle, &input, &off).unwrap();
        assert_eq!((plain.offset, plain.matrix), (cal.offset, cal.matrix));
        assert!(plain.wobble.is_none());
    }
}

/// A wobble of 0° is no wobble: the same samples, bit for bit, as without
/// the option (the process has its own random stream).
#[test]
fn zero_wobble_reproduces_the_seed_bit_for_bit() {
    let plain = simulate(&SimConfig::paper_protocol(9)).unwrap();
    let zero = wobbly(9, 0.0, 0.05);
    assert_eq!(plain.mag, zero.mag);
    assert_eq!(plain.accel, zero.accel);
    assert!(plain.wobble_tilt.is_empty());
    assert_eq!(zero.wobble_tilt.len(), zero.len());
    let bad = SimConfig {
        wobble: Some(WobbleSpec {
            rms_deg: 1.0,
            correlation_turns: 0.0,
        }),
        ..SimConfig::paper_protocol(1)
    };
    assert!(simulate(&bad).is_err());
}
