//! Refining an earlier calibration: the fit as a maximum a posteriori
//! (MAP) estimate with a prior calibration and its covariance
//! (methods.md, "Refining an earlier calibration").
//!
//! The parameters are those of the report, `θ = (x0, T)` in the order of
//! [`Covariance::OFFSET_MATRIX`]. The data-only fit of any method gives
//! `θ_d` with its covariance `Σ_d` (the method's Fisher covariance, or the
//! bootstrap's); the prior gives `θ_p` with `Σ_p`. The estimate minimises
//! the data's quadratic model plus the prior residual block,
//!
//! ```text
//! (θ − θ_d)ᵀ Σ_d⁻¹ (θ − θ_d) + (θ − θ_p)ᵀ Σ_p⁻¹ (θ − θ_p)
//! ```
//!
//! which is one Gauss–Newton step of the MAP problem from the data-only
//! optimum (where the data's gradient vanishes), taken in the covariance
//! form that needs no inverse of `Σ_d` (which may be singular, e.g. along
//! the scale):
//!
//! ```text
//! θ = θ_d + Σ_d (Σ_d + Σ_p)⁻¹ (θ_p − θ_d),   Σ = Σ_d − Σ_d (Σ_d + Σ_p)⁻¹ Σ_d
//! ```
//!
//! So a direction the recording determines well (small `Σ_d`, usually the
//! offset) follows the data, one it does not (large `Σ_d`: the shape along
//! a direction never visited) keeps the prior; `Σ_p → ∞` gives the plain
//! fit, `Σ_p → 0` the prior. Every method is refined this way, the linear
//! ones (`paper`, `full`) and the ellipsoid models as much as `mle` and
//! `accel`; a fit without a covariance (bootstrap runs 0) is refused.
//!
//! The overall scale of `T` is the output normalisation's choice, not a
//! property of the sensor, so the prior's matrix (and its covariance) is
//! first rescaled to the fit's `|det T|`; with the volume-preserving
//! normalisation the result is rescaled to `|det T| = 1` again.
//!
//! A prior without a covariance gets the stated default
//! [`DEFAULT_OFFSET_SIGMA`] × the field radius (input units) on each
//! offset component and [`DEFAULT_MATRIX_SIGMA`] × `|det T|^⅓` on each
//! matrix entry, independent.
//!
//! The report ([`PriorReport`]) gives, per parameter group, how far the
//! result is from the prior and from the data-only fit in prior standard
//! deviations: the Mahalanobis length `√(Δᵀ Σ_g⁺ Δ)` in the group's
//! prior covariance `Σ_g`. The groups: `offset` (3); for the matrix the
//! relative change `D = ΔT · T_p⁻¹` split into `scale_shape`, its
//! symmetric part without the overall scale (the trace, a gauge: 6 entries,
//! 5 independent), and `rotation`, its antisymmetric part (3, radians).

use nalgebra::{DMatrix, Matrix3, SMatrix, SVector, Vector3};

use crate::error::{Error, Result};
use crate::quality::{Covariance, Uncertainty};

/// Default prior σ of each offset component, as a fraction of the field
/// radius in input units (when the prior has no covariance).
pub const DEFAULT_OFFSET_SIGMA: f64 = 0.05;

/// Default prior σ of each matrix entry, as a fraction of `|det T|^⅓`
/// (when the prior has no covariance): 5 % of scale, about 3° of rotation.
pub const DEFAULT_MATRIX_SIGMA: f64 = 0.05;

type Vec12 = SVector<f64, 12>;
type Mat12 = SMatrix<f64, 12, 12>;

/// A prior calibration: `x_c = matrix · (x − offset)` with the covariance
/// of `(offset, matrix)` in [`Covariance::OFFSET_MATRIX`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct Prior {
    /// Offset, input units (the same sensor and units as the data).
    pub offset: Vector3<f64>,
    /// Correction matrix (any overall scale).
    pub matrix: Matrix3<f64>,
    /// Its 12 × 12 covariance (rows), `None` for the stated default.
    pub covariance: Option<Vec<Vec<f64>>>,
    /// Where it came from, for the report (`"cal.json"`, `"log"`).
    pub source: String,
}

