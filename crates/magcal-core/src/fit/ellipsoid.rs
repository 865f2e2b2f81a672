//! The ellipsoid `(x − x0)ᵀ S (x − x0) = 1` by linear least squares
//! (paper eq. 6–8).
//!
//! With `â = S / u`, `u = trace(S)`, the trace identity makes the fit linear
//! in nine unknowns. Row `i` of the design matrix `Λ` (m × 9) and the
//! right-hand side are (**erratum**: the printed row is garbled):
//!
//! ```text
//! Λ_i = [ (x²+y²−2z²)/3, (x²−2y²+z²)/3, 2xy, 2xz, 2yz, −x, −y, −z, −1 ]
//! t_i = −(x²+y²+z²)/3
//! ```
//!
//! and from the solution `e` of `Λ e ≈ t` (eq. 7–8):
//! `â11 = (1+e1+e2)/3`, `â22 = â11 − e2`, `â33 = â11 − e1`,
//! `â12 = e3`, `â13 = e4`, `â23 = e5`, `x0 = â⁻¹ (e6, e7, e8)ᵀ / 2`,
//! `1/u = e9 + x0ᵀ â x0` (**erratum**: the printed `e9` drops a factor 2 on
//! `â13 x0 z0`), `S = u · â`.
//!
//! Two solvers, same answer:
//!
//! - [`EllipsoidAccumulator`]: streaming. It keeps the 35 power sums
//!   `Σ dxᵃ dyᵇ dzᶜ` (`a+b+c ≤ 4`) of the samples about a reference point,
//!   which is everything the normal equations `ΛᵀΛ e = Λᵀt` (eq. 8) need:
//!   O(1) memory, one pass, and two accumulators merge exactly (moments are
//!   re-centred by the binomial theorem), so logs of any length and several
//!   threads work. At solve time the moments are re-centred on the mean
//!   and scaled by the rms radius before the 9 × 9 system is formed, which
//!   is what keeps its conditioning acceptable.
//! - [`fit_ellipsoid`]: batch. The m × 9 system in the same centred and
//!   scaled coordinates, solved by column-pivoted QR (faer), which does not
//!   square the condition number.
//!
//! Data that do not define an ellipsoid are refused: too few samples,
//! non-finite values, samples on a line or a plane, a rank-deficient
//! design, or a quadric that is not an ellipsoid.

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector3};

use super::kernel;
use crate::error::{Error, Result};
use crate::linalg::{cholesky_upper, solve_upper_normal};

/// The fixed size of the chunks [`EllipsoidAccumulator::from_slice_parallel`]
/// sums independently (the last chunk may be shorter; below twice this the
/// slice is summed as one chunk: spawning costs more than it saves).
/// Fixed, never derived from the number of threads, so that the sums — and
/// every fit built on them — are the same bits on any machine, whatever
/// its core count.
pub const PARALLEL_CHUNK: usize = 1 << 15;

/// Unknowns of the linear fit (and so the minimum number of samples).
pub const UNKNOWNS: usize = 9;

/// Below this estimated reciprocal condition number of the (centred,
/// scaled) design matrix the fit is refused as rank-deficient.
pub const MIN_RCOND: f64 = 1e-7;

/// Below this ratio of spreads (square root of covariance eigenvalue
/// ratios) the samples are refused as lying on a line or in a plane.
pub const MIN_SPREAD_RATIO: f64 = 0.02;

/// Which solver produced an [`EllipsoidFit`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Solver {
    /// Streaming normal equations (eq. 8) from power sums.
    NormalEquations,
    /// Batch column-pivoted QR of the m × 9 design.
    Qr,
    /// A request, never the solver of a fit: the normal equations, re-solved
    /// by QR when the design is ill-conditioned ([`fit_ellipsoid_auto`]).
    Auto,
}

/// Fits by the requested solver ([`Solver::Auto`]: [`fit_ellipsoid_auto`]).
///
/// # Errors
/// As [`fit_ellipsoid`].
pub fn fit_ellipsoid_with(xs: &[[f64; 3]], solver: Solver) -> Result<EllipsoidFit> {
    match solver {
        Solver::Qr => fit_ellipsoid(xs),
        Solver::NormalEquations => fit_ellipsoid_streaming(xs),
        Solver::Auto => fit_ellipsoid_auto(xs),
    }
}

/// A fitted ellipsoid `(x − x0)ᵀ S (x − x0) = 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidFit {
    /// Hard-iron offset `x0` (the ellipsoid's centre), input units.
    pub offset: Vector3<f64>,
    /// The symmetric positive definite `S = TᵀT` (eq. 5), input units⁻².
    pub s: Matrix3<f64>,
    /// `u = trace(S)`.
    pub u: f64,
    /// The solution `e1..e9` of eq. 8, in the centred and scaled
    /// coordinates `(x − centre) / scale`.
    pub e: [f64; 9],
    /// Centre of the normalisation (the sample mean).
    pub centre: Vector3<f64>,
    /// Scale of the normalisation (rms distance from the mean).
    pub scale: f64,
    /// Estimated reciprocal condition number of the normalised design.
    pub rcond: f64,
    /// Rms algebraic residual `|Λe − t| / √m` in normalised coordinates
    /// (from the power sums of the streaming solver it is a difference of
    /// O(1) terms, so its floor there is about 1e-8 rather than 1e-16).
    pub algebraic_rms: f64,
    /// Samples used.
    pub n_samples: usize,
    /// The solver used.
    pub solver: Solver,
}

impl EllipsoidFit {
    /// Semi-axes of the ellipsoid (input units), ascending.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::fit::fit_ellipsoid;
    /// let pts: Vec<[f64; 3]> = (0..400).map(|i| {
    ///     let (t, p) = (i as f64 * 0.7, i as f64 * 0.013);
    ///     [3.0 * t.cos() * p.sin(), 2.0 * t.sin() * p.sin(), 1.0 * p.cos()]
    /// }).collect();
    /// let r = fit_ellipsoid(&pts).unwrap().semi_axes();
    /// assert!((r[0] - 1.0).abs() < 1e-9 && (r[2] - 3.0).abs() < 1e-9);
    /// ```
    pub fn semi_axes(&self) -> Vector3<f64> {
        let ev = SymmetricEigen::new(self.s).eigenvalues;
        let mut r: Vec<f64> = ev.iter().map(|l| 1.0 / l.sqrt()).collect();
        r.sort_by(f64::total_cmp);
        Vector3::new(r[0], r[1], r[2])
    }

