//! A calibration in the form each tool loads: ArduPilot `.param`, PX4 /
//! QGroundControl `.params`, MATLAB `magcal` code, a C header and JSON.
//!
//! Pure functions `Calibration → String` (no file I/O), shared by the
//! command line (`magcal export`) and the Python package
//! (`Calibration.export`). Every target applies the correction in its own
//! convention; magcal's is `x_c = T · (x − x0)` (column vectors):
//!
//! | target | convention | file |
//! |---|---|---|
//! | ArduPilot | `m = DIA/ODI · SCALE · (R · x + OFS)`, `R` = orientation | [`ardupilot`] |
//! | PX4 | `m = R_enum · S · (x − OFF)` | [`px4`] |
//! | MATLAB `magcal` | `C = (D − b) · A`, row vectors | [`matlab`] |
//! | C header | `x_c[i] = Σ_j T[i][j] · (x[j] − x0[j])` | [`c_header`] |
//! | JSON | `magcal.calibration/1` | [`json`] |
//!
//! A target that cannot carry part of the correction says so, in a comment
//! of the file and in [`Export::dropped`], with what it costs in heading
//! ([`HeadingCost`]). A mirrored correction (`det T < 0`) is refused by the
//! ArduPilot and PX4 targets ([`ExportError::Mirrored`]), which only hold a
//! proper rotation.

pub mod accel;
pub mod ardupilot;
pub mod c_header;
pub mod json;
pub mod matlab;
pub mod px4;

use nalgebra::{Matrix3, Vector3};

use crate::Calibration;

/// Inclination assumed for the heading costs when the calibration does not
/// carry one (degrees, positive down).
pub const DEFAULT_INCLINATION_DEG: f64 = 60.0;

/// Which tool the export is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Format {
    /// ArduPilot `.param` (`NAME,VALUE` lines).
    ArduPilot,
    /// PX4 / QGroundControl `.params` (tab-separated).
    Px4,
    /// MATLAB code assigning `A`, `b`, `expmfs` (MATLAB `magcal`).
    Matlab,
    /// A C header of `static const float` arrays.
    CHeader,
    /// The `magcal.calibration/1` JSON document.
    Json,
}

impl Format {
    /// Every format, in the order of the docs.
    pub const ALL: [Format; 5] = [
        Format::ArduPilot,
        Format::Px4,
        Format::Matlab,
        Format::CHeader,
        Format::Json,
    ];

    /// The name used on the command line and in Python.
    pub fn as_str(self) -> &'static str {
        match self {
            Format::ArduPilot => "ardupilot",
            Format::Px4 => "px4",
            Format::Matlab => "matlab",
            Format::CHeader => "c-header",
            Format::Json => "json",
        }
    }

    /// Parses a format name (`"c_header"` is accepted for `"c-header"`).
    ///
    /// # Errors
    /// [`ExportError::InvalidArgument`] naming the known formats.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::export::Format;
    /// assert_eq!(Format::parse("px4").unwrap(), Format::Px4);
    /// assert_eq!(Format::parse("c_header").unwrap(), Format::CHeader);
    /// assert!(Format::parse("excel").is_err());
    /// ```
    pub fn parse(name: &str) -> Result<Format, ExportError> {
        let n = name.trim().to_ascii_lowercase().replace('_', "-");
        Format::ALL
            .into_iter()
            .find(|f| f.as_str() == n)
            .ok_or_else(|| {
                let names: Vec<&str> = Format::ALL.iter().map(|f| f.as_str()).collect();
                ExportError::InvalidArgument(format!(
                    "unknown export format '{name}': known formats are: {}",
                    names.join(", ")
                ))
            })
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The ArduPilot firmware generation, which decides how a custom rotation
/// is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ArduPilotFirmware {
    /// 4.2 and later: `COMPASS_ORIENTn = 101` (or 102) with
    /// `CUST_ROT_ENABLE = 1` and `CUST_ROT1_ROLL/PITCH/YAW`.
    #[default]
    V4_2,
    /// 4.1 and earlier: `COMPASS_ORIENTn = 100` with
    /// `COMPASS_CUS_ROLL/PIT/YAW` (one rotation for all external compasses).
    Legacy,
}

