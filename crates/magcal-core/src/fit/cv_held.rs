//! Cross-validation of the ellipsoid models **as they are fitted**: with
//! the shape parameters the training samples do not determine held
//! ([`fit_model_observable`]), each fold refitted and scored on its
//! held-out samples (issue 12, item 2; the gap "CV does not rank the held
//! fits").
//!
//! [`crate::fit::cv::cross_validate`] scores the *unheld* algebraic models
//! from power sums — exact and nearly free, and the right evidence when
//! the coverage determines every parameter. When it does not (a level
//! band, a single turn), the algebraic `diag` and `sym` are undetermined
//! or fit noise along the unvisited axis, while the models `auto` would
//! actually run hold those parameters and predict held-out samples
//! better than the sphere. [`cross_validate_held`] scores those fits: the
//! same blocks and folds, a geometric fit with holding per training set
//! (five per model), the held-out relative field-magnitude residual
//! `|T(x − x0)| − 1` pooled over the folds. [`needs_held_cv`] says when
//! the algebraic scores are not the fitted models' ones.

use nalgebra::Vector3;

use super::cv::{CvReport, FOLDS, ModelScore, assign_blocks, cross_validate};
use super::models::EllipsoidModel;
use super::models::observability::fit_model_observable;

/// Whether the algebraic cross-validation `cv` of `samples` scores other
/// models than the ones fitted with `threshold`: some model has no
/// algebraic score, or the fit of `diag` or `sym` on all samples holds a
/// parameter (or fails).
pub fn needs_held_cv(samples: &[[f64; 3]], cv: &CvReport, threshold: f64) -> bool {
    if !threshold.is_finite() {
        return false;
    }
    if cv.scores.iter().any(|s| s.cv_rms.is_none()) {
        return true;
    }
    [EllipsoidModel::Diag, EllipsoidModel::Sym]
        .iter()
        .any(|&m| {
            fit_model_observable(samples, m, threshold)
                .map_or(true, |f| f.parameters.iter().any(|p| p.held))
        })
}

/// Samples of one part of a fold.
type Samples = Vec<[f64; 3]>;

fn rss(samples: &[[f64; 3]], offset: &Vector3<f64>, t: &nalgebra::Matrix3<f64>) -> f64 {
    samples
        .iter()
        .map(|x| ((t * (Vector3::from(*x) - offset)).norm() - 1.0).powi(2))
        .sum()
}

/// `k`-fold cross-validation ([`FOLDS`], the blocks of
/// [`cross_validate`]) of the three models fitted with holding at
/// `threshold`; a model whose fit some training set refuses has no score.
pub fn cross_validate_held(samples: &[[f64; 3]], time: Option<&[f64]>, threshold: f64) -> CvReport {
    let n = samples.len();
    let (block, block_seconds, block_samples) = assign_blocks(n, time);
    let fold: Vec<usize> = block.iter().map(|b| b % FOLDS).collect();
    let part = |k: usize, inside: bool| -> Vec<[f64; 3]> {
        samples
            .iter()
            .zip(&fold)
            .filter(|(_, f)| (**f == k) == inside)
            .map(|(x, _)| *x)
            .collect()
    };
    let folds: Vec<(Samples, Samples)> = (0..FOLDS)
        .map(|k| (part(k, false), part(k, true)))
        .collect();
    let blocks = {
        let mut v = block.clone();
        v.dedup();
        v.len()
    };
    let scores = EllipsoidModel::ALL
        .iter()
        .map(|&model| {
            let (mut ss, mut count, mut ok) = (0.0, 0usize, true);
            let mut fold_rms = Vec::with_capacity(FOLDS);
            for (train, test) in &folds {
                if test.is_empty() {
                    fold_rms.push(None);
                    continue;
                }
                match fit_model_observable(train, model, threshold) {
                    Ok(f) => {
                        let s = rss(test, &f.fit.offset, &f.fit.matrix);
                        ss += s;
                        count += test.len();
                        fold_rms.push(Some((s / test.len() as f64).sqrt()));
                    }
                    Err(_) => {
                        ok = false;
                        fold_rms.push(None);
                    }
                }
            }
            let in_sample_rms = fit_model_observable(samples, model, threshold)
                .ok()
                .map(|f| (rss(samples, &f.fit.offset, &f.fit.matrix) / n.max(1) as f64).sqrt());
            ModelScore {
                model,
                cv_rms: (ok && count > 0).then(|| (ss / count as f64).sqrt()),
                fold_rms,
                in_sample_rms,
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

/// The evidence `auto` ranks by: the algebraic cross-validation, or, when
/// it does not score the models as fitted ([`needs_held_cv`]), the
/// cross-validation of the held fits.
pub fn cross_validate_as_fitted(
    samples: &[[f64; 3]],
    time: Option<&[f64]>,
    threshold: f64,
) -> CvReport {
    let cv = cross_validate(samples, time);
    if needs_held_cv(samples, &cv, threshold) {
        cross_validate_held(samples, time, threshold)
    } else {
        cv
    }
}