    /// Geometric-mean radius `det(S)^(−1/6)`, input units: the radius of
    /// the sphere with the ellipsoid's volume.
    pub fn mean_radius(&self) -> f64 {
        self.s.determinant().powf(-1.0 / 6.0)
    }
}

// ---------------------------------------------------------------------------
// Monomials of degree ≤ 4 in three variables.

const N_MONO: usize = 35;

/// Exponents `(a, b, c)` of the 35 monomials, by degree, then by
/// descending `a`, then descending `b` (the order [`monomials`] uses).
const EXPS: [[u8; 3]; N_MONO] = {
    let mut out = [[0u8; 3]; N_MONO];
    let mut n = 0;
    let mut deg = 0u8;
    while deg <= 4 {
        let mut a = deg as i32;
        while a >= 0 {
            let mut b = (deg as i32) - a;
            while b >= 0 {
                let c = deg as i32 - a - b;
                out[n] = [a as u8, b as u8, c as u8];
                n += 1;
                b -= 1;
            }
            a -= 1;
        }
        deg += 1;
    }
    out
};

/// `IDX[a][b][c]` = position of `xᵃ yᵇ zᶜ` in [`EXPS`] (255 if degree > 4).
const IDX: [[[u8; 5]; 5]; 5] = {
    let mut t = [[[255u8; 5]; 5]; 5];
    let mut n = 0;
    while n < N_MONO {
        let e = EXPS[n];
        t[e[0] as usize][e[1] as usize][e[2] as usize] = n as u8;
        n += 1;
    }
    t
};

fn idx(e: [u8; 3]) -> usize {
    IDX[e[0] as usize][e[1] as usize][e[2] as usize] as usize
}

/// All monomials of degree 1..=4 at `(x, y, z)`, in [`EXPS`] order without
/// the constant (index 0).
#[cfg(test)]
pub(crate) fn monomials(x: f64, y: f64, z: f64) -> [f64; N_MONO - 1] {
    let (xx, xy, xz, yy, yz, zz) = (x * x, x * y, x * z, y * y, y * z, z * z);
    [
        x,
        y,
        z,
        xx,
        xy,
        xz,
        yy,
        yz,
        zz,
        xx * x,
        xx * y,
        xx * z,
        xy * y,
        xy * z,
        xz * z,
        yy * y,
        yy * z,
        yz * z,
        zz * z,
        xx * xx,
        xx * xy,
        xx * xz,
        xx * yy,
        xx * yz,
        xx * zz,
        xy * yy,
        xy * yz,
        xy * zz,
        xz * zz,
        yy * yy,
        yy * yz,
        yy * zz,
        yz * zz,
        zz * zz,
    ]
}

fn binomial(n: u8, k: u8) -> f64 {
    const ROWS: [[f64; 5]; 5] = [
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, 1.0, 0.0, 0.0, 0.0],
        [1.0, 2.0, 1.0, 0.0, 0.0],
        [1.0, 3.0, 3.0, 1.0, 0.0],
        [1.0, 4.0, 6.0, 4.0, 1.0],
    ];
    ROWS[n as usize][k as usize]
}

/// Moments about a new origin: `Σ ((d − δ)/s)ᵃ…` from `Σ dᵃ…`.
fn shift_moments(m: &[f64; N_MONO], delta: [f64; 3], s: f64) -> [f64; N_MONO] {
    let pow = |v: f64, k: u8| v.powi(k as i32);
    let mut out = [0.0; N_MONO];
    for (n, e) in EXPS.iter().enumerate() {
        let mut acc = 0.0;
        for i in 0..=e[0] {
            for j in 0..=e[1] {
                for k in 0..=e[2] {
                    let c = binomial(e[0], i) * binomial(e[1], j) * binomial(e[2], k);
                    let d = pow(-delta[0], e[0] - i)
                        * pow(-delta[1], e[1] - j)
                        * pow(-delta[2], e[2] - k);
                    acc += c * d * m[idx([i, j, k])];
                }
            }
        }
        let deg = (e[0] + e[1] + e[2]) as i32;
        out[n] = acc / s.powi(deg);
    }
    out
}

// ---------------------------------------------------------------------------
// The design of eq. 6–8 as polynomials.

/// A polynomial as `(coefficient, exponents)` terms.
pub(crate) type Poly = &'static [(f64, [u8; 3])];

const THIRD: f64 = 1.0 / 3.0;

/// Columns of `Λ` (algorithm.md §2, corrected row).
pub(crate) const DESIGN: [Poly; UNKNOWNS] = [
    &[
        (THIRD, [2, 0, 0]),
        (THIRD, [0, 2, 0]),
        (-2.0 * THIRD, [0, 0, 2]),
    ],
    &[
        (THIRD, [2, 0, 0]),
        (-2.0 * THIRD, [0, 2, 0]),
        (THIRD, [0, 0, 2]),
    ],
    &[(2.0, [1, 1, 0])],
    &[(2.0, [1, 0, 1])],
    &[(2.0, [0, 1, 1])],
    &[(-1.0, [1, 0, 0])],
    &[(-1.0, [0, 1, 0])],
    &[(-1.0, [0, 0, 1])],
    &[(-1.0, [0, 0, 0])],
];

/// Right-hand side `t = −(x²+y²+z²)/3`.
pub(crate) const RHS: Poly = &[
    (-THIRD, [2, 0, 0]),
    (-THIRD, [0, 2, 0]),
    (-THIRD, [0, 0, 2]),
];

