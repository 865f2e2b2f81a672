//! Maximum-likelihood refinement of the three-turn model, and its
//! Cramér–Rao bound (algorithm.md §7).
//!
//! # The model
//!
//! Sample `i` of the turn about body axis `e_k` (held vertical) is
//!
//! ```text
//! x_i = C · b(ψ_i, I, k) + x0 + n_i,         n_i ~ N(0, σ² I₃)
//! b(ψ, I, k) = sin I · e_k + cos I · (cos ψ · u_k + sin ψ · v_k)
//! ```
//!
//! with `(e_k, u_k, v_k)` the right-handed triad completed cyclically:
//! turn x: `(e_x, e_y, e_z)`, turn y: `(e_y, e_z, e_x)`, turn z:
//! `(e_z, e_x, e_y)`. `ψ_i` is the angle of the horizontal field in the
//! turn's plane, measured from `u_k` towards `v_k`; it is a nuisance
//! parameter, *not* the compass heading of §1.
//!
//! - **Field strength fixed to 1.** `F` only scales `C` (§7), so `C` is in
//!   raw units per unit field and absorbs `F`; the correction `T = C⁻¹`
//!   maps the raw data to `|T (x − x0)| ≈ 1`. To compare with a simulator
//!   whose `x = C_sim x_c + x0` has `|x_c| = F`, use `C = F · C_sim`.
//! - **Pointing sign `s_k = +1` for every turn.** The sign of `I` absorbs
//!   the hemisphere and the pointing of the held axes: `I > 0` when the
//!   vertical field is along the held axes (axes pointing down in the
//!   northern hemisphere), `I < 0` when it is against them (all axes up in
//!   the north, or all down in the south). A log whose turns point
//!   different ways (one axis up, another down) is not this model and is
//!   refused: the data cannot tell it from a mirrored sensor.
//! - **Unknowns**: 13 globals, in the order of every vector and covariance
//!   of this module ([`PARAMETER_NAMES`]): `C` row-major (9), `x0` (3),
//!   `I` (1, radians); plus one `ψ_i` per labelled sample.
//! - **Unlabelled samples** (label `None`) are not used: without the turn
//!   axis the model has no `b` for them. They may still have served the
//!   method that gave the start values (e.g. the ellipsoid fit of step 1).
//!
//! The estimate minimises `Σ_i |r_i|²`, `r_i = x_i − C b_i − x0`, over the
//! globals and the headings together: with Gaussian noise of equal variance
//! on the three components this is the maximum-likelihood estimate.
//!
//! # The method: Levenberg–Marquardt with variable projection
//!
//! For fixed globals each `ψ_i` is a 1-D problem: the nearest point of one
//! ellipse. It starts from the angle of the sample in its turn's plane in
//! the current corrected frame, `atan2(z·v_k, z·u_k)` with
//! `z = C⁻¹ (x_i − x0)`, and takes Newton steps (with the Gauss–Newton
//! curvature `|j_i|²` as a floor on the second derivative) until the step
//! is below 1e-13 rad: two to four steps. The outer problem is least squares
//! in the 13 globals with the projected Jacobian
//! `J_i = (I − j_i j_iᵀ / |j_i|²) G_i` (Kaufman), `j_i = ∂r_i/∂ψ_i`,
//! `G_i = ∂r_i/∂globals`; because `j_iᵀ r_i = 0` at the inner optimum,
//! `Σ J_iᵀ r_i` is the exact gradient of the projected cost.
//!
//! Why this and not Gauss–Newton on all `13 + N` unknowns:
//!
//! - *Variable projection* turns a problem with thousands of unknowns into
//!   a dense 13-parameter one whose every evaluation is exact in the
//!   nuisance headings (each solved to rounding precision independently),
//!   which is known to converge in fewer iterations than the joint problem
//!   (Golub & Pereyra; Ruhe & Wedin). And the normal matrix
//!   `Σ J_iᵀ J_i` *is* the Schur complement that eliminates the headings
//!   from the full Fisher information, so the same matrix that drives the
//!   iteration gives the covariance of the globals and, at the true
//!   parameters, the Cramér–Rao bound ([`cramer_rao`]).
//! - *Levenberg–Marquardt* rather than plain Gauss–Newton because the start
//!   (for instance the paper's three steps, 0.3–0.8° off) is not always in
//!   the region where an undamped Gauss–Newton step lowers the cost, and
//!   the normal matrix is badly conditioned for short or uneven turns. LM
//!   with Marquardt's diagonal scaling accepts only steps that lower the
//!   cost, and near the optimum the damping decays to ~0, so it *is*
//!   Gauss–Newton there — fast, since this is a small-residual problem
//!   (noise ≪ field): 3 iterations from the paper's three steps on the
//!   simulated protocol, 4 on noise-free data.
//!
//! # Convergence
//!
//! The iteration is [`crate::optimize::lm`] (the one Levenberg–Marquardt
//! of the crate, its damping policy) with [`MleOptions::tolerance`] as the
//! relative cost tolerance and [`MleOptions::step_tolerance`] as the step
//! tolerance: changes of `C` and `x0` relative to the scale of `C` (its
//! Frobenius norm over √3, the field's radius in raw units), of `I` in
//! radians. It stops ([`Termination`]) when
//! - an accepted step lowered the cost by less than the tolerance, or the
//!   residuals are at the rounding level of the data
//!   ([`Termination::CostTolerance`]);
//! - an accepted step was below the step tolerance
//!   ([`Termination::StepTolerance`]);
//! - no damping made a step lower the cost ([`Termination::NoProgress`], a
//!   numerical minimum);
//! - the iteration cap was reached ([`Termination::MaxIterations`]): the
//!   refinement is then refused with [`Error::NotConverged`] — an
//!   estimate that is not at a minimum is never returned, even if the cost
//!   fell. The termination of a returned estimate is in
//!   [`MleResult::termination`] and in the step report of the JSON.
//!
//! # Uncertainty
//!
//! At the optimum `σ̂² = RSS / (3N − 13 − N)` (N headings are estimated
//! too), the covariance of the globals is `σ̂² (Σ J_iᵀ J_i)⁻¹`, and the
//! predicted heading error is `sqrt(tr(W Σ))` with `W` from
//! [`heading_weights`] (the delta method, §7).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::error::{Error, Result};
use crate::geometry::{Axis, rot_z, wrap_angle};
use std::cell::{Cell, RefCell};

use crate::linalg::{cholesky_upper, solve_upper_normal};
use crate::optimize::Termination;
use crate::optimize::lm::{self, LeastSquares, LmOptions};
use crate::quality::{Covariance, Uncertainty};

#[path = "mle_wobble.rs"]
mod wobble;
pub use wobble::{TurnWobble, Wobble};

/// Number of global parameters of the model (algorithm.md §7): `C` (9),
/// `x0` (3), `I` (1).
pub const N_GLOBALS: usize = 13;

/// Names of the 13 globals in the order of every parameter vector and
/// covariance of this module (algorithm.md §7): `C` row-major (`c_rs` is
/// `C[(r, s)]`, 1-based), then the offset, then the inclination (radians).
pub const PARAMETER_NAMES: [&str; N_GLOBALS] = [
    "c11",
    "c12",
    "c13",
    "c21",
    "c22",
    "c23",
    "c31",
    "c32",
    "c33",
    "x0_x",
    "x0_y",
    "x0_z",
    "inclination",
];

/// Labelled samples [`refine`] needs at least (algorithm.md §7): with the
/// N headings eliminated, the 2N remaining observations must clearly
/// outnumber the 13 globals (20 samples leave 27 degrees of freedom for
/// the noise estimate).
pub const MIN_SAMPLES: usize = 20;

/// Samples each turn must have for [`refine`] (algorithm.md §7): a turn's
/// ellipse in 3-D has 8 degrees of freedom and each sample contributes 2
/// once its heading is eliminated.
pub const MIN_TURN_SAMPLES: usize = 5;

type Vec13 = SVector<f64, N_GLOBALS>;
type Mat13 = SMatrix<f64, N_GLOBALS, N_GLOBALS>;

/// Name of the refinement in error messages.
const STEP: &str = "maximum-likelihood refinement (algorithm.md §7)";

/// Inner (heading) Newton iterations at most, and the step at which they
/// stop, radians.
const INNER_MAX_ITERATIONS: usize = 12;
const INNER_STEP_TOLERANCE: f64 = 1e-13;

