//! Irregular time stamps: what the gyro check ([`super::gyro`]) does with
//! them, said in a warning.
//!
//! The gyro fit integrates over each sample's own time step, so irregular
//! steps are used as they are; a step longer than
//! [`super::gyro::MAX_GAP_S`] (or one that goes backwards) ends a window
//! and is not integrated over. Time stamps that are host arrival times
//! (samples a few ms apart in bursts, with gaps of a quarter second
//! between — as in the real MPU-6050/HMC5883L recordings of
//! `tests/data/real/sunsided_set2`) give a gyro fit whose windows span the
//! gaps, and a rate that is the mean over a burst, not the sensor's: the
//! warning says what was found, so the user knows the gyro's numbers rest
//! on them.

use crate::methods::gyro::MAX_GAP_S;
use crate::stats::median;

/// A step longer than this many median steps is a gap between bursts.
pub const BURST_FACTOR: f64 = 10.0;

/// The time stamps are called irregular when at least this fraction of
/// the steps are gaps ([`BURST_FACTOR`]).
pub const BURST_FRACTION: f64 = 0.01;

/// What the steps between successive time stamps show.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steps {
    /// Steps between successive finite time stamps.
    pub count: usize,
    /// The median step (s) of the positive ones.
    pub median: f64,
    /// The longest step (s).
    pub longest: f64,
    /// Steps longer than [`BURST_FACTOR`] median steps.
    pub bursts: usize,
    /// Steps longer than [`MAX_GAP_S`]: no gyro-fit window spans them.
    pub gaps: usize,
    /// Steps of zero or backwards.
    pub not_advancing: usize,
}

/// The steps of `time` (non-finite stamps skipped); `None` with fewer
/// than two finite stamps.
///
/// # Examples
/// ```
/// use magcal_core::methods::time_stamps::steps;
/// let s = steps(&[0.0, 0.01, 0.02, 0.5, 0.51, 1.2]).unwrap();
/// assert_eq!((s.count, s.gaps, s.not_advancing), (5, 1, 0));
/// assert!((s.longest - 0.69).abs() < 1e-12);
/// ```
pub fn steps(time: &[f64]) -> Option<Steps> {
    let t: Vec<f64> = time.iter().copied().filter(|v| v.is_finite()).collect();
    let d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    let positive: Vec<f64> = d.iter().copied().filter(|s| *s > 0.0).collect();
    let med = if positive.is_empty() {
        0.0
    } else {
        median(&positive)
    };
    Some(Steps {
        count: d.len(),
        median: med,
        longest: d.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        bursts: d
            .iter()
            .filter(|s| med > 0.0 && **s > BURST_FACTOR * med)
            .count(),
        gaps: d.iter().filter(|s| **s > MAX_GAP_S).count(),
        not_advancing: d.iter().filter(|s| **s <= 0.0).count(),
    })
}

/// The warning for irregular time stamps (`W030-time-stamps-irregular`),
/// or `None` when they are regular: fewer than [`BURST_FRACTION`] of the
/// steps are over [`BURST_FACTOR`] median steps, none is over
/// [`MAX_GAP_S`] and none goes backwards.
///
/// # Examples
/// ```
/// use magcal_core::methods::time_stamps::warning;
/// let regular: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
/// assert!(warning(&regular).is_none());
/// let mut gap = regular.clone();
/// for t in &mut gap[50..] {
///     *t += 2.0;
/// }
/// assert!(warning(&gap).unwrap().starts_with("the time stamps are irregular"));
/// ```
pub fn warning(time: &[f64]) -> Option<String> {
    let s = steps(time)?;
    let fraction = s.bursts as f64 / s.count as f64;
    if fraction < BURST_FRACTION && s.gaps == 0 && s.not_advancing == 0 {
        return None;
    }
    let mut parts = Vec::new();
    if s.bursts > 0 {
        parts.push(format!(
            "{} of {} steps ({:.0} %) are longer than {BURST_FACTOR} times the median step of {:.1} ms, up to {:.3} s (samples come in bursts: host arrival times?)",
            s.bursts,
            s.count,
            100.0 * fraction,
            1e3 * s.median,
            s.longest
        ));
    }
    if s.not_advancing > 0 {
        parts.push(format!(
            "{} step(s) are zero or go backwards",
            s.not_advancing
        ));
    }
    Some(format!(
        "the time stamps are irregular: {}; the gyro check integrates each step as stamped and drops the {} gap(s) longer than {MAX_GAP_S} s{} — the gyro's scale and axes rest on these stamps: record the sensor's own time stamps if it has them",
        if parts.is_empty() {
            format!("the median step is {:.1} ms", 1e3 * s.median)
        } else {
            parts.join("; ")
        },
        s.gaps,
        if s.not_advancing > 0 {
            " and the steps that do not advance"
        } else {
            ""
        }
    ))
}
