//! Ellipsoid-only calibration models — hard and soft iron, nothing about
//! misalignment — and choosing between them by an information criterion.
//!
//! These are the three models MATLAB's `magcal` calls `"eye"`, `"diag"` and
//! `"sym"`. Each gives a correction `x_c = T (x − x0)` (paper eq. 3) with
//! `|T (x − x0)| ≈ 1` on the data, i.e. an ellipsoid
//! `(x − x0)ᵀ S (x − x0) = 1` with `S = TᵀT` (eq. 4–5):
//!
//! | model | `T` | parameters |
//! |---|---|---|
//! | [`EllipsoidModel::Sphere`] | `k·I` (hard iron only) | 3 + 1 = 4 |
//! | [`EllipsoidModel::Diag`] | diagonal (axis-aligned soft iron) | 3 + 3 = 6 |
//! | [`EllipsoidModel::Sym`] | symmetric, `T = S^(1/2)` | 3 + 6 = 9 |
//!
//! Since `T` is normalised so that the corrected field has unit length, the
//! radius (field strength) is the overall scale of `T` and adds no
//! parameter of its own (see [`EllipsoidModel::n_params`]). The ellipsoid
//! alone never reveals the misalignment rotation (eq. 9: any `D·T` with `D`
//! orthogonal fits as well); `Sym` picks the symmetric square root, the
//! choice that rotates the corrected data least.
//!
//! # Fitting: algebraic start, geometric refinement
//!
//! 1. **Algebraic fit** (linear least squares, algorithm.md §2). All three
//!    models are the design of eq. 7 with columns left out, in the same
//!    centred and scaled coordinates as [`fit_ellipsoid`], solved by the
//!    same column-pivoted QR and recovered by the same formulas:
//!    - `Sym` *is* [`fit_ellipsoid`] (9 unknowns), and `T = V √Λ Vᵀ` from
//!      `S = V Λ Vᵀ`;
//!    - `Diag` drops the three cross terms `2xy, 2xz, 2yz` (6 unknowns:
//!      `â11 − â33`, `â11 − â22`, the linear terms and the constant, with
//!      the trace normalisation `â11 + â22 + â33 = 1`);
//!    - `Sphere` also drops the two shape columns (4 unknowns): the row
//!      reduces to `|x|² = 2 c·x + d` with `c = x0` and
//!      `radius² = d + |c|²` (`c = 3/2 (e6, e7, e8)`, `d = 3 e9` in the
//!      normalised coordinates).
//! 2. **Geometric refinement.** Levenberg–Marquardt (analytic Jacobian, at
//!    most [`MAX_REFINE_ITERATIONS`] iterations, typically 3–7) over the
//!    model's own parameters — `(x0, k)`, `(x0, diag T)` or `(x0, the six
//!    entries of a symmetric T)` — minimising `Σ e_i²`, the radial
//!    distances defined below. Only steps that lower the sum are taken, so
//!    the result is never worse than the algebraic start; if the refined
//!    `T` is (numerically) singular or the sum did not go down, the
//!    algebraic solution is kept.
//!
//! # Comparing the models
//!
//! **Why refine before comparing.** The algebraic residuals are not
//! comparable between models: each design minimises a different algebraic
//! quantity (`|x|² − 2c·x − d` for the sphere, the trace-normalised
//! quadric for the ellipsoids), weighted differently over the data, and
//! none of them is the likelihood of a noise model. A geometric residual
//! has the *same* definition for all three, and the parameter sets are
//! nested (`k·I` ⊂ diagonal ⊂ symmetric), so the minimised sums obey
//! `RSS_sym ≤ RSS_diag ≤ RSS_sphere` and, for Gaussian noise,
//! `n ln(RSS/n)` is −2 log-likelihood up to a common constant:
//!
//! ```text
//! BIC = n ln(RSS/n) + k ln n,        AIC = n ln(RSS/n) + 2k
//! ```
//!
//! with `k` = [`EllipsoidModel::n_params`]. The noise variance is one more
//! parameter common to all three models and cancels in the comparison, so
//! it is not counted.
//!
//! **Which geometric residual.** The relative residual
//! `r_i = |T (x_i − x0)| − 1` is what [`ModelFit::residual_rms`] reports,
//! but it is *not* what is minimised or compared, because it is measured
//! in units of the fitted radius: a larger ellipsoid (smaller `T`) shrinks
//! every `r_i`. With samples all round the sphere an ellipsoid cannot grow
//! without missing them, but with partial coverage a model that does not
//! fit slides towards an ever larger ellipsoid whose flattish patch passes
//! through the data. Measured on the simulator's tumbling (3000 samples,
//! seed 2, 30 of 96 bins covered) with a sheared distortion, LM on `Σ r_i²`
//! for the diag model took `Σ r²` from 0.37 to 1e-5 — a residual rms of
//! 6e-5, far *below* the 1e-3 noise — with the offset running off to −264
//! field units after 2000 iterations; a BIC on `r` would have preferred
//! that degenerate fit to the correct sym one. The fit and the criteria use
//! instead the radial distance in input units,
//!
//! ```text
//! e_i = |d_i| − |d_i| / |T d_i| = R_i r_i,    d_i = x_i − x0,
//! ```
//!
//! where `R_i = |d_i| / |T d_i|` is the ellipsoid's radius along the ray
//! through `x_i`: the distance from the sample to the ellipsoid along the
//! ray from its centre, whose spread is the sensor noise whatever the
//! model's scale (for the mild eccentricities of magnetometers it is the
//! orthogonal distance to first order). On well-covered data `R_i` is
//! nearly constant and minimising `Σ e²` or `Σ r²` gives the same fit.
//! `RSS = Σ e_i² / s²` with `s` the rms distance of the samples from their
//! mean (the normalisation of [`fit_ellipsoid`], the same for all three
//! models), so the criteria are dimensionless; only differences between
//! models are meaningful.
//!
//! **Rounding floor.** `RSS/n` is floored at [`RMS_FLOOR`]² before the
//! logarithm: a model that fits to 1e-10 of the data's scale fits exactly,
//! and differences below that are rounding, not evidence. Without the
//! floor, noise-free data would be "explained better" by whichever model
//! happens to round more favourably.
//!
//! **Error rates.** Under the smaller model, `n ln(RSS_small/RSS_big)` is
//! about χ² with as many degrees of freedom as parameters added (measured
//! on 60 seeds of simulated tumbling, 3000 samples, noise 1e-3 of the
//! field: mean 2.1 for sphere → diag, 3.0 for diag → sym, and no wrong
//! choice in 120 selections). BIC prefers the bigger model when that
//! exceeds `Δk ln n` (16.0 and 24.0 at n = 3000), i.e. wrongly with
//! probability `e^(−8) ≈ 3e-4` (sphere data called diag) and ≈ 2e-5 (diag
//! data called sym).
//!
//! # Examples
//! ```
//! use magcal_core::fit::{EllipsoidModel, select_model};
//! // An axis-aligned ellipsoid with semi-axes 2, 3, 4 about (1, 0, -1).
//! let pts: Vec<[f64; 3]> = (0..600).map(|i| {
//!     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 600.0;
//!     let (t, r) = (i as f64 * 2.399963, (1.0 - z * z).sqrt());
//!     [1.0 + 2.0 * r * t.cos(), 3.0 * r * t.sin(), -1.0 + 4.0 * z]
//! }).collect();
//! let (best, all) = select_model(&pts)?;
//! assert_eq!(best.model, EllipsoidModel::Diag);
//! assert_eq!(all.len(), 3);
//! assert!((best.matrix[(2, 2)] - 0.25).abs() < 1e-9);
//! # Ok::<(), magcal_core::Error>(())
//! ```

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector3};

