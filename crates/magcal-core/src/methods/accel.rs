//! `accel`: accelerometer-aided alignment (algorithm.md §8).
//!
//! With gravity measured in every near-static sample, the component of the
//! true field along gravity is the same everywhere on a survey: the
//! dot-product invariant `b_i · d_i = F sin I`. In the sphere space of
//! step 1, `y_i = U (x_i − x0)`, and with `T = D U`:
//!
//! ```text
//! y_iᵀ Dᵀ d_i = c,    c = sin I   (unit field)
//! ```
//!
//! is linear in the nine entries of `W = Dᵀ / c`. magcal solves
//! `Σ_ab y_ia W_ab d_ib = 1` by least squares over the static samples,
//! flips W if `det W < 0` (then `c < 0`: the field points up — southern
//! hemisphere), takes the nearest rotation by SVD, and then refines
//! everything jointly — `x0`, the six entries of `U`, the rotation and `c`
//! — by Levenberg–Marquardt on two kinds of residual, each weighted by its
//! own robust noise estimate: the sphere residual `|U (x − x0)| − 1` of
//! every sample and the dot residual `(D U (x − x0)) · d − c` of every
//! static sample. Samples whose residual exceeds
//! [`OUTLIER_THRESHOLD`] robust standard deviations are rejected and the
//! fit repeated.
//!
//! No vertical turns are needed and turns a few degrees off vertical do
//! not matter. The result aligns the magnetometer to the accelerometer
//! frame, which is the body frame to the extent the accelerometer is.
//!
//! Sign convention: a resting accelerometer reads the specific force,
//! pointing *up*; gravity's direction is `d = −a / |a|`.

use nalgebra::{DMatrix, Matrix3, Rotation3, SMatrix, SVector, Vector3};

use crate::conventions::{AccelConvention, ConventionOptions, SignSource};
use crate::error::{Error, Result};
use crate::fit::Solver;
use crate::methods::paper::{Step1, step1};
use crate::optimize::Termination;
use crate::optimize::lm::{self, LeastSquares, LmOptions};
use crate::stats::{median, median_and_sigma_in_place};

/// Residuals beyond this many robust standard deviations (1.4826 · MAD)
/// are rejected as outliers (the one threshold of [`crate::stats`]).
pub use crate::stats::OUTLIER_THRESHOLD;

/// Near-static samples needed at least.
pub const MIN_STATIC: usize = 20;

/// Options of the accelerometer-aided method.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelOptions {
    /// A sample is near-static when `| |a| − g | ≤ accel_tolerance · g`,
    /// `g` the median `|a|` (so any accelerometer unit works).
    pub accel_tolerance: f64,
    /// … and, with a gyro, when its rate is at most this, rad/s (the
    /// pipeline converts the gyro to rad/s first, [`crate::methods::gyro`];
    /// with its unit undetermined the rate is not tested). Slow turning is
    /// fine: what spoils the invariant is linear acceleration, which the
    /// `|a|` test catches; the rate test bounds the effects of a time skew
    /// between the sensors and of a lever arm, which grow with the rate.
    pub max_gyro_rate: f64,
    /// Jointly refine x0 and U with the rotation (both residual kinds).
    pub joint: bool,
    /// Reject outliers (see [`OUTLIER_THRESHOLD`]).
    pub robust: bool,
}

impl Default for AccelOptions {
    fn default() -> Self {
        AccelOptions {
            accel_tolerance: 0.05,
            max_gyro_rate: 2.0,
            joint: true,
            robust: true,
        }
    }
}

/// The result of the accelerometer-aided method.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelResult {
    /// Hard-iron offset.
    pub offset: Vector3<f64>,
    /// `T = D U` with `|T (x − x0)| ≈ 1`.
    pub correction: Matrix3<f64>,
    /// The rotation D.
    pub rotation: Matrix3<f64>,
    /// The refined `U` (upper triangular).
    pub u: Matrix3<f64>,
    /// `c = sin I`.
    pub sin_inclination: f64,
    /// Indices of the near-static samples used for the invariant.
    pub static_indices: Vec<usize>,
    /// Samples rejected as outliers (indices into the input).
    pub rejected: Vec<usize>,
    /// Robust noise of the sphere residual (unit field).
    pub sigma_sphere: f64,
    /// Robust noise of the dot residual (unit field).
    pub sigma_dot: f64,
    /// Covariance of the 13 refined parameters (x0 3, U upper 6 in
    /// row order u11 u12 u13 u22 u23 u33, rotation 3, c 1), if the joint
    /// refinement ran.
    pub covariance: Option<DMatrix<f64>>,
    /// LM iterations of the final refinement.
    pub iterations: usize,
    /// Why the final refinement stopped.
    pub termination: Termination,
    /// Step 1 on all samples (the starting point).
    pub step1: Step1,
    /// The accelerometer's convention used, as a sign: `+1` specific
    /// force (gravity is `−a`), `−1` gravity (gravity is `+a`).
    pub accel_sign: f64,
    /// How the signs were settled.
    pub conventions: Option<crate::conventions::ConventionsReport>,
}