/// Options of [`refine`] (algorithm.md §7).
///
/// # Examples
/// ```
/// let o = magcal_core::methods::mle::MleOptions::default();
/// assert_eq!((o.max_iterations, o.tolerance, o.step_tolerance), (100, 1e-12, 1e-10));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MleOptions {
    /// Cap on Levenberg–Marquardt iterations (each computes one Jacobian).
    pub max_iterations: usize,
    /// Stop when an accepted step, or the undamped Gauss–Newton model,
    /// lowers the cost by less than this fraction of it.
    pub tolerance: f64,
    /// Stop when an accepted step changes `C` and `x0` by less than this
    /// fraction of the scale of `C`, and `I` by less than this many radians.
    pub step_tolerance: f64,
    /// Estimate a per-turn hand wobble and weight the turns by it
    /// ([`Wobble`]; turn labels only, not [`refine_with_verticals`]).
    /// Turns without significant wobble leave the estimate exactly as
    /// without this option.
    pub wobble: bool,
}

impl Default for MleOptions {
    /// 100 iterations, relative cost tolerance 1e-12, step tolerance 1e-10.
    fn default() -> Self {
        MleOptions {
            max_iterations: 100,
            tolerance: 1e-12,
            step_tolerance: 1e-10,
            wobble: true,
        }
    }
}

/// The maximum-likelihood estimate of the three-turn model
/// (algorithm.md §7), with its covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct MleResult {
    /// `C`, raw units per unit field (the field strength is fixed to 1).
    pub c: Matrix3<f64>,
    /// Hard-iron offset `x0`, raw units.
    pub offset: Vector3<f64>,
    /// Inclination `I`, radians, in `[−π/2, π/2]`; its sign says whether
    /// the vertical field is along (`+`) or against (`−`) the held axes.
    pub inclination: f64,
    /// The correction `T = C⁻¹` (`|T (x − x0)| ≈ 1`).
    pub correction: Matrix3<f64>,
    /// `ψ_i`, radians in `(−π, π]`, one per labelled sample in input order:
    /// the angle of the horizontal field in the turn's plane from `u_k`
    /// towards `v_k` (not the compass heading).
    pub headings: Vec<f64>,
    /// Noise estimate `sqrt(RSS / (3N − 13 − N))`, raw units (two degrees of
    /// freedom fewer when the turns' inclinations are free).
    pub sigma: f64,
    /// `σ̂² (Σ J_iᵀ J_i)⁻¹` of the 13 globals ([`PARAMETER_NAMES`] order),
    /// with the projected Jacobians at the optimum.
    pub covariance: SMatrix<f64, N_GLOBALS, N_GLOBALS>,
    /// Levenberg–Marquardt iterations made.
    pub iterations: usize,
    /// Residual sum of squares at the optimum, raw units².
    pub cost: f64,
    /// Residual sum of squares at the start values.
    pub initial_cost: f64,
    /// `true` when a convergence test passed or the iteration stopped at a
    /// numerical minimum ([`Termination::is_usable`]); always `true` for a
    /// returned result (an unconverged refinement is refused with
    /// [`Error::NotConverged`]), kept for readers of the field.
    pub converged: bool,
    /// Why the iteration stopped.
    pub termination: Termination,
    /// Labelled samples used (N).
    pub samples_used: usize,
    /// Predicted rms heading error of a level full turn, degrees: the delta
    /// method on [`MleResult::covariance`] at the estimate
    /// ([`heading_weights`], [`predicted_heading_error_deg`]).
    pub predicted_heading_error_deg: f64,
    /// The per-turn wobble estimate ([`MleOptions::wobble`]); `None` when
    /// not estimated.
    pub wobble: Option<Wobble>,
    /// Each turn's inclination less [`MleResult::inclination`], radians,
    /// turns x, y, z: free only in the fit weighted by the wobble (a hand's
    /// slow sway tilts each turn on average, which the turn cannot tell
    /// from a different inclination; methods.md), with their weighted mean
    /// zero; all zero otherwise.
    pub turn_inclination_shift: [f64; 3],
}

impl MleResult {
    /// Standard errors of the 13 globals ([`PARAMETER_NAMES`] order):
    /// square roots of the covariance diagonal (algorithm.md §7).
    pub fn standard_errors(&self) -> [f64; N_GLOBALS] {
        std::array::from_fn(|j| self.covariance[(j, j)].max(0.0).sqrt())
    }

    /// The uncertainty in the crate's report form (basis `"fisher"`,
    /// algorithm.md §7): the offset's standard errors, those of the entries
    /// of the unit-field correction `T = C⁻¹` (delta method,
    /// `∂T_ab/∂C_rs = −T_ar T_sb`), the inclination's in degrees and the
    /// predicted heading error.
    pub fn uncertainty(&self) -> Uncertainty {
        let t = &self.correction;
        let cov_c = self.covariance.fixed_view::<9, 9>(0, 0);
        let matrix_std = std::array::from_fn(|a| {
            std::array::from_fn(|b| {
                let g = SVector::<f64, 9>::from_fn(|j, _| -t[(a, j / 3)] * t[(j % 3, b)]);
                g.dot(&(cov_c * g)).max(0.0).sqrt()
            })
        });
        let se = self.standard_errors();
        // G: ∂(x0, T)/∂(C, x0, I), rows in Covariance::OFFSET_MATRIX order.
        let gmat = SMatrix::<f64, 12, N_GLOBALS>::from_fn(|k, j| {
            if k < 3 {
                f64::from(j == 9 + k)
            } else if j < 9 {
                let (a, b) = ((k - 3) / 3, (k - 3) % 3);
                -t[(a, j / 3)] * t[(j % 3, b)]
            } else {
                0.0
            }
        });
        let cov = gmat * self.covariance * gmat.transpose();
        let cov = (cov + cov.transpose()) * 0.5;
        Uncertainty {
            noise_sigma: self.sigma,
            offset_std: [se[9], se[10], se[11]],
            matrix_std,
            inclination_std_deg: Some(se[12].to_degrees()),
            predicted_heading_error_deg: Some(self.predicted_heading_error_deg),
            basis: "fisher".to_string(),
            bootstrap_runs: None,
            covariance: Some(Covariance::offset_matrix(&|i, j| cov[(i, j)])),
        }
    }
}

/// One labelled sample: its vertical axis `e` (a body axis for a turn, or
/// the measured gravity direction) and the triad `(e, u, v)`.
#[derive(Debug, Clone, Copy)]
struct Sample {
    x: Vector3<f64>,
    /// Turn index 0–2, or [`FREE_AXIS`] for a per-sample vertical.
    k: usize,
    e: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
}

/// `Sample::k` of a sample whose vertical is its own (accelerometer).
const FREE_AXIS: usize = 3;

impl Sample {
    fn turn(x: Vector3<f64>, k: usize) -> Self {
        let (ku, kv) = plane(k);
        let unit = |i: usize| {
            let mut v = Vector3::zeros();
            v[i] = 1.0;
            v
        };
        Sample {
            x,
            k,
            e: unit(k),
            u: unit(ku),
            v: unit(kv),
        }
    }

    /// A sample whose vertical is the unit vector `e`.
    fn free(x: Vector3<f64>, e: Vector3<f64>) -> Self {
        let e = e.normalize();
        let helper = if e.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u = (helper - e * e.dot(&helper)).normalize();
        let v = e.cross(&u);
        Sample {
            x,
            k: FREE_AXIS,
            e,
            u,
            v,
        }
    }

    /// The heading to start the nearest-point search from: that of the
    /// sample corrected by `t = C⁻¹`, in the turn's plane (`ci = cos I`,
    /// whose sign flips it for `|I| > 90°`).
    fn start_heading(&self, t: &Matrix3<f64>, x0: &Vector3<f64>, ci: f64) -> f64 {
        let z = t * (self.x - x0);
        (ci * z.dot(&self.v)).atan2(ci * z.dot(&self.u))
    }

    fn ellipse(&self, c: &Matrix3<f64>, si: f64, ci: f64) -> Ellipse {
        Ellipse {
            a: c * self.e * si,
            p: c * self.u * ci,
            q: c * self.v * ci,
        }
    }
}

/// The ellipse of turn k for given globals: `C b = a + cos ψ p + sin ψ q`.
#[derive(Debug, Clone, Copy)]
struct Ellipse {
    a: Vector3<f64>,
    p: Vector3<f64>,
    q: Vector3<f64>,
}

/// Indices of `u_k` and `v_k`: the cyclic completion of `e_k`.
fn plane(k: usize) -> (usize, usize) {
    ((k + 1) % 3, (k + 2) % 3)
}

