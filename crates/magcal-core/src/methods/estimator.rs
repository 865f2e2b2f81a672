//! What every method implements ([`Estimator`]) and what it returns
//! ([`Outcome`]), with the step-report builders the methods share. The
//! pipeline ([`super::pipeline`]) does the rest: input checks, the robust
//! loop, the output scale, quality and uncertainty.

use nalgebra::{Matrix3, Vector3};

use crate::calibration::{Method, ParamValue, StepReport};
use crate::error::{Error, Result};
use crate::fit::EllipsoidFit;
use crate::geometry::{Axis, angles_from_rotation};
use crate::methods::{Input, Options};
use crate::quality::Uncertainty;

/// One calibration method: its run on (a subset of) the input, with its
/// own step reports. Each method's file implements it; `methods::run`
/// dispatches on [`Method`].
pub(crate) trait Estimator {
    /// Runs the method on `input` (`labels`: the given or detected turn
    /// labels, if any) with unit-field output.
    fn run(
        &self,
        input: &Input<'_>,
        labels: Option<&[Option<Axis>]>,
        opts: &Options,
    ) -> Result<Outcome>;
}

/// One method's raw result, before robust re-runs and reporting.
pub(crate) struct Outcome {
    pub(crate) offset: Vector3<f64>,
    pub(crate) t_unit: Matrix3<f64>,
    pub(crate) steps: Vec<StepReport>,
    pub(crate) inclination: Option<f64>,
    pub(crate) uncertainty: Option<Uncertainty>,
    pub(crate) rcond: f64,
    pub(crate) method: Method,
    pub(crate) warnings: Vec<String>,
    /// How the signs were settled (set by `accel`; the pipeline settles
    /// the turn methods').
    pub(crate) conventions: Option<crate::conventions::ConventionsReport>,
    /// The per-turn wobble (`mle` only).
    pub(crate) wobble: Option<crate::methods::mle::Wobble>,
    /// The shape parameters of an ellipsoid model, determined or held
    /// ([`crate::fit::models::observability`]).
    pub(crate) shape: Option<Vec<crate::fit::models::observability::ShapeParameter>>,
}

impl Outcome {
    /// An outcome with no warnings.
    pub(crate) fn new(
        offset: Vector3<f64>,
        t_unit: Matrix3<f64>,
        steps: Vec<StepReport>,
        inclination: Option<f64>,
        uncertainty: Option<Uncertainty>,
        rcond: f64,
        method: Method,
    ) -> Self {
        Outcome {
            offset,
            t_unit,
            steps,
            inclination,
            uncertainty,
            rcond,
            method,
            warnings: Vec::new(),
            conventions: None,
            wobble: None,
            shape: None,
        }
    }
}

/// The turn labels a turn-based method needs.
pub(crate) fn need_labels(labels: Option<&[Option<Axis>]>) -> Result<&[Option<Axis>]> {
    labels.ok_or(Error::MissingTurn { axis: Axis::Z })
}

/// The report of step 1 (the ellipsoid fit and its Cholesky factor).
pub(crate) fn ellipsoid_step(fit: &EllipsoidFit, u: &Matrix3<f64>) -> StepReport {
    StepReport {
        name: "ellipsoid",
        equations: "eq. 6-9",
        parameters: vec![
            ("offset".into(), ParamValue::vector3(&fit.offset)),
            ("S".into(), ParamValue::matrix3(&fit.s)),
            ("U".into(), ParamValue::matrix3(u)),
            ("rcond".into(), ParamValue::Scalar(fit.rcond)),
        ],
        j_before: None,
        j_after: None,
        iterations: 0,
        evaluations: 0,
        termination: None,
        gradient_norm: None,
    }
}

/// A step with no minimiser.
pub(crate) fn closed_form_step(
    name: &'static str,
    equations: &'static str,
    parameters: Vec<(String, ParamValue)>,
) -> StepReport {
    StepReport {
        name,
        equations,
        parameters,
        j_before: None,
        j_after: None,
        iterations: 0,
        evaluations: 0,
        termination: None,
        gradient_norm: None,
    }
}

/// The parameters of an alignment rotation.
pub(crate) fn rotation_params(r: &Matrix3<f64>) -> Vec<(String, ParamValue)> {
    let a = angles_from_rotation(r);
    vec![
        ("rotation".into(), ParamValue::matrix3(r)),
        (
            "angles_deg".into(),
            ParamValue::Vector(a.iter().map(|v| v.to_degrees()).collect()),
        ),
    ]
}