/// Row `Λ_i` and `t_i` of eq. 7 at `v` in closed form ([`DESIGN`] and
/// [`RHS`] without the polynomial bookkeeping).
#[inline]
pub(crate) fn design_row(v: [f64; 3]) -> ([f64; UNKNOWNS], f64) {
    let [x, y, z] = v;
    let (xx, yy, zz) = (x * x, y * y, z * z);
    (
        [
            (xx + yy - 2.0 * zz) * THIRD,
            (xx - 2.0 * yy + zz) * THIRD,
            2.0 * x * y,
            2.0 * x * z,
            2.0 * y * z,
            -x,
            -y,
            -z,
            -1.0,
        ],
        -(xx + yy + zz) * THIRD,
    )
}

#[cfg(test)]
pub(crate) fn poly_eval(p: Poly, v: [f64; 3]) -> f64 {
    p.iter()
        .map(|(c, e)| c * v[0].powi(e[0] as i32) * v[1].powi(e[1] as i32) * v[2].powi(e[2] as i32))
        .sum()
}

/// `Σ_i p(x_i) q(x_i)` from the power sums.
fn poly_inner(p: Poly, q: Poly, m: &[f64; N_MONO]) -> f64 {
    let mut acc = 0.0;
    for (cp, ep) in p {
        for (cq, eq) in q {
            acc += cp * cq * m[idx([ep[0] + eq[0], ep[1] + eq[1], ep[2] + eq[2]])];
        }
    }
    acc
}

// ---------------------------------------------------------------------------
// Streaming accumulator.

/// Streaming accumulator of the normal equations of eq. 8.
///
/// Holds the 35 power sums of degree ≤ 4 of the samples about a reference
/// point (the first sample pushed): O(1) memory whatever the log length.
/// Two accumulators [`merge`](Self::merge) exactly, so a log can be split
/// across threads.
///
/// # Examples
/// ```
/// use magcal_core::fit::{EllipsoidAccumulator, fit_ellipsoid};
/// let pts: Vec<[f64; 3]> = (0..2000).map(|i| {
///     let (t, p) = (i as f64 * 0.61, i as f64 * 0.0031);
///     [5.0 + 2.0 * t.cos() * p.sin(), -1.0 + 1.5 * t.sin() * p.sin(), 0.5 + p.cos()]
/// }).collect();
/// let (a, b) = pts.split_at(700);
/// let mut left = EllipsoidAccumulator::new();
/// left.push_slice(a).unwrap();
/// let mut right = EllipsoidAccumulator::new();
/// right.push_slice(b).unwrap();
/// left.merge(&right);
/// let streamed = left.solve().unwrap();
/// let batch = fit_ellipsoid(&pts).unwrap();
/// assert!((streamed.offset - batch.offset).norm() < 1e-9);
/// assert!((streamed.offset.x - 5.0).abs() < 1e-9);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidAccumulator {
    origin: [f64; 3],
    /// Power sums about `origin`; index 0 is the count.
    m: [f64; N_MONO],
    n: usize,
}

impl Default for EllipsoidAccumulator {
    fn default() -> Self {
        Self::new()
    }
}

impl EllipsoidAccumulator {
    /// An empty accumulator.
    pub fn new() -> Self {
        EllipsoidAccumulator {
            origin: [0.0; 3],
            m: [0.0; N_MONO],
            n: 0,
        }
    }

    /// Samples accumulated so far.
    pub fn len(&self) -> usize {
        self.n
    }

    /// `true` if no sample was accumulated.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Mean of the samples (zero if empty).
    pub fn mean(&self) -> Vector3<f64> {
        if self.n == 0 {
            return Vector3::zeros();
        }
        let n = self.n as f64;
        Vector3::new(
            self.origin[0] + self.m[1] / n,
            self.origin[1] + self.m[2] / n,
            self.origin[2] + self.m[3] / n,
        )
    }

    /// Covariance of the samples (population normalisation).
    pub fn covariance(&self) -> Matrix3<f64> {
        if self.n == 0 {
            return Matrix3::zeros();
        }
        let n = self.n as f64;
        let mu = [self.m[1] / n, self.m[2] / n, self.m[3] / n];
        let mut c = Matrix3::zeros();
        for i in 0..3 {
            for j in 0..3 {
                let mut e = [0u8; 3];
                e[i] += 1;
                e[j] += 1;
                c[(i, j)] = self.m[idx(e)] / n - mu[i] * mu[j];
            }
        }
        c
    }

    /// Adds one sample.
    ///
    /// # Errors
    /// [`Error::NonFiniteSample`] (index = samples accumulated before it);
    /// the sample is not added.
    pub fn push(&mut self, x: [f64; 3]) -> Result<()> {
        self.push_slice(std::slice::from_ref(&x))
    }

    /// Adds a slice of samples. All or nothing: if any sample is not
    /// finite, none is added.
    ///
    /// # Errors
    /// [`Error::NonFiniteSample`] with the index the first bad sample would
    /// have had in this accumulator.
    pub fn push_slice(&mut self, xs: &[[f64; 3]]) -> Result<()> {
        let Some(first) = xs.first() else {
            return Ok(());
        };
        let (saved_origin, saved_n) = (self.origin, self.n);
        if self.n == 0 {
            self.origin = *first;
        }
        let mut sums: kernel::Sums = [0.0; N_MONO - 1];
        kernel::accumulate(xs, self.origin, &mut sums);
        // A NaN or an infinity in any coordinate makes a degree-1 sum (and
        // so the whole check) non-finite: one test instead of a second pass
        // over the data. Only then is the culprit looked for.
        if !sums.iter().all(|v| v.is_finite()) {
            self.origin = saved_origin;
            return Err(first_non_finite(xs, saved_n).unwrap_or_else(|| {
                Error::DataCondition(
                    "the samples are too large to accumulate (their fourth powers overflow); \
                     rescale them (e.g. to gauss or tesla)"
                        .into(),
                )
            }));
        }
        self.m[0] += xs.len() as f64;
        for (t, v) in self.m[1..].iter_mut().zip(sums) {
            *t += v;
        }
        self.n += xs.len();
        Ok(())
    }