use crate::error::{Error, Result};
use crate::fit::ellipsoid::{EllipsoidFit, fit_columns, fit_ellipsoid};
use crate::optimize::Termination;
use crate::optimize::lm::{self, LeastSquares, LmOptions};

pub mod observability;

/// Rms radial distance, relative to the data's scale, below which a fit
/// counts as exact: `RSS/n` is floored at `RMS_FLOOR²` in the information
/// criteria (see the [module docs](self)).
pub const RMS_FLOOR: f64 = 1e-10;

/// Iteration cap of the geometric (Levenberg–Marquardt) refinement.
pub const MAX_REFINE_ITERATIONS: usize = 50;

/// Relative cost and step tolerance of the geometric refinement
/// ([`LmOptions::cost_tolerance`], [`LmOptions::step_tolerance`]).
pub const REFINE_TOLERANCE: f64 = 1e-12;

/// The step named in [`Error::NotConverged`] by the refinement.
const REFINE_STEP: &str = "the geometric ellipsoid refinement";

/// An ellipsoid-only calibration model (MATLAB `magcal`'s `eye`, `diag`,
/// `sym`).
///
/// # Examples
/// ```
/// use magcal_core::fit::EllipsoidModel;
/// assert_eq!(EllipsoidModel::Diag.as_str(), "diag");
/// assert_eq!(EllipsoidModel::ALL.map(|m| m.n_params()), [4, 6, 9]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum EllipsoidModel {
    /// Hard iron only: `T = k·I`, a sphere of radius `1/k` about `x0`.
    Sphere,
    /// Hard iron and axis-aligned soft iron: `T` diagonal.
    Diag,
    /// Hard iron and full soft iron: `T` symmetric, the symmetric square
    /// root `S^(1/2)` of the ellipsoid matrix.
    Sym,
}

impl EllipsoidModel {
    /// The three models, fewest parameters first.
    pub const ALL: [EllipsoidModel; 3] = [
        EllipsoidModel::Sphere,
        EllipsoidModel::Diag,
        EllipsoidModel::Sym,
    ];

