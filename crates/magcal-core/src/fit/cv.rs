//! Out-of-sample evidence for the ellipsoid models: k-fold
//! cross-validation of the field-magnitude residual from per-block power
//! sums (issue 12, item 2).
//!
//! **Blocks and folds.** The recording is cut into consecutive blocks of
//! [`BLOCK_SECONDS`] (with time stamps) or of `n / (FOLDS · 20)` samples
//! (clamped to [`MIN_BLOCK_SAMPLES`]..=[`MAX_BLOCK_SAMPLES`]) without
//! them, and block `b` goes to fold `b mod` [`FOLDS`] (round-robin). A
//! held-out fold is then a comb of short stretches spread over the whole
//! recording: neighbouring samples — which share noise, drift and
//! attitude — sit in the same block, so they do not leak from the
//! training folds into the test; and a block is much shorter than a turn
//! (a turn of 20 blocks loses 1 in 5 to each fold), so no turn and no
//! region of the sphere is ever held out whole. (A recording with fewer
//! than `2 · FOLDS` blocks of time falls back to sample-count blocks.)
//!
//! **Cost.** Each block's samples are added once to its fold's
//! [`EllipsoidAccumulator`] — the 35 power sums of step 1, the same SIMD
//! kernel, one pass over the data. A training set is the merge of four
//! folds' sums (exact re-centring by the binomial theorem, 35 numbers), a
//! model's fit on it is a 4, 6 or 9 unknown solve of the normal
//! equations, and the held-out fold's algebraic residual `Σ (Λe − t)²` is
//! a quadratic form of *its* sums in the training coordinates. So the
//! whole 5-fold, 3-model cross-validation costs one accumulation pass
//! plus 15 tiny solves, whatever the length of the recording — no sample
//! is touched twice.
//!
//! **The score.** For a fit `(x0, S)` the algebraic residual of a sample
//! is `a = (|T(x − x0)|² − 1) / u_n` (`u_n = trace S` in the normalised
//! coordinates), so the relative field-magnitude residual is
//! `r = |T(x − x0)| − 1 ≈ u_n a / 2` to first order in `r` (at the 1 %
//! level, 0.5 % of itself). The score of a model is the rms of that `r`
//! over all held-out samples of all folds (pooled), i.e. the rms relative
//! error of the field magnitude the model predicts on data it has not
//! seen. A model that a fold's training part cannot determine (rank
//! deficient, not an ellipsoid) has no score: the data do not support it.

use nalgebra::{DMatrix, DVector, SymmetricEigen, Vector3};

use super::ellipsoid::{EllipsoidAccumulator, MIN_RCOND, Solver, UNKNOWNS, recover};
use super::models::EllipsoidModel;

/// Folds of the cross-validation.
pub const FOLDS: usize = 5;
/// Block length with time stamps, seconds (the issue's 1–2 s).
pub const BLOCK_SECONDS: f64 = 1.5;
/// Shortest block without time stamps, samples.
pub const MIN_BLOCK_SAMPLES: usize = 10;
/// Longest block without time stamps, samples.
pub const MAX_BLOCK_SAMPLES: usize = 200;

/// The cross-validated score of one model.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ModelScore {
    /// The model.
    pub model: EllipsoidModel,
    /// Pooled held-out rms of the relative field-magnitude residual
    /// (`None`: some fold could not determine the model).
    pub cv_rms: Option<f64>,
    /// The held-out rms of each fold.
    pub fold_rms: Vec<Option<f64>>,
    /// The same residual in sample (fitted to and scored on all samples).
    pub in_sample_rms: Option<f64>,
}

/// What [`cross_validate`] measured.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CvReport {
    /// Folds.
    pub folds: usize,
    /// Block length in seconds (time stamps), else `None`.
    pub block_seconds: Option<f64>,
    /// Block length in samples (no usable time stamps), else `None`.
    pub block_samples: Option<usize>,
    /// Blocks.
    pub blocks: usize,
    /// One score per model, fewest parameters first.
    pub scores: Vec<ModelScore>,
}

impl CvReport {
    /// The score of `model`.
    pub fn score(&self, model: EllipsoidModel) -> Option<&ModelScore> {
        self.scores.iter().find(|s| s.model == model)
    }

