//! The honesty of the predicted heading error (`Calibration::heading_error`)
//! on a grid of simulated cases: tilt of the turns (0, 0.3, 3°), noise
//! (0.5, 2 mG), samples per turn (72, 720), 2 % spikes, strong soft iron,
//! every method that predicts, 20 seeds. Turn-only runs get no
//! accelerometer and the grid's tilt as `turn_tilt`.
//!
//! `cargo test` runs a representative subset (`grid_subset_is_honest`);
//! the full grid is `#[ignore]`d and regenerates the table in
//! docs/accuracy.md:
//!
//! ```sh
//! cargo test -p magcal-core --test heading_error -- --ignored --nocapture
//! ```

use magcal_core::methods::heading_error::HeadingErrorReport;
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{Distortion, SimConfig, Simulation, simulate};
use magcal_core::{Axis, Method};
use nalgebra::{Matrix3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEEDS: u64 = 20;

/// One row of the grid.
#[derive(Clone, Copy, Debug)]
struct Case {
    sigma: f64,
    per_turn: usize,
    tilt: f64,
    spikes: f64,
    strong: bool,
}

fn config(seed: u64, c: Case) -> SimConfig {
    let mut cfg = SimConfig::paper_protocol(seed);
    cfg.noise_sigma = c.sigma;
    // Every turn takes 7.2 s whatever its sample count (a hand-held pace),
    // as docs/accuracy.md.
    cfg.rate_hz = c.per_turn as f64 / 7.2;
    for t in &mut cfg.turns {
        t.samples = c.per_turn;
        t.tilt_deg = c.tilt;
    }
    if c.strong {
        // Strong soft iron: scales 0.8–1.3, 10–15 % cross-coupling.
        cfg.distortion = Distortion::Matrix(Matrix3::new(
            1.30, 0.15, -0.10, 0.12, 0.80, 0.12, -0.08, 0.10, 1.05,
        ));
    }
    cfg
}

fn add_spikes(sim: &mut Simulation, fraction: f64, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    for x in &mut sim.mag {
        if rng.random::<f64>() < fraction {
            for v in x.iter_mut() {
                *v += rng.random_range(-0.6..0.6);
            }
        }
    }
}

/// The true rms 3-D angle, degrees, between the corrected and the true
/// field over all attitudes (a Fibonacci lattice of field directions).
fn actual_all_attitudes_deg(sim: &Simulation, o: &Vector3<f64>, t: &Matrix3<f64>) -> f64 {
    let n = 2000;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let f = sim.truth.field.strength;
    let mut ss = 0.0;
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let a = golden * i as f64;
        let b = Vector3::new(r * a.cos(), r * a.sin(), z) * f;
        let y = t * (sim.truth.distortion * b + sim.truth.offset - o);
        let ang = b.cross(&y).norm().atan2(b.dot(&y));
        ss += ang * ang;
    }
    (ss / n as f64).sqrt().to_degrees()
}

const METHODS: [Method; 5] = [
    Method::Paper,
    Method::Full,
    Method::Mle,
    Method::Accel,
    Method::Auto,
];

