//! The predicted heading error that covers what the data show and what the
//! method assumes (the JSON's `heading_error`).
//!
//! The method's own uncertainty (`mle`'s Fisher information, or a
//! bootstrap of the method) is a statement about the **noise** only. This
//! module adds what the noise model leaves out:
//!
//! - **Turn tilt** (turn-only methods `paper`, `full`, `mle`): each turn is
//!   assumed to be about an axis held exactly vertical. A constant tilt
//!   `δ_k` of turn `k` (a 2-vector perpendicular to the held axis) biases
//!   the alignment. The bias is propagated through the method itself: the
//!   fitted model `x = C b + x0` is taken as the truth, the model points of
//!   turn `k` are rotated so that the turn is about `e_k + δ_k`, the method
//!   is re-run on these noise-free data, and the error of its answer
//!   against the model is recorded — once unperturbed and once per tilt
//!   component at [`PROBE_DEG`], which gives the linear sensitivity `J` of
//!   every error (heading over a level turn, 3-D angle over the sphere of
//!   attitudes) to the six tilt components. With an accelerometer the tilt
//!   vector of every turn is measured (the mean direction of gravity in the
//!   body frame over the turn: constant for a constant tilt) and the bias
//!   is `J δ`; without one, each turn is allowed a tilt of
//!   [`PredictionOptions::turn_tilt_deg`] in a direction not known, and the
//!   predicted mean square is the average over that direction,
//!   `Σ_k τ² (|J_k1|² + |J_k2|²) / 2`.
//! - **Residual widening**: the noise part is computed for the larger of the
//!   method's noise σ and the robust σ of the residuals about the method's
//!   own model (the sphere, and for turn-only methods the constant vertical
//!   component of each turn): a residual larger than the noise model
//!   explains widens the prediction by the ratio. The noise itself is
//!   estimated independently of any fit, from the third differences of the
//!   raw samples (`x_{i+3} − 3x_{i+2} + 3x_{i+1} − x_i`, variance `20 σ²`,
//!   robust to spikes); a residual above 1.5× that noise is reported in a
//!   warning.
//! - **Two measures**: the rms heading error over a level full turn (the
//!   project's metric) and the rms 3-D angle between the corrected field
//!   and the true one over all attitudes (uniform on the sphere), which
//!   also sees an error of the z row that a level turn cannot.
//!
//! - **Shape** (`paper` only): its `diag(U)` and non-orthogonality need not
//!   map the samples onto a sphere (strong soft iron); the error of its
//!   correction against the unconstrained ellipsoid's, turned by the
//!   nearest rotation, is added.
//!
//! The total is `√((w · noise)² + tilt² + shape²)` in each measure. Heading is not
//! observable for `sphere`, `diag`, `sym`: the prediction is `None` and a
//! warning says so.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::calibration::Method;
use crate::error::{Error, Result};
use crate::geometry::{Axis, heading, rot_z, wrap_angle};
use crate::quality::Uncertainty;
use crate::stats::robust_sigma;

/// Default [`PredictionOptions::turn_tilt_deg`]: 1°, for hand-held turns
/// with the device resting on a table (docs/methods.md, "Predicted heading
/// error").
pub const DEFAULT_TURN_TILT_DEG: f64 = 1.0;

/// Largest [`PredictionOptions::turn_tilt_deg`] accepted: beyond it the
/// linearised propagation means little and the turn-only methods should
/// not be used.
pub const MAX_TURN_TILT_DEG: f64 = 20.0;

/// Tilt of each probe re-run of the propagation, degrees.
pub const PROBE_DEG: f64 = 0.5;

/// Points of the sphere of attitudes of the 3-D measure.
pub const SPHERE_POINTS: usize = 400;

/// Headings of the level-turn measure.
const LEVEL_POINTS: usize = 360;

/// Ratio of the residual σ to the noise σ above which a warning says the
/// model does not explain the data.
pub const RESIDUAL_WARNING_RATIO: f64 = 1.5;