/// Indices of near-static samples and their gravity directions (a
/// sample whose accelerometer or gyro is not finite is not one).
///
/// # Errors
/// [`Error::LengthMismatch`].
pub fn static_samples(
    accel: &[[f64; 3]],
    gyro: Option<&[[f64; 3]]>,
    opts: &AccelOptions,
) -> Result<(Vec<usize>, Vec<Vector3<f64>>)> {
    if let Some(g) = gyro
        && g.len() != accel.len()
    {
        return Err(Error::LengthMismatch {
            what: "the gyro",
            got: g.len(),
            samples: accel.len(),
        });
    }
    // A non-finite reading is not a near-static sample (the caller warns
    // about it); the others decide.
    let norms: Vec<f64> = accel.iter().map(|a| Vector3::from(*a).norm()).collect();
    let finite: Vec<f64> = norms.iter().copied().filter(|v| v.is_finite()).collect();
    let g = median(&finite);
    let mut idx = Vec::with_capacity(accel.len());
    let mut dirs = Vec::with_capacity(accel.len());
    for (i, a) in accel.iter().enumerate() {
        if !(g > 0.0) || !((norms[i] - g).abs() <= opts.accel_tolerance * g) {
            continue;
        }
        if let Some(gy) = gyro {
            let w = Vector3::from(gy[i]);
            if !(w.norm() <= opts.max_gyro_rate) {
                continue;
            }
        }
        idx.push(i);
        dirs.push(-Vector3::from(*a) / norms[i]);
    }
    Ok((idx, dirs))
}

fn check_gravity_spread(dirs: &[Vector3<f64>]) -> Result<()> {
    let mut scatter = Matrix3::zeros();
    for d in dirs {
        scatter += d * d.transpose();
    }
    scatter /= dirs.len() as f64;
    let ev = nalgebra::SymmetricEigen::new(scatter).eigenvalues;
    let ratio = (ev.min().max(0.0) / ev.max()).sqrt();
    if !(ratio >= 0.05) {
        return Err(Error::GravityNotVaried { ratio });
    }
    Ok(())
}

/// The linear solve for `W = Dᵀ / c`.
fn linear_w(ys: &[Vector3<f64>], ds: &[Vector3<f64>]) -> Result<Matrix3<f64>> {
    let m = ys.len();
    let mut a = vec![0.0; m * 9];
    for (i, (y, d)) in ys.iter().zip(ds).enumerate() {
        for r in 0..3 {
            for c in 0..3 {
                a[(r * 3 + c) * m + i] = y[r] * d[c];
            }
        }
    }
    let b = vec![1.0; m];
    let sol = crate::linalg::lstsq::solve(&a, &b, m, 9);
    if !(sol.rcond >= 1e-8) {
        return Err(Error::GravityNotVaried { ratio: sol.rcond });
    }
    let e = &sol.solution;
    Ok(Matrix3::new(
        e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8],
    ))
}

/// `W = Dᵀ / c` projected for a hemisphere `h` (the sign of c) and a
/// handedness `m` (det D): `h W` is `Dᵀ / |c|`; its nearest orthogonal
/// matrix with determinant `m` is Dᵀ (SVD), its scale `1/|c|`.
fn project_w(w: &Matrix3<f64>, h: f64, m: f64) -> (Matrix3<f64>, f64) {
    let w = w * h;
    let svd = w.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v"));
    let fix = (u * vt).determinant().signum() * m;
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, fix)) * vt;
    let scale = svd.singular_values.mean();
    (r.transpose(), h / scale)
}

/// Number of refined parameters: x0 (3), U upper (6), δ (3), c (1).
const N_PARAMS: usize = 13;

type Vec13 = SVector<f64, N_PARAMS>;
type Mat13 = SMatrix<f64, N_PARAMS, N_PARAMS>;

/// Parameter vector: x0 (3), U upper (6), rotation vector δ (3), c (1).
struct Params {
    offset: Vector3<f64>,
    u: Matrix3<f64>,
    rotation: Matrix3<f64>,
    c: f64,
}