impl ArduPilotFirmware {
    /// Parses `4.2` (or later: `4.3`, `4.5`, …) or `4.1` (or earlier);
    /// `legacy` is accepted for `4.1`.
    ///
    /// # Errors
    /// [`ExportError::InvalidArgument`] for anything else.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::export::ArduPilotFirmware as F;
    /// assert_eq!(F::parse("4.5").unwrap(), F::V4_2);
    /// assert_eq!(F::parse("4.0").unwrap(), F::Legacy);
    /// assert!(F::parse("new").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<Self, ExportError> {
        let t = s.trim().trim_start_matches(['v', 'V']);
        if t.eq_ignore_ascii_case("legacy") {
            return Ok(ArduPilotFirmware::Legacy);
        }
        let mut it = t.split('.');
        let major: Option<u32> = it.next().and_then(|m| m.parse().ok());
        let minor: u32 = it.next().and_then(|m| m.parse().ok()).unwrap_or(0);
        match major {
            Some(m) if m > 4 || (m == 4 && minor >= 2) => Ok(ArduPilotFirmware::V4_2),
            Some(_) => Ok(ArduPilotFirmware::Legacy),
            None => Err(ExportError::InvalidArgument(format!(
                "unknown ArduPilot firmware '{s}': give a version such as 4.2 (4.2 and later) or 4.1 (4.1 and earlier)"
            ))),
        }
    }
}

/// The unit of the calibration's input (and so of its offset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum FieldUnit {
    /// Gauss (a `log.bin` of an ADIS16480; PX4's unit).
    #[default]
    Gauss,
    /// Milligauss (ArduPilot's unit).
    MilliGauss,
    /// Microtesla.
    MicroTesla,
    /// Nanotesla.
    NanoTesla,
}

impl FieldUnit {
    /// Parses `gauss`/`G`, `mgauss`/`mG`, `uT`/`µT`, `nT`.
    ///
    /// # Errors
    /// [`ExportError::InvalidArgument`] for anything else.
    pub fn parse(s: &str) -> Result<Self, ExportError> {
        match s.trim().to_ascii_lowercase().as_str() {
            "g" | "gauss" => Ok(FieldUnit::Gauss),
            "mg" | "mgauss" | "milligauss" => Ok(FieldUnit::MilliGauss),
            "ut" | "µt" | "microtesla" => Ok(FieldUnit::MicroTesla),
            "nt" | "nanotesla" => Ok(FieldUnit::NanoTesla),
            _ => Err(ExportError::InvalidArgument(format!(
                "unknown field unit '{s}': use gauss, mgauss, uT or nT"
            ))),
        }
    }

    /// Gauss per one of this unit.
    pub fn in_gauss(self) -> f64 {
        match self {
            FieldUnit::Gauss => 1.0,
            FieldUnit::MilliGauss => 1e-3,
            FieldUnit::MicroTesla => 1e-2,
            FieldUnit::NanoTesla => 1e-5,
        }
    }

    /// The unit's name as written in comments.
    pub fn as_str(self) -> &'static str {
        match self {
            FieldUnit::Gauss => "gauss",
            FieldUnit::MilliGauss => "mgauss",
            FieldUnit::MicroTesla => "uT",
            FieldUnit::NanoTesla => "nT",
        }
    }
}

/// What the exports need besides the calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// The compass (or sensor slot) in the tool's own numbering: ArduPilot
    /// 1–3 (default 1), PX4 0–3 (default 0). Ignored by the other targets.
    pub compass: Option<u8>,
    /// The ArduPilot generation (custom-rotation parameters).
    pub firmware: ArduPilotFirmware,
    /// ArduPilot (4.2+): the custom-rotation slot, 1 or 2 (default 1).
    pub custom_rotation_slot: u8,
    /// The unit of the calibration's input.
    pub units: FieldUnit,
    /// The compass is the board's internal one: ArduPilot ignores
    /// `COMPASS_ORIENT` for it and PX4 makes it follow the board rotation,
    /// so the rotation part of the correction is dropped.
    pub internal: bool,
    /// PX4: the sensor's device id, written as `CAL_MAGn_ID`.
    pub device_id: Option<u32>,
    /// Inclination for the heading costs, degrees; default: the
    /// calibration's own estimate, else [`DEFAULT_INCLINATION_DEG`].
    pub inclination_deg: Option<f64>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            compass: None,
            firmware: ArduPilotFirmware::V4_2,
            custom_rotation_slot: 1,
            units: FieldUnit::Gauss,
            internal: false,
            device_id: None,
            inclination_deg: None,
        }
    }
}

impl ExportOptions {
    /// The inclination used for heading costs, degrees, and where it came
    /// from.
    pub fn inclination(&self, cal: &Calibration) -> (f64, &'static str) {
        if let Some(i) = self.inclination_deg {
            (i, "given")
        } else if let Some(i) = cal.quality.as_ref().and_then(|q| q.inclination_deg) {
            (i, "estimated by the calibration")
        } else {
            (
                DEFAULT_INCLINATION_DEG,
                "assumed (no estimate in the calibration)",
            )
        }
    }
}