    /// Accumulates a slice on every core (rayon): chunks of exactly
    /// [`PARALLEL_CHUNK`] samples (the last one shorter) are summed
    /// independently and [merged](Self::merge) in their order in `xs`.
    /// Slices shorter than twice [`PARALLEL_CHUNK`] are summed as one chunk
    /// on the calling thread.
    ///
    /// **Deterministic:** the chunks depend on `xs.len()` only, never on the
    /// number of threads, and the merge order is fixed, so the result is
    /// the same bits with 1, 2 or 64 threads (a 2-core laptop and a
    /// 16-core worker of a cluster agree exactly). The per-chunk kernel is
    /// chosen at run time by the instruction set (AVX2 + FMA on x86-64,
    /// else a portable path): machines on different paths may still differ
    /// in the last bits.
    ///
    /// # Errors
    /// [`Error::NonFiniteSample`] with the index of the first bad sample in
    /// `xs`.
    pub fn from_slice_parallel(xs: &[[f64; 3]]) -> Result<Self> {
        // (Short slices must not touch rayon: its first use starts the pool.)
        if xs.len() < 2 * PARALLEL_CHUNK {
            let mut acc = Self::new();
            acc.push_slice(xs)?;
            return Ok(acc);
        }
        let chunk = PARALLEL_CHUNK;
        use rayon::prelude::*;
        let parts: Vec<Result<Self>> = xs
            .par_chunks(chunk)
            .enumerate()
            .map(|(k, c)| {
                let mut acc = Self::new();
                acc.push_slice(c).map_err(|e| match e {
                    Error::NonFiniteSample { index, value } => Error::NonFiniteSample {
                        index: index + k * chunk,
                        value,
                    },
                    other => other,
                })?;
                Ok(acc)
            })
            .collect();
        let mut total = Self::new();
        for part in parts {
            total.merge(&part?);
        }
        Ok(total)
    }

    /// Adds everything `other` accumulated (exactly: its power sums are
    /// re-centred on this accumulator's reference point).
    pub fn merge(&mut self, other: &EllipsoidAccumulator) {
        if other.n == 0 {
            return;
        }
        if self.n == 0 {
            *self = other.clone();
            return;
        }
        let delta = [
            self.origin[0] - other.origin[0],
            self.origin[1] - other.origin[1],
            self.origin[2] - other.origin[2],
        ];
        let shifted = shift_moments(&other.m, delta, 1.0);
        for (a, b) in self.m.iter_mut().zip(shifted) {
            *a += b;
        }
        self.n += other.n;
    }

    /// The normal equations of eq. 8 in the shifted, scaled frame (`mu`,
    /// `scale`): the normal matrix, the right-hand side and `tᵀt`.
    fn normal_system(
        &self,
        mu: [f64; 3],
        scale: f64,
    ) -> (
        SMatrix<f64, UNKNOWNS, UNKNOWNS>,
        SVector<f64, UNKNOWNS>,
        f64,
    ) {
        let mm = shift_moments(&self.m, mu, scale);
        let mut normal = SMatrix::<f64, UNKNOWNS, UNKNOWNS>::zeros();
        let mut rhs = SVector::<f64, UNKNOWNS>::zeros();
        for j in 0..UNKNOWNS {
            for k in j..UNKNOWNS {
                let v = poly_inner(DESIGN[j], DESIGN[k], &mm);
                normal[(j, k)] = v;
                normal[(k, j)] = v;
            }
            rhs[j] = poly_inner(DESIGN[j], RHS, &mm);
        }
        (normal, rhs, poly_inner(RHS, RHS, &mm))
    }

    /// The reciprocal condition number of the normal matrix of eq. 8 (as
    /// [`EllipsoidFit::rcond`]), also where [`Self::solve`] refuses the
    /// surface (not an ellipsoid); 0 with too few samples or no spread.
    pub fn rcond(&self) -> f64 {
        let cov = self.covariance();
        if check_count(self.n).is_err() || check_spread(&cov).is_err() {
            return 0.0;
        }
        let n = self.n as f64;
        let mu = [self.m[1] / n, self.m[2] / n, self.m[3] / n];
        let rcond = normal_rcond(&self.normal_system(mu, cov.trace().sqrt()).0);
        if rcond.is_finite() { rcond } else { 0.0 }
    }

    /// Solves the normal equations (eq. 8) for the ellipsoid.
    ///
    /// # Errors
    /// [`Error::TooFewSamples`], [`Error::LinearData`],
    /// [`Error::PlanarData`], [`Error::RankDeficient`] or
    /// [`Error::NotAnEllipsoid`].
    pub fn solve(&self) -> Result<EllipsoidFit> {
        check_count(self.n)?;
        let cov = self.covariance();
        check_spread(&cov)?;
        let n = self.n as f64;
        let mu = [self.m[1] / n, self.m[2] / n, self.m[3] / n];
        let scale = cov.trace().sqrt();
        let (normal, rhs, tt) = self.normal_system(mu, scale);
        let rcond = normal_rcond(&normal);
        if !(rcond >= MIN_RCOND) {
            return Err(Error::RankDeficient { rcond });
        }
        let u = cholesky_upper(&normal).map_err(|_| Error::RankDeficient { rcond })?;
        let e = solve_upper_normal(&u, &rhs);
        let rss = tt - 2.0 * e.dot(&rhs) + e.dot(&(normal * e));
        let algebraic_rms = (rss.max(0.0) / n).sqrt();
        let centre = Vector3::new(
            self.origin[0] + mu[0],
            self.origin[1] + mu[1],
            self.origin[2] + mu[2],
        );
        let e: [f64; 9] = e.into();
        recover(
            e,
            centre,
            scale,
            self.n,
            rcond,
            algebraic_rms,
            Solver::NormalEquations,
        )
    }
}

