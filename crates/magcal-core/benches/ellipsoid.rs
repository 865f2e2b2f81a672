//! Criterion benchmarks of step 1 (paper eq. 6–8), as samples/s:
//!
//! - `accumulate`: the streaming power sums on one core (the SIMD kernel);
//! - `accumulate_parallel`: the same split across every core
//!   (`EllipsoidAccumulator::from_slice_parallel`; per core = total / cores);
//! - `fit_auto`: accumulation and solve, what `fit_ellipsoid_auto` and
//!   Python's `fit_ellipsoid` do;
//! - `qr`: the batch column-pivoted QR of the m × 9 design (to 1e6);
//! - `solve_normal_equations`: the 9 × 9 solve alone.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use magcal_core::fit::{EllipsoidAccumulator, fit_ellipsoid, fit_ellipsoid_auto};
use std::hint::black_box;

/// Deterministic points on a distorted ellipsoid with a little jitter.
fn samples(n: usize) -> Vec<[f64; 3]> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut jitter = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let t = i as f64 * 2.399963229728653;
            let r = (1.0 - z * z).sqrt();
            [
                0.12 + 0.51 * r * t.cos() + 0.01 * z + 1e-3 * jitter(),
                -0.08 + 0.49 * r * t.sin() + 1e-3 * jitter(),
                0.045 + 0.50 * z + 1e-3 * jitter(),
            ]
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("ellipsoid");
    for n in [1_000usize, 10_000, 100_000, 1_000_000, 10_000_000] {
        let data = samples(n);
        group.throughput(Throughput::Elements(n as u64));
        if n >= 1_000_000 {
            group.sample_size(10);
        }
        group.bench_with_input(BenchmarkId::new("accumulate", n), &data, |b, d| {
            b.iter(|| {
                let mut acc = EllipsoidAccumulator::new();
                acc.push_slice(black_box(d)).unwrap();
                black_box(acc)
            })
        });
        group.bench_with_input(BenchmarkId::new("accumulate_parallel", n), &data, |b, d| {
            b.iter(|| EllipsoidAccumulator::from_slice_parallel(black_box(d)).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("fit_auto", n), &data, |b, d| {
            b.iter(|| fit_ellipsoid_auto(black_box(d)).unwrap())
        });
        if n <= 1_000_000 {
            group.bench_with_input(BenchmarkId::new("qr", n), &data, |b, d| {
                b.iter(|| fit_ellipsoid(black_box(d)).unwrap())
            });
        }
    }
    let mut acc = EllipsoidAccumulator::new();
    acc.push_slice(&samples(10_000)).unwrap();
    group.throughput(Throughput::Elements(1));
    group.bench_function("solve_normal_equations", |b| {
        b.iter(|| black_box(&acc).solve().unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