fn pack(c: &Matrix3<f64>, x0: &Vector3<f64>, inclination: f64) -> Vec13 {
    Vec13::from_fn(|j, _| match j {
        0..9 => c[(j / 3, j % 3)],
        9..12 => x0[j - 9],
        _ => inclination,
    })
}

fn unpack(p: &Vec13) -> (Matrix3<f64>, Vector3<f64>, f64) {
    let c = Matrix3::from_fn(|r, s| p[3 * r + s]);
    (c, Vector3::new(p[9], p[10], p[11]), p[12])
}

#[cfg(test)]
fn ellipses(c: &Matrix3<f64>, inclination: f64) -> [Ellipse; 3] {
    let (si, ci) = inclination.sin_cos();
    std::array::from_fn(|k| {
        let (u, v) = plane(k);
        Ellipse {
            a: c.column(k) * si,
            p: c.column(u) * ci,
            q: c.column(v) * ci,
        }
    })
}

/// The nearest point of the ellipse to `y = x − x0`: Newton on
/// `φ(ψ) = ½ |y − C b(ψ)|²` from `psi`, the second derivative floored at
/// half the Gauss–Newton curvature `|j|²`, steps capped at 0.5 rad.
fn solve_heading(y: &Vector3<f64>, e: &Ellipse, mut psi: f64) -> f64 {
    let w = y - e.a;
    for _ in 0..INNER_MAX_ITERATIONS {
        let (s, c) = psi.sin_cos();
        let m = e.p * c + e.q * s;
        let r = w - m;
        let j = e.p * s - e.q * c; // ∂r/∂ψ
        let jj = j.norm_squared();
        if !(jj > 0.0) || !jj.is_finite() {
            break;
        }
        let d2 = (jj + r.dot(&m)).max(0.5 * jj);
        let step = (-r.dot(&j) / d2).clamp(-0.5, 0.5);
        psi += step;
        if !(step.abs() > INNER_STEP_TOLERANCE) {
            break;
        }
    }
    psi
}

/// A heading ψ with its sine and cosine (computed once, where the cost
/// needs them, and reused by the normal equations).
#[derive(Debug, Clone, Copy, Default)]
struct Heading {
    psi: f64,
    sin: f64,
    cos: f64,
    /// The sample's own tilt along the meridian in the fit weighted by the
    /// wobble (radians; 0 otherwise).
    delta: f64,
}

impl Heading {
    fn new(psi: f64) -> Self {
        Heading::tilted(psi, 0.0)
    }

    fn tilted(psi: f64, delta: f64) -> Self {
        let (sin, cos) = psi.sin_cos();
        Heading {
            psi,
            sin,
            cos,
            delta,
        }
    }
}

/// One sample's terms of the projected Jacobian `J = (I − ĵ ĵᵀ) G`
/// (algorithm.md §7) at globals `c`, `sin I`, `cos I` and heading ψ.
///
/// `G = ∂r/∂globals` has the structure `G[r, 3r + s] = −b_s`,
/// `G[r, 9 + r] = −1`, `G[:, 12] = −m` with `m = C ∂b/∂I`, so only `b`,
/// `m` and the unit vector `ĵ` along `j = ∂r/∂ψ` (zero when `j` vanishes
/// or is not finite: no projection) are returned, with the model point
/// `C b`.
struct SampleTerms {
    b: Vector3<f64>,
    m: Vector3<f64>,
    jh: Vector3<f64>,
    cb: Vector3<f64>,
}

impl SampleTerms {
    fn new(c: &Matrix3<f64>, si: f64, ci: f64, sample: &Sample, heading: &Heading) -> Self {
        let (s, co) = (heading.sin, heading.cos);
        let horizontal = sample.u * co + sample.v * s;
        let b = sample.e * si + horizontal * ci;
        let db_di = sample.e * ci - horizontal * si;
        let (ce, cu, cv) = (c * sample.e, c * sample.u, c * sample.v);
        let ch = cu * co + cv * s;
        let j = (cu * s - cv * co) * ci;
        let jj = j.norm_squared();
        let jh = if jj > 0.0 && jj.is_finite() {
            j / jj.sqrt()
        } else {
            Vector3::zeros()
        };
        SampleTerms {
            b,
            m: c * db_di,
            jh,
            cb: ce * si + ch * ci,
        }
    }
}

/// `Σ J_iᵀ J_i` and `Σ J_iᵀ r_i` of the projected Jacobians, accumulated
/// without forming `J_i`: `JᵀJ = GᵀG − q qᵀ` with `q = Gᵀ ĵ` (`I − ĵ ĵᵀ` is
/// a projector), where the sum of `GᵀG` needs only the moments of `b` and
/// `m` ([`SampleTerms`]), and `Jᵀ r = Gᵀ (r − ĵ (ĵ · r))`.
struct NormalAccumulator {
    /// `Σ b bᵀ`, `Σ b`, `Σ m bᵀ`, `Σ m`, `Σ |m|²`, the count.
    bb: Matrix3<f64>,
    b: Vector3<f64>,
    mb: Matrix3<f64>,
    m: Vector3<f64>,
    mm: f64,
    count: f64,
    /// Upper triangle of `Σ q qᵀ`.
    qq: [[f64; N_GLOBALS]; N_GLOBALS],
    /// `Σ Jᵀ r`.
    g: [f64; N_GLOBALS],
}

/// `Gᵀ v` for `G = ∂r/∂globals` (see [`SampleTerms`]): the row of the
/// normal matrix's rank-one terms for the direction `v`.
#[inline(always)]
pub(super) fn gt(v: &Vector3<f64>, b: &Vector3<f64>, m: &Vector3<f64>) -> [f64; N_GLOBALS] {
    [
        -v.x * b.x,
        -v.x * b.y,
        -v.x * b.z,
        -v.y * b.x,
        -v.y * b.y,
        -v.y * b.z,
        -v.z * b.x,
        -v.z * b.y,
        -v.z * b.z,
        -v.x,
        -v.y,
        -v.z,
        -m.dot(v),
    ]
}

impl NormalAccumulator {
    fn new() -> Self {
        NormalAccumulator {
            bb: Matrix3::zeros(),
            b: Vector3::zeros(),
            mb: Matrix3::zeros(),
            m: Vector3::zeros(),
            mm: 0.0,
            count: 0.0,
            qq: [[0.0; N_GLOBALS]; N_GLOBALS],
            g: [0.0; N_GLOBALS],
        }
    }

    /// The part of `Σ GᵀG` that does not depend on the whitening: the sums
    /// of `b bᵀ`, `b`, `m bᵀ`, `m`, `|m|²` and the count.
    #[inline(always)]
    pub(super) fn add_plain_sums(&mut self, b: &Vector3<f64>, m: &Vector3<f64>) {
        self.bb += b * b.transpose();
        self.b += b;
        self.mb += m * b.transpose();
        self.m += m;
        self.mm += m.norm_squared();
        self.count += 1.0;
    }

    /// Subtracts `Gᵀ v` from the gradient sum, `v` the (projected)
    /// residual of the sample.
    #[inline(always)]
    pub(super) fn sub_gradient(&mut self, v: &Vector3<f64>, b: &Vector3<f64>, m: &Vector3<f64>) {
        for row in 0..3 {
            for s in 0..3 {
                self.g[3 * row + s] -= v[row] * b[s];
            }
            self.g[9 + row] -= v[row];
        }
        self.g[12] -= m.dot(v);
    }

    /// Adds one sample, and its residual `r` when the gradient is wanted.
    #[inline(always)]
    fn add(&mut self, t: &SampleTerms, r: Option<&Vector3<f64>>) {
        let (b, m, jh) = (&t.b, &t.m, &t.jh);
        self.add_plain_sums(b, m);
        let q = gt(jh, b, m);
        for (i, (row, &qi)) in self.qq.iter_mut().zip(&q).enumerate() {
            for (acc, &qj) in row[i..].iter_mut().zip(&q[i..]) {
                *acc += qi * qj;
            }
        }
        if let Some(r) = r {
            let pr = r - jh * jh.dot(r);
            self.sub_gradient(&pr, b, m);
        }
    }