/// Options of the heading-error prediction (`Options::prediction`).
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionOptions {
    /// The tilt allowed for each turn's axis from the vertical, degrees,
    /// when no accelerometer measures it (turn-only methods; CLI
    /// `--turn-tilt`). Default [`DEFAULT_TURN_TILT_DEG`]; a turntable
    /// user passes e.g. 0.05.
    pub turn_tilt_deg: f64,
}

impl Default for PredictionOptions {
    fn default() -> Self {
        PredictionOptions {
            turn_tilt_deg: DEFAULT_TURN_TILT_DEG,
        }
    }
}

impl PredictionOptions {
    /// Checks `turn_tilt_deg` is finite and in `[0, MAX_TURN_TILT_DEG]`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the option.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::methods::heading_error::PredictionOptions;
    /// assert!(PredictionOptions::default().validate().is_ok());
    /// assert!(PredictionOptions { turn_tilt_deg: -1.0 }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        let t = self.turn_tilt_deg;
        if !(t.is_finite() && (0.0..=MAX_TURN_TILT_DEG).contains(&t)) {
            return Err(Error::InvalidArgument(format!(
                "turn_tilt must be a number of degrees in [0, {MAX_TURN_TILT_DEG}], got {t}"
            )));
        }
        Ok(())
    }
}

/// One part of the predicted error in the two measures, degrees rms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ErrorPart {
    /// Rms heading error over a level full turn, degrees.
    pub level_turn_deg: f64,
    /// Rms 3-D angle between the corrected and the true field over all
    /// attitudes, degrees.
    pub all_attitudes_deg: f64,
}

/// The tilt of one turn used by the prediction.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TurnTilt {
    /// The turn's axis.
    pub axis: Axis,
    /// Tilt of the turn's axis from the vertical, degrees (measured) or
    /// the allowance.
    pub tilt_deg: f64,
    /// `"accelerometer"` (measured: the mean direction of gravity over the
    /// turn) or `"allowance"` (`turn_tilt`, direction unknown).
    pub source: String,
}

/// The predicted heading error with its breakdown (the JSON's
/// `heading_error`).
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct HeadingErrorReport {
    /// `false` when the method does not determine the heading (`sphere`,
    /// `diag`, `sym`): every prediction below is then `None`.
    pub observable: bool,
    /// Predicted rms heading error over a level full turn, degrees (1σ):
    /// noise (widened) and tilt together.
    pub level_turn_deg: Option<f64>,
    /// Predicted rms 3-D angle between the corrected and the true field
    /// over all attitudes, degrees (1σ): noise (widened) and tilt together.
    pub all_attitudes_deg: Option<f64>,
    /// The noise part, before widening (from the method's own uncertainty:
    /// the covariance of offset and matrix).
    pub noise: Option<ErrorPart>,
    /// The factor (≥ 1) the noise part is widened by: the residual σ over
    /// the method's noise σ, when larger.
    pub widening: f64,
    /// The part due to the tilt of the turns (zero for methods that assume
    /// no vertical turn axis: `accel`).
    pub tilt: Option<ErrorPart>,
    /// The part due to the method's correction not mapping the samples
    /// onto a sphere (`paper` only, whose `diag(U)` and non-orthogonality
    /// need not): its error against the unconstrained ellipsoid's
    /// correction turned by the nearest rotation; `None` for the others.
    #[cfg_attr(feature = "serde", serde(default))]
    pub shape: Option<ErrorPart>,
    /// Noise σ per component from the third differences of the raw samples
    /// (independent of any fit), input units; `None` for fewer than 8
    /// samples.
    pub sigma_differences: Option<f64>,
    /// Robust σ of the residuals about the general model (the
    /// unconstrained ellipsoid, and each turn's best plane), input units.
    pub sigma_residual: f64,
    /// The noise σ the method's own uncertainty used, input units.
    pub sigma_method: Option<f64>,
    /// The tilt used for each turn (empty when the method assumes no
    /// vertical turns).
    pub turn_tilts: Vec<TurnTilt>,
    /// What the prediction assumes, in words.
    pub assumptions: Vec<String>,
}

