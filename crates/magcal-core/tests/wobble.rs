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

/// The share of turns whose wobble may go undetected (not significant,
/// σ_w = 0): with a slow sway the unweighted fit can absorb a turn's
/// wobble into `C` (its held residual then looks like noise) — over 200
/// seeds 0, 2, 0, 2, 0 and 4 turns of 600 per case (the largest such
/// turn 1.3°, 2° slow) before the weighted fit freed the turns'
/// inclinations, none since (docs/accuracy.md).
const UNDETECTED_SHARE: f64 = 0.01;

/// `mle`'s mean heading error over `full`'s at most, per case: measured
/// 0.988–1.019 on the default 24 seeds (docs/accuracy.md has 200);
/// white-noise weighting (the deliberate mutant `long-run-factor-dropped`)
/// exceeds it.
const MAX_RATIO_TO_FULL: f64 = 1.04;
/// Seeds per case: 24, or `MAGCAL_WOBBLE_SEEDS` (docs/accuracy.md's table
/// is made with 200). With 4 seeds, as this test first had, the ratio to
/// `full` of one case moved by ±0.2 from one seed set to the next.
fn seeds() -> u64 {
    std::env::var("MAGCAL_WOBBLE_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n >= 2)
        .unwrap_or(24)
}

/// The first seed: 100, or `MAGCAL_WOBBLE_FIRST_SEED` (a constant of the
/// weighting chosen on one seed set is checked on another).
fn first_seed() -> u64 {
    std::env::var("MAGCAL_WOBBLE_FIRST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100)
}

/// Every case of docs/accuracy.md: σ_w within ±30 % of the simulated one
/// for every turn whose wobble is detected (the ratio farthest from 1
/// per case 0.80–0.97 over 200 seeds), at most [`UNDETECTED_SHARE`] of the turns undetected; the
/// weighting lowers the mean heading error of `mle` to below 0.8 of the
/// unweighted one (measured 0.66–0.68 on the default 24 seeds, 0.71–0.72
/// on 200); against `full` it is at most [`MAX_RATIO_TO_FULL`] times
/// `full` (docs/accuracy.md).
#[test]
fn wobble_is_estimated_within_30_percent_and_weighting_it_helps() {
    let (seeds, first) = (seeds(), first_seed());
    println!("{seeds} seeds per case ({first}, {}, ...)", first + 1);
    println!(
        "| rms (deg) | correlation (turns) | true sigma_w (deg) | estimated (deg) | worst ratio | mle (deg) | mle unweighted (deg) | full (deg) | mle / full | mle - full (deg) | undetected turns (largest, deg) | turns pooled |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for rms in [0.5, 1.0, 2.0] {
        for corr in [0.05, 0.2] {
            let (mut e_mle, mut e_plain, mut e_full) = (0.0, 0.0, 0.0);
            let (mut t_sum, mut s_sum, mut worst) = (0.0, 0.0, 1.0f64);
            let mut diff = Vec::new();
            let (mut undetected, mut missed) = (0usize, 0.0f64);
            let mut pooled = 0usize;
            for seed in 0..seeds {
                let sim = wobbly(first + seed, rms, corr);
                let truth = true_sigma_w(&sim);
                let input = Input::new(&sim.mag).with_turns(&sim.turns);
                let (m, w) = heading(&sim, Method::Mle);
                let (f, _) = heading(&sim, Method::Full);
                let mut off = Options::default();
                off.mle.wobble = false;
                let p = calibrate(Method::Mle, &input, &off).unwrap();
                e_plain += sim.truth.heading_error_deg(&p.offset, &p.matrix) / seeds as f64;
                e_mle += m / seeds as f64;
                e_full += f / seeds as f64;
                diff.push(m - f);
                let w = w.expect("mle reports the wobble");
                pooled += usize::from(w.pooled);
                if !w.weighted {
                    failures.push(format!(
                        "rms {rms} corr {corr} seed {seed}: not weighted: {w:?}"
                    ));
                }
                for t in &w.turns {
                    let tr = truth[t.axis.index()];
                    t_sum += tr / (3 * seeds) as f64;
                    s_sum += t.sigma_w_deg / (3 * seeds) as f64;
                    if !t.significant {
                        // Below the detection limit: counted, not scored.
                        undetected += 1;
                        missed = missed.max(tr);
                        continue;
                    }
                    let ratio = t.sigma_w_deg / tr;
                    if (ratio - 1.0).abs() > (worst - 1.0).abs() {
                        worst = ratio;
                    }
                    if (ratio - 1.0).abs() >= 0.3 {
                        failures.push(format!(
                            "rms {rms} corr {corr} seed {seed} turn {}: estimated {:.3} deg, true {tr:.3} deg",
                            t.axis, t.sigma_w_deg
                        ));
                    }
                }
            }
            // The paired difference to `full` and its standard error.
            let n = diff.len() as f64;
            let d = diff.iter().sum::<f64>() / n;
            let se = (diff.iter().map(|v| (v - d).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
            println!(
                "| {rms} | {corr} | {t_sum:.3} | {s_sum:.3} | {worst:.2} | {e_mle:.3} | {e_plain:.3} | {e_full:.3} | {:.3} | {d:+.3} ± {se:.3} | {undetected} of {}{} | {pooled} of {seeds} |",
                e_mle / e_full,
                3 * seeds,
                if undetected > 0 {
                    format!(" ({missed:.2})")
                } else {
                    String::new()
                }
            );
            if undetected as f64 > 1.0 + UNDETECTED_SHARE * (3 * seeds) as f64 {
                failures.push(format!(
                    "rms {rms} corr {corr}: the wobble of {undetected} turns of {} not detected",
                    3 * seeds
                ));
            }
            if !(e_mle < 0.8 * e_plain) {
                failures.push(format!(
                    "rms {rms} corr {corr}: mle {e_mle:.4} deg, unweighted {e_plain:.4} deg"
                ));
            }
            // Every turn's wobble is significant here, so every fit pools
            // (methods.md: the turns share the largest weight).
            if pooled < seeds as usize {
                failures.push(format!(
                    "rms {rms} corr {corr}: the turns pooled in {pooled} of {seeds} fits"
                ));
            }
            if !(e_mle < MAX_RATIO_TO_FULL * e_full) {
                failures.push(format!(
                    "rms {rms} corr {corr}: mle {e_mle:.4} deg, full {e_full:.4} deg"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `auto` on turns only: `mle` when the turns are clean; with hand wobble
/// `mle` is passed over for `full` (docs/methods.md, `auto`), which is
/// then exactly `full` by name, with the warning that says why.
#[test]
fn auto_passes_over_a_wobbling_mle_for_full() {
    for (seed, wobble) in [
        (100, None),
        (101, Some((1.0, 0.2))),
        (102, Some((0.5, 0.05))),
    ] {
        let sim = match wobble {
            Some((rms, corr)) => wobbly(seed, rms, corr),
            None => simulate(&SimConfig::paper_protocol(seed)).unwrap(),
        };
        let input = Input::new(&sim.mag).with_turns(&sim.turns);
        let auto = calibrate(Method::Auto, &input, &Options::default()).unwrap();
        let outcomes: Vec<(Method, &str)> = auto
            .auto
            .as_ref()
            .unwrap()
            .candidates
            .iter()
            .map(|c| (c.method, c.outcome.as_str()))
            .collect();
        let codes: Vec<&str> = auto
            .warnings
            .iter()
            .map(|w| magcal_core::codes::Warning::classify(w).code)
            .collect();
        if wobble.is_none() {
            assert_eq!(auto.method, Method::Mle, "seed {seed}: {outcomes:?}");
            assert!(!codes.contains(&"W031-auto-wobble-full"), "{codes:?}");
            continue;
        }
        assert_eq!(auto.method, Method::Full, "seed {seed}: {outcomes:?}");
        assert_eq!(
            &outcomes[..2],
            &[(Method::Mle, "passed_over"), (Method::Full, "chosen")]
        );
        assert!(codes.contains(&"W031-auto-wobble-full"), "{codes:?}");
        let full = calibrate(Method::Full, &input, &Options::default()).unwrap();
        assert_eq!((auto.offset, auto.matrix), (full.offset, full.matrix));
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
