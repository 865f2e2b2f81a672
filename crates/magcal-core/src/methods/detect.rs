//! Automatic turn detection: when a log has no `turn` column but has an
//! accelerometer and/or a gyro, find the three turns of the protocol.
//!
//! 1. **Which body axis is vertical.** With an accelerometer, gravity's
//!    direction `d = −a/|a|`; axis k is vertical when `|d_k| ≥ cos 15°`
//!    (its sign says whether the axis points down or up). Without one, the
//!    gyro's rotation axis: axis k when the rate is above a fifth of the
//!    log's 90th-percentile rate and `|ω_k| ≥ cos 15° · |ω|`.
//! 2. **Segments.** Runs of samples with the same vertical axis and sign,
//!    bridging interruptions of at most [`MAX_GAP_SAMPLES`].
//! 3. **Where a full revolution was made.** The heading swept by the
//!    magnetometer about the vertical axis, in the sphere space of the
//!    ellipsoid fit (`U (x − x0)`), unwrapped and accumulated; a segment
//!    that sweeps at least [`MIN_REVOLUTION_DEG`] is a turn. This needs no
//!    time stamps and no gyro scale. For each axis the segment that sweeps
//!    most is kept.

use nalgebra::Vector3;

use crate::error::{Error, Result};
use crate::fit::Solver;
use crate::geometry::{Axis, wrap_angle};
use crate::methods::paper::step1;

/// Cosine of the largest angle between an axis and the vertical for it to
/// count as held vertical (15°).
pub const VERTICAL_COS: f64 = 0.965_925_826_289_068_3;

/// Interruptions of a segment up to this many samples are bridged.
pub const MAX_GAP_SAMPLES: usize = 5;

/// Heading a segment must sweep to count as a full turn, degrees.
pub const MIN_REVOLUTION_DEG: f64 = 350.0;

pub use crate::quality::DetectedTurn;

/// The labels found and the turns behind them.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// One label per sample (`None` outside the turns).
    pub labels: Vec<Option<Axis>>,
    /// The turns, in the order of the log.
    pub turns: Vec<DetectedTurn>,
}