/// A method re-run on synthetic data: samples in, unit-field
/// `(offset, t_unit)` out.
pub type Refit<'a> = dyn Fn(&[[f64; 3]]) -> Result<(Vector3<f64>, Matrix3<f64>)> + 'a;

/// Everything [`predict`] needs about one calibration.
pub struct PredictionInput<'a> {
    /// The method that ran.
    pub method: Method,
    /// All input samples, in their original order (for the noise from
    /// differences).
    pub all_mag: &'a [[f64; 3]],
    /// The samples the method kept.
    pub mag: &'a [[f64; 3]],
    /// Turn labels of the kept samples (given or detected).
    pub labels: Option<&'a [Option<Axis>]>,
    /// Accelerometer of the kept samples.
    pub accel: Option<&'a [[f64; 3]]>,
    /// Offset.
    pub offset: Vector3<f64>,
    /// Unit-field correction.
    pub t_unit: Matrix3<f64>,
    /// Output scale (`T = scale · t_unit`).
    pub scale: f64,
    /// Inclination of the level turn, radians.
    pub inclination: Option<f64>,
    /// The method's uncertainty (already in output units).
    pub uncertainty: Option<&'a Uncertainty>,
}

/// Error vectors of an estimate against a model: the level-turn heading
/// errors (radians) and the 3-D cross products `b × ŷ` over the sphere.
struct Errors {
    level: Vec<f64>,
    sphere: Vec<Vector3<f64>>,
}

impl Errors {
    fn sub_scaled(&self, base: &Errors, inv: f64) -> Errors {
        Errors {
            level: self
                .level
                .iter()
                .zip(&base.level)
                .map(|(a, b)| (a - b) * inv)
                .collect(),
            sphere: self
                .sphere
                .iter()
                .zip(&base.sphere)
                .map(|(a, b)| (a - b) * inv)
                .collect(),
        }
    }

    /// Mean squares `(level, sphere)`.
    fn mean_squares(&self) -> (f64, f64) {
        (
            self.level.iter().map(|v| v * v).sum::<f64>() / self.level.len() as f64,
            self.sphere.iter().map(|v| v.norm_squared()).sum::<f64>() / self.sphere.len() as f64,
        )
    }
}

/// Unit vectors spread evenly over the sphere (Fibonacci lattice).
fn sphere_points(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * i as f64;
            Vector3::new(r * t.cos(), r * t.sin(), z)
        })
        .collect()
}

/// The error vectors of `(o, t)` against the model `x = c b + x0` with a
/// level turn in a unit field of inclination `inc`.
fn errors(
    c: &Matrix3<f64>,
    x0: &Vector3<f64>,
    inc: f64,
    sphere: &[Vector3<f64>],
    o: &Vector3<f64>,
    t: &Matrix3<f64>,
) -> Errors {
    let ned = Vector3::new(inc.cos(), 0.0, inc.sin());
    let level = (0..LEVEL_POINTS)
        .map(|j| {
            let psi = std::f64::consts::TAU * j as f64 / LEVEL_POINTS as f64;
            let b = rot_z(psi).transpose() * ned;
            let y = t * (c * b + x0 - o);
            wrap_angle(heading(&y) - heading(&b))
        })
        .collect();
    let sphere = sphere
        .iter()
        .map(|b| {
            let y = t * (c * b + x0 - o);
            let n = y.norm();
            if n > 0.0 {
                b.cross(&(y / n))
            } else {
                Vector3::new(1.0, 0.0, 0.0)
            }
        })
        .collect();
    Errors { level, sphere }
}

/// Degrees from a mean square of radians.
fn deg_level(ms: f64) -> f64 {
    ms.max(0.0).sqrt().to_degrees()
}

