//! Arrays at the speed of logs: every method on 1e6 simulated samples (the
//! paper's three turns, with accelerometer, gyro, time and turn labels)
//! with the default options — bootstrap included — condensed first by
//! `magcal_core::condense` as Python's `magcal.calibrate` does
//! (docs/performance.md, "Arrays at the speed of logs"). `condense` alone
//! is timed too.
//!
//! `cargo bench -p magcal-core --bench condensed` (about two minutes on an
//! idle 2-core machine once built).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use magcal_core::Method;
use magcal_core::condense::{CondenseOptions, condense};
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, simulate};
use std::hint::black_box;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let total = 1_000_000;
    let mut cfg = SimConfig::paper_protocol(1);
    for t in &mut cfg.turns {
        t.samples = total / 3;
    }
    cfg.rate_hz = (total / 3) as f64 / 7.2;
    let s = simulate(&cfg).unwrap();
    let input = Input::new(&s.mag)
        .with_accel(&s.accel)
        .with_gyro(&s.gyro)
        .with_turns(&s.turns);
    let input = Input {
        time: Some(&s.time),
        ..input
    };
    let copts = CondenseOptions::default();
    let opts = Options::default();
    let mut group = c.benchmark_group("condensed_1000000");
    // Ten samples of each, one second of warm-up: the whole bench (nine
    // functions of up to about a second each) stays within three minutes.
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(6));
    group.bench_function(BenchmarkId::from_parameter("condense"), |b| {
        b.iter(|| condense(black_box(&input), &copts).unwrap())
    });
    for m in Method::ALL {
        group.bench_with_input(BenchmarkId::from_parameter(m.as_str()), &input, |b, inp| {
            b.iter(|| {
                let c = condense(black_box(inp), &copts).unwrap();
                calibrate(m, &c.input(), &opts).unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
