//! The gyro's unit and frame, measured from the data.
//!
//! In the body frame the field obeys `ḃ = −ω × b`: the magnetometer sees
//! the rotation the gyro measures. In the sphere space of step 1,
//! `y = U (x − x0)`, magcal fits
//!
//! ```text
//! ẏ ≈ −(K (g − β)) × y = [y]× K g − [y]× c,     c = K β
//! ```
//!
//! for a 3×3 `K` (and a bias term `c`) by linear least squares, in its
//! integral form over short windows of samples (the change of `y` against
//! the trapezoid integral of the right-hand side, with the samples' own
//! time steps, so irregular or bursty time stamps are used as they are;
//! a window that spans a gap longer than [`MAX_GAP_S`] or a step backwards
//! in time is dropped, and windows whose residual exceeds
//! [`crate::stats::OUTLIER_THRESHOLD`] robust standard deviations — the
//! re-orientation between two turns, a spike — are dropped and the fit
//! repeated). `K = s · R` (polar decomposition): the scale `s` is what the
//! gyro's values must be multiplied by to read rad/s (1 for rad/s, π/180
//! for deg/s), and `R` (orthogonal) is the rotation from the gyro's axes
//! to the magnetometer's (`det R < 0` when one frame is mirrored against
//! the other).
//!
//! [`prepare`] runs before any method: it decides the unit (declared in
//! [`GyroOptions::unit`], measured, or undetermined), refuses a declaration
//! the data contradict, and hands the methods the gyro in rad/s.
//! [`compare`] then compares the gyro's frame with the frame the
//! calibration aligned to (the accelerometer's for `accel`, the turn axes
//! for the turn-based methods), up to the magnetometer's handedness.

use std::f64::consts::PI;

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::calibration::{Calibration, Method, matrix_rows};
use crate::error::{Error, Result};
use crate::fit::Solver;
use crate::methods::paper::step1;
use crate::stats::{OUTLIER_THRESHOLD, median, median_and_sigma_in_place};

/// A time step longer than this (seconds) is a gap: no window spans it.
pub const MAX_GAP_S: f64 = 0.5;

/// Shortest span of one difference window, seconds (longer when the
/// median time step is: at least [`MIN_WINDOW_STEPS`] steps).
pub const MIN_WINDOW_S: f64 = 0.08;

/// Fewest median time steps in one window.
pub const MIN_WINDOW_STEPS: f64 = 4.0;

/// Windows needed at least for a measurement.
pub const MIN_WINDOWS: usize = 30;

/// A measured scale within this factor of a unit's is that unit.
pub const UNIT_FACTOR: f64 = 1.5;

/// A declared unit whose scale is more than this factor from the measured
/// one is contradicted by the data (refused).
pub const CONTRADICTION_FACTOR: f64 = 3.0;

/// The measured scale is trusted when its relative σ is below this.
pub const MAX_RELATIVE_SIGMA: f64 = 0.1;

/// The unit of a gyro's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GyroUnit {
    /// Radians per second.
    RadPerS,
    /// Degrees per second.
    DegPerS,
}

impl GyroUnit {
    /// Both units.
    pub const ALL: [GyroUnit; 2] = [GyroUnit::RadPerS, GyroUnit::DegPerS];

    /// What a value in this unit is multiplied by to read rad/s.
    pub fn to_rad_s(self) -> f64 {
        match self {
            GyroUnit::RadPerS => 1.0,
            GyroUnit::DegPerS => PI / 180.0,
        }
    }

    /// `"rad/s"` or `"deg/s"`.
    pub fn as_str(self) -> &'static str {
        match self {
            GyroUnit::RadPerS => "rad/s",
            GyroUnit::DegPerS => "deg/s",
        }
    }

    /// Parses `rad/s` or `deg/s`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming both.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::methods::gyro::GyroUnit;
    /// assert_eq!(GyroUnit::parse("deg/s").unwrap(), GyroUnit::DegPerS);
    /// assert!(GyroUnit::parse("rpm").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<GyroUnit> {
        GyroUnit::ALL
            .into_iter()
            .find(|u| u.as_str() == s.trim())
            .ok_or_else(|| {
                Error::InvalidArgument(format!("unknown gyro unit '{s}': give rad/s or deg/s"))
            })
    }
}