impl Params {
    fn pack(&self) -> Vec13 {
        let u = &self.u;
        Vec13::from_column_slice(&[
            self.offset.x,
            self.offset.y,
            self.offset.z,
            u[(0, 0)],
            u[(0, 1)],
            u[(0, 2)],
            u[(1, 1)],
            u[(1, 2)],
            u[(2, 2)],
            0.0,
            0.0,
            0.0,
            self.c,
        ])
    }

    /// Parameters from a packed vector; the rotation is `exp(δ) · base`.
    fn unpack(p: &Vec13, base: &Matrix3<f64>) -> Params {
        let u = Matrix3::new(p[3], p[4], p[5], 0.0, p[6], p[7], 0.0, 0.0, p[8]);
        let rot = Rotation3::new(rotation_vector(p)).into_inner() * base;
        Params {
            offset: Vector3::new(p[0], p[1], p[2]),
            u,
            rotation: rot,
            c: p[12],
        }
    }
}

/// The rotation vector δ of a packed parameter vector.
fn rotation_vector(p: &Vec13) -> Vector3<f64> {
    Vector3::new(p[9], p[10], p[11])
}

/// The left Jacobian of SO(3) at δ: `exp(δ + ε) ≈ exp(J_l(δ) ε) exp(δ)`,
/// `J_l = I + (1 − cos θ)/θ² [δ]× + (θ − sin θ)/θ³ [δ]×²`, θ = |δ|.
fn left_jacobian(delta: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = delta.norm_squared();
    let (a, b) = if t2 < 1e-8 {
        // Taylor series; the next terms are below 1e-17.
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        let (s, c) = t.sin_cos();
        ((1.0 - c) / t2, (t - s) / (t2 * t))
    };
    let k = delta.cross_matrix();
    Matrix3::identity() + k * a + k * k * b
}

/// Adds `row rowᵀ` to the upper triangle of `a` and `row · r` to `g`, for
/// a Jacobian row whose non-zero entries are the `N` from `OFF` on.
#[inline(always)]
fn accumulate<const OFF: usize, const N: usize>(
    a: &mut [[f64; N_PARAMS]; N_PARAMS],
    g: &mut [f64; N_PARAMS],
    row: &[f64; N],
    r: f64,
) {
    for i in 0..N {
        let ri = row[i];
        g[OFF + i] += ri * r;
        for j in i..N {
            a[OFF + i][OFF + j] += ri * row[j];
        }
    }
}

/// The whitened residuals: the sphere residual of every sample in
/// `sphere_x` and the dot residual of every static sample in `dot_x`.
struct Problem {
    /// Samples of the sphere residual.
    sphere_x: Vec<Vector3<f64>>,
    /// Indices (into the input) of the static samples.
    dot_idx: Vec<usize>,
    /// The static samples, in `dot_idx` order.
    dot_x: Vec<Vector3<f64>>,
    /// Their gravity directions.
    dirs: Vec<Vector3<f64>>,
    w_sphere: f64,
    w_dot: f64,
}

impl Problem {
    fn residuals(&self, p: &Params, joint: bool, out: &mut Vec<f64>) {
        out.clear();
        if joint {
            for x in &self.sphere_x {
                let y = p.u * (x - p.offset);
                out.push(self.w_sphere * (y.norm() - 1.0));
            }
        }
        for (x, d) in self.dot_x.iter().zip(&self.dirs) {
            let y = p.u * (x - p.offset);
            let v = p.rotation * y;
            out.push(self.w_dot * (v.dot(d) - p.c));
        }
    }

    /// The sum of the squared residuals (the same values, in the same order,
    /// as [`Problem::residuals`]).
    fn cost(&self, p: &Params, joint: bool) -> f64 {
        let mut f = 0.0;
        if joint {
            for x in &self.sphere_x {
                let y = p.u * (x - p.offset);
                let r = self.w_sphere * (y.norm() - 1.0);
                f += r * r;
            }
        }
        for (x, d) in self.dot_x.iter().zip(&self.dirs) {
            let y = p.u * (x - p.offset);
            let v = p.rotation * y;
            let r = self.w_dot * (v.dot(d) - p.c);
            f += r * r;
        }
        f
    }

