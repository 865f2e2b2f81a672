//! Fit only what the data determine (issue 12, item 2): a shape parameter
//! of `diag` or `sym` whose Cramér–Rao σ exceeds [`HOLD_THRESHOLD`] is
//! held, not estimated.
//!
//! After the geometric fit ([`fit_model`]) the Cramér–Rao covariance of
//! the parameters is `σ² (JᵀJ)⁻¹`, with `J` the Jacobian of the radial
//! distances (the refinement's own, [`Radial`]) and `σ²` their residual
//! variance `Σ e² / (n − p)`. The σ of each shape parameter `θ_j` of `T`
//! (the diagonal entries and, for `sym`, the off-diagonal ones) is taken
//! relative to the mean diagonal entry `k̄` — the overall scale, so that
//! 2 % means a 2 % uncertain scale factor along an axis. A parameter
//! above [`HOLD_THRESHOLD`] is **held at identity**: a diagonal entry at
//! the mean of the determined diagonal entries, an off-diagonal one at 0;
//! the fit is refined again over the others (the same Levenberg–Marquardt
//! with those parameters fixed), and the check repeats until no
//! parameter is above the threshold (at most [`MAX_HOLD_ROUNDS`]). One
//! parameter is held per round, the worst first: correlated parameters
//! (a vertical scale and the vertical offset, say) share a large marginal
//! σ that shrinks for the others once one of them is held.
//!
//! With samples all round the sphere every σ is of order
//! `noise / √n` (1e-5 at 3000 samples and 1e-3 noise) and nothing is held;
//! a recording in level flight sees the vertical axis only through its
//! few degrees of roll and pitch, and its vertical scale and cross terms
//! are held instead of fitted to noise (an undetermined vertical scale
//! fitted anyway bends the corrected field's vertical component, which is
//! exactly what the heading needs).

use nalgebra::{DMatrix, Matrix3, SVector, SymmetricEigen, Vector3};

use super::{EllipsoidModel, ModelFit, Radial, finish, fit_model, offset_of, refine_options, sums};
use crate::error::{Error, Result};
use crate::optimize::lm::{self, LeastSquares};

/// Largest Cramér–Rao σ of a shape parameter, relative to the scale, that
/// counts as determined (2 %).
pub const HOLD_THRESHOLD: f64 = 0.02;

/// Hold–refit rounds at most.
pub const MAX_HOLD_ROUNDS: usize = 6;

/// One shape parameter of a fitted model and whether the data determined
/// it.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ShapeParameter {
    /// `"T_xx"`, `"T_yy"`, `"T_zz"`, `"T_xy"`, `"T_xz"`, `"T_yz"` (or `"k"`
    /// for the sphere's scale).
    pub name: String,
    /// Its value relative to the mean diagonal entry (1 or 0 = identity).
    pub value: f64,
    /// Its Cramér–Rao σ relative to the mean diagonal entry (when it was
    /// last free); `None` when it could not be computed or is not finite
    /// (the parameter is undetermined).
    pub cr_sigma: Option<f64>,
    /// Held at identity rather than estimated.
    pub held: bool,
}

/// A fit with only the determined parameters estimated.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservableFit {
    /// The fit (with the held parameters at identity).
    pub fit: ModelFit,
    /// Every shape parameter, determined or held.
    pub parameters: Vec<ShapeParameter>,
    /// The threshold used.
    pub threshold: f64,
}

impl ObservableFit {
    /// The names of the held parameters.
    pub fn held(&self) -> Vec<&str> {
        self.parameters
            .iter()
            .filter(|p| p.held)
            .map(|p| p.name.as_str())
            .collect()
    }
}

const NAMES: [&str; 6] = ["T_xx", "T_yy", "T_zz", "T_xy", "T_xz", "T_yz"];

