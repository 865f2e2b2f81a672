//! Where the time goes when `magcal.calibrate` is given 10⁶ samples
//! (docs/performance.md, "Arrays at the speed of logs"): the paper's three
//! turns simulated with every channel, condensed by
//! `magcal_core::condense`, then each method with the default options,
//! with the bootstrap and with it off (`bootstrap_runs = 0`), so the
//! bootstrap's share shows. Prints the process CPU time of each stage
//! (all threads; from `/proc/self/stat`, 10 ms ticks) and its wall time.
//!
//! ```text
//! cargo run --release -p magcal-core --example arrays_profile [SAMPLES] [METHOD...]
//! ```
//!
//! Not a benchmark (`cargo bench -p magcal-core --bench condensed` is):
//! one run of each, for finding the slow stage on a busy machine, where
//! CPU time is the figure to read.

use magcal_core::Method;
use magcal_core::condense::{CondenseOptions, condense};
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, simulate};
use std::time::Instant;

/// The process's user + system CPU time so far, seconds (0 where
/// `/proc/self/stat` cannot be read).
fn cpu() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which is in parentheses).
    let rest = s.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of stat(5), 11 and 12 here.
    (tick(11) + tick(12)) / 100.0
}

fn timed<T>(label: &str, f: impl FnOnce() -> T) -> T {
    let (c0, w0) = (cpu(), Instant::now());
    let out = f();
    println!(
        "| {label} | {:.2} | {:.3} |",
        cpu() - c0,
        w0.elapsed().as_secs_f64()
    );
    out
}

fn main() {
    let mut args = std::env::args().skip(1);
    let total: usize = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let methods: Vec<Method> = {
        let named: Vec<Method> = args.filter_map(|a| Method::parse(&a).ok()).collect();
        if named.is_empty() {
            Method::ALL.to_vec()
        } else {
            named
        }
    };
    let mut cfg = SimConfig::paper_protocol(1);
    for t in &mut cfg.turns {
        t.samples = total / 3;
    }
    cfg.rate_hz = (total / 3) as f64 / 7.2;
    let s = simulate(&cfg).expect("simulate");
    let input = Input {
        time: Some(&s.time),
        ..Input::new(&s.mag)
            .with_accel(&s.accel)
            .with_gyro(&s.gyro)
            .with_turns(&s.turns)
    };
    println!("| stage ({} samples) | CPU s | wall s |", s.mag.len());
    println!("| --- | ---: | ---: |");
    let c = timed("condense", || {
        condense(&input, &CondenseOptions::default()).expect("condense")
    });
    let used = c.input();
    let opts = Options::default();
    let no_boot = Options {
        bootstrap_runs: 0,
        ..Options::default()
    };
    for m in methods {
        let cal = timed(&format!("{m} (default options)"), || {
            calibrate(m, &used, &opts)
        });
        if let Err(e) = &cal {
            println!("| {m}: {e} | | |");
            continue;
        }
        let _ = timed(&format!("{m} (bootstrap_runs = 0)"), || {
            calibrate(m, &used, &no_boot)
        });
    }
}