    /// `JᵀJ` and `Jᵀr` at `p` (whose rotation is `exp(δ) · base`), with
    /// the analytic Jacobian accumulated row by row: over all 13
    /// parameters, or with `all` false over δ and c only (the other
    /// entries are then zero).
    ///
    /// With `z = x − x0`, `y = U z`, `v = R y`:
    /// - sphere, `r = w (|y| − 1)`: `∂r/∂x0 = −w Uᵀ y / |y|`,
    ///   `∂r/∂U_ab = w y_a z_b / |y|`;
    /// - dot, `r = w (dᵀ v − c)` with `q = w Rᵀ d`: `∂r/∂x0 = −Uᵀ q`,
    ///   `∂r/∂U_ab = q_a z_b`, `∂r/∂δ = w J_l(δ)ᵀ (v × d)`, `∂r/∂c = −w`.
    fn normal_equations(
        &self,
        p: &Params,
        delta: &Vector3<f64>,
        joint: bool,
        all: bool,
    ) -> (Mat13, Vec13) {
        let mut a = [[0.0; N_PARAMS]; N_PARAMS];
        let mut g = [0.0; N_PARAMS];
        let ut = p.u.transpose();
        let (o, u) = (p.offset, p.u);
        if joint && all {
            let w = self.w_sphere;
            for x in &self.sphere_x {
                let z = x - o;
                let y = u * z;
                let n = y.norm();
                let r = w * (n - 1.0);
                let ky = y * (w / n);
                let s = ut * ky;
                let row = [
                    -s.x,
                    -s.y,
                    -s.z,
                    ky.x * z.x,
                    ky.x * z.y,
                    ky.x * z.z,
                    ky.y * z.y,
                    ky.y * z.z,
                    ky.z * z.z,
                ];
                accumulate::<0, 9>(&mut a, &mut g, &row, r);
            }
        }
        let w = self.w_dot;
        let rt = p.rotation.transpose();
        let jlt = left_jacobian(delta).transpose() * w;
        for (x, d) in self.dot_x.iter().zip(&self.dirs) {
            let z = x - o;
            let y = u * z;
            let v = p.rotation * y;
            let r = w * (v.dot(d) - p.c);
            let e = jlt * v.cross(d);
            if !all {
                accumulate::<9, 4>(&mut a, &mut g, &[e.x, e.y, e.z, -w], r);
                continue;
            }
            let q = rt * d * w;
            let s = ut * q;
            let row = [
                -s.x,
                -s.y,
                -s.z,
                q.x * z.x,
                q.x * z.y,
                q.x * z.z,
                q.y * z.y,
                q.y * z.z,
                q.z * z.z,
                e.x,
                e.y,
                e.z,
                -w,
            ];
            accumulate::<0, N_PARAMS>(&mut a, &mut g, &row, r);
        }
        let jtj = Mat13::from_fn(|i, j| if i <= j { a[i][j] } else { a[j][i] });
        (jtj, Vec13::from_column_slice(&g))
    }
}

/// The refinement as a least-squares problem of [`crate::optimize::lm`]:
/// the rotation is `exp(δ) · base`; with all of x0 and U fixed only the
/// δ and c rows of the normal equations are accumulated.
struct Refinement<'a> {
    prob: &'a Problem,
    base: &'a Matrix3<f64>,
    joint: bool,
}

impl LeastSquares<N_PARAMS> for Refinement<'_> {
    fn cost(&self, p: &Vec13) -> f64 {
        self.prob.cost(&Params::unpack(p, self.base), self.joint)
    }

    fn normal_equations(&self, p: &Vec13, free: &[bool; N_PARAMS]) -> (Mat13, Vec13) {
        let all = free[..9].iter().any(|&f| f);
        self.prob.normal_equations(
            &Params::unpack(p, self.base),
            &rotation_vector(p),
            self.joint,
            all,
        )
    }
}

/// Levenberg–Marquardt ([`crate::optimize::lm`], default options: 50
/// iterations, cost tolerance 1e-12) with the analytic Jacobian over the
/// free parameters (`free[j]` false keeps parameter j fixed). Returns the
/// optimum, (JᵀJ)⁻¹ at it, the iterations and why it stopped.
fn levenberg_marquardt(
    prob: &Problem,
    p0: Vec13,
    base: &Matrix3<f64>,
    joint: bool,
    free: &[bool; N_PARAMS],
) -> Result<(Vec13, Option<DMatrix<f64>>, usize, Termination)> {
    let r = lm::minimize(
        &Refinement { prob, base, joint },
        p0,
        free,
        &LmOptions::default(),
    )?;
    Ok((r.x, r.inverse_normal, r.iterations, r.termination))
}