impl EllipsoidAccumulator {
    /// The normal equations `(ΛᵀΛ, Λᵀt, tᵀt)` of eq. 8 for these samples
    /// in the coordinates `(x − centre) / scale` (for cross-validation:
    /// a held-out fold's sums in the training fold's coordinates).
    pub(crate) fn normal_system_at(
        &self,
        centre: &Vector3<f64>,
        scale: f64,
    ) -> (
        SMatrix<f64, UNKNOWNS, UNKNOWNS>,
        SVector<f64, UNKNOWNS>,
        f64,
    ) {
        let delta = [
            centre.x - self.origin[0],
            centre.y - self.origin[1],
            centre.z - self.origin[2],
        ];
        let mm = shift_moments(&self.m, delta, scale);
        let mut normal = SMatrix::<f64, UNKNOWNS, UNKNOWNS>::zeros();
        let mut rhs = SVector::<f64, UNKNOWNS>::zeros();
        for j in 0..UNKNOWNS {
            for k in j..UNKNOWNS {
                let v = poly_inner(DESIGN[j], DESIGN[k], &mm);
                normal[(j, k)] = v;
                normal[(k, j)] = v;
            }
            rhs[j] = poly_inner(DESIGN[j], RHS, &mm);
        }
        (normal, rhs, poly_inner(RHS, RHS, &mm))
    }
}

pub(crate) fn first_non_finite(xs: &[[f64; 3]], base: usize) -> Option<Error> {
    xs.iter().enumerate().find_map(|(i, x)| {
        x.iter()
            .find(|v| !v.is_finite())
            .map(|&value| Error::NonFiniteSample {
                index: base + i,
                value,
            })
    })
}

fn check_count(n: usize) -> Result<()> {
    if n < UNKNOWNS {
        return Err(Error::TooFewSamples {
            got: n,
            need: UNKNOWNS,
            what: "the ellipsoid fit",
        });
    }
    Ok(())
}

/// Refuses samples on a line or in a plane (covariance eigenvalues).
pub(crate) fn check_spread(cov: &Matrix3<f64>) -> Result<()> {
    let mut ev: Vec<f64> = SymmetricEigen::new(*cov)
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0))
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if !(ev[0] > 0.0) {
        return Err(Error::LinearData { ratio: 0.0 });
    }
    let r2 = (ev[1] / ev[0]).sqrt();
    if r2 < MIN_SPREAD_RATIO {
        return Err(Error::LinearData { ratio: r2 });
    }
    let r3 = (ev[2] / ev[0]).sqrt();
    if r3 < MIN_SPREAD_RATIO {
        return Err(Error::PlanarData { ratio: r3 });
    }
    Ok(())
}

/// From `e` (normalised coordinates) to `x0`, `S`, `u` (algorithm.md §2).
pub(crate) fn recover(
    e: [f64; 9],
    centre: Vector3<f64>,
    scale: f64,
    n_samples: usize,
    rcond: f64,
    algebraic_rms: f64,
    solver: Solver,
) -> Result<EllipsoidFit> {
    let a11 = (1.0 + e[0] + e[1]) / 3.0;
    let a22 = a11 - e[1];
    let a33 = a11 - e[0];
    let a = Matrix3::new(a11, e[2], e[3], e[2], a22, e[4], e[3], e[4], a33);
    let eig = SymmetricEigen::new(a).eigenvalues;
    let not_ellipsoid = |sign: f64| Error::NotAnEllipsoid {
        eigenvalues: [eig[0] * sign, eig[1] * sign, eig[2] * sign],
    };
    if eig.iter().any(|v| !(*v > 0.0)) {
        return Err(not_ellipsoid(1.0));
    }
    let ua = cholesky_upper(&a).map_err(|_| not_ellipsoid(1.0))?;
    let x0n = solve_upper_normal(&ua, &(Vector3::new(e[5], e[6], e[7]) * 0.5));
    let inv_u = e[8] + x0n.dot(&(a * x0n));
    if !(inv_u > 0.0) || !inv_u.is_finite() {
        // S = u·â with u ≤ 0: an empty (imaginary) quadric.
        return Err(not_ellipsoid(inv_u.signum()));
    }
    let s_norm = a / inv_u;
    let offset = centre + x0n * scale;
    let s = s_norm / (scale * scale);
    Ok(EllipsoidFit {
        offset,
        u: s.trace(),
        s,
        e,
        centre,
        scale,
        rcond,
        algebraic_rms,
        n_samples,
        solver,
    })
}

/// `sqrt(λmin / λmax)` of a symmetric positive semi-definite normal matrix
/// (0 when it is zero).
fn normal_rcond(normal: &SMatrix<f64, UNKNOWNS, UNKNOWNS>) -> f64 {
    let eig = SymmetricEigen::new(*normal).eigenvalues;
    let lmax = eig.max();
    let lmin = eig.min().max(0.0);
    if lmax > 0.0 {
        (lmin / lmax).sqrt()
    } else {
        0.0
    }
}

/// Fits the ellipsoid to a slice of samples by column-pivoted QR of the
/// m × 9 design (eq. 7) in centred and scaled coordinates.
///
/// Needs `72 · m` bytes for the design; for unbounded logs use
/// [`EllipsoidAccumulator`] or [`fit_ellipsoid_streaming`].
///
/// # Errors
/// [`Error::TooFewSamples`], [`Error::NonFiniteSample`],
/// [`Error::LinearData`], [`Error::PlanarData`], [`Error::RankDeficient`]
/// or [`Error::NotAnEllipsoid`].
///
/// # Examples
/// ```
/// use magcal_core::fit::fit_ellipsoid;
/// // A sphere of radius 2 about (1, 2, 3).
/// let pts: Vec<[f64; 3]> = (0..500).map(|i| {
///     let (t, p) = (i as f64 * 2.39996, (1.0 - 2.0 * (i as f64 + 0.5) / 500.0).acos());
///     [1.0 + 2.0 * t.cos() * p.sin(), 2.0 + 2.0 * t.sin() * p.sin(), 3.0 + 2.0 * p.cos()]
/// }).collect();
/// let fit = fit_ellipsoid(&pts).unwrap();
/// assert!((fit.offset - nalgebra::Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-10);
/// assert!((fit.s - nalgebra::Matrix3::identity() * 0.25).norm() < 1e-10);
///
/// // One circle is a plane, not an ellipsoid.
/// let circle: Vec<[f64; 3]> = (0..100).map(|i| {
///     let t = i as f64 * 0.0628;
///     [t.cos(), t.sin(), 0.3]
/// }).collect();
/// assert!(matches!(fit_ellipsoid(&circle), Err(magcal_core::Error::PlanarData { .. })));
/// ```
pub fn fit_ellipsoid(xs: &[[f64; 3]]) -> Result<EllipsoidFit> {
    const ALL: [usize; UNKNOWNS] = [0, 1, 2, 3, 4, 5, 6, 7, 8];
    fit_columns(xs, &ALL, "the ellipsoid fit")
}