/// Degrees from a mean square of the 3-D measure's cross products (sines:
/// `asin` of their rms, capped at 90°).
fn deg_sphere(ms: f64) -> f64 {
    ms.max(0.0).sqrt().min(1.0).asin().to_degrees()
}

/// The noise part in both measures from the 12×12 covariance of
/// `(offset, scale · T)`: `tr(J Σ Jᵀ) / N` with `J` the derivatives of the
/// error vectors by central differences at the estimate.
fn noise_part(
    c: &Matrix3<f64>,
    x0: &Vector3<f64>,
    t_out: &Matrix3<f64>,
    inc: f64,
    sphere: &[Vector3<f64>],
    cov: &[Vec<f64>],
) -> Option<ErrorPart> {
    if cov.len() != 12
        || cov
            .iter()
            .any(|r| r.len() != 12 || r.iter().any(|v| !v.is_finite()))
    {
        return None;
    }
    let r = c.determinant().abs().cbrt();
    let tn = t_out.norm() / 3f64.sqrt();
    let cols: Vec<Errors> = (0..12)
        .map(|k| {
            let h = if k < 3 { 1e-6 * r } else { 1e-6 * tn };
            let at = |s: f64| {
                let mut o = *x0;
                let mut t = *t_out;
                if k < 3 {
                    o[k] += s * h;
                } else {
                    t[((k - 3) / 3, (k - 3) % 3)] += s * h;
                }
                errors(c, x0, inc, sphere, &o, &t)
            };
            at(1.0).sub_scaled(&at(-1.0), 0.5 / h)
        })
        .collect();
    let mut ms_level = 0.0;
    let mut ms_sphere = 0.0;
    for i in 0..12 {
        for j in 0..12 {
            let s = cov[i][j];
            if s == 0.0 {
                continue;
            }
            let l: f64 = cols[i]
                .level
                .iter()
                .zip(&cols[j].level)
                .map(|(a, b)| a * b)
                .sum();
            let p: f64 = cols[i]
                .sphere
                .iter()
                .zip(&cols[j].sphere)
                .map(|(a, b)| a.dot(b))
                .sum();
            ms_level += s * l;
            ms_sphere += s * p;
        }
    }
    Some(ErrorPart {
        level_turn_deg: deg_level(ms_level / LEVEL_POINTS as f64),
        all_attitudes_deg: deg_sphere(ms_sphere / sphere.len() as f64),
    })
}

/// Noise σ per component, input units, from the third differences of the
/// samples in their recorded order (robust to spikes; independent of any
/// fit): `None` for fewer than 8 samples.
///
/// # Examples
/// ```
/// use magcal_core::methods::heading_error::sigma_from_differences;
/// // a smooth, slow circle has third differences of almost nothing
/// let x: Vec<[f64; 3]> = (0..500).map(|i| {
///     let a = i as f64 * 0.01;
///     [a.cos(), a.sin(), 0.3]
/// }).collect();
/// assert!(sigma_from_differences(&x).unwrap() < 1e-6);
/// ```
pub fn sigma_from_differences(mag: &[[f64; 3]]) -> Option<f64> {
    if mag.len() < 8 {
        return None;
    }
    let mut ss = 0.0;
    for k in 0..3 {
        let d: Vec<f64> = mag
            .windows(4)
            .map(|w| w[3][k] - 3.0 * w[2][k] + 3.0 * w[1][k] - w[0][k])
            .collect();
        ss += (robust_sigma(&d) / 20f64.sqrt()).powi(2);
    }
    Some((ss / 3.0).sqrt())
}

/// The general model of the data: the unconstrained ellipsoid (algebraic
/// fit and its Cholesky factor), unit field.
fn general_ellipsoid(mag: &[[f64; 3]]) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let f = crate::fit::fit_ellipsoid(mag).ok()?;
    let u = crate::linalg::cholesky_upper(&f.s).ok()?;
    Some((f.offset, u))
}