/// Runs the accelerometer-aided method.
///
/// # Errors
/// Step 1's refusals; [`Error::LengthMismatch`]; [`Error::NotStatic`] when
/// fewer than [`MIN_STATIC`] samples are near-static;
/// [`Error::GravityNotVaried`] when gravity was not seen along enough body
/// directions.
///
/// # Examples
/// ```
/// use magcal_core::methods::accel::{AccelOptions, calibrate};
/// use magcal_core::simulate::{SimConfig, simulate};
/// let mut cfg = SimConfig::paper_protocol(2);
/// for t in &mut cfg.turns { t.tilt_deg = 3.0; }   // sloppy turns
/// let sim = simulate(&cfg).unwrap();
/// let r = calibrate(&sim.mag, &sim.accel, Some(&sim.gyro), &AccelOptions::default()).unwrap();
/// assert!(sim.truth.heading_error_deg(&r.offset, &r.correction) < 0.1);
/// assert!((r.sin_inclination.asin().to_degrees() - 71.0).abs() < 0.3);
/// ```
pub fn calibrate(
    mag: &[[f64; 3]],
    accel: &[[f64; 3]],
    gyro: Option<&[[f64; 3]]>,
    opts: &AccelOptions,
) -> Result<AccelResult> {
    calibrate_with_conventions(mag, accel, gyro, opts, &ConventionOptions::default())
}