/// The batch QR fit with the design restricted to the columns `cols` of
/// [`DESIGN`] (the other unknowns are fixed at 0 in the solution handed to
/// `recover`): the full fit, and the `sphere`/`diag` models of
/// [`super::models`]. `what` names the fit in a [`Error::TooFewSamples`].
pub(crate) fn fit_columns(
    xs: &[[f64; 3]],
    cols: &[usize],
    what: &'static str,
) -> Result<EllipsoidFit> {
    if let Some(err) = first_non_finite(xs, 0) {
        return Err(err);
    }
    let k = cols.len();
    if xs.len() < k {
        return Err(Error::TooFewSamples {
            got: xs.len(),
            need: k,
            what,
        });
    }
    let m = xs.len();
    let mf = m as f64;
    let mean = xs.iter().map(|x| Vector3::from(*x)).sum::<Vector3<f64>>() / mf;
    let mut cov = Matrix3::zeros();
    for x in xs {
        let d = Vector3::from(*x) - mean;
        cov += d * d.transpose();
    }
    cov /= mf;
    check_spread(&cov)?;
    let scale = cov.trace().sqrt();

    let mut a = vec![0.0; m * k];
    let mut b = vec![0.0; m];
    let inv = 1.0 / scale;
    for (i, x) in xs.iter().enumerate() {
        let v = [
            (x[0] - mean.x) * inv,
            (x[1] - mean.y) * inv,
            (x[2] - mean.z) * inv,
        ];
        let (row, rhs) = design_row(v);
        for (j, &c) in cols.iter().enumerate() {
            a[j * m + i] = row[c];
        }
        b[i] = rhs;
    }
    let sol = crate::linalg::lstsq::solve(&a, &b, m, k);
    if !(sol.rcond >= MIN_RCOND) {
        return Err(Error::RankDeficient { rcond: sol.rcond });
    }
    let mut rss = 0.0;
    for (i, bi) in b.iter().enumerate() {
        let r: f64 = (0..k).map(|j| a[j * m + i] * sol.solution[j]).sum::<f64>() - bi;
        rss += r * r;
    }
    let mut e = [0.0; 9];
    for (&c, s) in cols.iter().zip(&sol.solution) {
        e[c] = *s;
    }
    recover(e, mean, scale, m, sol.rcond, (rss / mf).sqrt(), Solver::Qr)
}

/// Fits the ellipsoid by the streaming normal equations
/// ([`EllipsoidAccumulator`]) in one pass over the slice, split across
/// every core for long slices ([`EllipsoidAccumulator::from_slice_parallel`]).
///
/// # Errors
/// As [`EllipsoidAccumulator::solve`], plus [`Error::NonFiniteSample`].
pub fn fit_ellipsoid_streaming(xs: &[[f64; 3]]) -> Result<EllipsoidFit> {
    EllipsoidAccumulator::from_slice_parallel(xs)?.solve()
}

/// Below this reciprocal condition number [`fit_ellipsoid_auto`] re-solves
/// by QR: the normal equations square the condition number, so from here
/// on they would give up more than about six of the sixteen digits.
pub const AUTO_QR_BELOW_RCOND: f64 = 1e-3;

