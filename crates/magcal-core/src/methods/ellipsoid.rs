//! `sphere`, `diag`, `sym`: the ellipsoid-only models of
//! [`crate::fit::models`] as the pipeline runs them, with their step
//! report.

use crate::calibration::{Method, ParamValue, StepReport};
use crate::error::Result;
use crate::fit::models::EllipsoidModel;
use crate::fit::models::observability::fit_model_observable;
use crate::geometry::Axis;
use crate::methods::estimator::{Estimator, Outcome, closed_form_step};
use crate::methods::{Input, Options};

/// One ellipsoid-only model (`Method::Sphere`, `Method::Diag` or
/// `Method::Sym`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct EllipsoidMethod(pub(crate) Method);

impl Estimator for EllipsoidMethod {
    fn run(
        &self,
        input: &Input<'_>,
        labels: Option<&[Option<Axis>]>,
        opts: &Options,
    ) -> Result<Outcome> {
        let (mag, method) = (input.mag, self.0);
        let _ = labels;

        let model = match method {
            Method::Sphere => EllipsoidModel::Sphere,
            Method::Diag => EllipsoidModel::Diag,
            _ => EllipsoidModel::Sym,
        };
        let observed = fit_model_observable(mag, model, opts.selection.hold_threshold)?;
        let (fit, chosen) = (observed.fit.clone(), method);
        let steps = vec![StepReport {
            parameters: vec![
                (
                    "model".into(),
                    ParamValue::Scalar(fit.model.n_params() as f64),
                ),
                ("offset".into(), ParamValue::vector3(&fit.offset)),
                ("T".into(), ParamValue::matrix3(&fit.matrix)),
                ("residual_rms".into(), ParamValue::Scalar(fit.residual_rms)),
                ("bic".into(), ParamValue::Scalar(fit.bic)),
            ],
            iterations: fit.iterations,
            evaluations: fit.iterations,
            termination: Some(fit.termination),
            ..closed_form_step("ellipsoid_model", "eq. 4-8", Vec::new())
        }];
        // The condition of the full design (eq. 8), also where the 9-term
        // surface is not an ellipsoid (a held or smaller model was fitted).
        let rcond = crate::fit::fit_ellipsoid(mag).map_or_else(
            |_| {
                crate::fit::ellipsoid::EllipsoidAccumulator::from_slice_parallel(mag)
                    .map_or(0.0, |a| a.rcond())
            },
            |f| f.rcond,
        );
        let mut o = Outcome::new(fit.offset, fit.matrix, steps, None, None, rcond, chosen);
        o.shape = Some(observed.parameters);
        o.warnings.push(format!(
                "'{}' fits hard and soft iron only: the misalignment rotation is not observable from ellipsoid data alone (eq. 9) — record the three turns or log an accelerometer to get a trustworthy heading",
                chosen.as_str()
            ));
        Ok(o)
    }
}