/// [`calibrate`] with the user's statements about the signs
/// ([`crate::conventions`]): the data give `sign(det W)`, the product of
/// the handedness, the hemisphere and the accelerometer's convention; two
/// stated (or defaulted: specific force) settle the third, and the
/// rotation is taken proper or improper accordingly.
///
/// # Errors
/// As [`calibrate`], and [`Error::Conventions`] when the signs are not
/// settled.
pub fn calibrate_with_conventions(
    mag: &[[f64; 3]],
    accel: &[[f64; 3]],
    gyro: Option<&[[f64; 3]]>,
    opts: &AccelOptions,
    conv: &ConventionOptions,
) -> Result<AccelResult> {
    if accel.len() != mag.len() {
        return Err(Error::LengthMismatch {
            what: "the accelerometer",
            got: accel.len(),
            samples: mag.len(),
        });
    }
    let s1 = step1(mag, Solver::Auto)?;
    let (static_idx, static_dirs) = static_samples(accel, gyro, opts)?;
    if static_idx.len() < MIN_STATIC {
        return Err(Error::NotStatic {
            got: static_idx.len(),
            need: MIN_STATIC,
            tolerance_pct: opts.accel_tolerance * 100.0,
        });
    }
    check_gravity_spread(&static_dirs)?;
    // The accelerometer's convention as stated (specific force unless
    // told): gravity's direction is `−a_sign · a / |a|`.
    let a_assumed = conv.accel_convention.map_or(1.0, AccelConvention::sign);
    let mut static_dirs = static_dirs;
    if a_assumed < 0.0 {
        static_dirs.iter_mut().for_each(|d| *d = -*d);
    }
    let mut settled: Option<(crate::conventions::Settled, crate::conventions::Evidence)> = None;

    let mut rejected: Vec<usize> = Vec::new();
    let mut keep = vec![true; mag.len()];
    let mut offset = s1.fit.offset;
    let mut u = s1.u;
    let mut result = None;
    for _round in 0..6 {
        // Linear start on the current inliers.
        let mut dot_idx = Vec::with_capacity(static_idx.len());
        let mut dirs = Vec::with_capacity(static_idx.len());
        for (&i, d) in static_idx.iter().zip(&static_dirs) {
            if keep[i] {
                dot_idx.push(i);
                dirs.push(*d);
            }
        }
        if dot_idx.len() < MIN_STATIC {
            return Err(Error::NotStatic {
                got: dot_idx.len(),
                need: MIN_STATIC,
                tolerance_pct: opts.accel_tolerance * 100.0,
            });
        }
        let ys: Vec<Vector3<f64>> = dot_idx
            .iter()
            .map(|&i| u * (Vector3::from(mag[i]) - offset))
            .collect();
        let mut w = linear_w(&ys, &dirs)?;
        let (h, m) = match &settled {
            Some((st, _)) => (st.h, st.m),
            None => {
                let det_sign = if w.determinant() < 0.0 { -1.0 } else { 1.0 };
                // |I| and its σ from the proper reading's dot residuals.
                let (r, c) = project_w(&w, det_sign, 1.0);
                let mut res: Vec<f64> = ys
                    .iter()
                    .zip(&dirs)
                    .map(|(y, d)| (r * y).dot(d) - c)
                    .collect();
                let sd = median_and_sigma_in_place(&mut res).1;
                let abs_i = c.abs().min(1.0).asin();
                let e = crate::conventions::Evidence {
                    product: det_sign * a_assumed,
                    abs_inclination: abs_i,
                    sigma: sd / (ys.len() as f64).sqrt() / abs_i.cos().max(1e-3),
                    third: a_assumed,
                    third_source: if conv.accel_convention.is_some() {
                        SignSource::Stated
                    } else {
                        SignSource::Default
                    },
                    accel: true,
                };
                let words = || {
                    let (rm, _) = project_w(&w, 1.0, -1.0);
                    crate::conventions::mirrored_words(&(rm * u))
                };
                let st = crate::conventions::settle(&e, conv, &words)?;
                if st.k != a_assumed {
                    // The accelerometer reports the other sign: flip gravity.
                    static_dirs.iter_mut().for_each(|d| *d = -*d);
                    dirs.iter_mut().for_each(|d| *d = -*d);
                    w = -w;
                }
                let hm = (st.h, st.m);
                settled = Some((st, e));
                hm
            }
        };
        let (rot0, c0) = project_w(&w, h, m);
        let mut sphere_x = Vec::with_capacity(mag.len());
        for (x, &k) in mag.iter().zip(&keep) {
            if k {
                sphere_x.push(Vector3::from(*x));
            }
        }

        // Noise scales for the weights, from the linear solution.
        let mut sphere_res: Vec<f64> = sphere_x
            .iter()
            .map(|x| (u * (x - offset)).norm() - 1.0)
            .collect();
        let mut dot_res: Vec<f64> = ys
            .iter()
            .zip(&dirs)
            .map(|(y, d)| (rot0 * y).dot(d) - c0)
            .collect();
        let s_sphere = median_and_sigma_in_place(&mut sphere_res).1.max(1e-9);
        let s_dot = median_and_sigma_in_place(&mut dot_res).1.max(1e-9);
        let mut prob = Problem {
            sphere_x,
            dot_x: dot_idx.iter().map(|&i| Vector3::from(mag[i])).collect(),
            dot_idx,
            dirs,
            w_sphere: 1.0 / s_sphere,
            w_dot: 1.0 / s_dot,
        };
        let start = Params {
            offset,
            u,
            rotation: rot0,
            c: c0,
        };
        // Rotation and c first, then everything.
        let mut free = [false; N_PARAMS];
        free[9..].fill(true);
        let (p1, _, it1, term1) = levenberg_marquardt(&prob, start.pack(), &rot0, false, &free)?;
        let mid = Params::unpack(&p1, &rot0);
        let (final_p, cov, iterations, termination, base) = if opts.joint {
            let mut p = mid.pack();
            p[9] = 0.0;
            p[10] = 0.0;
            p[11] = 0.0;
            let base = mid.rotation;
            // Re-estimate the weights at the better start.
            let mut r = Vec::with_capacity(prob.sphere_x.len() + prob.dot_x.len());
            prob.residuals(&mid, true, &mut r);
            let (rs, rd) = r.split_at_mut(prob.sphere_x.len());
            rs.iter_mut().for_each(|v| *v /= prob.w_sphere);
            rd.iter_mut().for_each(|v| *v /= prob.w_dot);
            let s_sphere2 = median_and_sigma_in_place(rs).1;
            let s_dot2 = median_and_sigma_in_place(rd).1;
            prob.w_sphere = 1.0 / s_sphere2.max(1e-9);
            prob.w_dot = 1.0 / s_dot2.max(1e-9);
            let (p2, cov, it, term) =
                levenberg_marquardt(&prob, p, &base, true, &[true; N_PARAMS])?;
            (p2, cov, it, term, base)
        } else {
            (p1, None, it1, term1, rot0)
        };
        let fin = Params::unpack(&final_p, &base);

        // Residuals of every sample for outlier rejection.
        let mut new_keep = vec![true; mag.len()];
        if opts.robust {
            let sphere_all: Vec<f64> = mag
                .iter()
                .map(|x| (fin.u * (Vector3::from(*x) - fin.offset)).norm() - 1.0)
                .collect();
            let dot_all: Vec<f64> = static_idx
                .iter()
                .zip(&static_dirs)
                .map(|(&i, d)| {
                    (fin.rotation * fin.u * (Vector3::from(mag[i]) - fin.offset)).dot(d) - fin.c
                })
                .collect();
            let mut inl_s = Vec::with_capacity(mag.len());
            for (r, &k) in sphere_all.iter().zip(&keep) {
                if k {
                    inl_s.push(*r);
                }
            }
            let (ms, ss) = median_and_sigma_in_place(&mut inl_s);
            let ss = ss.max(1e-12);
            for (i, r) in sphere_all.iter().enumerate() {
                if (r - ms).abs() > OUTLIER_THRESHOLD * ss {
                    new_keep[i] = false;
                }
            }
            let mut inl_d = Vec::with_capacity(static_idx.len());
            for (&i, r) in static_idx.iter().zip(&dot_all) {
                if keep[i] {
                    inl_d.push(*r);
                }
            }
            let (md, sd) = median_and_sigma_in_place(&mut inl_d);
            let sd = sd.max(1e-12);
            for (k, &i) in static_idx.iter().enumerate() {
                if (dot_all[k] - md).abs() > OUTLIER_THRESHOLD * sd {
                    new_keep[i] = false;
                }
            }
        }
        // The residuals are whitened by their robust sigmas, so (JᵀJ)⁻¹ is
        // the covariance already.
        let changed = new_keep != keep;
        offset = fin.offset;
        u = fin.u;
        rejected = (0..mag.len()).filter(|&i| !new_keep[i]).collect();
        result = Some(AccelResult {
            offset: fin.offset,
            correction: fin.rotation * fin.u,
            rotation: fin.rotation,
            u: fin.u,
            sin_inclination: fin.c,
            static_indices: prob.dot_idx.clone(),
            rejected: rejected.clone(),
            sigma_sphere: 1.0 / prob.w_sphere,
            sigma_dot: 1.0 / prob.w_dot,
            covariance: cov,
            iterations,
            termination,
            step1: s1.clone(),
            accel_sign: a_assumed,
            conventions: None,
        });
        keep = new_keep;
        if !changed {
            break;
        }
    }
    let _ = rejected;
    let mut result =
        result.ok_or_else(|| Error::InvalidArgument("no refinement round ran".into()))?;
    if let Some((st, e)) = settled {
        result.accel_sign = st.k;
        result.conventions = Some(crate::conventions::report(
            &st,
            &e,
            Vec::new(),
            &result.correction,
        ));
    }
    Ok(result)
}