impl Prior {
    /// A prior from a calibration and, when it has one, its
    /// `uncertainty.covariance`.
    pub fn from_calibration(cal: &crate::Calibration, source: &str) -> Self {
        Prior {
            offset: cal.offset,
            matrix: cal.matrix,
            covariance: cal
                .uncertainty
                .as_ref()
                .and_then(|u| u.covariance.as_ref())
                .map(|c| c.matrix.clone()),
            source: source.to_string(),
        }
    }
}

/// Options of the MAP refinement ([`crate::methods::Options::prior`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PriorOptions {
    /// The prior; `None` (the default) for the plain fit.
    pub prior: Option<Prior>,
}

/// How far one parameter group moved, in prior standard deviations.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PriorPull {
    /// `"offset"`, `"scale_shape"` or `"rotation"`.
    pub group: String,
    /// Independent parameters in the group (3, 5, 3).
    pub parameters: usize,
    /// The result's distance from the prior, prior σ.
    pub from_prior_sigma: f64,
    /// The data-only fit's distance from the prior, prior σ.
    pub data_from_prior_sigma: f64,
    /// How far the prior pulled the result from the data-only fit, prior σ.
    pub pull_sigma: f64,
}

/// The `prior` object of the calibration document.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PriorReport {
    /// Where the prior came from.
    pub source: String,
    /// `"prior"` (its own covariance) or `"default"` (the stated default).
    pub covariance: String,
    /// The prior's offset, input units.
    pub prior_offset: [f64; 3],
    /// The prior's matrix rescaled to the fit's `|det T|`, row-major.
    pub prior_matrix: [[f64; 3]; 3],
    /// The data-only fit's offset.
    pub data_offset: [f64; 3],
    /// The data-only fit's matrix, row-major.
    pub data_matrix: [[f64; 3]; 3],
    /// Per group: offset, scale_shape, rotation.
    pub groups: Vec<PriorPull>,
}

/// The MAP result: offset, matrix, posterior covariance, report.
pub(crate) struct MapResult {
    pub(crate) offset: Vector3<f64>,
    pub(crate) matrix: Matrix3<f64>,
    pub(crate) covariance: Mat12,
    pub(crate) report: PriorReport,
}

fn pack(offset: &Vector3<f64>, m: &Matrix3<f64>) -> Vec12 {
    Vec12::from_fn(|k, _| {
        if k < 3 {
            offset[k]
        } else {
            m[((k - 3) / 3, (k - 3) % 3)]
        }
    })
}

fn mat12(rows: &[Vec<f64>], what: &str) -> Result<Mat12> {
    if rows.len() != 12 || rows.iter().any(|r| r.len() != 12) {
        return Err(Error::InvalidArgument(format!(
            "{what}: the covariance must be 12 x 12 (offset then matrix, row-major)"
        )));
    }
    let m = Mat12::from_fn(|i, j| rows[i][j]);
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "{what}: the covariance is not finite"
        )));
    }
    Ok((m + m.transpose()) * 0.5)
}

/// `Σ` made positive definite if it is not: a floor of (1e-6 × the
/// parameter's reference size)² on the diagonal.
fn floored(s: &Mat12, radius: f64, scale: f64) -> Option<Mat12> {
    if s.cholesky().is_some() {
        return Some(*s);
    }
    let mut f = *s;
    for k in 0..12 {
        let r = if k < 3 { radius } else { scale };
        f[(k, k)] += (1e-6 * r).powi(2);
    }
    f.cholesky().map(|_| f)
}