    /// `(Σ JᵀJ, Σ Jᵀ r)`.
    fn finish(&self) -> (Mat13, Vec13) {
        let mut a = Mat13::zeros();
        for r in 0..3 {
            for s in 0..3 {
                for d in 0..3 {
                    a[(3 * r + s, 3 * r + d)] = self.bb[(s, d)];
                }
                a[(3 * r + s, 9 + r)] = self.b[s];
                a[(3 * r + s, 12)] = self.mb[(r, s)];
            }
            a[(9 + r, 9 + r)] = self.count;
            a[(9 + r, 12)] = self.m[r];
        }
        a[(12, 12)] = self.mm;
        let a = Mat13::from_fn(|i, j| {
            let (lo, hi) = if i <= j { (i, j) } else { (j, i) };
            a[(lo, hi)] - self.qq[lo][hi]
        });
        (a, Vec13::from_column_slice(&self.g))
    }
}

/// The labelled samples, checked.
struct Problem {
    samples: Vec<Sample>,
    /// Largest |x|, for the rounding floor of the cost.
    x_scale: f64,
    /// Per-sample wobble weights (empty: unweighted), see [`Wobble`].
    weights: Vec<wobble::Weight>,
    /// The turns' inclination shifts found by the last weighted cost
    /// evaluation, for the normal equations at the same point (the
    /// minimiser evaluates the cost at a point before its normal
    /// equations, [`Projected`]).
    shift: Cell<[f64; 3]>,
}

impl Problem {
    fn new(samples: &[[f64; 3]], labels: &[Option<Axis>]) -> Result<Self> {
        if labels.len() != samples.len() {
            return Err(Error::LabelCount {
                got: labels.len(),
                samples: samples.len(),
            });
        }
        let mut out = Vec::with_capacity(samples.len());
        let mut x_scale: f64 = 0.0;
        for (index, (x, label)) in samples.iter().zip(labels).enumerate() {
            let Some(axis) = label else { continue };
            if let Some(&value) = x.iter().find(|v| !v.is_finite()) {
                return Err(Error::NonFiniteSample { index, value });
            }
            let x = Vector3::from(*x);
            x_scale = x_scale.max(x.amax());
            out.push(Sample::turn(x, axis.index()));
        }
        if out.len() < MIN_SAMPLES {
            return Err(Error::TooFewSamples {
                got: out.len(),
                need: MIN_SAMPLES,
                what: "the maximum-likelihood refinement (labelled turn samples)",
            });
        }
        for axis in Axis::ALL {
            let got = out.iter().filter(|s| s.k == axis.index()).count();
            if got == 0 {
                return Err(Error::MissingTurn { axis });
            }
            if got < MIN_TURN_SAMPLES {
                return Err(Error::TurnTooShort {
                    axis,
                    got,
                    need: MIN_TURN_SAMPLES,
                });
            }
        }
        Ok(Problem {
            samples: out,
            x_scale,
            weights: Vec::new(),
            shift: Cell::new([0.0; 3]),
        })
    }

    /// The projected cost `min_ψ Σ |r_i|²` at `p`, with the optimal headings
    /// written to `psi`; +∞ if not finite or `C` is singular.
    /// Whether the fit is weighted by the wobble (each sample with its own
    /// tilt, each turn with its own inclination; `mle_wobble`).
    fn weighted(&self) -> bool {
        !self.weights.is_empty()
    }

    fn cost(&self, p: &Vec13, psi: &mut [Heading]) -> f64 {
        if self.weighted() {
            return self.cost_weighted(p, psi);
        }
        let (c, x0, inclination) = unpack(p);
        let Some(t) = c.try_inverse() else {
            return f64::INFINITY;
        };
        let (si, ci) = inclination.sin_cos();
        let mut cost = 0.0;
        for (s, out) in self.samples.iter().zip(psi.iter_mut()) {
            let e = &s.ellipse(&c, si, ci);
            let y = s.x - x0;
            let h = Heading::new(solve_heading(&y, e, s.start_heading(&t, &x0, ci)));
            *out = h;
            cost += (y - e.a - e.p * h.cos - e.q * h.sin).norm_squared();
        }
        if cost.is_finite() {
            cost
        } else {
            f64::INFINITY
        }
    }

    /// `Σ J_iᵀ J_i` and `Σ J_iᵀ r_i` at `p` and headings `psi`.
    fn normal_equations(&self, p: &Vec13, psi: &[Heading]) -> (Mat13, Vec13) {
        if self.weighted() {
            return self.normal_equations_weighted(p, psi);
        }
        let (c, x0, inclination) = unpack(p);
        let (si, ci) = inclination.sin_cos();
        let mut acc = NormalAccumulator::new();
        for (s, h) in self.samples.iter().zip(psi) {
            let t = SampleTerms::new(&c, si, ci, s, h);
            let r = s.x - t.cb - x0;
            acc.add(&t, Some(&r));
        }
        acc.finish()
    }
}

/// The refinement as a least-squares problem of [`crate::optimize::lm`]
/// over the 13 globals (variable projection: every cost evaluation solves
/// the headings). The headings of the last cost evaluation are kept, so
/// the normal equations at an accepted point (always the last point whose
/// cost was evaluated) do not solve them again.
struct Projected<'a> {
    problem: &'a Problem,
    /// `(p, ψ(p))` of the last cost evaluation.
    last: RefCell<(Vec13, Vec<Heading>)>,
}

impl LeastSquares<N_GLOBALS> for Projected<'_> {
    fn cost(&self, p: &Vec13) -> f64 {
        let mut last = self.last.borrow_mut();
        let cost = self.problem.cost(p, &mut last.1);
        last.0 = *p;
        cost
    }

    fn normal_equations(&self, p: &Vec13, _free: &[bool; N_GLOBALS]) -> (Mat13, Vec13) {
        let mut last = self.last.borrow_mut();
        if last.0 != *p {
            self.problem.cost(p, &mut last.1);
            last.0 = *p;
        }
        self.problem.normal_equations(p, &last.1)
    }

    /// Changes of `C` and `x0` relative to the scale of `C` (its Frobenius
    /// norm over √3), of `I` in radians; the largest.
    fn relative_step(&self, p: &Vec13, step: &Vec13) -> f64 {
        let c_scale = (0..9).map(|j| p[j] * p[j]).sum::<f64>().sqrt() / 3f64.sqrt();
        (0..12)
            .map(|j| step[j].abs() / c_scale)
            .fold(step[12].abs(), f64::max)
    }
}

/// `(A)⁻¹` of a symmetric positive definite matrix, equilibrated
/// (`D A D` with `D = diag(A)^(−1/2)`) before the Cholesky factorisation.
fn spd_inverse(a: &Mat13) -> Result<Mat13> {
    let mut d = Vec13::zeros();
    for j in 0..N_GLOBALS {
        let v = a[(j, j)];
        if !(v > 0.0) || !v.is_finite() {
            return Err(Error::NotPositiveDefinite { pivot: j, value: v });
        }
        d[j] = 1.0 / v.sqrt();
    }
    let scaled = Mat13::from_fn(|i, j| d[i] * a[(i, j)] * d[j]);
    let u = cholesky_upper(&scaled)?;
    let mut inv = Mat13::zeros();
    for col in 0..N_GLOBALS {
        let x = solve_upper_normal(&u, &Vec13::from_fn(|i, _| f64::from(i == col)));
        inv.set_column(col, &x);
    }
    let inv = Mat13::from_fn(|i, j| d[i] * 0.5 * (inv[(i, j)] + inv[(j, i)]) * d[j]);
    Ok(inv)
}

/// Start values from `(x0, T0)`: `T0` rescaled so that the mean
/// `|T0 (x − x0)|` is 1, `C0 = T0⁻¹`, `I0 = asin(mean over the turns of the
/// mean vertical component of T0 (x − x0)/|·|)`.
fn start_values(problem: &Problem, offset0: &Vector3<f64>, t0: &Matrix3<f64>) -> Result<Vec13> {
    if offset0.iter().chain(t0.iter()).any(|v| !v.is_finite()) {
        return Err(Error::InvalidArgument(
            "the start offset and correction must be finite".to_string(),
        ));
    }
    if t0.try_inverse().is_none() || t0.determinant() == 0.0 {
        return Err(Error::InvalidArgument(
            "the start correction is singular: start from a calibration such as the paper's three steps".to_string(),
        ));
    }
    let mut radius = 0.0;
    let mut vertical = [0.0; 4];
    let mut count = [0usize; 4];
    for s in &problem.samples {
        let z = t0 * (s.x - offset0);
        let n = z.norm();
        radius += n;
        if n > 0.0 {
            vertical[s.k] += z.dot(&s.e) / n;
        }
        count[s.k] += 1;
    }
    radius /= problem.samples.len() as f64;
    if !(radius > 0.0) || !radius.is_finite() {
        return Err(Error::DataCondition(
            "the start calibration maps the samples to zero".to_string(),
        ));
    }
    let groups: Vec<f64> = (0..4)
        .filter(|&k| count[k] > 0)
        .map(|k| vertical[k] / count[k] as f64)
        .collect();
    let per_turn: [f64; 3] = std::array::from_fn(|k| groups.get(k).copied().unwrap_or(0.0));
    let (lo, hi) = groups
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    if lo < -0.1 && hi > 0.1 {
        return Err(Error::DataCondition(format!(
            "the turns disagree on the sign of the vertical field (held-axis components {:.3}, {:.3}, {:.3} for x, y, z): \
             this model needs every held axis pointing the same way — record the three turns with the held axis pointing down",
            per_turn[0], per_turn[1], per_turn[2]
        )));
    }
    let i0 = (groups.iter().sum::<f64>() / groups.len() as f64)
        .clamp(-1.0, 1.0)
        .asin();
    let c0 = (t0 / radius)
        .try_inverse()
        .ok_or_else(|| Error::DataCondition("the start correction is singular".to_string()))?;
    Ok(pack(&c0, offset0, i0))
}