    /// The lowest pooled held-out rms of any model.
    pub fn best_cv_rms(&self) -> Option<f64> {
        self.scores
            .iter()
            .filter_map(|s| s.cv_rms)
            .min_by(f64::total_cmp)
    }
}

/// Block index of every sample (see the [module docs](self)):
/// `(blocks, block_seconds, block_samples)`.
pub(crate) fn assign_blocks(
    n: usize,
    time: Option<&[f64]>,
) -> (Vec<usize>, Option<f64>, Option<usize>) {
    if let Some(t) = time
        && t.len() == n
        && n > 0
        && t.iter().all(|v| v.is_finite())
        && t.windows(2).all(|w| w[1] >= w[0])
    {
        let t0 = t[0];
        let b: Vec<usize> = t
            .iter()
            .map(|v| ((v - t0) / BLOCK_SECONDS).floor() as usize)
            .collect();
        if b.last().copied().unwrap_or(0) + 1 >= 2 * FOLDS {
            return (b, Some(BLOCK_SECONDS), None);
        }
    }
    let len = (n / (FOLDS * 20)).clamp(MIN_BLOCK_SAMPLES, MAX_BLOCK_SAMPLES);
    ((0..n).map(|i| i / len).collect(), None, Some(len))
}

/// The model's fit to `train`'s sums, scored on `test`'s sums: the
/// held-out sum of squared relative residuals, or `None` when `train`
/// cannot determine the model.
fn fold_score(
    train: &EllipsoidAccumulator,
    tests: &[&EllipsoidAccumulator],
    cols: &[usize],
) -> Option<Vec<f64>> {
    if train.len() < cols.len().max(UNKNOWNS) {
        return None;
    }
    let centre: Vector3<f64> = train.mean();
    let scale = train.covariance().trace().sqrt();
    if !(scale > 0.0) {
        return None;
    }
    let (normal, rhs, _) = train.normal_system_at(&centre, scale);
    let k = cols.len();
    let a = DMatrix::from_fn(k, k, |i, j| normal[(cols[i], cols[j])]);
    let b = DVector::from_fn(k, |i, _| rhs[cols[i]]);
    let eig = SymmetricEigen::new(a.clone()).eigenvalues;
    let (lo, hi) = (eig.min().max(0.0), eig.max());
    if !(hi > 0.0 && (lo / hi).sqrt() >= MIN_RCOND) {
        return None;
    }
    let sol = a.cholesky()?.solve(&b);
    let mut e = [0.0; UNKNOWNS];
    for (i, &c) in cols.iter().enumerate() {
        e[c] = sol[i];
    }
    let fit = recover(
        e,
        centre,
        scale,
        train.len(),
        1.0,
        0.0,
        Solver::NormalEquations,
    )
    .ok()?;
    let u_n = fit.u * scale * scale;
    let ev = nalgebra::SVector::<f64, UNKNOWNS>::from(e);
    Some(
        tests
            .iter()
            .map(|t| {
                let (nt, bt, tt) = t.normal_system_at(&centre, scale);
                let rss = (tt - 2.0 * ev.dot(&bt) + ev.dot(&(nt * ev))).max(0.0);
                0.25 * u_n * u_n * rss
            })
            .collect(),
    )
}