/// The group map: `(Δx0, vec ΔT) ↦ (Δx0, sym(D), antisym(D))` with
/// `D = ΔT · T_p⁻¹`.
fn group_map(tp_inv: &Matrix3<f64>) -> Mat12 {
    // vec(D)[3a + b] = Σ_c ΔT[a, c] · tp_inv[c, b]
    let l = SMatrix::<f64, 9, 9>::from_fn(|row, col| {
        let (a, b) = (row / 3, row % 3);
        let (r, c) = (col / 3, col % 3);
        if r == a { tp_inv[(c, b)] } else { 0.0 }
    });
    let d = |a: usize, b: usize| l.row(3 * a + b).into_owned();
    let mut g = Mat12::zeros();
    for k in 0..3 {
        g[(k, k)] = 1.0;
    }
    // The overall scale (the trace) is a gauge, matched before the
    // comparison: the diagonal enters about its mean.
    let tr = (d(0, 0) + d(1, 1) + d(2, 2)) / 3.0;
    let rows = [
        d(0, 0) - tr,
        d(1, 1) - tr,
        d(2, 2) - tr,
        (d(0, 1) + d(1, 0)) * 0.5,
        (d(0, 2) + d(2, 0)) * 0.5,
        (d(1, 2) + d(2, 1)) * 0.5,
        (d(2, 1) - d(1, 2)) * 0.5,
        (d(0, 2) - d(2, 0)) * 0.5,
        (d(1, 0) - d(0, 1)) * 0.5,
    ];
    for (i, r) in rows.iter().enumerate() {
        for (j, v) in r.iter().enumerate() {
            g[(3 + i, 3 + j)] = *v;
        }
    }
    g
}

/// `√(Δᵀ Σ⁺ Δ)` of the sub-vector `range` (pseudo-inverse, relative
/// tolerance 1e-12).
fn mahalanobis(delta: &Vec12, cov: &Mat12, range: std::ops::Range<usize>) -> f64 {
    let n = range.len();
    let s = DMatrix::from_fn(n, n, |i, j| cov[(range.start + i, range.start + j)]);
    let v = nalgebra::DVector::from_fn(n, |i, _| delta[range.start + i]);
    let tol = 1e-12 * s.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    match s.pseudo_inverse(tol) {
        Ok(p) => (v.transpose() * p * &v)[(0, 0)].max(0.0).sqrt(),
        Err(_) => f64::NAN,
    }
}