use crate::calibration::{Method, ParamValue, StepReport};
use crate::geometry::Axis;
use crate::methods::estimator::{
    Estimator, Outcome, closed_form_step, ellipsoid_step, rotation_params,
};
use crate::methods::{Input, Options};
/// `accel` as the pipeline runs it: the accelerometer-aided alignment,
/// the maximum likelihood with measured verticals, their step reports
/// (each with its termination).
#[derive(Debug, Clone, Copy)]
pub(crate) struct AccelMethod;

impl Estimator for AccelMethod {
    fn run(
        &self,
        input: &Input<'_>,
        _labels: Option<&[Option<Axis>]>,
        opts: &Options,
    ) -> Result<Outcome> {
        let mag = input.mag;

        let Some(acc) = input.accel else {
            return Err(Error::InvalidArgument(
                "method 'accel' needs accelerometer columns ax, ay, az".into(),
            ));
        };
        let mut ao = opts.accel.clone();
        ao.robust = opts.robust;
        let r = calibrate_with_conventions(mag, acc, input.gyro, &ao, &opts.conventions)?;
        let mut params = rotation_params(&r.rotation);
        params.push((
            "inclination_deg".into(),
            ParamValue::Scalar(r.sin_inclination.asin().to_degrees()),
        ));
        params.push((
            "static_samples".into(),
            ParamValue::Scalar(r.static_indices.len() as f64),
        ));
        // Maximum likelihood with the measured vertical of every static
        // inlier (algorithm.md §7 with e_k → d_i).
        let mut verticals = vec![None; mag.len()];
        for &i in &r.static_indices {
            if !r.rejected.contains(&i) {
                let a = Vector3::from(acc[i]);
                let d = -a * r.accel_sign / a.norm();
                verticals[i] = Some([d.x, d.y, d.z]);
            }
        }
        let ml = crate::methods::mle::refine_with_verticals(
            mag,
            &verticals,
            &r.offset,
            &r.correction,
            &opts.mle,
        )?;
        let steps = vec![
            ellipsoid_step(&r.step1.fit, &r.step1.u),
            StepReport {
                iterations: r.iterations,
                evaluations: r.iterations,
                termination: Some(r.termination),
                ..closed_form_step("accelerometer_alignment", "algorithm.md 8", params)
            },
            crate::methods::mle::mle_step(&ml, "algorithm.md 7-8"),
        ];
        let mut o = Outcome::new(
            ml.offset,
            ml.correction,
            steps,
            Some(ml.inclination),
            Some(ml.uncertainty()),
            r.step1.fit.rcond,
            Method::Accel,
        );
        o.conventions = r.conventions.clone();
        o.warnings.push(
                "the alignment is to the accelerometer's frame: it is the body frame to the extent the accelerometer is aligned to it"
                    .into(),
            );
        Ok(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    /// Deterministic pseudo-random numbers in [−0.5, 0.5).
    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        }
    }