/// Why an export was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// `det T < 0`: the correction mirrors the field, which a rotation
    /// parameter cannot express.
    #[error(
        "the correction is mirrored (det T = {det:.6}): {target} holds only proper rotations. The sensor's axes as delivered form a left-handed frame; fix the axes in the driver or the wiring — nearest fix: {fix} — then record and calibrate again (the MATLAB, C header and JSON exports carry a mirrored correction as it is)"
    )]
    Mirrored {
        /// The target that refused.
        target: &'static str,
        /// `det T`.
        det: f64,
        /// The axis permutation that makes the frame right-handed, e.g.
        /// `"body (x, y, z) = sensor (y, x, z): swap x and y"`.
        fix: String,
    },
    /// An option is outside its domain, or the calibration is not finite.
    #[error("{0}")]
    InvalidArgument(String),
}

impl ExportError {
    /// `true` when the calibration cannot be exported as asked (exit 1),
    /// `false` for a usage error (exit 2).
    pub fn is_data_error(&self) -> bool {
        matches!(self, ExportError::Mirrored { .. })
    }
}

/// What a rotation error costs in heading, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingCost {
    /// The largest heading error over a level full turn.
    pub level_turn_deg: f64,
    /// The largest tilt-compensated heading error over all attitudes
    /// (the attitude known exactly).
    pub all_attitudes_deg: f64,
    /// The inclination the figures were computed for, degrees.
    pub inclination_deg: f64,
}

/// A part of the correction that a target cannot carry.
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    /// What was dropped, in words.
    pub what: String,
    /// The dropped rotation: the exported field is `rotation · x_c`.
    pub rotation: Matrix3<f64>,
    /// Its angle, degrees.
    pub angle_deg: f64,
    /// What it costs in heading.
    pub cost: HeadingCost,
}

/// An exported calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Export {
    /// The target.
    pub format: Format,
    /// The file's text, with a final newline.
    pub text: String,
    /// What the target cannot carry (empty: the export is exact up to the
    /// target's number format).
    pub dropped: Vec<Dropped>,
    /// Remarks for the user (also written as comments in the file).
    pub notes: Vec<String>,
}

/// Exports `cal` for `format`.
///
/// # Errors
/// [`ExportError::Mirrored`] for a mirrored correction to ArduPilot or PX4;
/// [`ExportError::InvalidArgument`] for a non-finite calibration or an
/// option out of range.
///
/// # Examples
/// ```
/// use magcal_core::export::{export, ExportOptions, Format};
/// use magcal_core::{Calibration, Method};
/// use nalgebra::{Matrix3, Vector3};
/// let cal = Calibration::new(Method::Sym, Vector3::new(0.1, -0.2, 0.05), Matrix3::identity());
/// let e = export(&cal, Format::Matlab, &ExportOptions::default()).unwrap();
/// assert!(e.text.contains("b = [0.1, -0.2, 0.05];"));
/// assert!(e.dropped.is_empty());
/// ```
pub fn export(
    cal: &Calibration,
    format: Format,
    opts: &ExportOptions,
) -> Result<Export, ExportError> {
    check_finite(cal)?;
    match format {
        Format::ArduPilot => ardupilot::export(cal, opts),
        Format::Px4 => px4::export(cal, opts),
        Format::Matlab => Ok(matlab::export(cal, opts)),
        Format::CHeader => Ok(c_header::export(cal, opts)),
        Format::Json => Ok(json::export(cal)),
    }
}

fn check_finite(cal: &Calibration) -> Result<(), ExportError> {
    if cal
        .offset
        .iter()
        .chain(cal.matrix.iter())
        .all(|v| v.is_finite())
    {
        Ok(())
    } else {
        Err(ExportError::InvalidArgument(
            "the calibration holds a non-finite number: it cannot be exported".into(),
        ))
    }
}

/// The left polar decomposition `T = P · R`: `P` symmetric positive
/// definite, `R` orthogonal (a proper rotation when `det T > 0`, with
/// `det R = −1` when `det T < 0`).
///
/// The right decomposition follows: `T = R · S` with `S = Rᵀ · P · R`.
///
/// # Examples
/// ```
/// use magcal_core::export::left_polar;
/// use magcal_core::geometry::rot_z;
/// let p = nalgebra::Matrix3::new(1.1, 0.02, 0.0, 0.02, 0.95, 0.01, 0.0, 0.01, 1.0);
/// let (pp, r) = left_polar(&(p * rot_z(0.03)));
/// assert!((pp - p).norm() < 1e-12);
/// assert!((r - rot_z(0.03)).norm() < 1e-12);
/// ```
pub fn left_polar(t: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let svd = t.svd(true, true);
    let u = svd.u.expect("u requested");
    let v_t = svd.v_t.expect("v_t requested");
    let sigma = Matrix3::from_diagonal(&svd.singular_values);
    let p = u * sigma * u.transpose();
    let r = u * v_t;
    // Symmetrise away the rounding.
    ((p + p.transpose()) * 0.5, r)
}

