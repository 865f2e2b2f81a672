//! The paper's three-step method (Gainutdinova & Emaletdinova), exactly as
//! algorithm.md §2–4 restates it.
//!
//! 1. [`step1`] — least-squares ellipsoid (eq. 6–8), `S = UᵀU` by Cholesky
//!    (U upper), keep only `diag(U)`; scale factors normalised so the
//!    smallest is 1 (eq. 9–10 context).
//! 2. [`step2`] — misalignment angles θ1..θ3 minimising J (eq. 11) by the
//!    discrete Newton scheme (eq. 12), `M = R(θ) · diag(U)`,
//!    `R(θ) = Rz(θ3) Ry(θ2) Rx(θ1)`, from θ = 0.
//! 3. [`step3`] — the six non-orthogonality terms q_ij (eq. 14),
//!    `M = Q(q) · R(θ) · diag(U)`, from q = 0.
//!
//! The result is `T = k · Q R diag(U)` and `x0` (eq. 3), where `k` only sets
//! the output units ([`Normalization`]). J is evaluated on the data scaled
//! to the unit sphere, so its values are in units of (field strength)².

use nalgebra::{Const, Matrix3, SVector, Vector3};

use crate::calibration::{Calibration, Method, ParamValue, StepReport};
use crate::error::{Error, Result};
use crate::fit::{EllipsoidFit, Solver, fit_ellipsoid_with};
use crate::geometry::{Axis, Q_NAMES, non_orthogonality, rotation_from_angles};
use crate::linalg::cholesky_upper;
use crate::methods::functional::{FunctionalEvaluator, FunctionalForm, TurnSamples, functional};
use crate::optimize::{Abort, NewtonOptions, Objective, Report, minimize};

/// The overall scale of the output `x_c` (heading does not depend on it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Normalization {
    /// `|det T| = 1`: the corrected sphere has the volume of the raw
    /// ellipsoid, so `x_c` stays in the input's units.
    #[default]
    PreserveVolume,
    /// `|x_c| ≈ 1`.
    UnitField,
    /// `|x_c| ≈` the given local field strength (input units of choice).
    FieldStrength(f64),
}

/// Options of the paper's method.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperOptions {
    /// Range (as printed) or variance form of J.
    pub form: FunctionalForm,
    /// Options of the discrete Newton minimiser for steps 2 and 3.
    ///
    /// The default keeps the generic typical size 1 (so the Hessian's
    /// difference step is about 1.2e-4 rad, wide enough to average over the
    /// kinks that noise puts into the range form) and stops when ten
    /// iterations together lower J by less than 0.1 % of its value: on
    /// noisy data the range form is not smooth at its minimum and Newton
    /// then creeps along a kink for hundreds of iterations, changing the
    /// result by far less than its statistical uncertainty (see
    /// docs/algorithm.md for the measurement).
    pub newton: NewtonOptions,
    /// Output scale.
    pub normalization: Normalization,
    /// Ellipsoid solver for step 1 (default [`Solver::Auto`]: the normal
    /// equations of eq. 8, by QR when they are ill-conditioned).
    pub solver: Solver,
}

impl Default for PaperOptions {
    fn default() -> Self {
        PaperOptions {
            form: FunctionalForm::Range,
            newton: NewtonOptions {
                cost_tolerance: 1e-3,
                cost_window: 10,
                max_iterations: 500,
                ..NewtonOptions::default()
            },
            normalization: Normalization::PreserveVolume,
            solver: Solver::Auto,
        }
    }
}

/// Step 1's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Step1 {
    /// The ellipsoid (x0, S, u; eq. 6–8).
    pub fit: EllipsoidFit,
    /// Upper Cholesky factor, `S = UᵀU` (maps the ellipsoid to the unit
    /// sphere: `|U (x − x0)| = 1`).
    pub u: Matrix3<f64>,
    /// The paper's step-1 correction `diag(U)`.
    pub diag_u: Vector3<f64>,
    /// `diag(U)` normalised so that the smallest is exactly 1 (only the
    /// ratios matter for heading).
    pub scale_factors: Vector3<f64>,
}

