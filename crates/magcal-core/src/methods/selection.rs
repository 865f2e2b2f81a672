//! Which ellipsoid model the data support, which of its parameters they
//! determine, and whether a heading method's assumptions hold — all from
//! out-of-sample evidence (issue 12, item 2; `model_selection` in the
//! JSON).
//!
//! - **Model choice** ([`rank`]): `sphere`, `diag`, `sym` by 5-fold
//!   cross-validation of the field-magnitude residual
//!   ([`crate::fit::cv`]), the simplest model within one standard error of
//!   the best first. It replaces the BIC, which counts parameters but not
//!   whether the coverage determines them: with 12 % of the sphere covered
//!   the 9-parameter ellipsoid wins the BIC by fitting the noise along the
//!   unvisited axis and loses out of sample.
//! - **Observability** ([`crate::fit::models::observability`]): a shape
//!   parameter whose Cramér–Rao σ exceeds
//!   [`SelectionOptions::hold_threshold`] (2 % on a scale) is held at
//!   identity, not estimated — by `sphere`, `diag` and `sym` whether run
//!   by name or chosen by `auto`.
//! - **Assumptions of the heading methods** (`accel`, `mle`, `full`,
//!   `paper`): their correction is an ellipsoid too, constrained by what
//!   they assume (vertical turns, a rigid misalignment); if its in-sample
//!   field-magnitude residual exceeds [`ASSUMPTION_RATIO`] times the best
//!   held-out residual of an unconstrained ellipsoid, the constraint costs
//!   more than noise and a warning says so. `auto` does **not** switch
//!   method on it: a smaller magnitude residual never buys back the
//!   heading that only the heading methods determine (the ellipsoid
//!   models are `auto`'s fallback when those refuse the data).

use nalgebra::{Matrix3, Vector3};

use crate::calibration::Method;
use crate::fit::cv::{CvReport, cross_validate, rank_models};
use crate::fit::models::EllipsoidModel;
use crate::fit::models::observability::{HOLD_THRESHOLD, ShapeParameter};

/// A heading method's in-sample residual above this many times the best
/// held-out ellipsoid residual is a warning (its assumptions cost more
/// than the noise; the held-out residual of the right model is itself
/// above the in-sample noise, so 1.5 leaves room for seed scatter).
pub const ASSUMPTION_RATIO: f64 = 1.5;

/// Options of the model selection ([`crate::methods::Options::selection`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SelectionOptions {
    /// Largest relative Cramér–Rao σ of a shape parameter that is
    /// estimated (default [`HOLD_THRESHOLD`], 2 %); `f64::INFINITY` holds
    /// nothing.
    pub hold_threshold: f64,
}

impl Default for SelectionOptions {
    fn default() -> Self {
        SelectionOptions {
            hold_threshold: HOLD_THRESHOLD,
        }
    }
}

/// A heading method's assumption check.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AssumptionCheck {
    /// The method's in-sample rms of the relative field-magnitude residual
    /// `|T_unit (x − x0)| − 1`, over the samples it kept.
    pub in_sample_rms: f64,
    /// The best held-out rms of an ellipsoid model on the same samples.
    pub best_cv_rms: f64,
    /// `in_sample_rms / best_cv_rms`.
    pub ratio: f64,
    /// `ratio ≤` [`ASSUMPTION_RATIO`].
    pub holds: bool,
}

/// The `model_selection` document.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ModelSelection {
    /// Cross-validation of the three ellipsoid models on the samples the
    /// method kept.
    pub cv: CvReport,
    /// `auto`'s ranking of the ellipsoid models (its fallback order), best
    /// first; absent for a method asked by name.
    pub ranking: Option<Vec<String>>,
    /// The evidence `ranking` was made from
    /// ([`crate::fit::cv_held::cross_validate_as_fitted`] on the samples
    /// the screening kept): the algebraic cross-validation, or, when the
    /// coverage leaves a shape parameter undetermined, that of the held
    /// fits — which `cv` (always algebraic) does not show. Absent for a
    /// method asked by name.
    pub ranking_cv: Option<CvReport>,
    /// How the ranking is made, in words.
    pub rule: String,
    /// The relative Cramér–Rao σ above which a shape parameter is held.
    pub hold_threshold: f64,
    /// The shape parameters of an ellipsoid model, determined or held
    /// (empty for the heading methods).
    pub parameters: Vec<ShapeParameter>,
    /// The names of the held parameters.
    pub held: Vec<String>,
    /// For a heading method: does its constrained ellipsoid explain the
    /// field magnitude as well as an ellipsoid predicts it out of sample?
    pub assumption_check: Option<AssumptionCheck>,
}