impl std::fmt::Display for GyroUnit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Options of the gyro check ([`crate::methods::Options::gyro`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GyroOptions {
    /// The gyro's unit as declared by the user or the input format (a
    /// log.bin and flight logs hold rad/s); `None`: measured from the data
    /// when there are time stamps, else undetermined.
    pub unit: Option<GyroUnit>,
    /// Who declared [`GyroOptions::unit`], for the report (`"declared"`
    /// when `None`; e.g. `"the log.bin format"`).
    pub declared_by: Option<String>,
}

/// What magcal found about the gyro (JSON `gyro`).
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GyroReport {
    /// The unit used: `"rad/s"`, `"deg/s"`, or `None` when undetermined
    /// (the gyro's rate is then not used).
    pub unit: Option<String>,
    /// How the unit was settled: `"declared"`, `"measured"` or
    /// `"undetermined"`.
    pub how: String,
    /// The declared unit, if any, and who declared it (`"declared"` or
    /// the format).
    pub declared: Option<String>,
    /// The measured scale: what the gyro's values are multiplied by to
    /// read rad/s (≈ 1 for rad/s, ≈ π/180 = 0.01745 for deg/s).
    pub scale: Option<f64>,
    /// σ of [`GyroReport::scale`] from the fit.
    pub scale_sigma: Option<f64>,
    /// Difference windows the fit used.
    pub windows: usize,
    /// The measured rotation from the gyro's axes to the magnetometer's
    /// (step 1's sphere space), row-major; orthogonal, determinant −1
    /// when one frame is mirrored against the other.
    pub rotation_to_magnetometer: Option<[[f64; 3]; 3]>,
    /// The frame the gyro is compared with: `"accelerometer"` (method
    /// `accel`), `"turn axes"` (`paper`, `full`, `mle`); `None` when the
    /// method aligns to no frame (`sphere`, `diag`, `sym`) or the rotation
    /// was not measured.
    pub reference: Option<String>,
    /// The rotation from the gyro's axes to the reference frame, row-major
    /// (the magnetometer's handedness taken out).
    pub rotation_to_reference: Option<[[f64; 3]; 3]>,
    /// For each gyro axis x, y, z the reference axis it reads (`"+x"`,
    /// `"-y"`, …: the nearest signed permutation).
    pub axes: Option<[String; 3]>,
    /// Angle between the measured rotation and that signed permutation,
    /// degrees.
    pub axes_angle_deg: Option<f64>,
    /// `true` when the gyro's axes are the reference's (each `+x`, `+y`,
    /// `+z`); `None` without a comparison.
    pub agrees: Option<bool>,
    /// Gyro axes whose sign is the opposite of the reference's.
    pub flipped_axes: Vec<String>,
    /// Why the unit is undetermined or the rotation not measured.
    pub note: Option<String>,
}

/// The outcome of [`measure`].
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// `K` (gyro value → rad/s on the magnetometer's sphere-space axes).
    pub k: Matrix3<f64>,
    /// The scale `s` of `K = s R`.
    pub scale: f64,
    /// σ of the scale.
    pub scale_sigma: f64,
    /// The orthogonal factor `R`.
    pub rotation: Matrix3<f64>,
    /// Windows used.
    pub windows: usize,
}

type Mat12 = SMatrix<f64, 12, 12>;
type Vec12 = SVector<f64, 12>;
type Row12 = SMatrix<f64, 3, 12>;

/// `[y]× K g − [y]× c` as a 3×12 design block: parameters `K` row-major
/// (9) then `c` (3).
fn design(y: &Vector3<f64>, g: &Vector3<f64>) -> Row12 {
    let s = y.cross_matrix();
    let mut m = Row12::zeros();
    for r in 0..3 {
        for a in 0..3 {
            for b in 0..3 {
                m[(r, a * 3 + b)] = s[(r, a)] * g[b];
            }
            m[(r, 9 + a)] = -s[(r, a)];
        }
    }
    m
}

/// One difference window: `Δy` and its design block.
struct Window {
    dy: Vector3<f64>,
    a: Row12,
}

/// Fits `K` (module documentation). `Ok(Err(reason))` when the data do not
/// measure it (too few windows, motion about too few axes).
///
/// # Errors
/// Step 1's refusals are not errors here: they are a reason.
///
/// # Examples
/// ```
/// use magcal_core::methods::gyro::measure;
/// use magcal_core::simulate::{SimConfig, simulate};
/// let sim = simulate(&SimConfig::paper_protocol(1)).unwrap();
/// let deg: Vec<[f64; 3]> = sim.gyro.iter().map(|w| w.map(f64::to_degrees)).collect();
/// let m = measure(&sim.mag, &deg, &sim.time).unwrap();
/// assert!((m.scale / 1f64.to_radians() - 1.0).abs() < 0.05);
/// ```
pub fn measure(
    mag: &[[f64; 3]],
    gyro: &[[f64; 3]],
    time: &[f64],
) -> std::result::Result<Measurement, String> {
    let n = mag.len().min(gyro.len()).min(time.len());
    let s1 = step1(mag, Solver::Auto)
        .map_err(|e| format!("the magnetometer's ellipsoid could not be fitted ({e})"))?;
    let y: Vec<Vector3<f64>> = mag[..n]
        .iter()
        .map(|x| s1.u * (Vector3::from(*x) - s1.fit.offset))
        .collect();
    let g: Vec<Vector3<f64>> = gyro[..n].iter().map(|w| Vector3::from(*w)).collect();
    let steps: Vec<f64> = time
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if steps.is_empty() {
        return Err("the time stamps never increase".into());
    }
    let span = MIN_WINDOW_S.max(MIN_WINDOW_STEPS * median(&steps));
    let finite = |i: usize| {
        time[i].is_finite()
            && g[i].iter().all(|v| v.is_finite())
            && y[i].iter().all(|v| v.is_finite())
    };
    let mut windows = Vec::new();
    let mut j = 0;
    'outer: while j + 1 < n {
        if !finite(j) {
            j += 1;
            continue;
        }
        let mut a = Row12::zeros();
        let mut k = j;
        while time[k] - time[j] < span {
            if k + 1 >= n {
                break 'outer;
            }
            let dt = time[k + 1] - time[k];
            if !finite(k + 1) || !(0.0..=MAX_GAP_S).contains(&dt) {
                j = k + 1;
                continue 'outer;
            }
            a += (design(&y[k], &g[k]) + design(&y[k + 1], &g[k + 1])) * (0.5 * dt);
            k += 1;
        }
        windows.push(Window { dy: y[k] - y[j], a });
        j = k;
    }
    let mut keep = vec![true; windows.len()];
    let mut result = None;
    for _round in 0..4 {
        let used = keep.iter().filter(|k| **k).count();
        if used < MIN_WINDOWS {
            return Err(format!(
                "only {used} stretches of motion with time stamps (at least {MIN_WINDOWS} are needed)"
            ));
        }
        let mut nm = Mat12::zeros();
        let mut rhs = Vec12::zeros();
        for (w, _) in windows.iter().zip(&keep).filter(|(_, k)| **k) {
            nm += w.a.transpose() * w.a;
            rhs += w.a.transpose() * w.dy;
        }
        // Column scaling makes the conditioning test unit-free.
        let d = Vec12::from_fn(|i, _| {
            let v = nm[(i, i)];
            if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }
        });
        let dm = Mat12::from_diagonal(&d);
        let scaled = dm * nm * dm;
        let ev = scaled.symmetric_eigenvalues();
        let rcond = ev.min() / ev.max();
        if !(rcond > 1e-6) {
            return Err(
                "the motion does not turn the gyro about enough different axes to measure its scale and axes"
                    .into(),
            );
        }
        let Some(inv) = scaled.try_inverse() else {
            return Err("the gyro fit is singular".into());
        };
        let cov_unit = dm * inv * dm;
        let p = cov_unit * rhs;
        let k = Matrix3::new(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]);
        let pv = p;
        let res: Vec<f64> = windows.iter().map(|w| (w.dy - w.a * pv).norm()).collect();
        let mut inl: Vec<f64> = res
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(r, _)| *r)
            .collect();
        let dof = (3 * inl.len()).saturating_sub(12).max(1) as f64;
        let rss: f64 = inl.iter().map(|r| r * r).sum();
        let sigma2 = rss / dof;
        let used = inl.len();
        let (med, rs) = median_and_sigma_in_place(&mut inl);
        let svd = k.svd(true, true);
        let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v"));
        let rot = u * vt;
        let scale = (rot.transpose() * k).trace() / 3.0;
        // σ of trace(Rᵀ K)/3, linear in K's entries (row-major in p).
        let mut gvec = Vec12::zeros();
        for a in 0..3 {
            for b in 0..3 {
                gvec[a * 3 + b] = rot[(a, b)] / 3.0;
            }
        }
        let var = sigma2 * (gvec.transpose() * cov_unit * gvec)[(0, 0)];
        result = Some(Measurement {
            k,
            scale,
            scale_sigma: var.max(0.0).sqrt(),
            rotation: rot,
            windows: used,
        });
        let lim = med + OUTLIER_THRESHOLD * rs.max(1e-12);
        let new_keep: Vec<bool> = res.iter().map(|r| *r <= lim).collect();
        if new_keep == keep {
            break;
        }
        keep = new_keep;
    }
    result.ok_or_else(|| "no fit ran".into())
}

