//! Long arrays at the speed of logs: consecutive samples averaged in
//! blocks before a method runs, as a long `log.bin` is condensed on the
//! way in ([`crate::reduce`]).
//!
//! The justification is the one of [`crate::reduce`]: within a block of
//! consecutive samples the sensor turns by a small angle `δ`, so the block
//! mean carries the same information about the calibration as its samples,
//! with the noise divided by `√k`; the mean lies inside the ellipsoid by
//! `r·δ²/24`. Arrays given from Python, unlike a log, need not be a
//! recording in time order (a cloud of points on a sphere, shuffled
//! samples), so [`condense`] first checks that they are: neighbouring
//! samples (noise included) must lie within
//! [`CondenseOptions::max_block_angle_deg`] of each other (seen from the
//! centre of the data), else the arrays are passed through unchanged.
//! It then estimates the angle the sensor turns per sample from the chord
//! between samples a block apart, the noise (the chord between neighbours)
//! taken out, and only averages blocks that turn by at most that angle (by
//! default 2°: the mean falls short of the surface by 1.3e-5 of the
//! radius, well below the noise of any magnetometer). Blocks never span a
//! change of turn label or a jump between neighbours larger than the
//! angle.

use crate::Axis;
use crate::methods::Input;

/// Options of [`condense`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CondenseOptions {
    /// Arrays of at most this many samples are passed through unchanged;
    /// longer ones are condensed to about this many blocks (more when the
    /// angle limit needs shorter blocks). 0: never condense.
    pub max_samples: usize,
    /// Largest angle the sensor may turn within a block, degrees.
    pub max_block_angle_deg: f64,
}

/// Default [`CondenseOptions::max_samples`]: 2¹⁵ = 32 768 — where every
/// method takes well under a second on one core with its default options
/// (docs/performance.md).
pub const DEFAULT_MAX_SAMPLES: usize = 1 << 15;

impl Default for CondenseOptions {
    fn default() -> Self {
        CondenseOptions {
            max_samples: DEFAULT_MAX_SAMPLES,
            max_block_angle_deg: 2.0,
        }
    }
}

/// Condensed arrays (see [`condense`]); [`Condensed::input`] is what the
/// method sees.
#[derive(Debug, Clone, PartialEq)]
pub struct Condensed {
    /// Magnetometer block means.
    pub mag: Vec<[f64; 3]>,
    /// Accelerometer block means, if given.
    pub accel: Option<Vec<[f64; 3]>>,
    /// Gyroscope block means, if given.
    pub gyro: Option<Vec<[f64; 3]>>,
    /// Mean time of each block, if given.
    pub time: Option<Vec<f64>>,
    /// Each block's turn label (all its samples share it), if given.
    pub turns: Option<Vec<Option<Axis>>>,
    /// Samples per block (blocks cut short by a label change, a jump or the
    /// end hold fewer).
    pub block: usize,
    /// Samples given.
    pub samples: usize,
}

impl Condensed {
    /// The method's input.
    pub fn input(&self) -> Input<'_> {
        let mut i = Input::new(&self.mag);
        i.accel = self.accel.as_deref();
        i.gyro = self.gyro.as_deref();
        i.time = self.time.as_deref();
        i.turns = self.turns.as_deref();
        i
    }

    /// The warning a calibration of condensed samples carries.
    pub fn warning(&self) -> String {
        format!(
            "the {} samples were averaged in blocks of up to {} consecutive samples \
             ({} blocks) to calibrate at the speed of a log; noise figures are per block \
             (about {:.1}x smaller than per sample); pass condense=0 to calibrate every sample",
            self.samples,
            self.block,
            self.mag.len(),
            (self.block as f64).sqrt()
        )
    }
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The mean of rows (summed in order, then divided).
fn mean3(rows: &[[f64; 3]]) -> [f64; 3] {
    let mut m = [0.0; 3];
    for x in rows {
        for (a, b) in m.iter_mut().zip(x) {
            *a += b;
        }
    }
    m.map(|v| v / rows.len() as f64)
}

