//! Accelerometer calibration from static poses.
//!
//! The model is `a_c = C (a − b)` with `|a_c| = g` in every static pose
//! (the accelerometer at rest measures gravity alone, `+g` along the axis
//! that points up).
//!
//! 1. [`detect_poses`] cuts the record into windows of
//!    [`PoseOptions::window`] samples and keeps the *steady* ones: the
//!    spread of every axis at most [`PoseOptions::steady_factor`] times the
//!    accelerometer's noise (given, or the 10th percentile of the windows'
//!    spread) and at most [`PoseOptions::max_spread`] of `|a|`, and, with
//!    a gyro, a mean rate about the gyro's bias at most
//!    [`PoseOptions::max_gyro_rate`] (or, with the gyro's unit unknown, a
//!    multiple of the typical window's rate: [`PoseOptions::gyro_to_rad`]). Consecutive steady windows with the
//!    same mean form one pose; each pose is averaged.
//! 2. Poses whose directions are within [`PoseOptions::cluster_deg`] are
//!    one *orientation* (a pose repeated does not add an equation).
//! 3. [`calibrate_accel`] fits the model the orientations support:
//!    - unknown orientations give one scalar equation `|C (a − b)| = g`
//!      each: six orientations determine the offset and a diagonal scale
//!      ([`AccelModel::Diagonal`], with six exactly there is no residual
//!      left to judge the fit); the cross-axis terms (a symmetric `C`,
//!      [`AccelModel::Symmetric`]) need at least nine well-spread
//!      orientations (twelve or more recommended);
//!    - the six-face protocol ([`AccelModel::SixFace`], as PX4's): each
//!      face is assumed axis-aligned (its dominant axis), so each gives
//!      three equations and the full `C` — cross-axis terms *and* the
//!      rotation — is determined.
//!
//! The fit is Levenberg–Marquardt on the noise-weighted residuals; the
//! parameter σ come from the Jacobian at the solution.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::error::{Error, Result};
use crate::optimize::Termination;

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Distinct orientations needed by the diagonal model.
pub const MIN_ORIENTATIONS_DIAGONAL: usize = 6;
/// Distinct orientations needed by the symmetric (cross-axis) model.
pub const MIN_ORIENTATIONS_SYMMETRIC: usize = 9;
/// Distinct orientations recommended for the symmetric model.
pub const RECOMMENDED_ORIENTATIONS_SYMMETRIC: usize = 12;
/// A face of the six-face protocol must be within this of its axis, degrees.
pub const FACE_TOLERANCE_DEG: f64 = 25.0;
/// Reciprocal condition number below which the orientations do not pin
/// down the symmetric model (not well spread).
pub const MIN_RCOND: f64 = 1e-3;

/// The accelerometer model to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum AccelModel {
    /// The richest model the poses support: symmetric with nine or more
    /// well-spread orientations, else six-face when the poses are the six
    /// faces, else diagonal.
    Auto,
    /// Offset and diagonal scale (6 parameters, ≥ 6 orientations).
    Diagonal,
    /// Offset and symmetric `C`: scale and cross-axis terms (9
    /// parameters, ≥ 9 well-spread orientations).
    Symmetric,
    /// The six faces assumed axis-aligned: offset and full `C`, including
    /// the rotation (12 parameters, 18 equations).
    SixFace,
}

impl AccelModel {
    /// The name used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            AccelModel::Auto => "auto",
            AccelModel::Diagonal => "diagonal",
            AccelModel::Symmetric => "symmetric",
            AccelModel::SixFace => "six_face",
        }
    }

    /// Parses [`AccelModel::as_str`]'s names (`six-face` too).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for an unknown name.
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(AccelModel::Auto),
            "diagonal" | "diag" => Ok(AccelModel::Diagonal),
            "symmetric" | "sym" => Ok(AccelModel::Symmetric),
            "six_face" | "six-face" | "sixface" => Ok(AccelModel::SixFace),
            _ => Err(Error::InvalidArgument(format!(
                "unknown accelerometer model '{s}': use auto, diagonal, symmetric or six-face"
            ))),
        }
    }

    fn parameters(self) -> usize {
        match self {
            AccelModel::Diagonal => 6,
            AccelModel::Symmetric => 9,
            AccelModel::SixFace | AccelModel::Auto => 12,
        }
    }
}