/// The gyro as the methods use it, and the report so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// The gyro in rad/s (on its own axes), or `None` when the unit is
    /// undetermined (the methods then get the values as given, and the
    /// near-static selection does not test the rate).
    pub rad_s: Option<Vec<[f64; 3]>>,
    /// The report ([`compare`] completes it).
    pub report: GyroReport,
    /// The measured `R`, when measured.
    pub rotation: Option<Matrix3<f64>>,
    /// Warnings for the calibration.
    pub warnings: Vec<String>,
}

/// The nearest signed permutation of `m` (`None` if the rows' largest
/// entries are not in different columns), and the angle in degrees
/// between `m` and it (orthogonal `m`).
fn nearest_signed_permutation(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, f64)> {
    let mut p = Matrix3::zeros();
    let mut used = [false; 3];
    for i in 0..3 {
        let row = m.row(i);
        let j = (0..3).max_by(|&a, &b| row[a].abs().total_cmp(&row[b].abs()))?;
        if used[j] {
            return None;
        }
        used[j] = true;
        p[(i, j)] = row[j].signum();
    }
    let q = p.transpose() * m;
    let c = ((q.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    Some((p, c.acos().to_degrees()))
}

/// Decides the gyro's unit (module documentation); `Ok(None)` without a
/// gyro.
///
/// # Errors
/// [`Error::DataCondition`] when the declared unit is contradicted by the
/// data (saying what the data show).
pub fn prepare(
    mag: &[[f64; 3]],
    gyro: Option<&[[f64; 3]]>,
    time: Option<&[f64]>,
    opts: &GyroOptions,
) -> Result<Option<Prepared>> {
    let Some(gyro) = gyro else { return Ok(None) };
    let declared = opts.unit;
    let by = opts
        .declared_by
        .clone()
        .unwrap_or_else(|| "declared".into());
    let mut report = GyroReport {
        declared: declared.map(|u| format!("{u} ({by})")),
        ..GyroReport::default()
    };
    let mut warnings = Vec::new();
    if let Some(t) = time {
        warnings.extend(crate::methods::time_stamps::warning(t));
    }
    let measured = match time {
        Some(t) => measure(mag, gyro, t),
        None => Err("the input has no time stamps".into()),
    };
    let mut rotation = None;
    let mut found: Option<GyroUnit> = None;
    match &measured {
        Ok(m) => {
            report.scale = Some(m.scale);
            report.scale_sigma = Some(m.scale_sigma);
            report.windows = m.windows;
            report.rotation_to_magnetometer = Some(matrix_rows(&m.rotation));
            rotation = Some(m.rotation);
            let trusted = m.scale > 0.0 && m.scale_sigma < MAX_RELATIVE_SIGMA * m.scale;
            if trusted {
                found = GyroUnit::ALL
                    .into_iter()
                    .find(|u| (m.scale / u.to_rad_s()).ln().abs() < UNIT_FACTOR.ln());
            }
            if let Some(d) = declared
                && trusted
                && (m.scale / d.to_rad_s()).ln().abs() > CONTRADICTION_FACTOR.ln()
            {
                let shows = match found {
                    Some(u) => format!("the gyro reads {u}"),
                    None => "the gyro is in neither rad/s nor deg/s".into(),
                };
                return Err(Error::DataCondition(format!(
                    "the gyro unit is declared {d} ({by}), but the data show otherwise: the rotation the magnetometer sees is {:.4} ± {:.4} rad/s per gyro unit ({:.3} deg/s), so {shows} — declare the unit the data show, or fix the gyro's scaling",
                    m.scale,
                    m.scale_sigma,
                    m.scale.to_degrees()
                )));
            }
            if !trusted {
                report.note = Some(format!(
                    "the gyro's scale is poorly determined ({:.4} ± {:.4} rad/s per unit)",
                    m.scale, m.scale_sigma
                ));
            } else if found.is_none() {
                report.note = Some(format!(
                    "the gyro reads {:.4e} rad/s per unit: neither rad/s (1) nor deg/s (0.01745)",
                    m.scale
                ));
            }
        }
        Err(reason) => report.note = Some(reason.clone()),
    }
    let unit = match (declared, found) {
        (Some(d), _) => {
            report.how = "declared".into();
            Some(d)
        }
        (None, Some(f)) => {
            report.how = "measured".into();
            Some(f)
        }
        (None, None) => {
            report.how = "undetermined".into();
            warnings.push(format!(
                "the gyro's unit is undetermined ({}): its rate is not used (the near-static selection does not test it) — declare the unit (--gyro-unit rad/s|deg/s, Python gyro_unit=) or record time stamps",
                report.note.as_deref().unwrap_or("not measured")
            ));
            None
        }
    };
    report.unit = unit.map(|u| u.as_str().to_string());
    // The unit only: the gyro's axes are the body's as far as the methods
    // know (the turn detection labels body axes), whatever [`compare`]
    // finds.
    let rad_s = unit.map(|u| {
        let f = u.to_rad_s();
        gyro.iter().map(|w| w.map(|v| v * f)).collect()
    });
    Ok(Some(Prepared {
        rad_s,
        report,
        rotation,
        warnings,
    }))
}

/// Compares the measured gyro rotation with the frame `cal` aligned to
/// (module documentation), filling the report's comparison fields and
/// returning a warning when the axes disagree.
pub fn compare(prep: &mut Prepared, cal: &Calibration, mag: &[[f64; 3]]) -> Option<String> {
    let r = prep.rotation?;
    let reference = match cal.method {
        Method::Accel => "accelerometer",
        Method::Paper | Method::Full | Method::Mle => "turn axes",
        _ => return None,
    };
    let s1 = step1(mag, Solver::Auto).ok()?;
    let t = cal.matrix;
    let d0 = t * s1.u.try_inverse()?;
    let svd = d0.svd(true, true);
    let d = svd.u? * svd.v_t?;
    let e = d * r * t.determinant().signum();
    let (p, angle) = nearest_signed_permutation(&e)?;
    let names = ["x", "y", "z"];
    let mut axes: [String; 3] = Default::default();
    let mut flipped = Vec::new();
    for (j, name) in names.iter().enumerate() {
        let i = (0..3).find(|&i| p[(i, j)] != 0.0)?;
        let sign = p[(i, j)];
        axes[j] = format!("{}{}", if sign > 0.0 { "+" } else { "-" }, names[i]);
        if i == j && sign < 0.0 {
            flipped.push(name.to_string());
        }
    }
    let agrees = p == Matrix3::identity();
    let diagonal = (0..3).all(|i| p[(i, i)] != 0.0);
    let rep = &mut prep.report;
    rep.reference = Some(reference.into());
    rep.rotation_to_reference = Some(matrix_rows(&e));
    rep.axes = Some(axes.clone());
    rep.axes_angle_deg = Some(angle);
    rep.agrees = Some(agrees);
    rep.flipped_axes = flipped.clone();
    if agrees {
        return None;
    }
    let what = if !flipped.is_empty() && diagonal {
        format!(
            "the gyro's {} {} read{} the opposite sign of the {reference}'s",
            flipped.join(" and "),
            if flipped.len() > 1 { "axes" } else { "axis" },
            if flipped.len() > 1 { "" } else { "s" }
        )
    } else {
        format!("the gyro's axes are not the {reference}'s")
    };
    Some(format!(
        "{what} (gyro x, y, z read {}, {}, {} of the {reference}, within {angle:.1} degrees): fix the signs or the axis order in the driver, or check the mounting",
        axes[0], axes[1], axes[2]
    ))
}