/// Maximum-likelihood refinement of the three-turn model (algorithm.md §7)
/// by Levenberg–Marquardt with variable projection, from a calibration
/// `(offset0, correction0)` whose rows are aligned to the body axes (e.g.
/// the paper's three steps or the closed form of §6).
///
/// Only the direction of `correction0` matters: it is rescaled so that the
/// mean `|T0 (x − x0)|` over the labelled samples is 1. Unlabelled samples
/// are ignored (see the [module documentation](self)).
///
/// # Errors
/// - [`Error::LabelCount`] if `labels` and `samples` differ in length;
/// - [`Error::NonFiniteSample`] for a NaN or infinity in a labelled sample;
/// - [`Error::TooFewSamples`] for fewer than [`MIN_SAMPLES`] labelled
///   samples, [`Error::MissingTurn`] if a turn has none,
///   [`Error::TurnTooShort`] if it has fewer than [`MIN_TURN_SAMPLES`];
/// - [`Error::InvalidArgument`] for a non-finite or singular start, zero
///   `max_iterations`, a negative or non-finite tolerance, or turns whose
///   vertical field has different signs (held axes pointing different
///   ways);
/// - [`Error::NotConverged`] if the cost is not finite at the start, or the
///   iteration cap is reached before a convergence test passed (an
///   unconverged estimate is never returned, whether or not the cost
///   fell; a numerical minimum, [`Termination::NoProgress`], is
///   accepted and reported in [`MleResult::termination`]);
/// - [`Error::NotPositiveDefinite`] if the information matrix at the
///   optimum is singular (the data do not determine the 13 globals, e.g. a
///   vertical field).
///
/// # Examples
/// ```
/// # #[cfg(feature = "simulate")] {
/// use magcal_core::methods::mle::{MleOptions, refine};
/// use magcal_core::methods::paper::{PaperOptions, calibrate};
/// use magcal_core::simulate::{SimConfig, simulate};
/// let sim = simulate(&SimConfig::paper_protocol(5)).unwrap();
/// let start = calibrate(&sim.mag, &sim.turns, &PaperOptions::default()).unwrap();
/// let res = refine(&sim.mag, &sim.turns, &start.offset, &start.matrix, &MleOptions::default())
///     .unwrap();
/// assert!(res.converged);
/// assert!((res.inclination.to_degrees() - 71.0).abs() < 0.1);
/// assert!((res.sigma / 5e-4 - 1.0).abs() < 0.1);
/// let err = sim.truth.heading_error_deg(&res.offset, &res.correction);
/// assert!(err < 0.05, "{err}");
/// assert!(res.predicted_heading_error_deg > 0.003 && res.predicted_heading_error_deg < 0.03);
/// # }
/// ```
pub fn refine(
    samples: &[[f64; 3]],
    labels: &[Option<Axis>],
    offset0: &Vector3<f64>,
    correction0: &Matrix3<f64>,
    opts: &MleOptions,
) -> Result<MleResult> {
    if opts.max_iterations == 0 {
        return Err(Error::InvalidArgument(
            "max_iterations must be at least 1".to_string(),
        ));
    }
    for (name, v) in [
        ("tolerance", opts.tolerance),
        ("step_tolerance", opts.step_tolerance),
    ] {
        if !(v >= 0.0) || !v.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "{name} must be finite and >= 0, got {v}"
            )));
        }
    }
    let problem = Problem::new(samples, labels)?;
    let first = refine_problem(&problem, offset0, correction0, opts)?;
    if opts.wobble {
        wobble::refine_wobble(problem, first, opts)
    } else {
        Ok(first)
    }
}

/// [`refine`] with a measured vertical per sample instead of turn labels:
/// `verticals[i]` is the direction of gravity (pointing down) in the body
/// frame at sample `i`, from an accelerometer, or `None` to leave the
/// sample out. The model is the same with `e_k` replaced by the sample's
/// own vertical `d_i` (algorithm.md §8: the component of the field along
/// gravity is `F sin I` everywhere), so the estimate is the maximum
/// likelihood one for accelerometer-aided data and its covariance the
/// matching Fisher bound. Gravity is treated as exact.
///
/// # Errors
/// As [`refine`]; [`Error::LengthMismatch`] if `verticals` and `samples`
/// differ in length.
pub fn refine_with_verticals(
    samples: &[[f64; 3]],
    verticals: &[Option<[f64; 3]>],
    offset0: &Vector3<f64>,
    correction0: &Matrix3<f64>,
    opts: &MleOptions,
) -> Result<MleResult> {
    if verticals.len() != samples.len() {
        return Err(Error::LengthMismatch {
            what: "the verticals",
            got: verticals.len(),
            samples: samples.len(),
        });
    }
    let mut out = Vec::with_capacity(verticals.iter().filter(|d| d.is_some()).count());
    let mut x_scale: f64 = 0.0;
    for (index, (x, d)) in samples.iter().zip(verticals).enumerate() {
        let Some(d) = d else { continue };
        if let Some(&value) = x.iter().chain(d.iter()).find(|v| !v.is_finite()) {
            return Err(Error::NonFiniteSample { index, value });
        }
        let d = Vector3::from(*d);
        if !(d.norm() > 0.0) {
            continue;
        }
        let x = Vector3::from(*x);
        x_scale = x_scale.max(x.amax());
        out.push(Sample::free(x, d));
    }
    if out.len() < MIN_SAMPLES {
        return Err(Error::TooFewSamples {
            got: out.len(),
            need: MIN_SAMPLES,
            what: "the maximum-likelihood refinement (samples with a measured vertical)",
        });
    }
    let problem = Problem {
        samples: out,
        x_scale,
        weights: Vec::new(),
        shift: Cell::new([0.0; 3]),
    };
    refine_problem(&problem, offset0, correction0, opts)
}