/// [`fit_model`], then holds the shape parameters whose Cramér–Rao σ
/// (relative to the scale) exceeds `threshold` (see the
/// [module docs](self)). `threshold = ∞` holds nothing.
///
/// When the plain fit of `diag` or `sym` fails for lack of coverage
/// ([`Error::NotConverged`], [`Error::NotAnEllipsoid`],
/// [`Error::RankDeficient`]), the model starts from the sphere fit with
/// the parameters the samples do not determine held — the model then
/// fits what it can instead of refusing.
///
/// # Errors
/// As [`fit_model`]: also when the fallback from the sphere holds nothing
/// or fails (the plain fit's error). A refit with held parameters that
/// fails otherwise keeps the plain fit and reports nothing held.
///
/// # Examples
/// ```
/// use magcal_core::fit::EllipsoidModel;
/// use magcal_core::fit::models::observability::{HOLD_THRESHOLD, fit_model_observable};
/// // A level band (±2° about the horizontal): the vertical is barely seen.
/// let pts: Vec<[f64; 3]> = (0..2000).map(|i| {
///     let t = i as f64 * 0.031;
///     let el = 0.035 * (i as f64 * 0.0021).sin();
///     let w = 1.0 + 3e-3 * ((i * 7919 % 101) as f64 / 50.0 - 1.0);
///     [w * el.cos() * t.cos(), 1.1 * w * el.cos() * t.sin(), 0.9 * w * el.sin()]
/// }).collect();
/// let f = fit_model_observable(&pts, EllipsoidModel::Sym, HOLD_THRESHOLD)?;
/// assert!(f.held().contains(&"T_zz"), "{:?}", f.parameters);
/// assert!(!f.held().contains(&"T_xx"));
/// # Ok::<(), magcal_core::Error>(())
/// ```
pub fn fit_model_observable(
    samples: &[[f64; 3]],
    model: EllipsoidModel,
    threshold: f64,
) -> Result<ObservableFit> {
    // A model whose plain fit fails because the coverage leaves some of
    // its parameters undetermined starts from the sphere instead, with
    // those parameters held (the error stands when nothing can be held).
    let (fit, fallback) = match fit_model(samples, model) {
        Ok(f) => (f, None),
        Err(
            e @ (Error::NotConverged { .. }
            | Error::NotAnEllipsoid { .. }
            | Error::RankDeficient { .. }),
        ) if model != EllipsoidModel::Sphere => {
            let Ok(mut s) = fit_model(samples, EllipsoidModel::Sphere) else {
                return Err(e);
            };
            s.model = model;
            (s, Some(e))
        }
        Err(e) => return Err(e),
    };
    let n = samples.len() as f64;
    let mean = samples
        .iter()
        .map(|x| Vector3::from(*x))
        .sum::<Vector3<f64>>()
        / n;
    let scale = (samples
        .iter()
        .map(|x| (Vector3::from(*x) - mean).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt()
        .max(f64::MIN_POSITIVE);
    let v: Vec<Vector3<f64>> = samples
        .iter()
        .map(|x| (Vector3::from(*x) - mean) / scale)
        .collect();
    let out = match model {
        EllipsoidModel::Sphere => observe::<4>(model, fit, &v, mean, scale, threshold),
        EllipsoidModel::Diag => observe::<6>(model, fit, &v, mean, scale, threshold),
        EllipsoidModel::Sym => observe::<9>(model, fit, &v, mean, scale, threshold),
    };
    match (out, fallback) {
        (Ok(o), None) => Ok(o),
        (Ok(o), Some(_)) if o.parameters.iter().any(|p| p.held) => Ok(o),
        (_, Some(e)) => Err(e),
        (Err(e), None) => Err(e),
    }
}

/// Relative Cramér–Rao σ of the free parameters at `p` (`None` for the
/// others).
fn cr_sigmas<const N: usize>(
    problem: &Radial<'_, N>,
    p: &SVector<f64, N>,
    free: &[bool; N],
    kbar: f64,
) -> Vec<Option<f64>> {
    let cols: Vec<usize> = (0..N).filter(|&j| free[j]).collect();
    let (h, _) = problem.normal_equations(p, free);
    let sub = DMatrix::from_fn(cols.len(), cols.len(), |i, j| h[(cols[i], cols[j])]);
    let dof = problem.v.len().saturating_sub(cols.len()).max(1) as f64;
    let s2 = problem.cost(p) / dof;
    let eig = SymmetricEigen::new(sub);
    let lmax = eig.eigenvalues.max();
    let mut out = vec![None; N];
    for (i, &j) in cols.iter().enumerate() {
        let mut var = 0.0;
        for (k, &l) in eig.eigenvalues.iter().enumerate() {
            let vk = eig.eigenvectors[(i, k)];
            var += if l > 1e-14 * lmax {
                vk * vk / l
            } else if vk.abs() > 1e-8 {
                f64::INFINITY
            } else {
                0.0
            };
        }
        out[j] = Some((s2 * var).sqrt() / kbar);
    }
    out
}

fn observe<const N: usize>(
    model: EllipsoidModel,
    fit: ModelFit,
    v: &[Vector3<f64>],
    mean: Vector3<f64>,
    scale: f64,
    threshold: f64,
) -> Result<ObservableFit> {
    let basis = model.basis();
    let problem = Radial::<N> { v, basis: &basis };
    let x0n = (fit.offset - mean) / scale;
    let theta = model.coordinates(&(fit.matrix * scale));
    let mut p = SVector::<f64, N>::zeros();
    p.fixed_rows_mut::<3>(0).copy_from(&x0n);
    for (j, th) in theta.iter().enumerate() {
        p[3 + j] = *th;
    }
    let n_diag = if model == EllipsoidModel::Sphere {
        1
    } else {
        3
    };
    let kbar_of = |p: &SVector<f64, N>| {
        ((3..3 + n_diag).map(|j| p[j].abs()).sum::<f64>() / n_diag as f64).max(f64::MIN_POSITIVE)
    };
    let mut free = [true; N];
    let mut sigma = vec![None; N];
    let plain = |fit: ModelFit, sigma: &[Option<f64>], p: &SVector<f64, N>| {
        let kbar = kbar_of(p);
        ObservableFit {
            parameters: (3..N)
                .map(|j| ShapeParameter {
                    name: if model == EllipsoidModel::Sphere {
                        "k".into()
                    } else {
                        NAMES[j - 3].into()
                    },
                    value: p[j] / kbar,
                    // An infinite or NaN σ: undetermined (no number).
                    cr_sigma: sigma[j].filter(|s| s.is_finite()),
                    held: false,
                })
                .collect(),
            fit,
            threshold,
        }
    };
    let mut rounds = 0;
    loop {
        let kbar = kbar_of(&p);
        for (j, s) in cr_sigmas(&problem, &p, &free, kbar).into_iter().enumerate() {
            if s.is_some() {
                sigma[j] = s;
            }
        }
        // The sphere's one scale is never held: it is the field strength.
        // One at a time, the worst first: the σ of correlated parameters
        // shrink once one of them is held.
        let new: Vec<usize> = if model == EllipsoidModel::Sphere {
            Vec::new()
        } else {
            (3..N)
                .filter(|&j| free[j] && sigma[j].is_some_and(|s| s.is_nan() || s > threshold))
                .max_by(|&a, &b| {
                    let key = |j: usize| {
                        sigma[j].map_or(
                            f64::INFINITY,
                            |s| if s.is_nan() { f64::INFINITY } else { s },
                        )
                    };
                    key(a).total_cmp(&key(b))
                })
                .into_iter()
                .collect()
        };
        if new.is_empty() || rounds >= MAX_HOLD_ROUNDS {
            break;
        }
        rounds += 1;
        for &j in &new {
            free[j] = false;
        }
        let free_diag: Vec<f64> = (3..3 + n_diag).filter(|&j| free[j]).map(|j| p[j]).collect();
        let hold = if free_diag.is_empty() {
            kbar
        } else {
            free_diag.iter().sum::<f64>() / free_diag.len() as f64
        };
        for &j in &new {
            p[j] = if j < 3 + n_diag { hold } else { 0.0 };
        }
        match lm::minimize(&problem, p, &free, &refine_options()) {
            Ok(r) if r.termination.is_usable() => p = r.x,
            _ => return Ok(plain(fit, &sigma, &p)),
        }
    }
    if free.iter().all(|f| *f) {
        return Ok(plain(fit, &sigma, &p));
    }
    let t: Matrix3<f64> = problem.matrix(&p);
    let ev = SymmetricEigen::new((t + t.transpose()) * 0.5).eigenvalues;
    if !(ev.min() > 1e-12 * ev.max()) {
        return Ok(plain(fit, &sigma, &p));
    }
    let x0 = offset_of(&p);
    let rss = sums(v, &x0, &t);
    let mut held_fit = finish(model, mean + x0 * scale, t / scale, rss, v.len(), scale);
    held_fit.iterations = fit.iterations;
    held_fit.termination = fit.termination;
    let mut out = plain(held_fit, &sigma, &p);
    for (k, prm) in out.parameters.iter_mut().enumerate() {
        prm.held = !free[3 + k];
    }
    Ok(out)
}