    /// `"sphere"`, `"diag"` or `"sym"`.
    ///
    /// # Examples
    /// ```
    /// assert_eq!(magcal_core::fit::EllipsoidModel::Sphere.as_str(), "sphere");
    /// ```
    pub fn as_str(self) -> &'static str {
        match self {
            EllipsoidModel::Sphere => "sphere",
            EllipsoidModel::Diag => "diag",
            EllipsoidModel::Sym => "sym",
        }
    }

    /// Number of free parameters `k` of the model, as counted by the
    /// information criteria: the offset (3) plus the free entries of `T`
    /// — 4 (sphere), 6 (diag), 9 (sym).
    ///
    /// The radius adds nothing on top: `T` is normalised to a unit
    /// corrected field, so the field strength is the overall scale of `T`
    /// (`k = 1/radius` for the sphere) and already one of its entries. The
    /// noise variance, common to all three models, is not counted.
    ///
    /// # Examples
    /// ```
    /// assert_eq!(magcal_core::fit::EllipsoidModel::Sym.n_params(), 9);
    /// ```
    pub fn n_params(self) -> usize {
        3 + self.matrix_params()
    }

    fn matrix_params(self) -> usize {
        match self {
            EllipsoidModel::Sphere => 1,
            EllipsoidModel::Diag => 3,
            EllipsoidModel::Sym => 6,
        }
    }

    /// Columns of the eq. 7 design the algebraic fit keeps, and what the
    /// fit is called in a [`Error::TooFewSamples`].
    fn design(self) -> (&'static [usize], &'static str) {
        match self {
            EllipsoidModel::Sphere => (&[5, 6, 7, 8], "the sphere fit"),
            EllipsoidModel::Diag => (&[0, 1, 5, 6, 7, 8], "the axis-aligned ellipsoid fit"),
            EllipsoidModel::Sym => (&[0, 1, 2, 3, 4, 5, 6, 7, 8], "the ellipsoid fit"),
        }
    }

    /// Columns of the eq. 7 design the model keeps (cross-validation,
    /// [`crate::fit::cv`]).
    pub(crate) fn design_columns(self) -> &'static [usize] {
        self.design().0
    }

    /// Basis `E_j` of the model's matrices: `T = Σ θ_j E_j`.
    fn basis(self) -> Vec<Matrix3<f64>> {
        let e = |pairs: &[(usize, usize)]| {
            let mut m = Matrix3::zeros();
            for &(a, b) in pairs {
                m[(a, b)] = 1.0;
            }
            m
        };
        match self {
            EllipsoidModel::Sphere => vec![Matrix3::identity()],
            EllipsoidModel::Diag => vec![e(&[(0, 0)]), e(&[(1, 1)]), e(&[(2, 2)])],
            EllipsoidModel::Sym => vec![
                e(&[(0, 0)]),
                e(&[(1, 1)]),
                e(&[(2, 2)]),
                e(&[(0, 1), (1, 0)]),
                e(&[(0, 2), (2, 0)]),
                e(&[(1, 2), (2, 1)]),
            ],
        }
    }

    /// Coordinates `θ` of `t` in [`Self::basis`].
    fn coordinates(self, t: &Matrix3<f64>) -> Vec<f64> {
        match self {
            EllipsoidModel::Sphere => vec![t[(0, 0)]],
            EllipsoidModel::Diag => vec![t[(0, 0)], t[(1, 1)], t[(2, 2)]],
            EllipsoidModel::Sym => vec![
                t[(0, 0)],
                t[(1, 1)],
                t[(2, 2)],
                t[(0, 1)],
                t[(0, 2)],
                t[(1, 2)],
            ],
        }
    }
}

impl std::fmt::Display for EllipsoidModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One fitted [`EllipsoidModel`]: the correction `x_c = T (x − x0)` with
/// `|x_c| ≈ 1`, and how well it fits.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ModelFit {
    /// The model.
    pub model: EllipsoidModel,
    /// Hard-iron offset `x0`, input units.
    pub offset: Vector3<f64>,
    /// The correction `T` (`k·I`, diagonal or symmetric), normalised so that
    /// `|T (x − x0)| ≈ 1`; input units⁻¹.
    pub matrix: Matrix3<f64>,
    /// Rms of the relative residuals `|T (x_i − x0)| − 1` (relative to the
    /// field strength).
    pub residual_rms: f64,
    /// Rms of the radial distances `|d_i| − |d_i|/|T d_i|`,
    /// `d_i = x_i − x0`, from the samples to the ellipsoid, input units:
    /// the quantity the fit minimises and the criteria compare (see the
    /// [module docs](self)).
    pub radial_rms: f64,
    /// Samples used.
    pub n_samples: usize,
    /// Bayesian information criterion `n ln(RSS/n) + k ln n` of the
    /// radial distances (lower is better; see the [module docs](self) for
    /// `RSS`).
    pub bic: f64,
    /// Akaike information criterion `n ln(RSS/n) + 2k`.
    pub aic: f64,
    /// Iterations of the geometric refinement ([`crate::optimize::lm`]).
    pub iterations: usize,
    /// Why the geometric refinement stopped (always usable: a fit whose
    /// refinement did not converge is refused).
    pub termination: Termination,
}