/// The MAP estimate of the module documentation for the data-only fit
/// `(offset, matrix)` with its uncertainty, the field radius in input
/// units (for the default σ) and whether to rescale the result to
/// `|det T| = 1`.
///
/// # Errors
/// [`Error::InvalidArgument`] for a prior that is not finite, has a
/// singular matrix or a covariance that is not 12 × 12, finite and
/// positive semi-definite; [`Error::DataCondition`] when the fit has no
/// covariance to weigh against the prior.
pub(crate) fn refine(
    prior: &Prior,
    offset: &Vector3<f64>,
    matrix: &Matrix3<f64>,
    uncertainty: Option<&Uncertainty>,
    radius: f64,
    preserve_volume: bool,
) -> Result<MapResult> {
    let what = format!("the prior ({})", prior.source);
    if prior
        .offset
        .iter()
        .chain(prior.matrix.iter())
        .any(|v| !v.is_finite())
    {
        return Err(Error::InvalidArgument(format!("{what} is not finite")));
    }
    let (det_p, det_d) = (prior.matrix.determinant(), matrix.determinant());
    if !(det_p.abs() > 0.0) || prior.matrix.try_inverse().is_none() {
        return Err(Error::InvalidArgument(format!(
            "{what} has a singular matrix"
        )));
    }
    if det_p.signum() != det_d.signum() {
        return Err(Error::InvalidArgument(format!(
            "{what} and the fit disagree on the handedness of the matrix (determinants {det_p:.3e} and {det_d:.3e}): it is not a calibration of this sensor in these axes"
        )));
    }
    let scale = det_d.abs().cbrt();
    let k = scale / det_p.abs().cbrt();
    let mp = prior.matrix * k;
    let theta_p = pack(&prior.offset, &mp);
    let theta_d = pack(offset, matrix);
    let (sigma_p, basis) = match &prior.covariance {
        Some(rows) => {
            let mut s = mat12(rows, &what)?;
            for i in 0..12 {
                for j in 0..12 {
                    s[(i, j)] *= if i >= 3 { k } else { 1.0 } * if j >= 3 { k } else { 1.0 };
                }
            }
            let s = floored(&s, radius, scale).ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "{what}: the covariance is not positive semi-definite"
                ))
            })?;
            (s, "prior")
        }
        None => {
            let mut s = Mat12::zeros();
            for i in 0..12 {
                let sd = if i < 3 {
                    DEFAULT_OFFSET_SIGMA * radius
                } else {
                    DEFAULT_MATRIX_SIGMA * scale
                };
                s[(i, i)] = sd * sd;
            }
            if !(radius > 0.0 && radius.is_finite()) {
                return Err(Error::DataCondition(
                    "the field radius of the fit is not a positive number: no default prior σ"
                        .into(),
                ));
            }
            (s, "default")
        }
    };
    let Some(sigma_d) = uncertainty
        .and_then(|u| u.covariance.as_ref())
        .map(|c| mat12(&c.matrix, "the fit"))
        .transpose()?
    else {
        return Err(Error::DataCondition(
            "the fit has no covariance to weigh against the prior (no uncertainty: bootstrap runs 0?)".into(),
        ));
    };
    // The data's covariance may be singular (a bootstrap's along the
    // scale): a floor of (1e-6 × the parameter's size)² on its diagonal,
    // the resolution below which no calibration means anything, keeps
    // `Σ_d + Σ_p` well conditioned however sharp the prior.
    let mut sigma_d = sigma_d;
    for k in 0..12 {
        let r = if k < 3 { radius } else { scale };
        if r.is_finite() {
            sigma_d[(k, k)] += (1e-6 * r).powi(2);
        }
    }
    let chol = (sigma_d + sigma_p).cholesky().ok_or_else(|| {
        Error::DataCondition(
            "the fit's and the prior's covariances do not add up to a positive definite matrix"
                .into(),
        )
    })?;
    let x = chol.solve(&(theta_p - theta_d));
    let mut theta = theta_d + sigma_d * x;
    let post = sigma_d - sigma_d * chol.solve(&sigma_d);
    let mut post = (post + post.transpose()) * 0.5;
    let mut m = Matrix3::from_fn(|r, c| theta[3 + 3 * r + c]);
    if preserve_volume {
        let s = m.determinant().abs().powf(-1.0 / 3.0);
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::DataCondition(
                "the refined matrix is singular".into(),
            ));
        }
        m *= s;
        for i in 0..12 {
            for j in 0..12 {
                post[(i, j)] *= if i >= 3 { s } else { 1.0 } * if j >= 3 { s } else { 1.0 };
            }
        }
        theta = pack(&Vector3::new(theta[0], theta[1], theta[2]), &m);
    }
    let off = Vector3::new(theta[0], theta[1], theta[2]);
    let g = group_map(&mp.try_inverse().unwrap_or_else(Matrix3::identity));
    let cov_g = g * sigma_p * g.transpose();
    let gd = |a: &Vec12, b: &Vec12| g * (a - b);
    let (fp, dp, fd) = (
        gd(&theta, &theta_p),
        gd(&theta_d, &theta_p),
        gd(&theta, &theta_d),
    );
    let groups = [("offset", 0..3), ("scale_shape", 3..9), ("rotation", 9..12)]
        .into_iter()
        .map(|(name, r)| PriorPull {
            group: name.to_string(),
            parameters: if name == "scale_shape" { 5 } else { r.len() },
            from_prior_sigma: mahalanobis(&fp, &cov_g, r.clone()),
            data_from_prior_sigma: mahalanobis(&dp, &cov_g, r.clone()),
            pull_sigma: mahalanobis(&fd, &cov_g, r),
        })
        .collect();
    let rows = crate::calibration::matrix_rows;
    Ok(MapResult {
        offset: off,
        matrix: m,
        covariance: post,
        report: PriorReport {
            source: prior.source.clone(),
            covariance: basis.to_string(),
            prior_offset: prior.offset.into(),
            prior_matrix: rows(&mp),
            data_offset: (*offset).into(),
            data_matrix: rows(matrix),
            groups,
        },
    })
}

/// The uncertainty of the MAP result: the posterior covariance in place of
/// the fit's, with the standard errors from its diagonal (the noise, the
/// basis and the predicted heading error stay the data-only fit's: the
/// latter is then an upper bound).
pub(crate) fn posterior_uncertainty(u: &Uncertainty, post: &Mat12) -> Uncertainty {
    let mut u = u.clone();
    let sd = |k: usize| post[(k, k)].max(0.0).sqrt();
    u.offset_std = [sd(0), sd(1), sd(2)];
    u.matrix_std = [0, 1, 2].map(|r| [0, 1, 2].map(|c| sd(3 + 3 * r + c)));
    u.covariance = Some(Covariance::offset_matrix(&|i, j| post[(i, j)]));
    u
}