fn refine_problem(
    problem: &Problem,
    offset0: &Vector3<f64>,
    correction0: &Matrix3<f64>,
    opts: &MleOptions,
) -> Result<MleResult> {
    let n = problem.samples.len();
    let mut p = start_values(problem, offset0, correction0)?;

    // Residuals at the rounding level of the data: nothing left to fit.
    let floor = 3.0 * n as f64 * (16.0 * f64::EPSILON * problem.x_scale).powi(2);
    let ls = Projected {
        problem,
        last: RefCell::new((p, vec![Heading::default(); n])),
    };
    let initial_cost = ls.cost(&p);
    let lm_opts = LmOptions {
        max_iterations: opts.max_iterations,
        cost_tolerance: opts.tolerance,
        step_tolerance: opts.step_tolerance,
        cost_floor: floor,
        ..LmOptions::default()
    };
    let r = lm::minimize(&ls, p, &[true; N_GLOBALS], &lm_opts)?;
    let (iterations, termination, cost) = (r.iterations, r.termination, r.cost);
    // Not at a minimum (the cap was reached, or the start is not finite):
    // the estimate and its covariance would mean nothing, so refuse it.
    if !termination.is_usable() {
        return Err(Error::NotConverged {
            step: STEP,
            termination,
            iterations,
            cost,
        });
    }
    p = r.x;
    let mut psi = vec![Heading::default(); n];
    problem.cost(&p, &mut psi);
    let mut a = problem.normal_equations(&p, &psi).0;

    // Normalise I into [−π/2, π/2]: (I, ψ) and (π − I, ψ + π) give the same b.
    let mut inclination = wrap_angle(p[12]);
    let flip = inclination.abs() > std::f64::consts::FRAC_PI_2;
    if flip {
        inclination = wrap_angle(std::f64::consts::PI - inclination);
    }
    // `a` is at (p, ψ) already unless I changed (wrapping ψ by 2π does
    // not change the model).
    let recompute = inclination != p[12];
    p[12] = inclination;
    let mut turn_inclination_shift = if problem.weighted() {
        problem.shift.get()
    } else {
        [0.0; 3]
    };
    if flip {
        // I_k = I + ΔI_k becomes π − I − ΔI_k.
        turn_inclination_shift = turn_inclination_shift.map(|d| -d);
        problem.shift.set(turn_inclination_shift);
    }
    let headings: Vec<f64> = psi
        .iter()
        .map(|h| {
            wrap_angle(if flip {
                h.psi + std::f64::consts::PI
            } else {
                h.psi
            })
        })
        .collect();
    if recompute {
        let wrapped: Vec<Heading> = headings.iter().map(|&h| Heading::new(h)).collect();
        a = problem.normal_equations(&p, &wrapped).0;
    }
    let (c, offset, _) = unpack(&p);
    let correction = c
        .try_inverse()
        .ok_or_else(|| Error::DataCondition("the refined C is singular".to_string()))?;
    // Two more nuisance parameters when the turns' inclinations are free
    // about their (weighted) mean.
    let extra = if problem.weighted() { 2 } else { 0 };
    let dof = (2 * n).saturating_sub(N_GLOBALS + extra).max(1) as f64;
    let sigma = (cost / dof).sqrt();
    let covariance = spd_inverse(&a)? * (sigma * sigma);
    let weights = heading_weights(&c, &offset, inclination);
    Ok(MleResult {
        c,
        offset,
        inclination,
        correction,
        headings,
        sigma,
        covariance,
        iterations,
        cost,
        initial_cost,
        converged: termination.is_usable(),
        termination,
        samples_used: n,
        predicted_heading_error_deg: predicted_heading_error_deg(&weights, &covariance),
        wobble: None,
        turn_inclination_shift,
    })
}

/// Cramér–Rao bound of the 13 globals ([`PARAMETER_NAMES`] order) for the
/// model of algorithm.md §7 at the given (true) parameters, one heading
/// `ψ_i` and turn axis per sample, noise `σ` per component:
/// `σ² (Σ J_iᵀ J_i)⁻¹` with the projected Jacobians, which is the global
/// block of the inverse Fisher information of all `13 + N` unknowns (the
/// Schur complement that eliminates the headings).
///
/// `c` is in raw units per unit field (for a simulator with `|x_c| = F`,
/// pass `F · C_sim`); `ψ_i` is the in-plane angle of the true field in its
/// turn, `atan2(b·v_k, b·u_k)`. The bound does not depend on `offset`
/// (taken for symmetry with [`heading_weights`]).
///
/// # Errors
/// [`Error::InvalidArgument`] if `axes` and `headings` differ in length or
/// anything is not finite or `σ < 0`; [`Error::NotPositiveDefinite`] if
/// the information is singular (e.g. no samples, a vertical field).
///
/// # Examples
/// ```
/// use magcal_core::Axis;
/// use magcal_core::methods::mle::cramer_rao;
/// use nalgebra::{Matrix3, Vector3};
/// let (mut axes, mut psi) = (Vec::new(), Vec::new());
/// for axis in Axis::ALL {
///     for i in 0..100 {
///         axes.push(axis);
///         psi.push(i as f64 * std::f64::consts::TAU / 100.0);
///     }
/// }
/// let c = Matrix3::identity() * 0.5;
/// let crb = cramer_rao(&c, &Vector3::zeros(), 1.2, &axes, &psi, 1e-3).unwrap();
/// // four times the noise variance, four times the bound
/// let crb2 = cramer_rao(&c, &Vector3::zeros(), 1.2, &axes, &psi, 2e-3).unwrap();
/// assert!((crb2 - crb * 4.0).norm() < 1e-12 * crb.norm());
/// assert!(crb[(12, 12)] > 0.0);
/// ```
pub fn cramer_rao(
    c: &Matrix3<f64>,
    offset: &Vector3<f64>,
    inclination: f64,
    axes: &[Axis],
    headings: &[f64],
    sigma: f64,
) -> Result<SMatrix<f64, N_GLOBALS, N_GLOBALS>> {
    if axes.len() != headings.len() {
        return Err(Error::InvalidArgument(format!(
            "{} headings for {} axes: give one heading per sample",
            headings.len(),
            axes.len()
        )));
    }
    let finite = c.iter().chain(offset.iter()).all(|v| v.is_finite())
        && inclination.is_finite()
        && headings.iter().all(|v| v.is_finite());
    if !finite || !(sigma >= 0.0) || !sigma.is_finite() {
        return Err(Error::InvalidArgument(
            "the Cramér–Rao bound needs finite parameters and headings and a noise sigma >= 0"
                .to_string(),
        ));
    }
    let (si, ci) = inclination.sin_cos();
    let mut acc = NormalAccumulator::new();
    for (axis, &h) in axes.iter().zip(headings) {
        let sample = Sample::turn(Vector3::zeros(), axis.index());
        acc.add(
            &SampleTerms::new(c, si, ci, &sample, &Heading::new(h)),
            None,
        );
    }
    let (a, _) = acc.finish();
    Ok(spd_inverse(&a)? * (sigma * sigma))
}

/// Headings of the level full turn of the heading-error metric, radians:
/// 0°, 1°, …, 359°.
fn level_turn() -> impl Iterator<Item = f64> {
    (0..360).map(|d| f64::from(d).to_radians())
}

/// The heading weights `W = mean(g gᵀ)` over a level full turn (360
/// headings, 1° apart) of `g = ∂ heading(T (raw − x0)) / ∂globals`, with
/// `T = C⁻¹`, `raw = C b + x0` and `b` the unit field of inclination `I`
/// seen by a level body (algorithm.md §7, delta method). `tr(W Σ)` is then
/// the expected mean-square heading error for a parameter covariance `Σ`.
///
/// With `m = T (raw − x0) = b`: `dm = −T dC b − T dx0`, and
/// `dψ = aᵀ dm` with `a = (m_y, −m_x, 0) / (m_x² + m_y²)` for
/// `ψ = atan2(−m_y, m_x)`. The inclination column is zero (the metric's
/// field is given), and neither the declination nor `offset` matters.
/// A singular `c` gives a matrix of NaN.
///
/// # Examples
/// ```
/// use magcal_core::methods::mle::heading_weights;
/// use nalgebra::{Matrix3, Vector3};
/// let w = heading_weights(&(Matrix3::identity() * 0.5), &Vector3::zeros(), 1.2);
/// // a rotation of C about the vertical shifts every heading alike:
/// // dC = [ω]× C with ω = ε e_z changes C12 by −ε/2 and C21 by +ε/2
/// let mut g = nalgebra::SVector::<f64, 13>::zeros();
/// g[1] = -0.5;
/// g[3] = 0.5;
/// let ms = (g.transpose() * w * g)[(0, 0)];
/// assert!((ms - 1.0).abs() < 1e-12); // a heading error of ε, squared
/// ```
pub fn heading_weights(
    c: &Matrix3<f64>,
    offset: &Vector3<f64>,
    inclination: f64,
) -> SMatrix<f64, N_GLOBALS, N_GLOBALS> {
    let _ = offset;
    let Some(t) = c.try_inverse() else {
        return Mat13::from_element(f64::NAN);
    };
    let (si, ci) = inclination.sin_cos();
    let field = Vector3::new(ci, 0.0, si);
    let mut w = Mat13::zeros();
    let mut count = 0.0;
    for psi in level_turn() {
        let m = rot_z(psi).transpose() * field;
        let rho2 = m.x * m.x + m.y * m.y;
        let a = Vector3::new(m.y, -m.x, 0.0) / rho2;
        let ta = t.transpose() * a;
        let g = Vec13::from_fn(|j, _| match j {
            0..9 => -ta[j / 3] * m[j % 3],
            9..12 => -ta[j - 9],
            _ => 0.0,
        });
        w += g * g.transpose();
        count += 1.0;
    }
    w / count
}