/// Options of pose detection and of the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseOptions {
    /// Samples per window (at least 3).
    pub window: usize,
    /// Steady windows a pose needs at least.
    pub min_windows: usize,
    /// A window is steady when the standard deviation of every axis is at
    /// most this times the noise.
    pub steady_factor: f64,
    /// … and at most this fraction of the window's mean `|a|`, whatever the
    /// noise estimate (a record without any still pose would otherwise
    /// estimate its motion as the noise).
    pub max_spread: f64,
    /// The accelerometer's noise (standard deviation of one sample, one
    /// axis), in its unit; `None`: the 10th percentile of the windows'
    /// largest axis deviation.
    pub noise: Option<f64>,
    /// With a gyro whose unit is known ([`PoseOptions::gyro_to_rad`]), a
    /// steady window's mean rate about the gyro's bias is at most this, in
    /// rad/s. The bias is the per-axis median of the window means over the
    /// windows the accelerometer finds steady (a MEMS gyro at rest reads a
    /// few deg/s).
    pub max_gyro_rate: f64,
    /// rad/s per unit of the gyro (1 for rad/s, π/180 for deg/s); `None`
    /// when the unit is not known: a steady window's rate about the bias
    /// is then at most [`PoseOptions::steady_factor`] times the 10th
    /// percentile of the windows' rates (unit-free, as the accelerometer's
    /// noise).
    pub gyro_to_rad: Option<f64>,
    /// Poses whose directions are within this many degrees are one
    /// orientation.
    pub cluster_deg: f64,
    /// Gravity in the accelerometer's unit; `None`: 9.80665 when the
    /// median `|a|` is within 20 % of it, else 1 (a unit of g).
    pub gravity: Option<f64>,
    /// The model to fit.
    pub model: AccelModel,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            window: 25,
            min_windows: 2,
            steady_factor: 3.0,
            max_spread: 0.02,
            noise: None,
            max_gyro_rate: 0.1,
            gyro_to_rad: None,
            cluster_deg: 10.0,
            gravity: None,
            model: AccelModel::Auto,
        }
    }
}

/// One static pose: a run of steady windows.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose {
    /// Index of its first sample.
    pub start: usize,
    /// Samples in it.
    pub len: usize,
    /// Mean raw reading.
    pub mean: [f64; 3],
    /// Standard deviation of each axis.
    pub std: [f64; 3],
    /// Index of its orientation (cluster).
    pub orientation: usize,
    /// Residual `|C (mean − b)| − g` after the fit (for the six-face model
    /// the length of the vector residual `C (mean − b) − g·face`).
    pub residual: f64,
}

/// The face names: the axis that reads `+g` points up.
pub const FACES: [&str; 6] = [
    "+x up (ax ≈ +g)",
    "−x up (ax ≈ −g)",
    "+y up (ay ≈ +g)",
    "−y up (ay ≈ −g)",
    "+z up (az ≈ +g)",
    "−z up (az ≈ −g)",
];

/// The face index (as [`FACES`]) of a reading's dominant axis and its
/// angle to that axis, degrees.
pub fn face_of(a: &[f64; 3]) -> (usize, f64) {
    let v = Vector3::from(*a);
    let n = v.norm();
    let k = v.iamax();
    let s = v[k];
    let idx = 2 * k + usize::from(s < 0.0);
    let cos = (s.abs() / n).clamp(-1.0, 1.0);
    (idx, cos.acos().to_degrees())
}

fn face_vector(face: usize) -> Vector3<f64> {
    let mut v = Vector3::zeros();
    v[face / 2] = if face % 2 == 0 { 1.0 } else { -1.0 };
    v
}