/// Noise σ per component, input units, from the radial residual of the
/// unconstrained ellipsoid fit (the most general model of the
/// magnetometer): what a method's bootstrap should simulate, whatever
/// constraint the method itself imposes. `None` when the ellipsoid fit
/// fails.
pub(crate) fn ellipsoid_sigma(mag: &[[f64; 3]]) -> Option<f64> {
    let (o, u) = general_ellipsoid(mag)?;
    let s = super::assess::noise_sigma(mag, &o, &u);
    (s.is_finite() && s > 0.0).then_some(s)
}

/// Robust σ of the residuals about the general model of the data, input
/// units: the radial residual of every kept sample about the unconstrained
/// ellipsoid and, with turns, the distance of each labelled sample from
/// its turn's best plane in the ellipsoid-corrected frame (a constant tilt
/// is the plane's normal and leaves no residual: it is the tilt part's; a
/// wobble, a changing field or a wrong model leaves one). Falls back to
/// the method's own model when the ellipsoid fit fails.
fn sigma_residual(
    mag: &[[f64; 3]],
    labels: Option<&[Option<Axis>]>,
    offset: &Vector3<f64>,
    t_unit: &Matrix3<f64>,
) -> f64 {
    let (o, u) = general_ellipsoid(mag).unwrap_or((*offset, *t_unit));
    let r = u.determinant().abs().powf(-1.0 / 3.0);
    let v: Vec<Vector3<f64>> = mag.iter().map(|x| u * (Vector3::from(*x) - o)).collect();
    let mut res: Vec<f64> = v.iter().map(|y| (y.norm() - 1.0) * r).collect();
    if let Some(labels) = labels {
        for axis in Axis::ALL {
            let pts: Vec<Vector3<f64>> = v
                .iter()
                .zip(labels)
                .filter(|(_, l)| **l == Some(axis))
                .map(|(y, _)| y / y.norm().max(1e-300))
                .collect();
            if pts.len() < 4 {
                continue;
            }
            let mean = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
            let cov = pts
                .iter()
                .map(|p| (p - mean) * (p - mean).transpose())
                .sum::<Matrix3<f64>>();
            let eig = cov.symmetric_eigen();
            let k = eig.eigenvalues.imin();
            let n = eig.eigenvectors.column(k).into_owned();
            res.extend(pts.iter().map(|p| (p - mean).dot(&n) * r));
        }
    }
    robust_sigma(&res)
}

/// The measured tilt vector of each turn from the accelerometer: the two
/// components, perpendicular to the held axis, of the mean direction of
/// gravity over the turn (sign taken so the held axis is positive).
fn measured_tilts(labels: &[Option<Axis>], accel: &[[f64; 3]]) -> Vec<(Axis, [f64; 2])> {
    let mut out = Vec::new();
    for axis in Axis::ALL {
        let k = axis.index();
        let mut sum = Vector3::zeros();
        for (l, a) in labels.iter().zip(accel) {
            let a = Vector3::from(*a);
            if *l == Some(axis) && a.iter().all(|v| v.is_finite()) && a.norm() > 0.0 {
                sum -= a / a.norm();
            }
        }
        if sum.norm() == 0.0 {
            continue;
        }
        let d = sum.normalize() * sum[k].signum();
        out.push((axis, [d[(k + 1) % 3], d[(k + 2) % 3]]));
    }
    out
}

/// The rotation taking `e_k` to `e_k + δ1 e_{k+1} + δ2 e_{k+2}`
/// (normalised).
fn tilt_rotation(k: usize, d: [f64; 2]) -> Matrix3<f64> {
    let mut e = Vector3::zeros();
    e[k] = 1.0;
    let mut g = e;
    g[(k + 1) % 3] += d[0];
    g[(k + 2) % 3] += d[1];
    Rotation3::rotation_between(&e, &g)
        .map(|r| r.into_inner())
        .unwrap_or_else(Matrix3::identity)
}