/// Fits one ellipsoid-only model: algebraic least squares, then geometric
/// refinement of the radial distances `|d| − |d|/|T d|`, `d = x − x0`
/// (see the [module docs](self)).
///
/// # Errors
/// - [`Error::NonFiniteSample`] — a NaN or infinity, with its index;
/// - [`Error::TooFewSamples`] — fewer samples than the algebraic fit's
///   unknowns (4 sphere, 6 diag, 9 sym);
/// - [`Error::LinearData`], [`Error::PlanarData`] — samples near a line or
///   a plane (the checks of [`fit_ellipsoid`], thresholds
///   [`MIN_SPREAD_RATIO`](crate::fit::ellipsoid::MIN_SPREAD_RATIO));
/// - [`Error::RankDeficient`] — reciprocal condition number of the
///   normalised design below [`MIN_RCOND`](crate::fit::ellipsoid::MIN_RCOND) (e.g. two parallel circles
///   for `diag` and `sym`);
/// - [`Error::NotAnEllipsoid`] — the fitted quadric is not an ellipsoid
///   (a non-positive axis, or a negative radius² for the sphere);
/// - [`Error::NotConverged`] — the geometric
///   refinement did not converge in [`MAX_REFINE_ITERATIONS`] iterations
///   (or its cost is not finite at the algebraic start). A refinement that
///   stops at a numerical minimum ([`Termination::NoProgress`]) is
///   accepted; [`ModelFit::termination`] says how it stopped.
///
/// # Examples
/// ```
/// use magcal_core::fit::{EllipsoidModel, fit_model};
/// use nalgebra::Vector3;
/// // A sphere of radius 2 about (1, 2, 3).
/// let pts: Vec<[f64; 3]> = (0..500).map(|i| {
///     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 500.0;
///     let (t, r) = (i as f64 * 2.399963, (1.0 - z * z).sqrt());
///     [1.0 + 2.0 * r * t.cos(), 2.0 + 2.0 * r * t.sin(), 3.0 + 2.0 * z]
/// }).collect();
/// let fit = fit_model(&pts, EllipsoidModel::Sphere)?;
/// assert!((fit.offset - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-10);
/// assert!((fit.matrix[(0, 0)] - 0.5).abs() < 1e-12); // k = 1 / radius
/// assert!(fit.residual_rms < 1e-12);
///
/// assert!(matches!(
///     fit_model(&pts[..3], EllipsoidModel::Sphere),
///     Err(magcal_core::Error::TooFewSamples { got: 3, need: 4, .. })
/// ));
/// # Ok::<(), magcal_core::Error>(())
/// ```
pub fn fit_model(samples: &[[f64; 3]], model: EllipsoidModel) -> Result<ModelFit> {
    let (fit, t) = algebraic(samples, model)?;
    let (centre, scale) = (fit.centre, fit.scale);
    let v: Vec<Vector3<f64>> = samples
        .iter()
        .map(|x| (Vector3::from(*x) - centre) / scale)
        .collect();
    let x0n = (fit.offset - centre) / scale;
    let tn = t * scale;
    let (x0n, tn, rss, iterations, termination) = refine(model, &v, x0n, tn)?;
    let mut fit = finish(model, centre + x0n * scale, tn / scale, rss, v.len(), scale);
    fit.iterations = iterations;
    fit.termination = termination;
    Ok(fit)
}