/// Step 1: ellipsoid fit, Cholesky, diagonal scale factors.
///
/// # Errors
/// Any refusal of the ellipsoid fit ([`fit_ellipsoid`](crate::fit::fit_ellipsoid)).
///
/// # Examples
/// ```
/// use magcal_core::methods::paper::step1;
/// use magcal_core::fit::Solver;
/// let pts: Vec<[f64; 3]> = (0..600).map(|i| {
///     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 600.0;
///     let (t, r) = (i as f64 * 2.39996, (1.0 - z * z).sqrt());
///     [2.0 * r * t.cos() + 1.0, r * t.sin(), 0.5 * z]
/// }).collect();
/// let s1 = step1(&pts, Solver::Qr).unwrap();
/// // Semi-axes 2, 1, 0.5: diag(U) ∝ 1/semi-axis, the smallest is x's.
/// assert!((s1.scale_factors.x - 1.0).abs() < 1e-12);
/// assert!((s1.scale_factors.z - 4.0).abs() < 1e-9);
/// assert!((s1.diag_u.y / s1.diag_u.x - 2.0).abs() < 1e-9);
/// ```
pub fn step1(samples: &[[f64; 3]], solver: Solver) -> Result<Step1> {
    let fit = fit_ellipsoid_with(samples, solver)?;
    let u = cholesky_upper(&fit.s)?;
    let diag_u = u.diagonal();
    let scale_factors = diag_u / diag_u.min();
    Ok(Step1 {
        fit,
        u,
        diag_u,
        scale_factors,
    })
}

/// A Newton-fitted step: parameters, J before and after, the report.
#[derive(Debug, Clone, PartialEq)]
pub struct AngleStep<const N: usize> {
    /// The estimated parameters (θ in radians, or q).
    pub params: [f64; N],
    /// J before the step (parameters 0).
    pub j_before: f64,
    /// J after.
    pub j_after: f64,
    /// The minimiser's report.
    pub report: Report<Const<N>>,
}

struct StepObjective<'a, F: Fn(&[f64]) -> Matrix3<f64>> {
    j: FunctionalEvaluator<'a>,
    matrix: F,
}

impl<const N: usize, F: Fn(&[f64]) -> Matrix3<f64>> Objective<Const<N>> for StepObjective<'_, F> {
    fn value(&mut self, p: &SVector<f64, N>) -> std::result::Result<f64, Abort> {
        Ok(self.j.value(&(self.matrix)(p.as_slice())))
    }
}

fn newton_step<const N: usize>(
    step: &'static str,
    turns: &TurnSamples,
    opts: &PaperOptions,
    matrix: impl Fn(&[f64]) -> Matrix3<f64>,
) -> Result<AngleStep<N>> {
    let mut obj = StepObjective {
        j: FunctionalEvaluator::new(turns, opts.form),
        matrix,
    };
    let report = minimize(&mut obj, SVector::<f64, N>::zeros(), &opts.newton)?;
    if !report.termination.is_usable() {
        return Err(Error::NotConverged {
            step,
            termination: report.termination,
            iterations: report.iterations,
            cost: report.cost,
        });
    }
    Ok(AngleStep {
        params: report.x.into(),
        j_before: report.initial_cost,
        j_after: report.cost,
        report,
    })
}

/// Step 2: the misalignment angles θ (eq. 11–12), `M = R(θ) · D` where
/// `turns` already holds `D · (x − x0)` (D = diag(U) in the paper).
///
/// # Errors
/// [`Error::NotConverged`] if the minimiser hits its iteration cap.
pub fn step2(turns: &TurnSamples, opts: &PaperOptions) -> Result<AngleStep<3>> {
    newton_step("step 2 (misalignment angles)", turns, opts, |p| {
        rotation_from_angles([p[0], p[1], p[2]])
    })
}

/// Step 3: the non-orthogonality terms q (eq. 14), `M = Q(q) · R(θ) · D`.
///
/// # Errors
/// [`Error::NotConverged`] if the minimiser hits its iteration cap.
pub fn step3(turns: &TurnSamples, theta: [f64; 3], opts: &PaperOptions) -> Result<AngleStep<6>> {
    let r = rotation_from_angles(theta);
    newton_step("step 3 (non-orthogonality)", turns, opts, move |p| {
        non_orthogonality([p[0], p[1], p[2], p[3], p[4], p[5]]) * r
    })
}