/// The tilt part: `(level, sphere)` mean squares for the measured tilts or
/// the allowance, by re-running the method on tilted noise-free model data.
#[allow(clippy::too_many_arguments)]
fn tilt_part(
    p: &PredictionInput<'_>,
    labels: &[Option<Axis>],
    c: &Matrix3<f64>,
    inc: f64,
    sphere: &[Vector3<f64>],
    measured: Option<&[(Axis, [f64; 2])]>,
    allowance: f64,
    refit: &Refit<'_>,
) -> Option<(f64, f64)> {
    let model = super::assess::model_points(p.mag, Some(labels), &p.offset, &p.t_unit);
    let run = |turn: Option<(usize, [f64; 2])>| -> Option<Errors> {
        let rot = turn.map(|(k, d)| (k, tilt_rotation(k, d)));
        let xs: Vec<[f64; 3]> = model
            .iter()
            .zip(labels)
            .map(|(b, l)| {
                let b = match (rot, l) {
                    (Some((k, q)), Some(a)) if a.index() == k => q * b,
                    _ => *b,
                };
                (c * b + p.offset).into()
            })
            .collect();
        let (o, t) = refit(&xs).ok()?;
        Some(errors(c, &p.offset, inc, sphere, &o, &t))
    };
    let base = run(None)?;
    let eps = PROBE_DEG.to_radians();
    let mut total = (0.0, 0.0);
    let mut bias: Option<Errors> = None;
    for axis in Axis::ALL {
        let k = axis.index();
        if !labels.contains(&Some(axis)) {
            continue;
        }
        for j in 0..2 {
            let mut d = [0.0; 2];
            d[j] = eps;
            let col = run(Some((k, d)))?.sub_scaled(&base, 1.0 / eps);
            match measured {
                Some(m) => {
                    let dj = m
                        .iter()
                        .find(|(a, _)| *a == axis)
                        .map_or(0.0, |(_, v)| v[j]);
                    let b = bias.get_or_insert_with(|| Errors {
                        level: vec![0.0; base.level.len()],
                        sphere: vec![Vector3::zeros(); base.sphere.len()],
                    });
                    for (x, y) in b.level.iter_mut().zip(&col.level) {
                        *x += y * dj;
                    }
                    for (x, y) in b.sphere.iter_mut().zip(&col.sphere) {
                        *x += y * dj;
                    }
                }
                None => {
                    let (l, s) = col.mean_squares();
                    let a2 = allowance * allowance / 2.0;
                    total.0 += l * a2;
                    total.1 += s * a2;
                }
            }
        }
    }
    Some(match bias {
        Some(b) => b.mean_squares(),
        None => total,
    })
}

/// The shape part (`paper`): the error of the method's correction against
/// the unconstrained ellipsoid's `U` turned by the rotation nearest to the
/// method's (`t_unit U⁻¹ = R S`, polar decomposition): what the method's
/// non-rotational misfit of the sphere costs, the rotation taken as the
/// method's.
fn shape_part(p: &PredictionInput<'_>, inc: f64, sphere: &[Vector3<f64>]) -> Option<ErrorPart> {
    let (o_g, u_g) = general_ellipsoid(p.mag)?;
    let m = p.t_unit * u_g.try_inverse()?;
    let svd = m.svd(true, true);
    let r = svd.u? * svd.v_t?;
    let c_ref = (r * u_g).try_inverse()?;
    let (l, s) = errors(&c_ref, &o_g, inc, sphere, &p.offset, &p.t_unit).mean_squares();
    Some(ErrorPart {
        level_turn_deg: deg_level(l),
        all_attitudes_deg: deg_sphere(s),
    })
}