/// The predicted rms heading error `sqrt(tr(W Σ))`, degrees
/// (algorithm.md §7), from [`heading_weights`] `W` and a covariance `Σ` of
/// the globals (from [`refine`] or [`cramer_rao`]).
///
/// # Examples
/// ```
/// use magcal_core::methods::mle::predicted_heading_error_deg;
/// use nalgebra::SMatrix;
/// let mut w = SMatrix::<f64, 13, 13>::zeros();
/// w[(0, 0)] = 1.0;
/// let mut s = SMatrix::<f64, 13, 13>::zeros();
/// s[(0, 0)] = 1e-6; // 1 mrad²
/// let e = predicted_heading_error_deg(&w, &s);
/// assert!((e - 1e-3f64.to_degrees()).abs() < 1e-15);
/// ```
pub fn predicted_heading_error_deg(
    weights: &SMatrix<f64, N_GLOBALS, N_GLOBALS>,
    covariance: &SMatrix<f64, N_GLOBALS, N_GLOBALS>,
) -> f64 {
    let tr = weights.component_mul(&covariance.transpose()).sum();
    tr.max(0.0).sqrt().to_degrees()
}

use crate::calibration::Method;
use crate::methods::estimator::{
    Estimator, Outcome, closed_form_step, ellipsoid_step, need_labels, rotation_params,
};
use crate::methods::{Input, Options};
/// `mle` as the pipeline runs it: `full` as the start, the refinement and
/// its step report (with its termination).
#[derive(Debug, Clone, Copy)]
pub(crate) struct MleMethod;

impl Estimator for MleMethod {
    fn run(
        &self,
        input: &Input<'_>,
        labels: Option<&[Option<Axis>]>,
        opts: &Options,
    ) -> Result<Outcome> {
        let mag = input.mag;
        let labels = need_labels(labels)?;
        let (s1, t, a) = crate::methods::full::run_full(mag, labels)?;
        let r = refine(mag, labels, &s1.fit.offset, &t, &opts.mle)?;
        let steps = vec![
            ellipsoid_step(&s1.fit, &s1.u),
            closed_form_step(
                "alignment",
                "algorithm.md 6 (Wahba)",
                rotation_params(&a.rotation),
            ),
            mle_step(&r, "algorithm.md 7"),
        ];
        let mut o = Outcome::new(
            r.offset,
            r.correction,
            steps,
            Some(r.inclination),
            Some(r.uncertainty()),
            s1.fit.rcond,
            Method::Mle,
        );
        o.warnings = crate::methods::full::alignment_warnings(&a);
        o.wobble = r.wobble.clone();
        Ok(o)
    }
}

