//! Long recordings in bounded memory: consecutive samples averaged in
//! equal blocks, streamed.
//!
//! An hour at 2460 Hz is about 9 M samples; every method needs its samples
//! in memory (the maximum-likelihood methods revisit each one at every
//! iteration), which would be hundreds of megabytes and seconds per
//! iteration. [`BlockReducer`] takes samples one at a time and keeps at most
//! `max_blocks` block means: it starts with blocks of one sample (so a
//! recording that fits is passed through exactly), and whenever the blocks
//! fill up it merges neighbours pairwise, doubling the block size.
//!
//! Why this loses (almost) nothing: within a block of `k` consecutive
//! samples the sensor turns by a tiny angle, so the model is linear across
//! the block and the block mean carries the same information about the
//! calibration as the `k` samples, with noise `σ/√k`. The mean of samples
//! on an arc of angle `δ` lies inside the ellipsoid by `r·δ²/24`: at 64
//! samples per block and a turn of 360° in 10 s at 2460 Hz, `δ = 0.94°` and
//! the shortfall is 7e-5 of the radius, far below the block noise of the
//! ADIS16480. Noise figures computed from blocks are per block (the method
//! reports them as they are; [`Reduced::block`] says how many samples each
//! mean holds).

/// Default largest number of blocks: 2¹⁷ = 131 072 (about 12 MB with an
/// accelerometer and a gyro), so recordings up to that many samples are
/// passed through unchanged.
pub const DEFAULT_MAX_BLOCKS: usize = 1 << 17;

/// The block means of a recording (see the module documentation).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Reduced {
    /// Magnetometer block means.
    pub mag: Vec<[f64; 3]>,
    /// Accelerometer block means, if every sample had one.
    pub accel: Option<Vec<[f64; 3]>>,
    /// Gyroscope block means, if every sample had one.
    pub gyro: Option<Vec<[f64; 3]>>,
    /// Mean time stamp of each block.
    pub time: Vec<f64>,
    /// The caller's index (e.g. record number) of each block's first sample.
    pub first: Vec<u64>,
    /// Samples per block (a power of two; the last block may hold fewer).
    pub block: usize,
    /// Samples pushed in all.
    pub samples: u64,
}

/// Streams samples into at most `max_blocks` equal block means.
///
/// # Examples
/// ```
/// use magcal_core::reduce::BlockReducer;
/// let mut r = BlockReducer::new(4);
/// for i in 0..10u64 {
///     r.push(i, i as f64, [i as f64, 0.0, 0.0], None, None);
/// }
/// let out = r.finish();
/// // 10 samples into at most 4 blocks: blocks of 4, the last one of 2.
/// assert_eq!(out.block, 4);
/// assert_eq!(out.first, vec![0, 4, 8]);
/// assert_eq!(out.mag[1][0], 5.5);
/// assert_eq!(out.mag[2][0], 8.5);
/// assert!(out.accel.is_none());
/// ```
#[derive(Debug, Clone)]
pub struct BlockReducer {
    max_blocks: usize,
    out: Reduced,
    all_accel: bool,
    all_gyro: bool,
    accel: Vec<[f64; 3]>,
    gyro: Vec<[f64; 3]>,
    // The block being filled.
    n: usize,
    first: u64,
    sum_t: f64,
    sum_m: [f64; 3],
    sum_a: [f64; 3],
    sum_g: [f64; 3],
}

fn add(acc: &mut [f64; 3], v: [f64; 3]) {
    for (a, b) in acc.iter_mut().zip(v) {
        *a += b;
    }
}

fn scaled(v: [f64; 3], s: f64) -> [f64; 3] {
    v.map(|x| x * s)
}

fn mid(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        0.5 * (a[0] + b[0]),
        0.5 * (a[1] + b[1]),
        0.5 * (a[2] + b[2]),
    ]
}

impl BlockReducer {
    /// A reducer keeping at most `max_blocks` blocks (rounded up to an even
    /// number ≥ 2).
    pub fn new(max_blocks: usize) -> Self {
        let max_blocks = max_blocks.max(2).next_multiple_of(2);
        BlockReducer {
            max_blocks,
            out: Reduced {
                block: 1,
                ..Reduced::default()
            },
            all_accel: true,
            all_gyro: true,
            accel: Vec::new(),
            gyro: Vec::new(),
            n: 0,
            first: 0,
            sum_t: 0.0,
            sum_m: [0.0; 3],
            sum_a: [0.0; 3],
            sum_g: [0.0; 3],
        }
    }

    /// Samples pushed so far.
    pub fn samples(&self) -> u64 {
        self.out.samples
    }