/// An accelerometer calibration: `a_c = matrix · (a − offset)`.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AccelCalibration {
    /// The model fitted (never [`AccelModel::Auto`]).
    pub model: AccelModel,
    /// The offset `b`, in the accelerometer's unit.
    pub offset: Vector3<f64>,
    /// The correction `C` (dimensionless).
    pub matrix: Matrix3<f64>,
    /// σ of each offset component.
    pub offset_sigma: Vector3<f64>,
    /// σ of each entry of `C` (0 for entries the model fixes).
    pub matrix_sigma: Matrix3<f64>,
    /// Gravity in the accelerometer's unit (the `|a_c|` fitted to).
    pub gravity: f64,
    /// The accelerometer noise used (one sample, one axis).
    pub noise: f64,
    /// The static poses found, in time order.
    pub poses: Vec<Pose>,
    /// Distinct orientations.
    pub orientations: usize,
    /// Equations minus parameters (0: no residual left to judge the fit).
    pub dof: usize,
    /// RMS of the pose residuals, in the accelerometer's unit.
    pub residual_rms: f64,
    /// χ² per degree of freedom of the orientation residuals against their
    /// noise (`None` with no degree of freedom). Well above 1: the model
    /// does not explain the poses (moving poses, or a model too poor).
    pub chi2_per_dof: Option<f64>,
    /// Which models the poses support, in words.
    pub supported: String,
    /// Things the user should know.
    pub warnings: Vec<String>,
}

impl AccelCalibration {
    /// Applies the correction to one reading.
    pub fn apply(&self, a: &[f64; 3]) -> [f64; 3] {
        (self.matrix * (Vector3::from(*a) - self.offset)).into()
    }
}

/// Detects the static poses of an accelerometer record.
///
/// # Errors
/// [`Error::InvalidArgument`] for bad options or a gyro of another length,
/// [`Error::NonFiniteSample`], [`Error::TooFewSamples`] when there is not
/// one window.
pub fn detect_poses(
    accel: &[[f64; 3]],
    gyro: Option<&[[f64; 3]]>,
    opts: &PoseOptions,
) -> Result<(Vec<Pose>, f64)> {
    if opts.window < 3 || opts.min_windows == 0 {
        return Err(Error::InvalidArgument(
            "the pose window needs at least 3 samples and a pose at least one window".into(),
        ));
    }
    if !(opts.steady_factor > 0.0
        && opts.cluster_deg > 0.0
        && opts.max_gyro_rate >= 0.0
        && opts.max_spread > 0.0)
    {
        return Err(Error::InvalidArgument(
            "steady factor and cluster angle must be positive, the gyro rate non-negative".into(),
        ));
    }
    if let Some(g) = gyro
        && g.len() != accel.len()
    {
        return Err(Error::LengthMismatch {
            what: "gyro",
            got: g.len(),
            samples: accel.len(),
        });
    }
    for (index, a) in accel.iter().enumerate() {
        if let Some(&value) = a.iter().find(|v| !v.is_finite()) {
            return Err(Error::NonFiniteSample { index, value });
        }
    }
    let w = opts.window;
    let nw = accel.len() / w;
    if nw == 0 {
        return Err(Error::TooFewSamples {
            got: accel.len(),
            need: w,
            what: "pose detection",
        });
    }
    struct Win {
        mean: Vector3<f64>,
        sd: Vector3<f64>,
        rate: f64,
    }
    let mut wins: Vec<Win> = (0..nw)
        .map(|k| {
            let s = &accel[k * w..(k + 1) * w];
            let (mean, sd) = mean_sd(s);
            Win {
                mean,
                sd,
                rate: 0.0,
            }
        })
        .collect();
    let noise = match opts.noise {
        Some(n) if n.is_finite() && n > 0.0 => n,
        Some(n) => {
            return Err(Error::InvalidArgument(format!(
                "the accelerometer noise must be positive, not {n}"
            )));
        }
        None => {
            let mut sds: Vec<f64> = wins.iter().map(|w| w.sd.max()).collect();
            sds.sort_by(f64::total_cmp);
            let scale = wins.iter().map(|w| w.mean.norm()).fold(0.0, f64::max);
            sds[sds.len() / 10].max(1e-9 * scale.max(f64::MIN_POSITIVE))
        }
    };
    let accel_steady = |x: &Win| {
        x.sd.max() <= opts.steady_factor * noise && x.sd.max() <= opts.max_spread * x.mean.norm()
    };
    let mut max_rate = f64::INFINITY;
    if let Some(g) = gyro {
        // The gyro's bias: the per-axis median of the window means where
        // the accelerometer is steady (all windows when none is).
        let means: Vec<Vector3<f64>> = (0..nw)
            .map(|k| {
                g[k * w..(k + 1) * w]
                    .iter()
                    .map(|r| Vector3::from(*r))
                    .sum::<Vector3<f64>>()
                    / w as f64
            })
            .collect();
        let still: Vec<usize> = (0..nw).filter(|&k| accel_steady(&wins[k])).collect();
        let pick: Vec<usize> = if still.is_empty() {
            (0..nw).collect()
        } else {
            still
        };
        let mut bias = Vector3::zeros();
        for axis in 0..3 {
            let mut v: Vec<f64> = pick.iter().map(|&k| means[k][axis]).collect();
            v.sort_by(f64::total_cmp);
            bias[axis] = v[v.len() / 2];
        }
        for (k, win) in wins.iter_mut().enumerate() {
            win.rate = g[k * w..(k + 1) * w]
                .iter()
                .map(|r| (Vector3::from(*r) - bias).norm())
                .sum::<f64>()
                / w as f64;
        }
        max_rate = match opts.gyro_to_rad {
            Some(to_rad) if to_rad.is_finite() && to_rad > 0.0 => opts.max_gyro_rate / to_rad,
            Some(to_rad) => {
                return Err(Error::InvalidArgument(format!(
                    "the gyro's unit must be a positive number of rad/s, not {to_rad}"
                )));
            }
            None => {
                let mut r: Vec<f64> = wins.iter().map(|x| x.rate).collect();
                r.sort_by(f64::total_cmp);
                opts.steady_factor * r[r.len() / 10]
            }
        };
    }
    let steady = |x: &Win| accel_steady(x) && x.rate <= max_rate;
    let mut poses = Vec::new();
    let mut run: Vec<usize> = Vec::new();
    let flush = |run: &mut Vec<usize>, poses: &mut Vec<Pose>| {
        if run.len() >= opts.min_windows {
            let start = run[0] * w;
            let len = run.len() * w;
            let (mean, sd) = mean_sd(&accel[start..start + len]);
            poses.push(Pose {
                start,
                len,
                mean: mean.into(),
                std: sd.into(),
                orientation: 0,
                residual: f64::NAN,
            });
        }
        run.clear();
    };
    for (k, win) in wins.iter().enumerate() {
        if !steady(win) {
            flush(&mut run, &mut poses);
            continue;
        }
        if let Some(&last) = run.last()
            && (wins[last].mean - win.mean).norm() > opts.steady_factor * noise
        {
            flush(&mut run, &mut poses);
        }
        run.push(k);
    }
    flush(&mut run, &mut poses);
    Ok((poses, noise))
}