    fn random_problem(rnd: &mut impl FnMut() -> f64) -> Problem {
        let point = |rnd: &mut dyn FnMut() -> f64| {
            Vector3::new(0.3 + rnd(), -0.2 + rnd(), 0.1 + rnd()) * 2.0
        };
        let sphere_x: Vec<Vector3<f64>> = (0..40).map(|_| point(rnd)).collect();
        let dot_x: Vec<Vector3<f64>> = (0..25).map(|_| point(rnd)).collect();
        let dirs = (0..25)
            .map(|_| Vector3::new(rnd(), rnd(), rnd() - 1.0).normalize())
            .collect();
        Problem {
            sphere_x,
            dot_idx: (0..25).collect(),
            dot_x,
            dirs,
            w_sphere: 3.0,
            w_dot: 5.0,
        }
    }

    /// `JᵀJ` and `Jᵀr` with the central-difference Jacobian of
    /// [`Problem::residuals`].
    fn finite_difference_normal_equations(
        prob: &Problem,
        p: &Vec13,
        base: &Matrix3<f64>,
        joint: bool,
    ) -> (Mat13, Vec13) {
        let mut r = Vec::new();
        prob.residuals(&Params::unpack(p, base), joint, &mut r);
        let m = r.len();
        let mut jac = DMatrix::<f64>::zeros(m, N_PARAMS);
        let (mut rp, mut rm) = (Vec::new(), Vec::new());
        for j in 0..N_PARAMS {
            let h = 1e-6;
            let (mut pp, mut pm) = (*p, *p);
            pp[j] += h;
            pm[j] -= h;
            prob.residuals(&Params::unpack(&pp, base), joint, &mut rp);
            prob.residuals(&Params::unpack(&pm, base), joint, &mut rm);
            for i in 0..m {
                jac[(i, j)] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        let jtj = jac.transpose() * &jac;
        let g = jac.transpose() * DVector::from_vec(r);
        (
            Mat13::from_fn(|i, j| jtj[(i, j)]),
            Vec13::from_fn(|i, _| g[i]),
        )
    }

    #[test]
    fn accel_analytic_jacobian_matches_central_differences() {
        let mut rnd = rng(7);
        let prob = random_problem(&mut rnd);
        let base = Rotation3::new(Vector3::new(0.4, -0.7, 1.1)).into_inner();
        // δ of 0.5 rad and of 1e-5 rad (the series branch of J_l).
        for scale in [1.0, 2e-5] {
            let mut p = Vec13::from_fn(|_, _| rnd());
            p[3] += 1.1;
            p[6] += 0.9;
            p[8] += 1.2;
            for k in 9..12 {
                p[k] *= scale;
            }
            let delta = rotation_vector(&p);
            let params = Params::unpack(&p, &base);
            let (a, g) = prob.normal_equations(&params, &delta, true, true);
            let (fa, fg) = finite_difference_normal_equations(&prob, &p, &base, true);
            let da = (a - fa).abs().max() / fa.abs().max();
            let dg = (g - fg).abs().max() / fg.abs().max();
            assert!(da < 1e-8 && dg < 1e-8, "δ scale {scale}: {da:e} {dg:e}");

            // Dot residuals only, rotation and c only.
            let (a, g) = prob.normal_equations(&params, &delta, false, false);
            let (fa, fg) = finite_difference_normal_equations(&prob, &p, &base, false);
            let blk = |m: &Mat13| m.fixed_view::<4, 4>(9, 9).into_owned();
            let da = (blk(&a) - blk(&fa)).abs().max() / blk(&fa).abs().max();
            let dg = (g.fixed_rows::<4>(9) - fg.fixed_rows::<4>(9)).abs().max()
                / fg.fixed_rows::<4>(9).abs().max();
            assert!(da < 1e-8 && dg < 1e-8, "δ scale {scale}: {da:e} {dg:e}");
            assert!(a.fixed_view::<13, 9>(0, 0).iter().all(|v| *v == 0.0));
            assert!(g.fixed_rows::<9>(0).iter().all(|v| *v == 0.0));
        }
    }

    #[test]
    fn accel_cost_is_the_sum_of_squared_residuals() {
        let mut rnd = rng(11);
        let prob = random_problem(&mut rnd);
        let mut p = Vec13::from_fn(|_, _| rnd());
        p[3] += 1.0;
        p[6] += 1.0;
        p[8] += 1.0;
        let params = Params::unpack(&p, &Matrix3::identity());
        for joint in [false, true] {
            let mut r = Vec::new();
            prob.residuals(&params, joint, &mut r);
            let f: f64 = r.iter().map(|v| v * v).sum();
            assert_eq!(prob.cost(&params, joint), f);
        }
    }
}