/// Fits all three models and picks the one with the lowest BIC of the
/// radial distances (ties go to the model with fewer parameters).
///
/// Returns the best fit and every fit that succeeded, fewest parameters
/// first. A model whose fit is refused is left out (for example `sym` with
/// 5 samples), so the list can be shorter than three.
///
/// # Errors
/// If all three fits are refused, the `sym` fit's error (see
/// [`fit_model`]).
///
/// # Examples
/// ```
/// use magcal_core::fit::{EllipsoidModel, select_model};
/// use nalgebra::{Matrix3, Vector3};
/// // A sheared ellipsoid: only the full model fits it.
/// let c = Matrix3::new(1.0, 0.3, 0.0, 0.0, 1.1, 0.2, 0.1, 0.0, 0.9);
/// let pts: Vec<[f64; 3]> = (0..600).map(|i| {
///     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 600.0;
///     let (t, r) = (i as f64 * 2.399963, (1.0 - z * z).sqrt());
///     (c * Vector3::new(r * t.cos(), r * t.sin(), z)).into()
/// }).collect();
/// let (best, all) = select_model(&pts)?;
/// assert_eq!(best.model, EllipsoidModel::Sym);
/// assert_eq!(all.iter().map(|f| f.model).collect::<Vec<_>>(), EllipsoidModel::ALL);
/// // T is symmetric and TᵀT = S = C⁻ᵀC⁻¹.
/// let s = c.try_inverse().unwrap().transpose() * c.try_inverse().unwrap();
/// assert!((best.matrix - best.matrix.transpose()).norm() < 1e-12);
/// assert!((best.matrix.transpose() * best.matrix - s).norm() < 1e-9);
/// # Ok::<(), magcal_core::Error>(())
/// ```
pub fn select_model(samples: &[[f64; 3]]) -> Result<(ModelFit, Vec<ModelFit>)> {
    let mut fits = Vec::with_capacity(3);
    let mut last_err = None;
    for model in EllipsoidModel::ALL {
        match fit_model(samples, model) {
            Ok(f) => fits.push(f),
            Err(e) => last_err = Some(e),
        }
    }
    let mut best: Option<&ModelFit> = None;
    for f in &fits {
        // Strictly lower: a tie keeps the earlier (smaller) model.
        if best.is_none_or(|b| f.bic < b.bic) {
            best = Some(f);
        }
    }
    match best {
        Some(b) => Ok((b.clone(), fits)),
        // All failed: the last error is the sym fit's.
        None => Err(last_err.expect("three models were tried")),
    }
}

/// The algebraic fit of `model`: the eq. 7 design restricted to the
/// model's columns, and the model's `T` (raw units).
fn algebraic(xs: &[[f64; 3]], model: EllipsoidModel) -> Result<(EllipsoidFit, Matrix3<f64>)> {
    let fit = match model {
        EllipsoidModel::Sym => fit_ellipsoid(xs)?,
        EllipsoidModel::Sphere | EllipsoidModel::Diag => restricted_fit(xs, model)?,
    };
    let t = match model {
        EllipsoidModel::Sphere => Matrix3::identity() * (fit.s.trace() / 3.0).sqrt(),
        EllipsoidModel::Diag => Matrix3::from_diagonal(&fit.s.diagonal().map(f64::sqrt)),
        EllipsoidModel::Sym => {
            // recover() guarantees positive eigenvalues.
            let eig = SymmetricEigen::new(fit.s);
            let v = eig.eigenvectors;
            symmetrised(v * Matrix3::from_diagonal(&eig.eigenvalues.map(f64::sqrt)) * v.transpose())
        }
    };
    Ok((fit, t))
}

/// [`fit_ellipsoid`] with the design restricted to the model's columns
/// (the others are fixed at 0 in the solution handed to `recover`).
fn restricted_fit(xs: &[[f64; 3]], model: EllipsoidModel) -> Result<EllipsoidFit> {
    let (cols, what) = model.design();
    fit_columns(xs, cols, what)
}

/// The two residuals of one sample at `(x0, T)`: the radial distance
/// `e = |d| − |d|/|T d|` from the sample to the ellipsoid along the ray
/// from its centre (`d = x − x0`), in the units of `x`, and the relative
/// residual `r = |T d| − 1`.
fn residuals(x: &Vector3<f64>, x0: &Vector3<f64>, t: &Matrix3<f64>) -> (f64, f64) {
    let d = x - x0;
    let (a, b) = (d.norm(), (t * d).norm());
    let r = b - 1.0;
    // A sample at the centre is a smallest semi-axis away from the surface
    // (1/‖T‖ bounds it from below).
    let e = if b > 0.0 { a * r / b } else { -1.0 / t.norm() };
    (e, r)
}

/// `(Σ e_i², Σ r_i²)`, see [`residuals`].
fn sums(v: &[Vector3<f64>], x0: &Vector3<f64>, t: &Matrix3<f64>) -> (f64, f64) {
    v.iter().fold((0.0, 0.0), |(se, sr), x| {
        let (e, r) = residuals(x, x0, t);
        (se + e * e, sr + r * r)
    })
}

/// What the geometric refinement returns: `(x0, T)` in normalised
/// coordinates, their `(Σ e², Σ r²)`, the iterations and the termination.
type Refined = (Vector3<f64>, Matrix3<f64>, (f64, f64), usize, Termination);

/// Geometric refinement in normalised coordinates; returns the better of
/// the refined and the starting solution, with its `(Σ e², Σ r²)`, and the
/// solver's iterations and termination.
///
/// # Errors
/// [`Error::NotConverged`] (see [`lm_refine`]).
fn refine(
    model: EllipsoidModel,
    v: &[Vector3<f64>],
    x0: Vector3<f64>,
    t: Matrix3<f64>,
) -> Result<Refined> {
    let start = sums(v, &x0, &t);
    let basis = model.basis();
    let theta = model.coordinates(&t);
    let (x0r, tr, iterations, termination) = match model {
        EllipsoidModel::Sphere => lm_refine::<4>(v, &basis, x0, &theta)?,
        EllipsoidModel::Diag => lm_refine::<6>(v, &basis, x0, &theta)?,
        EllipsoidModel::Sym => lm_refine::<9>(v, &basis, x0, &theta)?,
    };
    // A refined T that is singular, or a refined cost not below the
    // start's (rounding), leaves the algebraic solution.
    if let Some(tr) = canonical(model, &tr) {
        let rss = sums(v, &x0r, &tr);
        if rss.0.is_finite() && rss.1.is_finite() && rss.0 < start.0 {
            return Ok((x0r, tr, rss, iterations, termination));
        }
    }
    Ok((x0, t, start, iterations, termination))
}