/// The signed axis permutation with `det = −1` nearest to the improper
/// orthogonal `r`, in words: how to remap the sensor's axes in the driver.
pub fn mirror_fix(r: &Matrix3<f64>) -> String {
    const PERMS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut best: Option<(f64, [usize; 3], [f64; 3])> = None;
    for p in PERMS {
        for signs in 0..8u8 {
            let s = [0, 1, 2].map(|k| if signs & (1 << k) != 0 { -1.0 } else { 1.0 });
            let mut m = Matrix3::zeros();
            for i in 0..3 {
                m[(i, p[i])] = s[i];
            }
            if m.determinant() > 0.0 {
                continue;
            }
            let score = (m.transpose() * r).trace();
            if best.is_none_or(|b| score > b.0) {
                best = Some((score, p, s));
            }
        }
    }
    let (_, p, s) = best.expect("48 candidates");
    let names = ["x", "y", "z"];
    let terms: Vec<String> = (0..3)
        .map(|i| format!("{}{}", if s[i] < 0.0 { "-" } else { "" }, names[p[i]]))
        .collect();
    let mut words = Vec::new();
    for i in 0..3 {
        if p[i] != i && p[p[i]] == i && i < p[i] {
            words.push(format!("swap {} and {}", names[i], names[p[i]]));
        }
    }
    if p != [0, 1, 2] && words.is_empty() {
        words.push("cycle the axes".to_string());
    }
    for i in 0..3 {
        if s[i] < 0.0 {
            words.push(format!("negate body {}", names[i]));
        }
    }
    format!(
        "body (x, y, z) = sensor ({}, {}, {}): {}",
        terms[0],
        terms[1],
        terms[2],
        words.join(", ")
    )
}

/// The [`ExportError::Mirrored`] for `target` if `det T < 0`.
pub(crate) fn refuse_mirrored(cal: &Calibration, target: &'static str) -> Result<(), ExportError> {
    let det = cal.matrix.determinant();
    if det < 0.0 {
        let (_, r) = left_polar(&cal.matrix);
        return Err(ExportError::Mirrored {
            target,
            det,
            fix: mirror_fix(&r),
        });
    }
    Ok(())
}

/// Rotation by `angle` radians about the unit vector `axis` (Rodrigues).
fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let k = Matrix3::new(
        0.0, -axis.z, axis.y, axis.z, 0.0, -axis.x, -axis.y, axis.x, 0.0,
    );
    Matrix3::identity() + k * angle.sin() + k * k * (1.0 - angle.cos())
}

/// The axis (unit) and angle (radians) of a rotation.
fn rotation_axis(d: &Matrix3<f64>) -> (Vector3<f64>, f64) {
    let angle = crate::geometry::rotation_angle(d);
    let w = Vector3::new(
        d[(2, 1)] - d[(1, 2)],
        d[(0, 2)] - d[(2, 0)],
        d[(1, 0)] - d[(0, 1)],
    );
    if w.norm() > 1e-9 {
        return (w.normalize(), angle);
    }
    if angle < 1e-6 {
        return (Vector3::z(), 0.0);
    }
    // Near 180°: the axis is the column of (D + I)/2 of largest norm.
    let b = (d + Matrix3::identity()) * 0.5;
    let mut best = b.column(0).into_owned();
    for j in 1..3 {
        if b.column(j).norm() > best.norm() {
            best = b.column(j).into_owned();
        }
    }
    (best.normalize(), angle)
}

/// The heading error, radians, of the earth-frame field `m_e` (NED, in
/// the x-z plane, true heading 0) rotated by `e`.
fn heading_error(e: &Matrix3<f64>, m_e: &Vector3<f64>) -> f64 {
    let m = e * m_e;
    crate::geometry::wrap_angle(m.y.atan2(m.x)).abs()
}