    /// Adds one sample: the caller's `index` for it (kept for each block's
    /// first sample), its time, magnetometer, and accelerometer and gyro if
    /// it has them (a block mean of either exists only if every sample of
    /// the recording had one).
    pub fn push(
        &mut self,
        index: u64,
        time: f64,
        mag: [f64; 3],
        accel: Option<[f64; 3]>,
        gyro: Option<[f64; 3]>,
    ) {
        if self.n == 0 {
            self.first = index;
        }
        self.n += 1;
        self.out.samples += 1;
        self.sum_t += time;
        add(&mut self.sum_m, mag);
        match accel {
            Some(a) => add(&mut self.sum_a, a),
            None => self.all_accel = false,
        }
        match gyro {
            Some(g) => add(&mut self.sum_g, g),
            None => self.all_gyro = false,
        }
        if self.n == self.out.block {
            self.close();
            if self.out.mag.len() == self.max_blocks {
                self.halve();
            }
        }
    }

    fn close(&mut self) {
        let s = 1.0 / self.n as f64;
        self.out.mag.push(scaled(self.sum_m, s));
        self.accel.push(scaled(self.sum_a, s));
        self.gyro.push(scaled(self.sum_g, s));
        self.out.time.push(self.sum_t * s);
        self.out.first.push(self.first);
        self.n = 0;
        self.sum_t = 0.0;
        self.sum_m = [0.0; 3];
        self.sum_a = [0.0; 3];
        self.sum_g = [0.0; 3];
    }

    /// Merges neighbouring blocks pairwise (all are full and equal here).
    fn halve(&mut self) {
        fn pairs(v: &mut Vec<[f64; 3]>) {
            let h = v.len() / 2;
            for i in 0..h {
                v[i] = mid(v[2 * i], v[2 * i + 1]);
            }
            v.truncate(h);
        }
        pairs(&mut self.out.mag);
        pairs(&mut self.accel);
        pairs(&mut self.gyro);
        let h = self.out.time.len() / 2;
        for i in 0..h {
            self.out.time[i] = 0.5 * (self.out.time[2 * i] + self.out.time[2 * i + 1]);
            self.out.first[i] = self.out.first[2 * i];
        }
        self.out.time.truncate(h);
        self.out.first.truncate(h);
        self.out.block *= 2;
    }

    /// The block means (the last, partial block included).
    pub fn finish(mut self) -> Reduced {
        if self.n > 0 {
            self.close();
        }
        let any = !self.out.mag.is_empty();
        self.out.accel = (self.all_accel && any).then_some(self.accel);
        self.out.gyro = (self.all_gyro && any).then_some(self.gyro);
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_recordings_pass_through_exactly() {
        let mut r = BlockReducer::new(1000);
        let pts: Vec<[f64; 3]> = (0..999)
            .map(|i| [0.1 * i as f64, (i as f64).sin(), 1.0 / (1.0 + i as f64)])
            .collect();
        for (i, p) in pts.iter().enumerate() {
            r.push(i as u64 + 1, i as f64 * 0.01, *p, Some(*p), Some([0.0; 3]));
        }
        let out = r.finish();
        assert_eq!(out.block, 1);
        assert_eq!(out.mag, pts);
        assert_eq!(out.accel.as_ref(), Some(&pts));
        assert_eq!(out.first[10], 11);
        assert_eq!(out.samples, 999);
    }

    #[test]
    fn block_means_are_the_means_of_consecutive_samples() {
        let n = 10_000u64;
        let mut r = BlockReducer::new(64);
        for i in 0..n {
            let v = [i as f64, (i * i) as f64, 1.0];
            r.push(i, i as f64, v, Some(v), None);
        }
        let out = r.finish();
        assert!(
            out.mag.len() <= 64 && out.mag.len() > 32,
            "{}",
            out.mag.len()
        );
        assert_eq!(out.block, 256);
        assert!(out.gyro.is_none());
        for (b, m) in out.mag.iter().enumerate() {
            let start = b as u64 * 256;
            let end = (start + 256).min(n);
            let k = (end - start) as f64;
            let mean0 = (start..end).map(|i| i as f64).sum::<f64>() / k;
            let mean1 = (start..end).map(|i| (i * i) as f64).sum::<f64>() / k;
            assert_eq!(out.first[b], start);
            assert!((m[0] - mean0).abs() < 1e-9 * mean0.max(1.0));
            assert!((m[1] - mean1).abs() < 1e-9 * mean1.max(1.0));
            assert_eq!(out.time[b], m[0]);
        }
    }

    #[test]
    fn a_missing_accelerometer_reading_drops_the_accelerometer() {
        let mut r = BlockReducer::new(8);
        for i in 0..20u64 {
            let a = (i != 13).then_some([0.0, 0.0, 1.0]);
            r.push(i, 0.0, [1.0; 3], a, Some([0.0; 3]));
        }
        let out = r.finish();
        assert!(out.accel.is_none() && out.gyro.is_some());
        assert!(BlockReducer::new(8).finish().mag.is_empty());
    }
}