/// `(m + mᵀ)/2`: exactly symmetric (rounding in `V Λ Vᵀ` is not).
fn symmetrised(m: Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}

/// Puts a refined `T` in the model's canonical form without changing any
/// `|T d|`: positive diagonal for sphere and diag, the positive definite
/// `(T²)^(1/2)` for sym. `None` if `T` is (numerically) singular.
fn canonical(model: EllipsoidModel, t: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let out = match model {
        EllipsoidModel::Sphere | EllipsoidModel::Diag => {
            Matrix3::from_diagonal(&t.diagonal().map(f64::abs))
        }
        EllipsoidModel::Sym => {
            let eig = SymmetricEigen::new(symmetrised(*t));
            let v = eig.eigenvectors;
            symmetrised(v * Matrix3::from_diagonal(&eig.eigenvalues.map(f64::abs)) * v.transpose())
        }
    };
    let ev = SymmetricEigen::new(out).eigenvalues;
    let (lo, hi) = (ev.min(), ev.max());
    (out.iter().all(|x| x.is_finite()) && lo > 1e-12 * hi).then_some(out)
}

/// The geometric refinement as a least-squares problem of
/// [`crate::optimize::lm`]: the radial distances
/// `e_i = |d_i| − |d_i|/|T(p) d_i|`, `d_i = v_i − x0`, over
/// `p = (x0, θ)` with `T(p) = Σ θ_j basis_j` and `N = 3 + basis.len()`.
///
/// With `a = |d|`, `b = |T d|`, `u = T d / b`, the analytic Jacobian row is
/// `∂e/∂x0 = −(1 − 1/b) d/a − (a/b²) Tᵀu` and `∂e/∂θ_j = (a/b²) uᵀ E_j d`.
/// `JᵀJ` and `Jᵀe` are accumulated sample by sample (no m × N Jacobian is
/// stored); a sample at the centre (`a = 0` or `b = 0`) adds nothing.
struct Radial<'a, const N: usize> {
    v: &'a [Vector3<f64>],
    basis: &'a [Matrix3<f64>],
}

impl<const N: usize> Radial<'_, N> {
    fn matrix(&self, p: &SVector<f64, N>) -> Matrix3<f64> {
        self.basis
            .iter()
            .enumerate()
            .map(|(j, e)| e * p[3 + j])
            .sum::<Matrix3<f64>>()
    }
}

fn offset_of<const N: usize>(p: &SVector<f64, N>) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

impl<const N: usize> LeastSquares<N> for Radial<'_, N> {
    fn cost(&self, p: &SVector<f64, N>) -> f64 {
        sums(self.v, &offset_of(p), &self.matrix(p)).0
    }

    fn normal_equations(
        &self,
        p: &SVector<f64, N>,
        _free: &[bool; N],
    ) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
        let (x0p, t) = (offset_of(p), self.matrix(p));
        let mut h = SMatrix::<f64, N, N>::zeros();
        let mut g = SVector::<f64, N>::zeros();
        for x in self.v {
            let d = x - x0p;
            let y = t * d;
            let (a, b) = (d.norm(), y.norm());
            if !(a > 0.0 && b > 0.0) {
                continue;
            }
            let u = y / b;
            let c = a / (b * b);
            let mut row = SVector::<f64, N>::zeros();
            let dx0 = -(d * ((1.0 - 1.0 / b) / a)) - t.transpose() * u * c;
            row.fixed_rows_mut::<3>(0).copy_from(&dx0);
            for (j, e) in self.basis.iter().enumerate() {
                row[3 + j] = c * u.dot(&(e * d));
            }
            h += row * row.transpose();
            g += row * (a - a / b);
        }
        (h, g)
    }
}

/// The refinement's options: [`MAX_REFINE_ITERATIONS`], relative cost and
/// step tolerances [`REFINE_TOLERANCE`], and the shared damping policy.
fn refine_options() -> LmOptions {
    LmOptions {
        max_iterations: MAX_REFINE_ITERATIONS,
        cost_tolerance: REFINE_TOLERANCE,
        step_tolerance: REFINE_TOLERANCE,
        ..LmOptions::default()
    }
}