/// The heading-error report of one calibration, with its warnings.
///
/// `refit` re-runs the method (noise-free, no robust loop) with the kept
/// turn labels; it is called 7 times for a turn-only method with three
/// turns and not at all otherwise.
pub fn predict(
    p: &PredictionInput<'_>,
    opts: &PredictionOptions,
    refit: &Refit<'_>,
) -> (HeadingErrorReport, Vec<String>) {
    let mut warnings = Vec::new();
    let sigma_differences = sigma_from_differences(p.all_mag);
    let turn_only = p.method.needs_turns();
    let labels = if turn_only { p.labels } else { None };
    let sigma_res = sigma_residual(p.mag, labels, &p.offset, &p.t_unit);
    let sigma_method = p.uncertainty.map(|u| u.noise_sigma);
    let mut report = HeadingErrorReport {
        observable: false,
        widening: 1.0,
        sigma_differences,
        sigma_residual: sigma_res,
        sigma_method,
        ..HeadingErrorReport::default()
    };
    if let Some(sd) = sigma_differences
        && sd > 0.0
        && sigma_res > RESIDUAL_WARNING_RATIO * sd
    {
        warnings.push(format!(
            "the residual about the model ({sigma_res:.3e}) is {:.1}x the noise from successive differences ({sd:.3e}): the model does not explain the data (tilted or wobbling turns, a field that changed, motion too fast for the sample rate); the predicted error is widened",
            sigma_res / sd
        ));
    }
    let observable = !matches!(p.method, Method::Sphere | Method::Diag | Method::Sym);
    let (Some(inc), true) = (p.inclination, observable) else {
        warnings.push(format!(
            "no heading-error prediction: '{}' does not determine the heading (the rotation about the field is not observable from an ellipsoid) — the heading error may be anything",
            p.method
        ));
        report
            .assumptions
            .push("heading not observable: no prediction".into());
        return (report, warnings);
    };
    let Some(c) = p.t_unit.try_inverse() else {
        return (report, warnings);
    };
    report.observable = true;
    let sphere = sphere_points(SPHERE_POINTS);
    let t_out = p.t_unit * p.scale;
    let noise = p.uncertainty.and_then(|u| {
        let n = u
            .covariance
            .as_ref()
            .and_then(|cv| noise_part(&c, &p.offset, &t_out, inc, &sphere, &cv.matrix))?;
        // A bootstrap's rms against the model also holds the method's
        // noise-induced bias (`paper`, `full`: it grows as σ²), which the
        // covariance (about the runs' mean) leaves out: take the larger,
        // the 3-D measure in proportion.
        Some(match u.predicted_heading_error_deg {
            Some(l) if l > n.level_turn_deg && n.level_turn_deg > 0.0 => ErrorPart {
                level_turn_deg: l,
                all_attitudes_deg: n.all_attitudes_deg * l / n.level_turn_deg,
            },
            _ => n,
        })
    });
    let shape = (p.method == Method::Paper)
        .then(|| shape_part(p, inc, &sphere))
        .flatten();
    if let Some(u) = p.uncertainty
        && u.noise_sigma > 0.0
    {
        report.widening = (sigma_res / u.noise_sigma).max(1.0);
    }
    report.assumptions.push(format!(
        "noise: the method's uncertainty ({}), widened by {:.2} (residual sigma over the method's noise sigma, when larger)",
        p.uncertainty.map_or("none", |u| u.basis.as_str()),
        report.widening
    ));
    let mut tilt = None;
    if turn_only && let Some(labels) = p.labels {
        let measured = p.accel.map(|a| measured_tilts(labels, a));
        let source = if measured.is_some() {
            "accelerometer"
        } else {
            "allowance"
        };
        for axis in Axis::ALL {
            if !labels.contains(&Some(axis)) {
                continue;
            }
            let tilt_deg = match &measured {
                Some(m) => m
                    .iter()
                    .find(|(a, _)| *a == axis)
                    .map_or(0.0, |(_, d)| d[0].hypot(d[1]).asin().to_degrees()),
                None => opts.turn_tilt_deg,
            };
            report.turn_tilts.push(TurnTilt {
                axis,
                tilt_deg,
                source: source.into(),
            });
        }
        report.assumptions.push(match &measured {
            Some(_) => "turn tilt: measured by the accelerometer for each turn (its frame taken as the body frame)".into(),
            None => format!(
                "turn tilt: each turn's axis within {} deg of vertical in an unknown direction (turn_tilt; no accelerometer to measure it)",
                opts.turn_tilt_deg
            ),
        });
        match tilt_part(
            p,
            labels,
            &c,
            inc,
            &sphere,
            measured.as_deref(),
            opts.turn_tilt_deg.to_radians(),
            refit,
        ) {
            Some((l, s)) => {
                tilt = Some(ErrorPart {
                    level_turn_deg: deg_level(l),
                    all_attitudes_deg: deg_sphere(s),
                })
            }
            None => warnings.push(
                "the effect of the turns' tilt on the heading could not be propagated (the method refused the tilted model data): the predicted heading error covers the noise only".into(),
            ),
        }
    } else {
        report
            .assumptions
            .push("turn tilt: not assumed by this method".into());
        tilt = Some(ErrorPart::default());
    }
    report.noise = noise;
    report.tilt = tilt;
    report.shape = shape;
    if shape.is_some() {
        report.assumptions.push(
            "shape: the method's correction is compared with the unconstrained ellipsoid's (paper's diag(U) and non-orthogonality need not map the samples onto a sphere)".into(),
        );
    }
    let t = tilt.unwrap_or_default();
    let sh = shape.unwrap_or_default();
    if let Some(n) = noise {
        let w = report.widening;
        report.level_turn_deg = Some(
            (w * n.level_turn_deg)
                .hypot(t.level_turn_deg)
                .hypot(sh.level_turn_deg),
        );
        report.all_attitudes_deg = Some(
            (w * n.all_attitudes_deg)
                .hypot(t.all_attitudes_deg)
                .hypot(sh.all_attitudes_deg),
        );
    } else if p.uncertainty.is_none() && tilt.is_some() {
        // No noise figure (bootstrap off): the tilt part alone is a lower
        // bound, said so.
        report
            .assumptions
            .push("noise: no uncertainty computed (bootstrap_runs 0): the prediction is the tilt part alone".into());
        report.level_turn_deg = Some(t.level_turn_deg);
        report.all_attitudes_deg = Some(t.all_attitudes_deg);
    }
    (report, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_rotation_tilts_the_axis() {
        let q = tilt_rotation(2, [0.01, -0.02]);
        let g = q * Vector3::new(0.0, 0.0, 1.0);
        assert!((g - Vector3::new(0.01, -0.02, 1.0).normalize()).norm() < 1e-12);
    }

    #[test]
    fn exact_estimate_has_no_error() {
        let c = Matrix3::new(1.1, 0.02, 0.0, 0.01, 0.9, 0.01, 0.0, 0.03, 1.0);
        let x0 = Vector3::new(0.1, 0.2, 0.3);
        let sp = sphere_points(50);
        let e = errors(&c, &x0, 1.2, &sp, &x0, &c.try_inverse().unwrap());
        let (l, s) = e.mean_squares();
        assert!(l < 1e-24 && s < 1e-24);
        // a rotation of 1° about z: 1° over the level turn and over the sphere
        // sqrt(2/3)·1° (the rms of sin of the angle to the z axis)
        let t = rot_z(1f64.to_radians()) * c.try_inverse().unwrap();
        let sp = sphere_points(4000);
        let (l, s) = errors(&c, &x0, 1.2, &sp, &x0, &t).mean_squares();
        assert!((deg_level(l) - 1.0).abs() < 1e-6, "{}", deg_level(l));
        assert!(
            (deg_sphere(s) - (2.0f64 / 3.0).sqrt()).abs() < 2e-3,
            "{}",
            deg_sphere(s)
        );
    }
}