/// The rule of [`rank`], as reported.
pub const RULE: &str = "5-fold cross-validation (interleaved blocks, round-robin) of the field-magnitude residual: the simplest model within one standard error of the best held-out rms first; a shape parameter with a Cramér-Rao sigma above hold_threshold (relative to the scale) is held at identity";

fn method_of(m: EllipsoidModel) -> Method {
    match m {
        EllipsoidModel::Sphere => Method::Sphere,
        EllipsoidModel::Diag => Method::Diag,
        EllipsoidModel::Sym => Method::Sym,
    }
}

/// The ellipsoid models ranked by out-of-sample evidence, and the
/// evidence ([`rank_held`] at [`HOLD_THRESHOLD`]).
pub fn rank(mag: &[[f64; 3]], time: Option<&[f64]>) -> (Vec<Method>, CvReport) {
    rank_held(mag, time, HOLD_THRESHOLD)
}

/// The ellipsoid models ranked by the out-of-sample evidence of the
/// models as they are fitted with holding at `threshold`
/// ([`crate::fit::cv_held::cross_validate_as_fitted`]: the algebraic
/// cross-validation when it scores them, the held fits refitted per fold
/// when some parameter is held or some model undetermined), and the
/// evidence.
pub fn rank_held(
    mag: &[[f64; 3]],
    time: Option<&[f64]>,
    threshold: f64,
) -> (Vec<Method>, CvReport) {
    let cv = crate::fit::cv_held::cross_validate_as_fitted(mag, time, threshold);
    let ranked = rank_models(&cv).into_iter().map(method_of).collect();
    (ranked, cv)
}

/// The report of one calibration: the cross-validation on the kept
/// samples, the ellipsoid model's parameters, the heading method's
/// assumption check. Returns it and the warnings it raises.
pub fn report(
    method: Method,
    kept: &[[f64; 3]],
    kept_time: Option<&[f64]>,
    offset: &Vector3<f64>,
    t_unit: &Matrix3<f64>,
    parameters: Option<Vec<ShapeParameter>>,
    opts: &SelectionOptions,
) -> (ModelSelection, Vec<String>) {
    let cv = cross_validate(kept, kept_time);
    let mut warnings = Vec::new();
    let parameters = parameters.unwrap_or_default();
    let held: Vec<String> = parameters
        .iter()
        .filter(|p| p.held)
        .map(|p| p.name.clone())
        .collect();
    if !held.is_empty() {
        let why: Vec<String> = parameters
            .iter()
            .filter(|p| p.held)
            .map(|p| match p.cr_sigma {
                Some(s) if s.is_finite() => format!("{} ({:.1} %)", p.name, 100.0 * s),
                _ => format!("{} (undetermined)", p.name),
            })
            .collect();
        warnings.push(format!(
            "the samples do not determine {}: Cramér-Rao sigma above {:.0} % of the scale, held at identity instead of estimated — turn the device through more orientations to determine them",
            why.join(", "),
            100.0 * opts.hold_threshold
        ));
    }
    let heading = !matches!(method, Method::Sphere | Method::Diag | Method::Sym);
    let assumption_check = if heading {
        cv.best_cv_rms().filter(|b| *b > 0.0).map(|best| {
            let n = kept.len().max(1) as f64;
            let ss: f64 = kept
                .iter()
                .map(|x| {
                    let r = (t_unit * (Vector3::from(*x) - offset)).norm() - 1.0;
                    r * r
                })
                .sum();
            let in_sample_rms = (ss / n).sqrt();
            let ratio = in_sample_rms / best;
            AssumptionCheck {
                in_sample_rms,
                best_cv_rms: best,
                ratio,
                holds: ratio <= ASSUMPTION_RATIO,
            }
        })
    } else {
        None
    };
    if let Some(a) = &assumption_check
        && !a.holds
    {
        warnings.push(format!(
            "'{method}' explains the field magnitude worse ({:.2} % rms) than an unconstrained ellipsoid predicts held-out samples ({:.2} %): its assumptions (vertical turns, a rigid misalignment, an exact gravity) may not hold for this recording — the heading is still the one only this method determines",
            100.0 * a.in_sample_rms,
            100.0 * a.best_cv_rms
        ));
    }
    (
        ModelSelection {
            cv,
            ranking: None,
            ranking_cv: None,
            rule: RULE.into(),
            hold_threshold: opts.hold_threshold,
            parameters,
            held,
            assumption_check,
        },
        warnings,
    )
}