/// `k`-fold cross-validation ([`FOLDS`]) of the three ellipsoid models on
/// `samples` (see the [module docs](self)); `time` (seconds, one per
/// sample) sets the blocks when it is usable.
///
/// # Examples
/// ```
/// use magcal_core::fit::{EllipsoidModel, cv::cross_validate};
/// // An axis-aligned ellipsoid, a little noise: diag and sym explain
/// // held-out samples, the sphere does not.
/// let pts: Vec<[f64; 3]> = (0..3000).map(|i| {
///     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 3000.0;
///     let (t, r) = (i as f64 * 0.05, (1.0 - z * z).sqrt());
///     let w = 1.0 + 1e-3 * ((i * 7919 % 101) as f64 / 50.0 - 1.0);
///     [2.0 * w * r * t.cos(), 3.0 * w * r * t.sin(), 4.0 * w * z]
/// }).collect();
/// let cv = cross_validate(&pts, None);
/// let s = |m| cv.score(m).unwrap().cv_rms.unwrap();
/// assert!(s(EllipsoidModel::Diag) < 1e-3);
/// assert!(s(EllipsoidModel::Sphere) > 0.05);
/// ```
pub fn cross_validate(samples: &[[f64; 3]], time: Option<&[f64]>) -> CvReport {
    let n = samples.len();
    let (block, block_seconds, block_samples) = assign_blocks(n, time);
    let mut acc: Vec<EllipsoidAccumulator> =
        (0..FOLDS).map(|_| EllipsoidAccumulator::new()).collect();
    let mut start = 0;
    while start < n {
        let b = block[start];
        let mut end = start + 1;
        while end < n && block[end] == b {
            end += 1;
        }
        // Non-finite samples are refused before any fit runs; a failure
        // here leaves the block out.
        let _ = acc[b % FOLDS].push_slice(&samples[start..end]);
        start = end;
    }
    let blocks = {
        let mut v = block.clone();
        v.dedup();
        v.len()
    };
    let mut all = EllipsoidAccumulator::new();
    for a in &acc {
        all.merge(a);
    }
    let scores = EllipsoidModel::ALL
        .iter()
        .map(|&model| {
            let cols = model.design_columns();
            let mut fold_rms = Vec::with_capacity(FOLDS);
            let (mut ss, mut count, mut ok) = (0.0, 0usize, true);
            for (k, test) in acc.iter().enumerate() {
                let mut train = EllipsoidAccumulator::new();
                for (j, a) in acc.iter().enumerate() {
                    if j != k {
                        train.merge(a);
                    }
                }
                if test.is_empty() {
                    fold_rms.push(None);
                    continue;
                }
                match fold_score(&train, &[test], cols) {
                    Some(v) => {
                        ss += v[0];
                        count += test.len();
                        fold_rms.push(Some((v[0] / test.len() as f64).sqrt()));
                    }
                    None => {
                        ok = false;
                        fold_rms.push(None);
                    }
                }
            }
            let in_sample =
                fold_score(&all, &[&all], cols).map(|v| (v[0] / all.len().max(1) as f64).sqrt());
            ModelScore {
                model,
                cv_rms: (ok && count > 0).then(|| (ss / count as f64).sqrt()),
                fold_rms,
                in_sample_rms: in_sample,
            }
        })
        .collect();
    CvReport {
        folds: FOLDS,
        block_seconds,
        block_samples,
        blocks,
        scores,
    }
}

/// Rms below which two scores are the same (the power-sum residual is a
/// difference of O(1) terms: its floor is about 1e-8).
pub const SCORE_FLOOR: f64 = 1e-7;

/// The models ranked by out-of-sample evidence: the model with the fewest
/// parameters whose held-out rms is within one standard error (the
/// spread of the fold scores over `√FOLDS`, at least [`SCORE_FLOOR`]) of
/// the best comes first — a bigger model must *predict* better, not just
/// fit better — then the others by held-out rms; models without a score
/// come last, fewest parameters first.
pub fn rank_models(cv: &CvReport) -> Vec<EllipsoidModel> {
    let scored: Vec<&ModelScore> = cv.scores.iter().filter(|s| s.cv_rms.is_some()).collect();
    let Some(best) = scored
        .iter()
        .min_by(|a, b| a.cv_rms.unwrap().total_cmp(&b.cv_rms.unwrap()))
    else {
        return EllipsoidModel::ALL.to_vec();
    };
    let f: Vec<f64> = best.fold_rms.iter().flatten().copied().collect();
    let mean = f.iter().sum::<f64>() / f.len().max(1) as f64;
    let sd =
        (f.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (f.len().max(2) - 1) as f64).sqrt();
    let se = (sd / (f.len().max(1) as f64).sqrt()).max(SCORE_FLOOR);
    let bar = best.cv_rms.unwrap() + se;
    let first = scored
        .iter()
        .find(|s| s.cv_rms.unwrap() <= bar)
        .map(|s| s.model)
        .unwrap_or(best.model);
    let mut rest: Vec<&ModelScore> = scored
        .iter()
        .copied()
        .filter(|s| s.model != first)
        .collect();
    rest.sort_by(|a, b| a.cv_rms.unwrap().total_cmp(&b.cv_rms.unwrap()));
    let mut out = vec![first];
    out.extend(rest.iter().map(|s| s.model));
    for m in EllipsoidModel::ALL {
        if !out.contains(&m) {
            out.push(m);
        }
    }
    out
}