/// Runs the refinement ([`Radial`]) from `(x0, θ)`; returns the refined
/// `(x0, T)` and the solver's report.
///
/// # Errors
/// [`Error::NotConverged`] if the cost is not finite at the start or the
/// iteration cap is reached.
fn lm_refine<const N: usize>(
    v: &[Vector3<f64>],
    basis: &[Matrix3<f64>],
    x0: Vector3<f64>,
    theta: &[f64],
) -> Result<(Vector3<f64>, Matrix3<f64>, usize, Termination)> {
    debug_assert_eq!(basis.len() + 3, N);
    let problem = Radial::<N> { v, basis };
    let mut p = SVector::<f64, N>::zeros();
    p.fixed_rows_mut::<3>(0).copy_from(&x0);
    for (j, th) in theta.iter().enumerate() {
        p[3 + j] = *th;
    }
    let r = lm::minimize(&problem, p, &[true; N], &refine_options())?;
    if !r.termination.is_usable() {
        return Err(Error::NotConverged {
            step: REFINE_STEP,
            termination: r.termination,
            iterations: r.iterations,
            cost: r.cost,
        });
    }
    Ok((
        offset_of(&r.x),
        problem.matrix(&r.x),
        r.iterations,
        r.termination,
    ))
}

/// Assembles a [`ModelFit`]; `rss = (Σ e², Σ r²)` in the normalised
/// coordinates of data scale `scale`.
fn finish(
    model: EllipsoidModel,
    offset: Vector3<f64>,
    matrix: Matrix3<f64>,
    rss: (f64, f64),
    n: usize,
    scale: f64,
) -> ModelFit {
    let nf = n as f64;
    let k = model.n_params() as f64;
    let mse = rss.0 / nf;
    let log_term = nf * mse.max(RMS_FLOOR * RMS_FLOOR).ln();
    ModelFit {
        model,
        offset,
        matrix,
        residual_rms: (rss.1 / nf).sqrt(),
        radial_rms: mse.sqrt() * scale,
        n_samples: n,
        bic: log_term + k * nf.ln(),
        aic: log_term + 2.0 * k,
        iterations: 0,
        termination: Termination::CostTolerance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points `c · u + x0` for `n` unit vectors `u` spread over the sphere,
    /// with a deterministic pseudo-random radial and tangential
    /// perturbation of relative size `noise`.
    fn points(c: &Matrix3<f64>, x0: Vector3<f64>, n: usize, noise: f64) -> Vec<[f64; 3]> {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let t = i as f64 * 2.399963229728653;
                let r = (1.0 - z * z).sqrt();
                let u = Vector3::new(r * t.cos(), r * t.sin(), z);
                let w = Vector3::new(next(), next(), next()) * noise;
                (c * (u + w) + x0).into()
            })
            .collect()
    }

    #[test]
    fn restricted_designs_match_their_closed_forms() {
        // Sphere: |x|² = 2c·x + d with radius² = d + |c|², solved directly.
        let x0 = Vector3::new(3.0, -1.0, 2.0);
        let pts = points(&(Matrix3::identity() * 1.7), x0, 300, 0.01);
        let (fit, t) = algebraic(&pts, EllipsoidModel::Sphere).unwrap();
        let m = pts.len();
        let mut a = vec![0.0; m * 4];
        let b: Vec<f64> = pts
            .iter()
            .map(|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
            .collect();
        for (i, p) in pts.iter().enumerate() {
            for j in 0..3 {
                a[j * m + i] = 2.0 * p[j];
            }
            a[3 * m + i] = 1.0;
        }
        let sol = crate::linalg::lstsq::solve(&a, &b, m, 4).solution;
        let c = Vector3::new(sol[0], sol[1], sol[2]);
        let radius = (sol[3] + c.norm_squared()).sqrt();
        assert!((fit.offset - c).norm() < 1e-9, "{} vs {c}", fit.offset);
        assert!((1.0 / t[(0, 0)] - radius).abs() < 1e-9);
        assert!((t - Matrix3::identity() * t[(0, 0)]).norm() == 0.0);
        // Diag: S comes out exactly diagonal.
        let c = Matrix3::from_diagonal(&Vector3::new(2.0, 3.0, 4.0));
        let (fit, t) = algebraic(&points(&c, x0, 300, 0.01), EllipsoidModel::Diag).unwrap();
        assert_eq!(fit.s[(0, 1)], 0.0);
        assert_eq!(fit.s[(1, 2)], 0.0);
        assert!((t * t - fit.s).norm() < 1e-14 * fit.s.norm());
    }

    #[test]
    fn refinement_never_raises_the_geometric_cost() {
        let c = Matrix3::new(1.2, 0.1, 0.0, 0.0, 0.9, 0.05, 0.0, 0.0, 1.0) * 40.0;
        let x0 = Vector3::new(10.0, -5.0, 3.0);
        let pts = points(&c, x0, 800, 0.02);
        for model in EllipsoidModel::ALL {
            let (alg, t) = algebraic(&pts, model).unwrap();
            let v: Vec<Vector3<f64>> = pts
                .iter()
                .map(|p| (Vector3::from(*p) - alg.centre) / alg.scale)
                .collect();
            let at = |x0: &Vector3<f64>, t: &Matrix3<f64>| {
                sums(&v, &((x0 - alg.centre) / alg.scale), &(t * alg.scale))
            };
            let before = at(&alg.offset, &t);
            let fit = fit_model(&pts, model).unwrap();
            let after = at(&fit.offset, &fit.matrix);
            assert!(after.0 <= before.0, "{model}: {after:?} > {before:?}");
            assert!(fit.termination.is_usable(), "{:?}", fit.termination);
            assert!((1..MAX_REFINE_ITERATIONS).contains(&fit.iterations));
            let rms = (after.1 / pts.len() as f64).sqrt();
            assert!((rms - fit.residual_rms).abs() < 1e-12 * rms);
            if model == EllipsoidModel::Sym {
                // noise is visible: refinement must strictly improve on
                // the algebraic (biased) solution
                assert!(after.0 < before.0 * (1.0 - 1e-6), "{after:?} vs {before:?}");
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        // One LM step from a perturbed start must agree with the
        // Gauss–Newton step computed from a central-difference Jacobian.
        let c = Matrix3::new(1.1, 0.1, 0.0, 0.1, 0.9, 0.05, 0.0, 0.05, 1.0);
        let v: Vec<Vector3<f64>> = points(&c, Vector3::zeros(), 200, 0.05)
            .into_iter()
            .map(Vector3::from)
            .collect();
        let basis = EllipsoidModel::Sym.basis();
        let x0 = Vector3::new(0.05, -0.02, 0.03);
        let t = c.try_inverse().unwrap() * 1.02;
        let t = symmetrised(t);
        let theta = EllipsoidModel::Sym.coordinates(&t);
        let mut p = SVector::<f64, 9>::zeros();
        p.fixed_rows_mut::<3>(0).copy_from(&x0);
        for (j, th) in theta.iter().enumerate() {
            p[3 + j] = *th;
        }
        let eval = |p: &SVector<f64, 9>, x: &Vector3<f64>| {
            let t: Matrix3<f64> = basis.iter().enumerate().map(|(j, e)| e * p[3 + j]).sum();
            residuals(x, &Vector3::new(p[0], p[1], p[2]), &t).0
        };
        let tm: Matrix3<f64> = basis.iter().enumerate().map(|(j, e)| e * p[3 + j]).sum();
        for x in v.iter().take(20) {
            let d = x - x0;
            let y = tm * d;
            let (a, b) = (d.norm(), y.norm());
            let u = y / b;
            let cc = a / (b * b);
            let dx0 = -(d * ((1.0 - 1.0 / b) / a)) - tm.transpose() * u * cc;
            for k in 0..9 {
                let h = 1e-6;
                let mut pp = p;
                pp[k] += h;
                let mut pm = p;
                pm[k] -= h;
                let fd = (eval(&pp, x) - eval(&pm, x)) / (2.0 * h);
                let an = if k < 3 {
                    dx0[k]
                } else {
                    cc * u.dot(&(basis[k - 3] * d))
                };
                assert!((fd - an).abs() < 1e-7, "param {k}: {fd} vs {an}");
            }
        }
    }

    #[test]
    fn canonical_form_keeps_the_residuals() {
        let t = Matrix3::new(1.0, 0.2, 0.0, 0.2, -0.8, 0.1, 0.0, 0.1, 1.1);
        let c = canonical(EllipsoidModel::Sym, &t).unwrap();
        let d = Vector3::new(0.3, -1.2, 0.7);
        assert!(((t * d).norm() - (c * d).norm()).abs() < 1e-14);
        assert!(SymmetricEigen::new(c).eigenvalues.min() > 0.0);
        assert!(canonical(EllipsoidModel::Diag, &Matrix3::from_diagonal_element(0.0)).is_none());
    }

    #[test]
    fn bic_floor_makes_exact_fits_ties() {
        let (o, i) = (Vector3::zeros(), Matrix3::identity());
        let a = finish(EllipsoidModel::Sphere, o, i, (0.0, 0.0), 100, 1.0);
        let b = finish(EllipsoidModel::Sym, o, i, (1e-30, 1e-30), 100, 1.0);
        assert!(a.bic.is_finite() && a.bic < b.bic);
        assert!((b.bic - a.bic - 5.0 * 100f64.ln()).abs() < 1e-9);
        assert!((b.aic - a.aic - 10.0).abs() < 1e-9);
        // Above the floor, BIC follows n ln(RSS/n).
        let c = finish(EllipsoidModel::Sphere, o, i, (1e-4, 0.0), 100, 2.0);
        assert!((c.radial_rms - 2e-3).abs() < 1e-15);
        assert!((c.bic - (100.0 * 1e-6f64.ln() + 4.0 * 100f64.ln())).abs() < 1e-9);
    }
}