/// Predicted and actual errors of one method over the seeds.
#[derive(Default, Debug)]
struct Stat {
    pred_level: Vec<f64>,
    act_level: Vec<f64>,
    pred_all: Vec<f64>,
    act_all: Vec<f64>,
    refused: usize,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

impl Stat {
    /// Predicted rms ÷ actual rms, level turn.
    fn ratio_level(&self) -> f64 {
        rms(&self.pred_level) / rms(&self.act_level)
    }
    fn ratio_all(&self) -> f64 {
        rms(&self.pred_all) / rms(&self.act_all)
    }
    /// Fraction of seeds with actual ≤ 2 × predicted (level turn).
    fn coverage(&self) -> f64 {
        let ok = self
            .act_level
            .iter()
            .zip(&self.pred_level)
            .filter(|(a, p)| **a <= 2.0 * **p)
            .count();
        ok as f64 / self.act_level.len().max(1) as f64
    }
}

fn run_case(c: Case, seeds: u64) -> Vec<Stat> {
    let mut stats: Vec<Stat> = METHODS.iter().map(|_| Stat::default()).collect();
    for seed in 0..seeds {
        let mut sim = simulate(&config(seed, c)).unwrap();
        if c.spikes > 0.0 {
            add_spikes(&mut sim, c.spikes, seed);
        }
        for (j, m) in METHODS.iter().enumerate() {
            let turn_only = m.needs_turns();
            let input = if turn_only {
                Input::new(&sim.mag).with_turns(&sim.turns)
            } else if *m == Method::Auto {
                Input::new(&sim.mag)
                    .with_turns(&sim.turns)
                    .with_accel(&sim.accel)
                    .with_gyro(&sim.gyro)
            } else {
                Input::new(&sim.mag)
                    .with_accel(&sim.accel)
                    .with_gyro(&sim.gyro)
            };
            let mut opts = Options::default();
            opts.prediction.turn_tilt_deg = c.tilt;
            let cal = match calibrate(*m, &input, &opts) {
                Ok(cal) => cal,
                Err(_) => {
                    stats[j].refused += 1;
                    continue;
                }
            };
            let h: &HeadingErrorReport = cal.heading_error.as_ref().expect("heading_error");
            let (Some(pl), Some(pa)) = (h.level_turn_deg, h.all_attitudes_deg) else {
                panic!("{m} {c:?} seed {seed}: no prediction: {h:?}");
            };
            let s = &mut stats[j];
            s.pred_level.push(pl);
            s.pred_all.push(pa);
            s.act_level
                .push(sim.truth.heading_error_deg(&cal.offset, &cal.matrix));
            s.act_all
                .push(actual_all_attitudes_deg(&sim, &cal.offset, &cal.matrix));
        }
    }
    stats
}

fn describe(c: Case) -> String {
    format!(
        "| {:.1} | {} | {} | {:.0} % | {} |",
        c.sigma * 1e3,
        c.per_turn,
        c.tilt,
        c.spikes * 100.0,
        if c.strong { "strong" } else { "paper's" }
    )
}

/// Checks one row: ratio within 0.33–3 in both measures for every method,
/// coverage (actual ≤ 2 × predicted) at least 80 % of the seeds (about
/// 95 % expected; 20 seeds leave room for binomial scatter).
fn check(c: Case, stats: &[Stat], failures: &mut Vec<String>) {
    for (m, s) in METHODS.iter().zip(stats) {
        if s.act_level.is_empty() {
            failures.push(format!("{m} {c:?}: refused every seed"));
            continue;
        }
        let (rl, ra, cov) = (s.ratio_level(), s.ratio_all(), s.coverage());
        eprintln!(
            "{m:>6} {c:?}: level {rl:.2} (pred {:.4} act {:.4}) all {ra:.2} (pred {:.4} act {:.4}) cov {cov:.2} refused {}",
            rms(&s.pred_level),
            rms(&s.act_level),
            rms(&s.pred_all),
            rms(&s.act_all),
            s.refused
        );
        if !(0.33..=3.0).contains(&rl) || !(0.33..=3.0).contains(&ra) || cov < 0.8 {
            failures.push(format!(
                "{m} {c:?}: predicted/actual level {rl:.2} (pred rms {:.4}, actual rms {:.4}), all attitudes {ra:.2}, coverage {cov:.2}",
                rms(&s.pred_level),
                rms(&s.act_level)
            ));
        }
    }
}

fn grid() -> Vec<Case> {
    let mut v = Vec::new();
    for sigma in [0.5e-3, 2e-3] {
        for per_turn in [720usize, 72] {
            for tilt in [0.0, 0.3, 3.0] {
                for (spikes, strong) in [(0.0, false), (0.02, false), (0.0, true)] {
                    v.push(Case {
                        sigma,
                        per_turn,
                        tilt,
                        spikes,
                        strong,
                    });
                }
            }
        }
    }
    v
}

#[test]
fn grid_subset_is_honest() {
    // Representative rows: each tilt, each noise, each size, spikes and
    // strong soft iron at least once.
    let subset = [
        Case {
            sigma: 2e-3,
            per_turn: 720,
            tilt: 0.0,
            spikes: 0.0,
            strong: true,
        },
        Case {
            sigma: 0.5e-3,
            per_turn: 72,
            tilt: 0.0,
            spikes: 0.02,
            strong: false,
        },
        Case {
            sigma: 2e-3,
            per_turn: 72,
            tilt: 0.3,
            spikes: 0.0,
            strong: true,
        },
        Case {
            sigma: 0.5e-3,
            per_turn: 72,
            tilt: 3.0,
            spikes: 0.0,
            strong: false,
        },
    ];
    let mut failures = Vec::new();
    for c in subset {
        let stats = run_case(c, SEEDS);
        check(c, &stats, &mut failures);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The full grid; writes its table into docs/accuracy.md.
#[test]
#[ignore = "the full grid takes minutes: run with --ignored to regenerate docs/accuracy.md"]
fn full_grid_is_honest_and_regenerates_the_docs() {
    let mut table = String::new();
    table.push_str("| σ (mG) | samples/turn | tilt (°) | spikes | soft iron |");
    for m in METHODS {
        table.push_str(&format!(" {m} |"));
    }
    table.push_str(" worst coverage |\n|---|---|---|---|---|");
    for _ in METHODS {
        table.push_str("---|");
    }
    table.push_str("---|\n");
    let mut failures = Vec::new();
    for c in grid() {
        let stats = run_case(c, SEEDS);
        check(c, &stats, &mut failures);
        table.push_str(&describe(c));
        let mut worst: f64 = 1.0;
        for s in &stats {
            if s.act_level.is_empty() {
                table.push_str(" refused |");
                continue;
            }
            worst = worst.min(s.coverage());
            let refused = if s.refused > 0 {
                format!(" ({} refused)", s.refused)
            } else {
                String::new()
            };
            table.push_str(&format!(
                " {:.2} / {:.2}{refused} |",
                s.ratio_level(),
                s.ratio_all()
            ));
        }
        table.push_str(&format!(" {:.0} % |\n", 100.0 * worst));
        eprint!("{}", table.lines().last().unwrap_or(""));
        eprintln!();
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/accuracy.md");
    let doc = std::fs::read_to_string(&path).unwrap();
    let (begin, end) = (
        "<!-- heading-error-grid:begin -->",
        "<!-- heading-error-grid:end -->",
    );
    let section = format!("{begin}\n{table}{end}");
    let new = match (doc.find(begin), doc.find(end)) {
        (Some(a), Some(b)) => format!("{}{section}{}", &doc[..a], &doc[b + end.len()..]),
        _ => format!("{doc}\n{section}\n"),
    };
    std::fs::write(&path, new).unwrap();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn fallbacks_predict_nothing_and_say_so() {
    let sim = simulate(&SimConfig::paper_protocol(4)).unwrap();
    for m in [Method::Sphere, Method::Diag, Method::Sym] {
        let cal = calibrate(m, &Input::new(&sim.mag), &Options::default()).unwrap();
        let h = cal.heading_error.as_ref().unwrap();
        assert!(!h.observable, "{m}");
        assert_eq!((h.level_turn_deg, h.all_attitudes_deg), (None, None), "{m}");
        assert!(
            cal.warnings
                .iter()
                .any(|w| w.contains("no heading-error prediction")),
            "{m}: {:?}",
            cal.warnings
        );
    }
}

#[test]
fn measured_tilt_is_used_where_an_accelerometer_is_present() {
    // mle with turns 0.3° off vertical and an accelerometer: the report
    // measures the tilt and predicts the bias (issue 11: 0.008° predicted
    // for 0.66° actual before).
    let mut ratios = Vec::new();
    for seed in 0..6 {
        let mut cfg = SimConfig::paper_protocol(seed);
        for t in &mut cfg.turns {
            t.tilt_deg = 0.3;
        }
        let sim = simulate(&cfg).unwrap();
        let input = Input::new(&sim.mag)
            .with_turns(&sim.turns)
            .with_accel(&sim.accel);
        let cal = calibrate(Method::Mle, &input, &Options::default()).unwrap();
        let h = cal.heading_error.as_ref().unwrap();
        assert!(h.turn_tilts.iter().all(|t| t.source == "accelerometer"));
        for t in &h.turn_tilts {
            assert!((t.tilt_deg - 0.3).abs() < 0.02, "{t:?}");
        }
        let actual = sim.truth.heading_error_deg(&cal.offset, &cal.matrix);
        ratios.push(h.level_turn_deg.unwrap() / actual);
    }
    // The measured tilt gives the bias itself, seed by seed.
    for r in &ratios {
        assert!((0.8..=1.25).contains(r), "{ratios:?}");
    }
}

#[test]
fn tilt_propagation_matches_the_small_angle_rule() {
    // At I = 71°, a turn tilted by τ biases the heading by about τ·tan I
    // for the turn about the vertical-at-level axis (z): 0.3° → ~0.6° rms
    // over the three turns' random directions (docs/accuracy.md measures
    // 0.60 for mle). The allowance τ gives the rms over tilt directions.
    let sim = simulate(&SimConfig::paper_protocol(2)).unwrap();
    let input = Input::new(&sim.mag).with_turns(&sim.turns);
    let mut opts = Options::default();
    opts.prediction.turn_tilt_deg = 0.3;
    let cal = calibrate(Method::Mle, &input, &opts).unwrap();
    let h = cal.heading_error.as_ref().unwrap();
    let t = h.tilt.unwrap();
    assert!(
        (0.45..0.8).contains(&t.level_turn_deg),
        "tilt part {t:?} for 0.3 deg"
    );
    // Linear in the allowance.
    opts.prediction.turn_tilt_deg = 3.0;
    let cal3 = calibrate(Method::Mle, &input, &opts).unwrap();
    let t3 = cal3.heading_error.as_ref().unwrap().tilt.unwrap();
    assert!(
        (t3.level_turn_deg / t.level_turn_deg - 10.0).abs() < 0.01,
        "{t3:?} vs {t:?}"
    );
    // The turns are labelled x, y, z: one tilt per turn.
    let axes: Vec<Axis> = h.turn_tilts.iter().map(|t| t.axis).collect();
    assert_eq!(axes.len(), 3);
}
