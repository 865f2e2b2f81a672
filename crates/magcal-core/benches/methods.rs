//! Criterion benchmarks of every calibration method through
//! `methods::calibrate`, on 1e4 and 1e6 simulated samples (the paper's
//! three turns; the accelerometer-aided methods get the accelerometer).
//! Uncertainty by bootstrap is switched off so that the method itself is
//! timed; `default` is what a user gets (`Method::Auto`,
//! `Options::default()`, bootstrap included where it applies), and
//! `paper_pipeline` is the paper's three steps alone
//! (`methods::paper::calibrate`, no robust screening, no quality report).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use magcal_core::Method;
use magcal_core::methods::paper::{self, PaperOptions};
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, Simulation, simulate};
use std::hint::black_box;

fn sim(total: usize) -> Simulation {
    let mut cfg = SimConfig::paper_protocol(1);
    for t in &mut cfg.turns {
        t.samples = total / 3;
    }
    cfg.rate_hz = (total / 3) as f64 / 7.2;
    simulate(&cfg).unwrap()
}

fn bench(c: &mut Criterion) {
    let opts = Options {
        bootstrap_runs: 0,
        ..Options::default()
    };
    for total in [10_000usize, 1_000_000] {
        let s = sim(total);
        let mut group = c.benchmark_group(format!("methods_{total}"));
        if total > 100_000 {
            group.sample_size(10);
        }
        for m in Method::ALL {
            let input = match m {
                Method::Accel | Method::Auto => {
                    Input::new(&s.mag).with_accel(&s.accel).with_gyro(&s.gyro)
                }
                _ => Input::new(&s.mag).with_turns(&s.turns),
            };
            group.bench_with_input(BenchmarkId::from_parameter(m.as_str()), &input, |b, inp| {
                b.iter(|| calibrate(m, black_box(inp), &opts).unwrap())
            });
        }
        let full = Input::new(&s.mag).with_accel(&s.accel).with_gyro(&s.gyro);
        group.bench_with_input(BenchmarkId::from_parameter("default"), &full, |b, inp| {
            b.iter(|| calibrate(Method::Auto, black_box(inp), &Options::default()).unwrap())
        });
        let popts = PaperOptions::default();
        group.bench_function(BenchmarkId::from_parameter("paper_pipeline"), |b| {
            b.iter(|| paper::calibrate(black_box(&s.mag), black_box(&s.turns), &popts).unwrap())
        });
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