fn mean_sd(s: &[[f64; 3]]) -> (Vector3<f64>, Vector3<f64>) {
    let n = s.len() as f64;
    let mean = s.iter().map(|a| Vector3::from(*a)).sum::<Vector3<f64>>() / n;
    let var = s
        .iter()
        .map(|a| (Vector3::from(*a) - mean).map(|d| d * d))
        .sum::<Vector3<f64>>()
        / (n - 1.0).max(1.0);
    (mean, var.map(f64::sqrt))
}

/// Groups poses into orientations (sets [`Pose::orientation`]); returns
/// each orientation's sample-weighted mean and sample count.
pub fn cluster_poses(poses: &mut [Pose], cluster_deg: f64) -> Vec<(Vector3<f64>, usize)> {
    let cos_max = cluster_deg.to_radians().cos();
    let mut clusters: Vec<(Vector3<f64>, usize)> = Vec::new();
    for p in poses.iter_mut() {
        let m = Vector3::from(p.mean);
        let found = clusters.iter().position(|(c, n)| {
            let c = c / *n as f64;
            c.dot(&m) / (c.norm() * m.norm()) >= cos_max
        });
        match found {
            Some(i) => {
                clusters[i].0 += m * p.len as f64;
                clusters[i].1 += p.len;
                p.orientation = i;
            }
            None => {
                p.orientation = clusters.len();
                clusters.push((m * p.len as f64, p.len));
            }
        }
    }
    clusters
        .into_iter()
        .map(|(s, n)| (s / n as f64, n))
        .collect()
}