/// Detects the protocol's turns.
///
/// # Errors
/// [`Error::InvalidArgument`] if neither accelerometer nor gyro is given;
/// [`Error::LengthMismatch`] for channels of the wrong length; step 1's
/// refusals (the sweep is measured in its sphere space).
///
/// # Examples
/// ```
/// use magcal_core::methods::detect::detect_turns;
/// use magcal_core::simulate::{SimConfig, simulate};
/// let sim = simulate(&SimConfig::paper_protocol(4)).unwrap();
/// let found = detect_turns(&sim.mag, Some(&sim.accel), None).unwrap();
/// assert_eq!(found.turns.len(), 3);
/// let agree = found.labels.iter().zip(&sim.turns).filter(|(a, b)| a == b).count();
/// assert!(agree as f64 > 0.98 * sim.turns.len() as f64);
/// ```
pub fn detect_turns(
    mag: &[[f64; 3]],
    accel: Option<&[[f64; 3]]>,
    gyro: Option<&[[f64; 3]]>,
) -> Result<Detection> {
    for (what, ch) in [("the accelerometer", accel), ("the gyro", gyro)] {
        if let Some(c) = ch
            && c.len() != mag.len()
        {
            return Err(Error::LengthMismatch {
                what,
                got: c.len(),
                samples: mag.len(),
            });
        }
    }
    if mag.is_empty() {
        return Err(Error::TooFewSamples {
            got: 0,
            need: crate::fit::ellipsoid::UNKNOWNS,
            what: "turn detection",
        });
    }
    // Vertical axis and sign per sample.
    let vertical: Vec<Option<(Axis, i8)>> = match (accel, gyro) {
        (Some(a), _) => a
            .iter()
            .map(|s| {
                let v = Vector3::from(*s);
                let n = v.norm();
                if !(n > 0.0) {
                    return None;
                }
                let d = -v / n;
                let k = d.iamax();
                (d[k].abs() >= VERTICAL_COS)
                    .then(|| (Axis::ALL[k], if d[k] > 0.0 { 1 } else { -1 }))
            })
            .collect(),
        (None, Some(g)) => {
            // Non-finite readings take no part (nor a label).
            let mut rates: Vec<f64> = g
                .iter()
                .map(|w| Vector3::from(*w).norm())
                .filter(|r| r.is_finite())
                .collect();
            rates.sort_by(f64::total_cmp);
            let p90 = rates
                .get((rates.len() * 9) / 10)
                .copied()
                .unwrap_or(f64::NAN);
            g.iter()
                .map(|s| {
                    let w = Vector3::from(*s);
                    let n = w.norm();
                    if !(n > 0.2 * p90) {
                        return None;
                    }
                    let k = w.iamax();
                    (w[k].abs() >= VERTICAL_COS * n).then_some((Axis::ALL[k], 0))
                })
                .collect()
        }
        (None, None) => {
            return Err(Error::InvalidArgument(
                "turn detection needs an accelerometer or a gyro; without them label the turns in a 'turn' column"
                    .into(),
            ));
        }
    };
    let source = if accel.is_some() {
        "accelerometer"
    } else {
        "gyro"
    };

    // Segments of constant vertical axis, bridging short gaps.
    let mut segments: Vec<(Axis, i8, usize, usize)> = Vec::new();
    let mut i = 0;
    while i < vertical.len() {
        let Some((axis, sign)) = vertical[i] else {
            i += 1;
            continue;
        };
        let start = i;
        let mut end = i + 1;
        let mut j = i + 1;
        while j < vertical.len() && j - end <= MAX_GAP_SAMPLES {
            if vertical[j] == Some((axis, sign)) {
                end = j + 1;
            } else if vertical[j].is_some() {
                break;
            }
            j += 1;
        }
        segments.push((axis, sign, start, end));
        i = end;
    }

    // Heading swept in the sphere space.
    let s1 = step1(mag, Solver::Auto)?;
    let sweep = |axis: Axis, start: usize, end: usize| {
        let k = axis.index();
        let (a, b) = ((k + 1) % 3, (k + 2) % 3);
        let mut total = 0.0;
        let mut prev: Option<f64> = None;
        for x in &mag[start..end] {
            let y = s1.u * (Vector3::from(*x) - s1.fit.offset);
            let ang = y[b].atan2(y[a]);
            if let Some(p) = prev {
                total += wrap_angle(ang - p);
            }
            prev = Some(ang);
        }
        total.abs().to_degrees()
    };
    let mut best: [Option<DetectedTurn>; 3] = Default::default();
    for (axis, sign, start, end) in segments {
        let rev = sweep(axis, start, end);
        if rev < MIN_REVOLUTION_DEG {
            continue;
        }
        let slot = &mut best[axis.index()];
        if slot.as_ref().is_none_or(|t| rev > t.revolution_deg) {
            *slot = Some(DetectedTurn {
                axis,
                pointing: sign,
                start,
                end,
                revolution_deg: rev,
                source: source.to_string(),
            });
        }
    }
    let mut turns: Vec<DetectedTurn> = best.into_iter().flatten().collect();
    turns.sort_by_key(|t| t.start);
    let mut labels = vec![None; mag.len()];
    for t in &turns {
        for l in &mut labels[t.start..t.end] {
            *l = Some(t.axis);
        }
    }
    Ok(Detection { labels, turns })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_input_is_refused_not_indexed() {
        for (a, g) in [(Some(&[][..]), None), (None, Some(&[][..]))] {
            let err = detect_turns(&[], a, g).unwrap_err();
            assert!(matches!(err, Error::TooFewSamples { got: 0, .. }), "{err}");
        }
    }
}