/// Step 1 (eq. 6–8) by the fastest solver that is accurate for the data:
/// the streaming normal equations ([`fit_ellipsoid_streaming`], parallel,
/// no m × 9 matrix), re-solved by column-pivoted QR ([`fit_ellipsoid`])
/// when the design's reciprocal condition number is below
/// [`AUTO_QR_BELOW_RCOND`] (samples covering little of the ellipsoid).
///
/// # Examples
/// ```
/// use magcal_core::fit::{Solver, fit_ellipsoid, fit_ellipsoid_auto};
/// let pts: Vec<[f64; 3]> = (0..4000).map(|i| {
///     let (t, p) = (i as f64 * 0.61, i as f64 * 0.0031 % 3.1);
///     [0.2 + 0.5 * t.cos() * p.sin(), -0.1 + 0.45 * t.sin() * p.sin(), 0.05 + 0.52 * p.cos()]
/// }).collect();
/// let fast = fit_ellipsoid_auto(&pts).unwrap();
/// assert_eq!(fast.solver, Solver::NormalEquations);
/// assert!((fast.offset - fit_ellipsoid(&pts).unwrap().offset).norm() < 1e-12);
/// ```
///
/// # Errors
/// As [`fit_ellipsoid`].
pub fn fit_ellipsoid_auto(xs: &[[f64; 3]]) -> Result<EllipsoidFit> {
    match fit_ellipsoid_streaming(xs) {
        Ok(fit) if fit.rcond >= AUTO_QR_BELOW_RCOND => Ok(fit),
        // Ill-conditioned, or refused as rank-deficient only because the
        // squared condition number crossed the threshold: QR decides.
        Ok(_) | Err(Error::RankDeficient { .. }) => fit_ellipsoid(xs),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Points on the ellipsoid x = C·unit + x0, spread over the sphere.
    fn ellipsoid_points(c: &Matrix3<f64>, x0: Vector3<f64>, n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let t = i as f64 * 2.399963229728653;
                let r = (1.0 - z * z).sqrt();
                let p = c * Vector3::new(r * t.cos(), r * t.sin(), z) + x0;
                [p.x, p.y, p.z]
            })
            .collect()
    }

    #[test]
    fn closed_form_design_row_is_the_polynomial_one() {
        let v = [0.3, -1.2, 0.7];
        let (row, rhs) = design_row(v);
        for (r, p) in row.iter().zip(DESIGN) {
            assert!((r - poly_eval(p, v)).abs() < 1e-15);
        }
        assert!((rhs - poly_eval(RHS, v)).abs() < 1e-15);
    }

    #[test]
    fn monomial_tables_agree() {
        let v = [1.3, -0.7, 2.1];
        let mono = monomials(v[0], v[1], v[2]);
        for (n, e) in EXPS.iter().enumerate().skip(1) {
            let direct = v[0].powi(e[0] as i32) * v[1].powi(e[1] as i32) * v[2].powi(e[2] as i32);
            assert!((mono[n - 1] - direct).abs() < 1e-12, "{e:?}");
            assert_eq!(idx(*e), n);
        }
    }

    #[test]
    fn parallel_accumulation_equals_serial_and_names_the_bad_sample() {
        let c = Matrix3::new(0.5, 0.01, 0.0, 0.0, 0.45, 0.02, 0.0, 0.0, 0.52);
        let pts = ellipsoid_points(&c, Vector3::new(0.2, -0.1, 0.05), 5 * PARALLEL_CHUNK + 17);
        let mut serial = EllipsoidAccumulator::new();
        serial.push_slice(&pts).unwrap();
        let par = EllipsoidAccumulator::from_slice_parallel(&pts).unwrap();
        assert_eq!(par.len(), pts.len());
        let (a, b) = (serial.solve().unwrap(), par.solve().unwrap());
        assert!((a.offset - b.offset).norm() < 1e-13);
        assert!((a.s - b.s).norm() < 1e-12 * a.s.norm());
        let auto = fit_ellipsoid_auto(&pts).unwrap();
        assert_eq!(auto.solver, Solver::NormalEquations);
        assert!((auto.offset - fit_ellipsoid(&pts).unwrap().offset).norm() < 1e-12);

        let mut bad = pts.clone();
        let at = 3 * PARALLEL_CHUNK + 5;
        bad[at][1] = f64::NAN;
        bad[at + 9][0] = f64::INFINITY;
        match EllipsoidAccumulator::from_slice_parallel(&bad) {
            Err(Error::NonFiniteSample { index, .. }) => assert_eq!(index, at),
            other => panic!("{other:?}"),
        }
        // All or nothing: a refused slice leaves the accumulator as it was.
        let mut acc = EllipsoidAccumulator::new();
        acc.push_slice(&pts[..100]).unwrap();
        let before = acc.clone();
        assert!(acc.push_slice(&bad[at - 10..at + 10]).is_err());
        assert_eq!(acc, before);
        // Finite samples whose fourth powers overflow are refused too.
        let mut acc = EllipsoidAccumulator::new();
        assert!(matches!(
            acc.push_slice(&[[0.0; 3], [1e200, 0.0, 0.0]]),
            Err(Error::DataCondition(_))
        ));
        assert!(acc.is_empty());
    }

    #[test]
    fn auto_falls_back_to_qr_for_a_poorly_covered_ellipsoid() {
        // A thin cap of the sphere: the design is ill-conditioned.
        let pts: Vec<[f64; 3]> = (0..3000)
            .map(|i| {
                let t = i as f64 * 2.399963229728653;
                let z = 1.0 - 0.02 * (i as f64 + 0.5) / 3000.0;
                let r = (1.0 - z * z).sqrt();
                [r * t.cos(), r * t.sin(), z]
            })
            .collect();
        let fit = fit_ellipsoid_auto(&pts).unwrap();
        assert_eq!(fit.solver, Solver::Qr);
        assert!(fit.rcond < AUTO_QR_BELOW_RCOND);
    }

    /// The accumulator's rcond is the streaming fit's, and stays finite
    /// for a surface that is not an ellipsoid (found by the `calibrate`
    /// fuzz target: a NaN condition number in an `Ok`).
    #[test]
    fn accumulator_rcond_is_the_fits_and_finite_for_a_hyperboloid() {
        let c = Matrix3::new(1.2, 0.05, -0.02, 0.0, 0.9, 0.03, 0.01, 0.0, 1.05) * 3000.0;
        let pts = ellipsoid_points(&c, Vector3::new(15.0, -8.0, 4.0), 2000);
        let acc = EllipsoidAccumulator::from_slice_parallel(&pts).unwrap();
        let fit = acc.solve().unwrap();
        assert!(
            (acc.rcond() - fit.rcond).abs() <= 1e-12 * fit.rcond,
            "{}",
            acc.rcond()
        );
        // x² + y² − z² = 1: a hyperboloid.
        let hyp: Vec<[f64; 3]> = (0..400)
            .map(|i| {
                let (u, v) = (f64::from(i % 20) * 0.3, f64::from(i / 20) * 0.1 - 1.0);
                [v.cosh() * u.cos(), v.cosh() * u.sin(), v.sinh()]
            })
            .collect();
        let acc = EllipsoidAccumulator::from_slice_parallel(&hyp).unwrap();
        assert!(acc.solve().is_err());
        let r = acc.rcond();
        assert!(r.is_finite() && r > 0.0, "{r}");
    }

    #[test]
    fn recovers_a_known_ellipsoid_both_solvers() {
        let c = Matrix3::new(1.2, 0.05, -0.02, 0.0, 0.9, 0.03, 0.01, 0.0, 1.05) * 3000.0;
        let x0 = Vector3::new(1500.0, -800.0, 420.0);
        let pts = ellipsoid_points(&c, x0, 3000);
        let t = c.try_inverse().unwrap();
        let s_true = t.transpose() * t;
        for fit in [
            fit_ellipsoid(&pts).unwrap(),
            fit_ellipsoid_streaming(&pts).unwrap(),
        ] {
            assert!((fit.offset - x0).norm() < 1e-8 * 3000.0, "{:?}", fit.offset);
            assert!(
                (fit.s - s_true).norm() < 1e-10 * s_true.norm(),
                "{:?}",
                fit.solver
            );
            assert!((fit.u - s_true.trace()).abs() < 1e-10 * s_true.trace());
            // From power sums the residual is a difference of O(1) terms,
            // so its floor is √ε ≈ 1e-8, not ε.
            let floor = match fit.solver {
                Solver::Qr => 1e-10,
                Solver::NormalEquations | Solver::Auto => 1e-7,
            };
            assert!(fit.algebraic_rms < floor, "{}", fit.algebraic_rms);
        }
    }

    #[test]
    fn the_erratum_matters_for_tilted_ellipsoids() {
        // With x0 having x and z components and a nonzero â13, the printed
        // e9 (missing the factor 2 on â13·x0·z0) would give the wrong u.
        let c = Matrix3::new(1.0, 0.0, 0.3, 0.0, 1.0, 0.0, 0.3, 0.0, 1.0);
        let x0 = Vector3::new(2.0, 0.0, 3.0);
        // Partial coverage (a cap of the sphere) so that the normalisation
        // centre (the mean) is far from x0 and the term is not negligible.
        let cap: Vec<[f64; 3]> = ellipsoid_points(&Matrix3::identity(), Vector3::zeros(), 1600)
            .into_iter()
            .filter(|p| p[0] + p[2] > 0.2)
            .map(|p| {
                let q = c * Vector3::from(p) + x0;
                [q.x, q.y, q.z]
            })
            .collect();
        let fit = fit_ellipsoid(&cap).unwrap();
        let t = c.try_inverse().unwrap();
        let s_true = t.transpose() * t;
        assert!((fit.s - s_true).norm() < 1e-9);
        // The printed formula, evaluated on the same solution (normalised
        // coordinates): 1/u would be off by â13·x0·z0 in those units.
        let e = fit.e;
        let a11 = (1.0 + e[0] + e[1]) / 3.0;
        let a = Matrix3::new(
            a11,
            e[2],
            e[3],
            e[2],
            a11 - e[1],
            e[4],
            e[3],
            e[4],
            a11 - e[0],
        );
        let x0n = (fit.offset - fit.centre) / fit.scale;
        let correct = e[8] + x0n.dot(&(a * x0n));
        let printed = correct - a[(0, 2)] * x0n.x * x0n.z;
        assert!(x0n.x.abs() > 0.1 && x0n.z.abs() > 0.1, "{x0n:?}");
        assert!(
            (correct - printed).abs() > 1e-3 * correct.abs(),
            "{correct} vs {printed}"
        );
    }

    #[test]
    fn refusals_are_typed() {
        let pts = ellipsoid_points(&Matrix3::identity(), Vector3::zeros(), 200);
        assert_eq!(
            fit_ellipsoid(&pts[..8]).unwrap_err(),
            Error::TooFewSamples {
                got: 8,
                need: 9,
                what: "the ellipsoid fit"
            }
        );
        let mut bad = pts.clone();
        bad[17][2] = f64::NAN;
        assert!(matches!(
            fit_ellipsoid(&bad),
            Err(Error::NonFiniteSample { index: 17, .. })
        ));
        let mut acc = EllipsoidAccumulator::new();
        acc.push_slice(&pts[..10]).unwrap();
        assert!(matches!(
            acc.push_slice(&bad),
            Err(Error::NonFiniteSample { index: 27, .. })
        ));
        assert_eq!(acc.len(), 10, "a refused slice adds nothing");
        let line: Vec<[f64; 3]> = (0..50).map(|i| [i as f64, 2.0 * i as f64, 1.0]).collect();
        assert!(matches!(
            fit_ellipsoid(&line),
            Err(Error::LinearData { .. })
        ));
        assert!(matches!(
            fit_ellipsoid_streaming(&line),
            Err(Error::LinearData { .. })
        ));
        // A hyperboloid of one sheet: x² + y² − z² = 1.
        let hyper: Vec<[f64; 3]> = (0..400)
            .map(|i| {
                let t = i as f64 * 0.37;
                let h = (i as f64 / 400.0 - 0.5) * 2.0;
                let r = (1.0 + h * h).sqrt();
                [r * t.cos(), r * t.sin(), h]
            })
            .collect();
        for r in [fit_ellipsoid(&hyper), fit_ellipsoid_streaming(&hyper)] {
            assert!(matches!(r, Err(Error::NotAnEllipsoid { .. })), "{r:?}");
        }
        // Two parallel circles: points on a cylinder — 3-D spread but the
        // quadric through them is not unique.
        let cyl: Vec<[f64; 3]> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.31;
                [t.cos(), t.sin(), if i % 2 == 0 { 0.5 } else { -0.5 }]
            })
            .collect();
        for r in [fit_ellipsoid(&cyl), fit_ellipsoid_streaming(&cyl)] {
            assert!(matches!(r, Err(Error::RankDeficient { .. })), "{r:?}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn streaming_merge_equals_batch(
            split in 10usize..990,
            off in proptest::array::uniform3(-1e3f64..1e3),
            skew in proptest::array::uniform3(-0.2f64..0.2),
        ) {
            let c = Matrix3::new(1.0, skew[0], skew[1], 0.0, 0.8, skew[2], 0.0, 0.0, 1.2) * 50.0;
            let pts = ellipsoid_points(&c, Vector3::from(off), 1000);
            let mut noisy = pts.clone();
            for (i, p) in noisy.iter_mut().enumerate() {
                p[i % 3] += ((i * 7919) % 13) as f64 * 0.01 - 0.06;
            }
            let batch = fit_ellipsoid(&noisy).unwrap();
            let mut a = EllipsoidAccumulator::new();
            a.push_slice(&noisy[..split]).unwrap();
            let mut b = EllipsoidAccumulator::new();
            for p in &noisy[split..] { b.push(*p).unwrap(); }
            a.merge(&b);
            prop_assert_eq!(a.len(), 1000);
            let streamed = a.solve().unwrap();
            prop_assert!((streamed.offset - batch.offset).norm() < 1e-7 * 50.0);
            prop_assert!((streamed.s - batch.s).norm() < 1e-7 * batch.s.norm());
        }
    }
}