/// Unpacks a parameter vector into `(b, C)`.
fn unpack(model: AccelModel, p: &DVector<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let b = Vector3::new(p[0], p[1], p[2]);
    let c = match model {
        AccelModel::Diagonal => Matrix3::from_diagonal(&Vector3::new(p[3], p[4], p[5])),
        AccelModel::Symmetric => Matrix3::new(
            p[3], p[6], p[7], //
            p[6], p[4], p[8], //
            p[7], p[8], p[5],
        ),
        _ => Matrix3::from_row_slice(&p.as_slice()[3..12]),
    };
    (b, c)
}

fn pack(model: AccelModel, b: &Vector3<f64>, c: &Matrix3<f64>) -> DVector<f64> {
    let mut v = vec![b.x, b.y, b.z];
    match model {
        AccelModel::Diagonal => v.extend([c[(0, 0)], c[(1, 1)], c[(2, 2)]]),
        AccelModel::Symmetric => v.extend([
            c[(0, 0)],
            c[(1, 1)],
            c[(2, 2)],
            c[(0, 1)],
            c[(0, 2)],
            c[(1, 2)],
        ]),
        _ => {
            for i in 0..3 {
                for j in 0..3 {
                    v.push(c[(i, j)]);
                }
            }
        }
    }
    DVector::from_vec(v)
}

/// The residuals of the orientations, divided by their σ.
fn residuals(
    model: AccelModel,
    p: &DVector<f64>,
    obs: &[(Vector3<f64>, f64, usize)],
    g: f64,
) -> DVector<f64> {
    let (b, c) = unpack(model, p);
    let mut r = Vec::with_capacity(obs.len() * 3);
    for (a, sigma, face) in obs {
        let u = c * (a - b);
        if model == AccelModel::SixFace {
            let e = u - face_vector(*face) * g;
            r.extend(e.iter().map(|x| x / sigma));
        } else {
            r.push((u.norm() - g) / sigma);
        }
    }
    DVector::from_vec(r)
}

fn jacobian(
    model: AccelModel,
    p: &DVector<f64>,
    obs: &[(Vector3<f64>, f64, usize)],
    g: f64,
) -> DMatrix<f64> {
    let r0 = residuals(model, p, obs, g);
    let mut j = DMatrix::zeros(r0.len(), p.len());
    for k in 0..p.len() {
        let h = 1e-6 * p[k].abs().max(1e-3 * g).max(1e-6);
        let mut pp = p.clone();
        pp[k] += h;
        let rp = residuals(model, &pp, obs, g);
        pp[k] -= 2.0 * h;
        let rm = residuals(model, &pp, obs, g);
        j.set_column(k, &((rp - rm) / (2.0 * h)));
    }
    j
}