/// Everything the three steps produced.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperResult {
    /// The calibration (`x_c = T (x − x0)`, `T = k · Q R diag(U)`).
    pub calibration: Calibration,
    /// Step 1.
    pub step1: Step1,
    /// Step 2 (θ in radians).
    pub step2: AngleStep<3>,
    /// Step 3 (q in `Q_NAMES` order).
    pub step3: AngleStep<6>,
    /// The rotation `R(θ)`.
    pub rotation: Matrix3<f64>,
    /// The matrix `Q(q)`.
    pub non_orthogonality: Matrix3<f64>,
}

/// The whole method with every intermediate result.
///
/// # Errors
/// Any refusal of step 1; [`Error::LabelCount`], [`Error::MissingTurn`],
/// [`Error::TurnTooShort`], [`Error::IncompleteTurn`] for the turns;
/// [`Error::NotConverged`] from steps 2 and 3.
pub fn calibrate_detailed(
    samples: &[[f64; 3]],
    labels: &[Option<Axis>],
    opts: &PaperOptions,
) -> Result<PaperResult> {
    if labels.len() != samples.len() {
        return Err(Error::LabelCount {
            got: labels.len(),
            samples: samples.len(),
        });
    }
    let s1 = step1(samples, opts.solver)?;
    let d = Matrix3::from_diagonal(&s1.diag_u);
    let turns = TurnSamples::new(samples, labels, &s1.fit.offset, &d)?;
    let s2 = step2(&turns, opts)?;
    let rotation = rotation_from_angles(s2.params);
    let s3 = step3(&turns, s2.params, opts)?;
    let q = non_orthogonality(s3.params);
    let t_unit = q * rotation * d;
    let k = match opts.normalization {
        Normalization::UnitField => 1.0,
        Normalization::FieldStrength(f) => f,
        Normalization::PreserveVolume => t_unit.determinant().abs().powf(-1.0 / 3.0),
    };
    if !(k.is_finite() && k > 0.0) {
        let msg = format!("the output scale must be a positive number, got {k}");
        // A field strength is the caller's; the volume-preserving scale
        // comes from the data (a singular fitted correction).
        return Err(match opts.normalization {
            Normalization::FieldStrength(_) => Error::InvalidArgument(msg),
            _ => Error::DataCondition(msg),
        });
    }
    let matrix = t_unit * k;

    let fit = &s1.fit;
    let j1 = functional(&Matrix3::identity(), &turns, opts.form);
    let steps = vec![
        StepReport {
            name: "ellipsoid",
            equations: "eq. 6-10",
            parameters: vec![
                ("offset".into(), ParamValue::vector3(&fit.offset)),
                ("S".into(), ParamValue::matrix3(&fit.s)),
                ("u".into(), ParamValue::Scalar(fit.u)),
                ("U".into(), ParamValue::matrix3(&s1.u)),
                ("diag_U".into(), ParamValue::vector3(&s1.diag_u)),
                (
                    "scale_factors".into(),
                    ParamValue::vector3(&s1.scale_factors),
                ),
                ("rcond".into(), ParamValue::Scalar(fit.rcond)),
            ],
            j_before: None,
            j_after: Some(j1),
            iterations: 0,
            evaluations: 0,
            termination: None,
            gradient_norm: None,
        },
        StepReport {
            name: "misalignment",
            equations: "eq. 11-12",
            parameters: vec![
                ("theta_rad".into(), ParamValue::Vector(s2.params.to_vec())),
                (
                    "theta_deg".into(),
                    ParamValue::Vector(s2.params.iter().map(|t| t.to_degrees()).collect()),
                ),
            ],
            j_before: Some(s2.j_before),
            j_after: Some(s2.j_after),
            iterations: s2.report.iterations,
            evaluations: s2.report.evaluations,
            termination: Some(s2.report.termination),
            gradient_norm: Some(s2.report.gradient_norm),
        },
        StepReport {
            name: "non_orthogonality",
            equations: "eq. 11, 14",
            parameters: Q_NAMES
                .iter()
                .zip(s3.params)
                .map(|(n, v)| (n.to_string(), ParamValue::Scalar(v)))
                .collect(),
            j_before: Some(s3.j_before),
            j_after: Some(s3.j_after),
            iterations: s3.report.iterations,
            evaluations: s3.report.evaluations,
            termination: Some(s3.report.termination),
            gradient_norm: Some(s3.report.gradient_norm),
        },
    ];
    let mut calibration = Calibration::new(Method::Paper, fit.offset, matrix);
    calibration.n_samples = samples.len();
    calibration.steps = steps;
    Ok(PaperResult {
        calibration,
        step1: s1,
        step2: s2,
        step3: s3,
        rotation,
        non_orthogonality: q,
    })
}