/// What a rotation error `d` of the corrected field (the exported field is
/// `d · x_c`) costs in heading at inclination `inclination_deg`:
///
/// - over a level full turn: the body at heading ψ sees `b = Rz(ψ)ᵀ m_e`
///   and reports `atan2(−b'_y, b'_x)` of `b' = d · b`; the largest error over
///   ψ (0.01° steps);
/// - over all attitudes: with the attitude `C` known exactly (tilt
///   compensation by a perfect accelerometer), the field seen in the
///   earth frame is `C d Cᵀ m_e`, a rotation by the same angle about any
///   axis; the largest heading error over all axes (1° grid, then
///   refined to 1e-6°).
///
/// # Examples
/// ```
/// use magcal_core::export::heading_cost;
/// use magcal_core::geometry::rot_z;
/// // a yaw error costs exactly its angle on a level turn
/// let c = heading_cost(&rot_z(2f64.to_radians()), 60.0);
/// assert!((c.level_turn_deg - 2.0).abs() < 1e-9);
/// assert!(c.all_attitudes_deg >= c.level_turn_deg);
/// ```
pub fn heading_cost(d: &Matrix3<f64>, inclination_deg: f64) -> HeadingCost {
    let inc = inclination_deg.to_radians();
    let m_e = Vector3::new(inc.cos(), 0.0, inc.sin());
    // Level turn.
    let mut level: f64 = 0.0;
    for k in 0..36_000 {
        let psi = (k as f64 * 0.01).to_radians();
        let rz = crate::geometry::rot_z(psi);
        // earth-frame view of the body error at heading ψ: Rz d Rzᵀ
        level = level.max(heading_error(&(rz * d * rz.transpose()), &m_e));
    }
    // All attitudes: the error is a rotation by `angle` about any axis.
    let (_, angle) = rotation_axis(d);
    let eval = |lat: f64, lon: f64| {
        let n = Vector3::new(lat.cos() * lon.cos(), lat.cos() * lon.sin(), lat.sin());
        heading_error(&axis_angle(&n, angle), &m_e)
    };
    let mut best = (0.0, 0.0, -1.0);
    for i in -90..=90 {
        for j in 0..360 {
            let (lat, lon) = ((i as f64).to_radians(), (j as f64).to_radians());
            let v = eval(lat, lon);
            if v > best.2 {
                best = (lat, lon, v);
            }
        }
    }
    let mut step = 1f64.to_radians();
    while step > 1e-8f64.to_radians() {
        let mut improved = true;
        while improved {
            improved = false;
            for (dl, dn) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                let (lat, lon) = (
                    (best.0 + dl).clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2),
                    best.1 + dn,
                );
                let v = eval(lat, lon);
                if v > best.2 {
                    best = (lat, lon, v);
                    improved = true;
                }
            }
        }
        step *= 0.5;
    }
    HeadingCost {
        level_turn_deg: level.to_degrees(),
        all_attitudes_deg: best.2.max(level).to_degrees(),
        inclination_deg,
    }
}

/// A dropped rotation with its cost.
pub(crate) fn dropped(what: String, rotation: Matrix3<f64>, inclination_deg: f64) -> Dropped {
    Dropped {
        what,
        angle_deg: crate::geometry::rotation_angle(&rotation).to_degrees(),
        cost: heading_cost(&rotation, inclination_deg),
        rotation,
    }
}

/// A number as the tool will hold it: the shortest text of its `f32`.
pub(crate) fn f32_text(v: f64) -> String {
    let f = v as f32;
    if f == 0.0 {
        "0".to_string()
    } else {
        format!("{f}")
    }
}

/// A number in full (`f64`, shortest round-trip text).
pub(crate) fn f64_text(v: f64) -> String {
    format!("{v:?}")
}

/// Appends a parameter file's `# NOTE:` lines — its notes, then what was
/// dropped ([`dropped_lines`]) — or, when nothing was dropped, the line
/// that says so.
pub(crate) fn push_note_lines(
    t: &mut String,
    notes: &[String],
    dropped: &[Dropped],
    inclination: (f64, &str),
) {
    for line in notes
        .iter()
        .chain(dropped_lines(dropped, inclination).iter())
    {
        t.push_str(&format!("# NOTE: {line}\n"));
    }
    if dropped.is_empty() {
        t.push_str("# Nothing of the correction is dropped (up to float32 rounding).\n");
    }
}

/// The comment lines describing what was dropped (without comment marks).
pub(crate) fn dropped_lines(dropped: &[Dropped], (_, source): (f64, &str)) -> Vec<String> {
    let mut out = Vec::new();
    for d in dropped {
        out.push(format!("DROPPED: {} ({:.4} deg).", d.what, d.angle_deg));
        out.push(format!(
            "  heading cost at inclination {:.1} deg ({source}): up to {:.4} deg over a level turn, up to {:.4} deg over all attitudes (tilt-compensated).",
            d.cost.inclination_deg, d.cost.level_turn_deg, d.cost.all_attitudes_deg
        ));
    }
    out
}