/// Levenberg–Marquardt on the weighted residuals.
fn levenberg_marquardt(
    model: AccelModel,
    mut p: DVector<f64>,
    obs: &[(Vector3<f64>, f64, usize)],
    g: f64,
) -> Result<DVector<f64>> {
    let mut r = residuals(model, &p, obs, g);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for it in 0..200 {
        let j = jacobian(model, &p, obs, g);
        let jtj = j.transpose() * &j;
        let jtr = j.transpose() * &r;
        let mut improved = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for k in 0..p.len() {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let pn = &p + &step;
            let rn = residuals(model, &pn, obs, g);
            let cn = rn.norm_squared();
            if cn.is_finite() && cn <= cost {
                let small = step.norm() <= 1e-12 * (1.0 + p.norm());
                let flat = cost - cn <= 1e-15 * cost.max(f64::MIN_POSITIVE);
                p = pn;
                r = rn;
                cost = cn;
                lambda = (lambda / 10.0).max(1e-12);
                improved = true;
                if small || flat {
                    return Ok(p);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            // No step lowers the cost: a numerical minimum.
            if cost.is_finite() {
                return Ok(p);
            }
            return Err(Error::NotConverged {
                step: "the accelerometer fit",
                termination: Termination::NoProgress,
                iterations: it,
                cost,
            });
        }
    }
    Err(Error::NotConverged {
        step: "the accelerometer fit",
        termination: Termination::MaxIterations,
        iterations: 200,
        cost,
    })
}

/// Reciprocal condition number of the column-scaled `JᵀJ`.
fn rcond(j: &DMatrix<f64>) -> f64 {
    let mut js = j.clone();
    for mut c in js.column_iter_mut() {
        let n = c.norm();
        if n > 0.0 {
            c /= n;
        }
    }
    let ev = (js.transpose() * js).symmetric_eigenvalues();
    let max = ev.max();
    let min = ev.min();
    if max > 0.0 {
        (min.max(0.0) / max).sqrt()
    } else {
        0.0
    }
}

fn missing_faces(present: &[bool; 6]) -> Vec<String> {
    (0..6)
        .filter(|&f| !present[f])
        .map(|f| format!("no pose with {}", FACES[f]))
        .collect()
}

/// Calibrates an accelerometer from a record holding static poses.
///
/// # Errors
/// Those of [`detect_poses`]; [`Error::TooFewPoses`] when the poses do not
/// support the model asked for (naming the missing orientations);
/// [`Error::RankDeficient`] when nine or more orientations do not pin the
/// symmetric model down (asked for explicitly); [`Error::NotConverged`].
pub fn calibrate_accel(
    accel: &[[f64; 3]],
    gyro: Option<&[[f64; 3]]>,
    opts: &PoseOptions,
) -> Result<AccelCalibration> {
    let (mut poses, noise) = detect_poses(accel, gyro, opts)?;
    let clusters = cluster_poses(&mut poses, opts.cluster_deg);
    let mut present = [false; 6];
    let mut faces = Vec::with_capacity(clusters.len());
    let mut aligned = true;
    let mut face_count = [0usize; 6];
    for (m, _) in &clusters {
        let (f, ang) = face_of(&(*m).into());
        faces.push(f);
        face_count[f] += 1;
        if ang <= FACE_TOLERANCE_DEG {
            present[f] = true;
        } else {
            aligned = false;
        }
    }
    let six_faces = present.iter().all(|&p| p) && clusters.len() == 6 && aligned;
    let gravity = match opts.gravity {
        Some(g) if g.is_finite() && g > 0.0 => g,
        Some(g) => {
            return Err(Error::InvalidArgument(format!(
                "gravity must be positive, not {g}"
            )));
        }
        None => {
            let mut norms: Vec<f64> = if poses.is_empty() {
                accel.iter().map(|a| Vector3::from(*a).norm()).collect()
            } else {
                poses.iter().map(|p| Vector3::from(p.mean).norm()).collect()
            };
            norms.sort_by(f64::total_cmp);
            let med = norms[norms.len() / 2];
            if (med / STANDARD_GRAVITY - 1.0).abs() <= 0.2 {
                STANDARD_GRAVITY
            } else {
                1.0
            }
        }
    };
    let n = clusters.len();
    let supported = if n >= MIN_ORIENTATIONS_SYMMETRIC {
        format!(
            "{n} distinct orientations: offset, scale and cross-axis terms (symmetric model){}",
            if n < RECOMMENDED_ORIENTATIONS_SYMMETRIC {
                format!("; {RECOMMENDED_ORIENTATIONS_SYMMETRIC} or more are recommended")
            } else {
                String::new()
            }
        )
    } else if six_faces {
        "the six faces, assumed axis-aligned: offset, scale, cross-axis terms and rotation (six-face model)".to_string()
    } else if n >= MIN_ORIENTATIONS_DIAGONAL {
        format!(
            "{n} distinct orientations: offset and diagonal scale only (cross-axis terms need {MIN_ORIENTATIONS_SYMMETRIC} or more well-spread orientations, or the six faces)"
        )
    } else {
        format!("{n} distinct orientations: not enough for any model")
    };
    let mut warnings = Vec::new();
    let too_few = |need: usize, extra: Vec<String>| {
        let mut missing = missing_faces(&present);
        missing.extend(extra);
        Error::TooFewPoses {
            got: n,
            need,
            missing: missing.join("; "),
        }
    };
    let model = match opts.model {
        AccelModel::Auto => {
            if n >= MIN_ORIENTATIONS_SYMMETRIC {
                AccelModel::Symmetric
            } else if six_faces {
                AccelModel::SixFace
            } else if n >= MIN_ORIENTATIONS_DIAGONAL {
                AccelModel::Diagonal
            } else {
                return Err(too_few(MIN_ORIENTATIONS_DIAGONAL, vec![]));
            }
        }
        AccelModel::Diagonal if n < MIN_ORIENTATIONS_DIAGONAL => {
            return Err(too_few(MIN_ORIENTATIONS_DIAGONAL, vec![]));
        }
        AccelModel::Symmetric if n < MIN_ORIENTATIONS_SYMMETRIC => {
            return Err(too_few(
                MIN_ORIENTATIONS_SYMMETRIC,
                vec![format!(
                    "{} more orientations tilted between the faces (e.g. resting on edges or corners)",
                    MIN_ORIENTATIONS_SYMMETRIC - n.min(MIN_ORIENTATIONS_SYMMETRIC)
                )],
            ));
        }
        AccelModel::SixFace if !six_faces => {
            let mut extra = Vec::new();
            if !aligned {
                extra.push(format!(
                    "a pose more than {FACE_TOLERANCE_DEG:.0}° from every axis (the six-face model needs each pose on a face)"
                ));
            }
            for (f, &c) in face_count.iter().enumerate() {
                if c > 1 {
                    extra.push(format!("{c} distinct orientations near {}", FACES[f]));
                }
            }
            return Err(too_few(6, extra));
        }
        m => m,
    };
    if n == MIN_ORIENTATIONS_DIAGONAL && model == AccelModel::Diagonal {
        warnings.push(
            "six orientations for six parameters: the fit is exact, no residual is left to judge it — record more orientations to check it".to_string(),
        );
    }
    // Observations: orientation means, σ of a mean, face.
    let obs: Vec<(Vector3<f64>, f64, usize)> = clusters
        .iter()
        .zip(&faces)
        .map(|((m, count), &f)| (*m, noise / (*count as f64).sqrt(), f))
        .collect();
    let fit = |model: AccelModel| -> Result<(DVector<f64>, DMatrix<f64>)> {
        let p0 = initial(model, &obs, gravity);
        let p = levenberg_marquardt(model, p0, &obs, gravity)?;
        let j = jacobian(model, &p, &obs, gravity);
        Ok((p, j))
    };
    let (mut model, (mut p, mut j)) = (model, fit(model)?);
    if model == AccelModel::Symmetric {
        let rc = rcond(&j);
        if rc < MIN_RCOND {
            if opts.model == AccelModel::Symmetric {
                return Err(Error::RankDeficient { rcond: rc });
            }
            model = if six_faces {
                AccelModel::SixFace
            } else {
                AccelModel::Diagonal
            };
            warnings.push(format!(
                "the {n} orientations are not well spread (reciprocal condition {rc:.1e}): fitted the {} model instead — add orientations tilted between the faces",
                model.as_str()
            ));
            (p, j) = fit(model)?;
        }
    }
    let r = residuals(model, &p, &obs, gravity);
    let m = r.len();
    let np = model.parameters();
    let dof = m.saturating_sub(np);
    let chi2 = r.norm_squared();
    let chi2_per_dof = (dof > 0).then(|| chi2 / dof as f64);
    let inflate = chi2_per_dof.map_or(1.0, |c| c.max(1.0)).sqrt();
    if let Some(c) = chi2_per_dof
        && c > 10.0
    {
        warnings.push(format!(
            "the residuals are {:.1} times the noise: the poses were not all static, or the {} model does not describe the sensor",
            c.sqrt(),
            model.as_str()
        ));
    }
    let cov = (j.transpose() * &j)
        .try_inverse()
        .ok_or(Error::RankDeficient { rcond: 0.0 })?;
    let sig = DVector::from_iterator(np, (0..np).map(|k| cov[(k, k)].max(0.0).sqrt() * inflate));
    let (offset, matrix) = unpack(model, &p);
    let (offset_sigma, mut matrix_sigma) = unpack(model, &sig);
    if model == AccelModel::Symmetric {
        // The symmetric entries share one parameter: same σ both sides.
        matrix_sigma = matrix_sigma.map(f64::abs);
    }
    let mut sq = 0.0;
    for pose in &mut poses {
        let u = matrix * (Vector3::from(pose.mean) - offset);
        pose.residual = if model == AccelModel::SixFace {
            (u - face_vector(faces[pose.orientation]) * gravity).norm()
        } else {
            u.norm() - gravity
        };
        sq += pose.residual * pose.residual;
    }
    let residual_rms = (sq / poses.len() as f64).sqrt();
    if model == AccelModel::Symmetric && n < RECOMMENDED_ORIENTATIONS_SYMMETRIC {
        warnings.push(format!(
            "{n} orientations for the cross-axis terms: {RECOMMENDED_ORIENTATIONS_SYMMETRIC} or more well-spread orientations are recommended"
        ));
    }
    Ok(AccelCalibration {
        model,
        offset,
        matrix,
        offset_sigma,
        matrix_sigma,
        gravity,
        noise,
        poses,
        orientations: n,
        dof,
        residual_rms,
        chi2_per_dof,
        supported,
        warnings,
    })
}

/// Starting point: per-axis extremes of the orientation means.
fn initial(model: AccelModel, obs: &[(Vector3<f64>, f64, usize)], g: f64) -> DVector<f64> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for (a, _, _) in obs {
        lo = lo.inf(a);
        hi = hi.sup(a);
    }
    let mut b = (lo + hi) / 2.0;
    let mut s = (hi - lo).map(|d| 2.0 * g / d);
    if !(s.iter().all(|v| v.is_finite() && *v > 0.0) && s.max() / s.min() < 3.0) {
        let mean = obs.iter().map(|(a, _, _)| a.norm()).sum::<f64>() / obs.len() as f64;
        b = Vector3::zeros();
        s = Vector3::repeat(g / mean);
    }
    pack(model, &b, &Matrix3::from_diagonal(&s))
}

/// A simulated static-pose record with its known distortion.
#[cfg(feature = "simulate")]
#[derive(Debug, Clone)]
pub struct AccelSimulation {
    /// The raw readings.
    pub accel: Vec<[f64; 3]>,
    /// The true offset `b`.
    pub offset: Vector3<f64>,
    /// The true correction `C` (`a_true = C (a − b)`).
    pub matrix: Matrix3<f64>,
    /// The true gravity directions of the poses (body frame, unit).
    pub directions: Vec<Vector3<f64>>,
}

/// Simulates static poses: for each `direction` (body frame, the axis that
/// points up; normalised), `hold` samples of `g·d` distorted as
/// `a = C⁻¹ a_true + b` plus white noise `noise` (σ, per axis), each pose
/// followed by `moves` samples of motion between poses. Seeded.
///
/// # Errors
/// [`Error::InvalidArgument`] when `matrix` is singular.
#[cfg(feature = "simulate")]
#[allow(clippy::too_many_arguments)]
pub fn simulate_poses(
    directions: &[Vector3<f64>],
    offset: Vector3<f64>,
    matrix: Matrix3<f64>,
    gravity: f64,
    noise: f64,
    hold: usize,
    moves: usize,
    seed: u64,
) -> Result<AccelSimulation> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let inv = matrix
        .try_inverse()
        .ok_or_else(|| Error::InvalidArgument("singular accelerometer matrix".into()))?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let nd = Normal::new(0.0, noise.max(0.0))
        .map_err(|e| Error::InvalidArgument(format!("noise: {e}")))?;
    let dirs: Vec<Vector3<f64>> = directions.iter().map(|d| d.normalize()).collect();
    let mut accel = Vec::new();
    for (i, d) in dirs.iter().enumerate() {
        for _ in 0..hold {
            let a = inv * (d * gravity) + offset;
            accel.push([
                a.x + nd.sample(&mut rng),
                a.y + nd.sample(&mut rng),
                a.z + nd.sample(&mut rng),
            ]);
        }
        let next = dirs[(i + 1) % dirs.len()];
        for k in 0..moves {
            let t = (k as f64 + 0.5) / moves as f64;
            // Motion: the direction slerps towards the next pose with a
            // shake of 0.2 g, so no window in it is steady.
            let dir = (d * (1.0 - t) + next * t).normalize();
            let shake = 0.2 * gravity * (k as f64 * 0.7).sin();
            let a = inv * (dir * (gravity + shake)) + offset;
            accel.push([
                a.x + nd.sample(&mut rng),
                a.y + nd.sample(&mut rng),
                a.z + nd.sample(&mut rng),
            ]);
        }
    }
    Ok(AccelSimulation {
        accel,
        offset,
        matrix,
        directions: dirs,
    })
}