/// The paper's three-step calibration.
///
/// `labels[i]` says which turn sample `i` belongs to (`None`: not part of
/// a turn; such samples still enter the ellipsoid fit).
///
/// # Errors
/// As [`calibrate_detailed`].
///
/// # Examples
/// ```
/// # #[cfg(feature = "simulate")] {
/// use magcal_core::methods::paper::{PaperOptions, calibrate};
/// use magcal_core::simulate::{SimConfig, simulate};
/// let sim = simulate(&SimConfig::paper_protocol(7)).unwrap();
/// let cal = calibrate(&sim.mag, &sim.turns, &PaperOptions::default()).unwrap();
/// assert_eq!(cal.steps.len(), 3);
/// assert!(sim.truth.heading_error_deg(&cal.offset, &cal.matrix) < 1.0);
/// # }
/// ```
pub fn calibrate(
    samples: &[[f64; 3]],
    labels: &[Option<Axis>],
    opts: &PaperOptions,
) -> Result<Calibration> {
    calibrate_detailed(samples, labels, opts).map(|r| r.calibration)
}

use crate::methods::estimator::{Estimator, Outcome, need_labels};
use crate::methods::{Input, Options};
/// `paper` as the pipeline runs it: the unit-field three steps, their
/// step reports as [`calibrate_detailed`] writes them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PaperMethod;

impl Estimator for PaperMethod {
    fn run(
        &self,
        input: &Input<'_>,
        labels: Option<&[Option<Axis>]>,
        opts: &Options,
    ) -> Result<Outcome> {
        let mag = input.mag;
        let labels = need_labels(labels)?;
        let mut p = opts.paper.clone();
        p.normalization = Normalization::UnitField;
        // The paper's steps find small misalignments only: sensor axes a
        // signed permutation away from the body's (swapped or negated
        // axes, a sensor mounted turned) are remapped first, by the
        // nearest proper signed permutation to the closed-form alignment
        // (full), and the correction composed back: T = T̃ P, x0 = Pᵀ x̃0.
        // The pipeline then settles the signs as for every turn method.
        let perm = crate::methods::full::run_full(mag, labels)
            .ok()
            .map(|(_, _, a)| crate::conventions::nearest_signed_permutation(&a.rotation, Some(1.0)))
            .filter(|pm| *pm != Matrix3::identity());
        let Some(pm) = perm else {
            let r = calibrate_detailed(mag, labels, &p)?;
            return Ok(Outcome::new(
                r.calibration.offset,
                r.calibration.matrix,
                r.calibration.steps,
                None,
                None,
                r.step1.fit.rcond,
                Method::Paper,
            ));
        };
        let remapped: Vec<[f64; 3]> = mag
            .iter()
            .map(|x| {
                let v = pm * Vector3::from(*x);
                [v.x, v.y, v.z]
            })
            .collect();
        let r = calibrate_detailed(&remapped, labels, &p)?;
        let mut o = Outcome::new(
            pm.transpose() * r.calibration.offset,
            r.calibration.matrix * pm,
            r.calibration.steps,
            None,
            None,
            r.step1.fit.rcond,
            Method::Paper,
        );
        o.warnings.push(format!(
            "the sensor axes are far from the body axes ({}): the paper's steps ran on the axes remapped that way, and the correction includes the remapping",
            crate::conventions::permutation_words(&pm)
        ));
        Ok(o)
    }
}