/// The value at quantile `q` of `v` (reordered).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// Averages long arrays in blocks of consecutive samples (module
/// documentation), or `None` when they are short enough, when
/// `max_samples` is 0, when the channels are of different lengths (the
/// method reports that), or when neighbouring samples are too far apart
/// for any block of two to turn by less than the angle limit.
///
/// # Examples
/// ```
/// use magcal_core::condense::{CondenseOptions, condense};
/// use magcal_core::methods::Input;
/// // A slow full turn, 100 000 samples: condensed to about 32 768 blocks.
/// let n = 100_000;
/// let mag: Vec<[f64; 3]> = (0..n)
///     .map(|i| {
///         let a = i as f64 / n as f64 * std::f64::consts::TAU;
///         [a.cos(), a.sin(), 0.3]
///     })
///     .collect();
/// let c = condense(&Input::new(&mag), &CondenseOptions::default()).unwrap();
/// assert_eq!(c.block, 4);
/// assert_eq!(c.mag.len(), 25_000);
/// // Shuffled samples are not a recording: left alone.
/// let mut shuffled = mag.clone();
/// for i in 0..n { shuffled.swap(i, (i * 7919) % n); }
/// assert!(condense(&Input::new(&shuffled), &CondenseOptions::default()).is_none());
/// ```
pub fn condense(input: &Input<'_>, opts: &CondenseOptions) -> Option<Condensed> {
    let mag = input.mag;
    let n = mag.len();
    if opts.max_samples == 0 || n <= opts.max_samples.max(2) {
        return None;
    }
    let same_len = |l: Option<usize>| l.is_none_or(|l| l == n);
    if !(same_len(input.accel.map(<[_]>::len))
        && same_len(input.gyro.map(<[_]>::len))
        && same_len(input.time.map(<[_]>::len))
        && same_len(input.turns.map(<[_]>::len)))
    {
        return None;
    }
    if mag.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    // A radius: the median distance from the mean (smaller than the true
    // radius when the coverage is one-sided, which only shortens blocks).
    let c = mean3(mag);
    let mut r: Vec<f64> = mag
        .iter()
        .step_by((n / 65_536).max(1))
        .map(|x| dist(x, &c))
        .collect();
    let radius = quantile(&mut r, 0.5);
    if !(radius > 0.0) {
        return None;
    }
    let k_need = n.div_ceil(opts.max_samples);
    let limit = opts.max_block_angle_deg.to_radians();
    let steps: Vec<f64> = mag
        .windows(2)
        .map(|w| dist(&w[0], &w[1]) / radius)
        .collect();
    // The squared distance between samples `lag` apart over the radius²,
    // 90th percentile (of at most 65 536 pairs): the true chord² plus the
    // noise (6σ²/r², the same at every lag).
    let stride = (n / 65_536).max(1);
    let spread = |lag: usize| {
        let mut d: Vec<f64> = (0..n - lag)
            .step_by(stride)
            .map(|i| (dist(&mag[i], &mag[i + lag]) / radius).powi(2))
            .collect();
        quantile(&mut d, 0.9)
    };
    let d1 = spread(1);
    // Neighbours further apart than the limit (noise included) are not a
    // recording in time order (or one too fast to average): left alone.
    if !(d1.sqrt() < limit) {
        return None;
    }
    // The true angle turned per sample: the chord between samples `lag`
    // apart, the noise (the chord between neighbours) taken out, over
    // `lag`; the largest over lags 2, 4, 8, … up to a block (a short lag
    // sees the turn before the chord bends, a long one sees it above the
    // noise, and a lag of a whole turn, whose chord is 0, cannot hide it).
    let mut per_sample = 0.0_f64;
    let mut lag = 2;
    while lag < n && lag <= 2 * k_need {
        per_sample = per_sample.max((spread(lag) - d1).max(0.0).sqrt() / lag as f64);
        lag *= 2;
    }
    let k_max = if per_sample > 0.0 {
        (limit / per_sample).floor()
    } else {
        f64::INFINITY
    };
    let k = (k_need as f64).min(k_max);
    if k < 2.0 {
        return None;
    }
    let k = k as usize;

    let mut out = Condensed {
        mag: Vec::with_capacity(n / k + 1),
        accel: input.accel.map(|_| Vec::with_capacity(n / k + 1)),
        gyro: input.gyro.map(|_| Vec::with_capacity(n / k + 1)),
        time: input.time.map(|_| Vec::with_capacity(n / k + 1)),
        turns: input.turns.map(|_| Vec::with_capacity(n / k + 1)),
        block: k,
        samples: n,
    };
    let mut start = 0;
    for i in 1..=n {
        let cut = i == n
            || i - start == k
            || steps[i - 1] > limit
            || input.turns.is_some_and(|t| t[i] != t[start]);
        if !cut {
            continue;
        }
        out.mag.push(mean3(&mag[start..i]));
        if let (Some(o), Some(a)) = (out.accel.as_mut(), input.accel) {
            o.push(mean3(&a[start..i]));
        }
        if let (Some(o), Some(g)) = (out.gyro.as_mut(), input.gyro) {
            o.push(mean3(&g[start..i]));
        }
        if let (Some(o), Some(t)) = (out.time.as_mut(), input.time) {
            o.push(t[start..i].iter().sum::<f64>() / (i - start) as f64);
        }
        if let (Some(o), Some(t)) = (out.turns.as_mut(), input.turns) {
            o.push(t[start]);
        }
        start = i;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turn(n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                [2.0 * a.cos() + 0.5, a.sin(), 0.3]
            })
            .collect()
    }

    #[test]
    fn short_arrays_and_zero_are_left_alone() {
        let m = turn(1000);
        assert!(condense(&Input::new(&m), &CondenseOptions::default()).is_none());
        let o = CondenseOptions {
            max_samples: 0,
            ..Default::default()
        };
        assert!(condense(&Input::new(&turn(100_000)), &o).is_none());
    }

    #[test]
    fn blocks_respect_labels_and_jumps() {
        let n = 10_000;
        let m = turn(n);
        let labels: Vec<Option<Axis>> = (0..n)
            .map(|i| if i < 5001 { Some(Axis::Z) } else { None })
            .collect();
        let o = CondenseOptions {
            max_samples: 1000,
            ..Default::default()
        };
        let c = condense(&Input::new(&m).with_turns(&labels), &o).unwrap();
        assert_eq!(c.block, 10);
        // 5001 = 500 blocks of 10 and one of 1; then 4999 = 499 of 10 and
        // one of 9.
        assert_eq!(c.mag.len(), 501 + 500);
        let t = c.turns.as_ref().unwrap();
        assert_eq!(t[500], Some(Axis::Z));
        assert_eq!(t[501], None);
        assert_eq!(c.mag[500], m[5000]);
        // The block mean of the first ten samples.
        let want: f64 = m[..10].iter().map(|x| x[0]).sum::<f64>() / 10.0;
        assert!((c.mag[0][0] - want).abs() < 1e-15);
        assert!(c.warning().contains("10000 samples"));
        // A jump (two recordings one after the other) cuts a block.
        let mut jumped = m.clone();
        for x in &mut jumped[5005..] {
            x[2] += 1.0;
        }
        let c = condense(&Input::new(&jumped), &o).unwrap();
        assert_eq!(c.mag[500], mean3(&jumped[5000..5005]));
        assert_eq!(c.mag[501], mean3(&jumped[5005..5015]));
    }

    #[test]
    fn a_fast_turn_gets_short_blocks() {
        // 1000 samples per turn: about 0.4 degrees apart, so a handful per
        // block of 2 degrees, whatever max_samples asks.
        let m: Vec<[f64; 3]> = (0..10).flat_map(|_| turn(1000)).collect();
        let o = CondenseOptions {
            max_samples: 100,
            ..Default::default()
        };
        let c = condense(&Input::new(&m), &o).unwrap();
        // max_samples alone would ask for blocks of 100.
        assert!((2..=6).contains(&c.block), "block {}", c.block);
    }
}