/// The step report of a maximum-likelihood refinement.
pub(crate) fn mle_step(r: &MleResult, equations: &'static str) -> crate::calibration::StepReport {
    crate::calibration::StepReport {
        iterations: r.iterations,
        evaluations: r.iterations,
        termination: Some(r.termination),
        ..crate::methods::estimator::closed_form_step(
            "maximum_likelihood",
            equations,
            vec![
                ("C".into(), crate::calibration::ParamValue::matrix3(&r.c)),
                (
                    "offset".into(),
                    crate::calibration::ParamValue::vector3(&r.offset),
                ),
                (
                    "inclination_deg".into(),
                    crate::calibration::ParamValue::Scalar(r.inclination.to_degrees()),
                ),
                (
                    "sigma".into(),
                    crate::calibration::ParamValue::Scalar(r.sigma),
                ),
            ],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::heading;
    use nalgebra::DMatrix;

    fn c_test() -> Matrix3<f64> {
        Matrix3::new(
            0.51, 0.012, -0.008, -0.01, 0.49, 0.006, 0.004, -0.011, 0.505,
        )
    }

    const X0: Vector3<f64> = Vector3::new(0.12, -0.08, 0.045);
    const INC: f64 = 1.2392; // 71°

    /// Model data: `n` samples per turn, irregular headings, optional
    /// deterministic pseudo-noise of size `noise`.
    fn model_data(n: usize, noise: f64) -> (Vec<[f64; 3]>, Vec<Option<Axis>>, Vec<f64>) {
        let c = c_test();
        let (mut xs, mut labels, mut psis) = (Vec::new(), Vec::new(), Vec::new());
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for axis in Axis::ALL {
            let k = axis.index();
            let (ku, kv) = plane(k);
            for i in 0..n {
                let t = i as f64 / n as f64;
                let psi =
                    wrap_angle(0.7 * k as f64 + std::f64::consts::TAU * t + 0.3 * (t * 6.0).sin());
                let mut b = Vector3::zeros();
                b[k] = INC.sin();
                b[ku] = INC.cos() * psi.cos();
                b[kv] = INC.cos() * psi.sin();
                let nz = Vector3::new(rnd(), rnd(), rnd()) * noise;
                xs.push((c * b + X0 + nz).into());
                labels.push(Some(axis));
                psis.push(psi);
            }
        }
        (xs, labels, psis)
    }

    #[test]
    fn mle_inner_solver_finds_the_nearest_point() {
        let c = c_test();
        let ell = ellipses(&c, INC);
        for (k, e) in ell.iter().enumerate() {
            for i in 0..20 {
                let psi_true = i as f64 * 0.31 - 3.0;
                let (s, co) = f64::sin_cos(psi_true);
                let y = e.a + e.p * co + e.q * s + Vector3::new(0.01, -0.02, 0.015);
                let h = solve_heading(&y, e, psi_true + 0.05);
                let f = |p: f64| (y - e.a - e.p * p.cos() - e.q * p.sin()).norm_squared();
                let best = (0..200_000)
                    .map(|j| psi_true - 0.5 + j as f64 * 5e-6)
                    .map(f)
                    .fold(f64::INFINITY, f64::min);
                assert!(f(h) <= best + 1e-15, "k {k} i {i}: {} vs {best}", f(h));
                // stationary
                let j = e.p * h.sin() - e.q * h.cos();
                let r = y - e.a - e.p * h.cos() - e.q * h.sin();
                assert!(r.dot(&j).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn mle_kaufman_gradient_matches_finite_differences_of_projected_cost() {
        let (xs, labels, _) = model_data(30, 0.02);
        let problem = Problem::new(&xs, &labels).unwrap();
        let n = problem.samples.len();
        let mut p = pack(&c_test(), &X0, INC);
        p[0] += 0.003;
        p[10] -= 0.002;
        p[12] += 0.01;
        let mut psi = vec![Heading::default(); n];
        problem.cost(&p, &mut psi);
        let (_, g) = problem.normal_equations(&p, &psi);
        let mut scratch = vec![Heading::default(); n];
        for j in 0..N_GLOBALS {
            let h = 1e-6;
            let (mut pp, mut pm) = (p, p);
            pp[j] += h;
            pm[j] -= h;
            let fd =
                (problem.cost(&pp, &mut scratch) - problem.cost(&pm, &mut scratch)) / (2.0 * h);
            // ∇(Σ|r|²) = 2 Σ Jᵀ r
            assert!(
                (fd - 2.0 * g[j]).abs() < 1e-7 * (1.0 + fd.abs()),
                "{}: fd {fd:e}, analytic {:e}",
                PARAMETER_NAMES[j],
                2.0 * g[j]
            );
        }
    }

    #[test]
    fn mle_crb_is_the_global_block_of_the_full_inverse_fisher() {
        let (_, labels, psis) = model_data(6, 0.0);
        let axes: Vec<Axis> = labels.iter().map(|l| l.unwrap()).collect();
        let c = c_test();
        let crb = cramer_rao(&c, &X0, INC, &axes, &psis, 1.0).unwrap();
        // full Jacobian of all 3N residuals w.r.t. 13 + N unknowns
        let n = axes.len();
        let ell = ellipses(&c, INC);
        let mut full = DMatrix::<f64>::zeros(3 * n, N_GLOBALS + n);
        for (i, (axis, &h)) in axes.iter().zip(&psis).enumerate() {
            let k = axis.index();
            // unprojected G: evaluate with a zero j by hand
            let (si, ci) = INC.sin_cos();
            let (s, co) = h.sin_cos();
            let (ku, kv) = plane(k);
            let mut b = Vector3::zeros();
            b[k] = si;
            b[ku] = ci * co;
            b[kv] = ci * s;
            let mut dbi = Vector3::zeros();
            dbi[k] = ci;
            dbi[ku] = -si * co;
            dbi[kv] = -si * s;
            for r in 0..3 {
                for col in 0..3 {
                    full[(3 * i + r, 3 * r + col)] = -b[col];
                }
                full[(3 * i + r, 9 + r)] = -1.0;
                full[(3 * i + r, 12)] = -(c * dbi)[r];
                full[(3 * i + r, N_GLOBALS + i)] = (ell[k].p * s - ell[k].q * co)[r];
            }
        }
        let fisher = full.transpose() * &full;
        let inv = fisher.try_inverse().unwrap();
        let block = inv.view((0, 0), (N_GLOBALS, N_GLOBALS));
        let diff = (block - crb).abs().max();
        assert!(diff < 1e-8 * crb.abs().max(), "max diff {diff:e}");
    }

    #[test]
    fn mle_heading_weights_match_finite_differences_of_the_heading() {
        let c = c_test();
        let t = c.try_inverse().unwrap();
        let w = heading_weights(&c, &X0, INC);
        // a direction in parameter space
        let dir = Vec13::from_fn(|j, _| ((j as f64) * 0.7).sin() * if j < 12 { 1.0 } else { 0.0 });
        let field = Vector3::new(INC.cos(), 0.0, INC.sin());
        let h = 1e-7;
        let p = pack(&c, &X0, INC);
        let (cp, xp, _) = unpack(&(p + dir * h));
        let (cm, xm, _) = unpack(&(p - dir * h));
        let (tp, tm) = (cp.try_inverse().unwrap(), cm.try_inverse().unwrap());
        let mut ms = 0.0;
        for psi in level_turn() {
            let b = rot_z(psi).transpose() * field;
            let raw = c * b + X0;
            let d =
                wrap_angle(heading(&(tp * (raw - xp))) - heading(&(tm * (raw - xm)))) / (2.0 * h);
            ms += d * d / 360.0;
            assert!(wrap_angle(heading(&(t * (raw - X0))) - heading(&b)).abs() < 1e-12);
        }
        let quad = (dir.transpose() * w * dir)[(0, 0)];
        assert!((quad - ms).abs() < 1e-6 * ms, "{quad} vs {ms}");
    }

    #[test]
    fn mle_recovers_exact_model_data() {
        let (xs, labels, psis) = model_data(40, 0.0);
        // a start 1–2 % and a degree off
        let t0 = crate::geometry::rot_z(0.02) * c_test().try_inverse().unwrap() * 1.7;
        let x0 = X0 + Vector3::new(0.004, -0.003, 0.002);
        let res = refine(&xs, &labels, &x0, &t0, &MleOptions::default()).unwrap();
        assert!(res.converged, "{:?}", res.termination);
        assert!((res.c - c_test()).abs().max() < 1e-10, "{}", res.c);
        assert!((res.offset - X0).abs().max() < 1e-10);
        assert!((res.inclination - INC).abs() < 1e-10);
        for (h, p) in res.headings.iter().zip(&psis) {
            assert!(wrap_angle(h - p).abs() < 1e-9);
        }
        assert!(res.iterations < 15, "{} iterations", res.iterations);
    }

    #[test]
    fn mle_unconverged_is_refused_not_returned() {
        // The cost falls in the one allowed iteration, but no convergence
        // test passed: a typed refusal, never a silent estimate.
        let (xs, labels, _) = model_data(40, 1e-3);
        let t0 = crate::geometry::rot_z(0.02) * c_test().try_inverse().unwrap() * 1.7;
        let x0 = X0 + Vector3::new(0.004, -0.003, 0.002);
        let o = MleOptions {
            max_iterations: 1,
            ..MleOptions::default()
        };
        match refine(&xs, &labels, &x0, &t0, &o) {
            Err(Error::NotConverged {
                termination: Termination::MaxIterations,
                iterations: 1,
                ..
            }) => {}
            other => panic!("{other:?}"),
        }
        // With the default cap the same start converges, and says how.
        let res = refine(&xs, &labels, &x0, &t0, &MleOptions::default()).unwrap();
        assert!(res.termination.is_usable(), "{:?}", res.termination);
        assert!(res.converged);
    }

    #[test]
    fn mle_all_axes_up_gives_negative_inclination() {
        // All held axes pointing up: b_k = −sin I; same as I → −I.
        let (xs, labels, _) = model_data(40, 0.0);
        let c = c_test();
        // Mirror the data: x' = C (−b) + x0 ⇔ C' = −C with I' = −I… instead
        // regenerate through the model with −I directly.
        let flipped: Vec<[f64; 3]> = xs
            .iter()
            .zip(&labels)
            .map(|(x, l)| {
                let k = l.unwrap().index();
                let v = Vector3::from(*x) - X0;
                let b = c.try_inverse().unwrap() * v;
                let mut b2 = b;
                b2[k] = -b[k];
                (c * b2 + X0).into()
            })
            .collect();
        let t0 = c.try_inverse().unwrap();
        let res = refine(&flipped, &labels, &X0, &t0, &MleOptions::default()).unwrap();
        assert!((res.inclination + INC).abs() < 1e-10, "{}", res.inclination);
        assert!((res.c - c).abs().max() < 1e-10);
    }

    #[test]
    fn mle_refusals() {
        let (xs, labels, _) = model_data(10, 1e-3);
        let t0 = c_test().try_inverse().unwrap();
        let o = MleOptions::default();
        assert!(matches!(
            refine(&xs, &labels[1..], &X0, &t0, &o),
            Err(Error::LabelCount { .. })
        ));
        let mut bad = xs.clone();
        bad[3][1] = f64::NAN;
        assert!(matches!(
            refine(&bad, &labels, &X0, &t0, &o),
            Err(Error::NonFiniteSample { index: 3, .. })
        ));
        assert!(matches!(
            refine(&xs, &labels, &X0, &Matrix3::zeros(), &o),
            Err(Error::InvalidArgument(_))
        ));
        let short: Vec<_> = labels
            .iter()
            .enumerate()
            .map(|(i, l)| if i < 6 { *l } else { None })
            .chain(std::iter::empty())
            .collect();
        assert!(matches!(
            refine(&xs, &short, &X0, &t0, &o),
            Err(Error::TooFewSamples { got: 6, .. })
        ));
        let mut one_short = labels.clone();
        for l in one_short.iter_mut().take(7) {
            *l = None;
        }
        assert!(matches!(
            refine(&xs, &one_short, &X0, &t0, &o),
            Err(Error::TurnTooShort {
                axis: Axis::X,
                got: 3,
                ..
            })
        ));
        let zero_it = MleOptions {
            max_iterations: 0,
            ..o
        };
        assert!(matches!(
            refine(&xs, &labels, &X0, &t0, &zero_it),
            Err(Error::InvalidArgument(_))
        ));
        assert!(matches!(
            cramer_rao(&c_test(), &X0, INC, &[Axis::X], &[], 1.0),
            Err(Error::InvalidArgument(_))
        ));
        assert!(matches!(
            cramer_rao(&c_test(), &X0, INC, &[], &[], 1.0),
            Err(Error::NotPositiveDefinite { .. })
        ));
    }

    #[test]
    fn mle_mixed_pointing_is_refused() {
        let (xs, labels, _) = model_data(20, 0.0);
        let c = c_test();
        let t = c.try_inverse().unwrap();
        let mixed: Vec<[f64; 3]> = xs
            .iter()
            .zip(&labels)
            .map(|(x, l)| {
                let k = l.unwrap().index();
                let mut b = t * (Vector3::from(*x) - X0);
                if k == 0 {
                    b[0] = -b[0];
                }
                (c * b + X0).into()
            })
            .collect();
        let err = refine(&mixed, &labels, &X0, &t, &MleOptions::default()).unwrap_err();
        assert!(
            matches!(err, Error::DataCondition(ref m) if m.contains("pointing")),
            "{err}"
        );
    }

    #[test]
    fn mle_uncertainty_report() {
        let (xs, labels, _) = model_data(100, 2e-3);
        let t0 = c_test().try_inverse().unwrap();
        let res = refine(&xs, &labels, &X0, &t0, &MleOptions::default()).unwrap();
        let u = res.uncertainty();
        assert_eq!(u.basis, "fisher");
        // uniform noise of width 2e-3 has σ = 2e-3/√12
        assert!(
            (u.noise_sigma / (2e-3 / 12f64.sqrt()) - 1.0).abs() < 0.15,
            "{}",
            u.noise_sigma
        );
        assert!(u.offset_std.iter().all(|s| *s > 0.0 && *s < 1e-3));
        assert!(u.matrix_std.iter().flatten().all(|s| *s > 0.0 && *s < 1e-2));
        assert!(u.predicted_heading_error_deg.unwrap() > 0.0);
    }
}
