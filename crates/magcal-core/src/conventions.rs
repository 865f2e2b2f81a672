//! Handedness, hemisphere and the accelerometer's sign (algorithm.md §6, §8).
//!
//! The data determine only the **product** of three signs:
//!
//! - `m`: the magnetometer's handedness against the body (or accelerometer)
//!   frame — `+1` proper, `−1` mirrored (swapped or negated axes, det T < 0);
//! - `h`: the hemisphere, the sign of the vertical field — `+1` north (the
//!   field points down), `−1` south;
//! - `k`: the third sign of the method. For `accel` the accelerometer's
//!   convention — `+1` specific force (a resting accelerometer reads +1 g
//!   *up*, as documented), `−1` gravity. For the turn-only methods the
//!   product of the held axes' pointings `s_x s_y s_z` (`+1` down).
//!
//! The dot-product invariant is unchanged under `(D, c) → (−D, −c)`, the
//! turn planes under a flip of every normal, and the gyro cannot tell `b`
//! from `−b` (both obey `ḃ = −ω × b`). So magcal takes two of the signs and
//! derives the third ([`settle`]): stated ones first (`--hemisphere`,
//! `--location` through the World Magnetic Model, a flight log's GPS,
//! `--mag-handedness`, `--accel-convention`), then the defaults (specific
//! force; held axes pointing down, or as the accelerometer saw them). With
//! neither `m` nor `h` stated a proper magnetometer is assumed only when it
//! puts the field pointing down (the northern hemisphere); otherwise, and
//! whenever `|I| < max(5°, 3σ_I)` (the sign cannot be trusted), the data are
//! refused with [`crate::Error::Conventions`] naming every reading.
//!
//! What was assumed, stated or derived is reported ([`ConventionsReport`],
//! the `conventions` key of the JSON).

use nalgebra::{Matrix3, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Axis;

/// The sign of the vertical field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Hemisphere {
    /// The field points down (inclination > 0).
    North,
    /// The field points up (inclination < 0).
    South,
}

impl Hemisphere {
    /// `+1` north, `−1` south.
    pub fn sign(self) -> f64 {
        match self {
            Hemisphere::North => 1.0,
            Hemisphere::South => -1.0,
        }
    }

    /// From a sign (`≥ 0` north).
    pub fn from_sign(s: f64) -> Self {
        if s >= 0.0 {
            Hemisphere::North
        } else {
            Hemisphere::South
        }
    }

    /// `"north"` or `"south"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Hemisphere::North => "north",
            Hemisphere::South => "south",
        }
    }

    /// Parses `north`/`south` (also `n`/`s`).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for anything else.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::conventions::Hemisphere;
    /// assert_eq!(Hemisphere::parse("south").unwrap(), Hemisphere::South);
    /// assert!(Hemisphere::parse("up").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "north" | "n" => Ok(Hemisphere::North),
            "south" | "s" => Ok(Hemisphere::South),
            other => Err(Error::InvalidArgument(format!(
                "unknown hemisphere '{other}': use north or south"
            ))),
        }
    }
}

/// The magnetometer's handedness against the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Handedness {
    /// A right-handed triad (det T > 0).
    Proper,
    /// A left-handed triad: swapped or negated axes (det T < 0).
    Mirrored,
}

impl Handedness {
    /// `+1` proper, `−1` mirrored.
    pub fn sign(self) -> f64 {
        match self {
            Handedness::Proper => 1.0,
            Handedness::Mirrored => -1.0,
        }
    }

    /// From a sign (`≥ 0` proper).
    pub fn from_sign(s: f64) -> Self {
        if s >= 0.0 {
            Handedness::Proper
        } else {
            Handedness::Mirrored
        }
    }

    /// `"proper"` or `"mirrored"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Handedness::Proper => "proper",
            Handedness::Mirrored => "mirrored",
        }
    }

    /// Parses `proper`/`mirrored`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for anything else.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::conventions::Handedness;
    /// assert_eq!(Handedness::parse("mirrored").unwrap(), Handedness::Mirrored);
    /// ```
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "proper" | "right-handed" => Ok(Handedness::Proper),
            "mirrored" | "left-handed" => Ok(Handedness::Mirrored),
            other => Err(Error::InvalidArgument(format!(
                "unknown magnetometer handedness '{other}': use proper or mirrored"
            ))),
        }
    }
}

/// What the accelerometer reports at rest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum AccelConvention {
    /// The specific force: +1 g pointing up at rest (the documented
    /// convention of magcal's input, and of most IMUs).
    SpecificForce,
    /// Gravity: +1 g pointing down at rest.
    Gravity,
}

impl AccelConvention {
    /// `+1` specific force, `−1` gravity.
    pub fn sign(self) -> f64 {
        match self {
            AccelConvention::SpecificForce => 1.0,
            AccelConvention::Gravity => -1.0,
        }
    }

    /// From a sign (`≥ 0` specific force).
    pub fn from_sign(s: f64) -> Self {
        if s >= 0.0 {
            AccelConvention::SpecificForce
        } else {
            AccelConvention::Gravity
        }
    }

    /// `"specific_force"` or `"gravity"`.
    pub fn as_str(self) -> &'static str {
        match self {
            AccelConvention::SpecificForce => "specific_force",
            AccelConvention::Gravity => "gravity",
        }
    }

    /// Parses `specific-force` (or `specific_force`) / `gravity`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for anything else.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::conventions::AccelConvention;
    /// assert_eq!(AccelConvention::parse("gravity").unwrap(), AccelConvention::Gravity);
    /// assert_eq!(AccelConvention::parse("specific-force").unwrap(), AccelConvention::SpecificForce);
    /// ```
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "specific-force" | "specificforce" => Ok(AccelConvention::SpecificForce),
            "gravity" => Ok(AccelConvention::Gravity),
            other => Err(Error::InvalidArgument(format!(
                "unknown accelerometer convention '{other}': use specific-force or gravity"
            ))),
        }
    }
}

/// Where a settled sign came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum SignSource {
    /// Stated by the user (`--hemisphere`, `--mag-handedness`,
    /// `--accel-convention`).
    Stated,
    /// From `--location` through the World Magnetic Model.
    Location,
    /// From a flight log's GPS fix through the World Magnetic Model.
    FlightLogGps,
    /// Derived from the data and the two other signs.
    Derived,
    /// Assumed (proper and north, when that fits the data).
    Assumed,
    /// The documented default (specific force; held axes down).
    Default,
    /// Measured (a held axis's pointing, by the accelerometer).
    Measured,
}

impl SignSource {
    /// The snake-case name used in the JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            SignSource::Stated => "stated",
            SignSource::Location => "location",
            SignSource::FlightLogGps => "flight_log_gps",
            SignSource::Derived => "derived",
            SignSource::Assumed => "assumed",
            SignSource::Default => "default",
            SignSource::Measured => "measured",
        }
    }

    fn is_statement(self) -> bool {
        matches!(
            self,
            SignSource::Stated | SignSource::Location | SignSource::FlightLogGps
        )
    }
}

/// What the user states about the signs (group of [`crate::methods::Options`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConventionOptions {
    /// The hemisphere (`--hemisphere`, or from a location).
    pub hemisphere: Option<Hemisphere>,
    /// Where [`ConventionOptions::hemisphere`] came from
    /// ([`SignSource::Stated`] when `None`).
    pub hemisphere_source: Option<SignSource>,
    /// The magnetometer's handedness (`--mag-handedness`).
    pub mag_handedness: Option<Handedness>,
    /// The accelerometer's convention (`--accel-convention`; specific
    /// force when `None`).
    pub accel_convention: Option<AccelConvention>,
    /// Body axes that pointed **up** during their turn (`--held-up`); with
    /// `Some`, every other held axis pointed down. `None`: measured by the
    /// accelerometer where there is one, otherwise assumed down.
    pub held_axes_up: Option<Vec<Axis>>,
}

/// One held axis's pointing during its turn.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct HeldAxis {
    /// The body axis.
    pub axis: Axis,
    /// `"down"` or `"up"`.
    pub pointing: String,
    /// How it was settled (`"assumed"`, `"measured"`, `"stated"`).
    pub from: SignSource,
}

/// How the signs were settled: the `conventions` key of the calibration
/// document.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ConventionsReport {
    /// The magnetometer's handedness.
    pub mag_handedness: Handedness,
    /// How it was settled.
    pub mag_handedness_from: SignSource,
    /// The hemisphere (the sign of the vertical field).
    pub hemisphere: Hemisphere,
    /// How it was settled.
    pub hemisphere_from: SignSource,
    /// The accelerometer's convention, when an accelerometer was used.
    pub accel_convention: Option<AccelConvention>,
    /// How it was settled.
    pub accel_convention_from: Option<SignSource>,
    /// The held axes of the turn-only methods (empty for `accel`).
    pub held_axes: Vec<HeldAxis>,
    /// The sign product the data show (`m · h · k`).
    pub data_sign: f64,
    /// `|I|`, degrees, from which the product was read.
    pub abs_inclination_deg: f64,
    /// Its standard deviation, degrees.
    pub inclination_sigma_deg: f64,
    /// For a mirrored magnetometer: the nearest signed axis permutation,
    /// in words (what to fix in the driver or wiring).
    pub nearest_permutation: Option<String>,
}

/// The sign evidence of one method's result.
#[derive(Debug, Clone)]
pub(crate) struct Evidence {
    /// `m · h · k` as the data show it (`±1`).
    pub product: f64,
    /// `|I|`, radians.
    pub abs_inclination: f64,
    /// Its σ, radians.
    pub sigma: f64,
    /// The third sign: its value (before settling) and source.
    pub third: f64,
    /// Where the third sign came from.
    pub third_source: SignSource,
    /// `true` for `accel` (the third sign is the accelerometer's
    /// convention), `false` for the turn methods (the held axes).
    pub accel: bool,
}

/// The settled signs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Settled {
    pub m: f64,
    pub m_from: SignSource,
    pub h: f64,
    pub h_from: SignSource,
    pub k: f64,
    pub k_from: SignSource,
}

/// The largest `|I|` below which the sign cannot be trusted: `max(5°, 3σ)`.
fn trusted(e: &Evidence) -> bool {
    e.abs_inclination >= 5f64.to_radians().max(3.0 * e.sigma)
}

/// Settles the three signs from the statements and the data's product.
///
/// `mirror_words` names the nearest signed permutation under the mirrored
/// reading (for the refusal's text).
pub(crate) fn settle(
    e: &Evidence,
    opts: &ConventionOptions,
    mirror_words: &dyn Fn() -> String,
) -> Result<Settled> {
    let h_stated = opts.hemisphere.map(|h| {
        (
            h.sign(),
            opts.hemisphere_source.unwrap_or(SignSource::Stated),
        )
    });
    let m_stated = opts.mag_handedness.map(|m| (m.sign(), SignSource::Stated));
    let ok = trusted(e);
    let inc_deg = e.abs_inclination.to_degrees();
    let sigma_deg = e.sigma.to_degrees();
    let small = || {
        format!(
            "the inclination the data show, |I| = {inc_deg:.1} deg (sigma {sigma_deg:.1} deg), is too small to tell whether the field points up or down (it must be at least max(5, 3 sigma) degrees)"
        )
    };
    let third_name = if e.accel {
        "the accelerometer's convention"
    } else {
        "the held axes' pointing"
    };
    match (h_stated, m_stated) {
        (Some((h, h_from)), Some((m, m_from))) => {
            let mut k = e.third;
            let mut k_from = e.third_source;
            if ok && e.product * m * h != k {
                if e.third_source.is_statement() {
                    return Err(Error::Conventions(format!(
                        "the data contradict the statements: with a {} magnetometer in the {} hemisphere, {} must be the opposite of what was {} — check the statements (the data show the field pointing {} in the sensor frame, |I| = {inc_deg:.1} deg)",
                        Handedness::from_sign(m).as_str(),
                        Hemisphere::from_sign(h).as_str(),
                        third_name,
                        if e.accel {
                            "stated"
                        } else {
                            "stated or measured"
                        },
                        if e.product * e.third > 0.0 {
                            "down"
                        } else {
                            "up"
                        },
                    )));
                }
                k = -k;
                k_from = SignSource::Derived;
            }
            Ok(Settled {
                m,
                m_from,
                h,
                h_from,
                k,
                k_from,
            })
        }
        (Some((h, h_from)), None) => {
            if !ok {
                return Err(Error::Conventions(format!(
                    "{}: state the magnetometer's handedness as well (--mag-handedness proper|mirrored)",
                    small()
                )));
            }
            Ok(Settled {
                m: e.product * h * e.third,
                m_from: SignSource::Derived,
                h,
                h_from,
                k: e.third,
                k_from: e.third_source,
            })
        }
        (None, Some((m, m_from))) => {
            if !ok {
                return Err(Error::Conventions(format!(
                    "{}: state the hemisphere as well (--hemisphere north|south or --location LAT,LON)",
                    small()
                )));
            }
            Ok(Settled {
                m,
                m_from,
                h: e.product * m * e.third,
                h_from: SignSource::Derived,
                k: e.third,
                k_from: e.third_source,
            })
        }
        (None, None) => {
            if ok && e.product * e.third > 0.0 {
                return Ok(Settled {
                    m: 1.0,
                    m_from: SignSource::Assumed,
                    h: 1.0,
                    h_from: SignSource::Assumed,
                    k: e.third,
                    k_from: e.third_source,
                });
            }
            let mut readings = vec![
                "the southern hemisphere: `--hemisphere south` (or `--location LAT,LON`)"
                    .to_string(),
                format!(
                    "mirrored axes: {} — fix them in the driver or wiring, or state `--mag-handedness mirrored` with the hemisphere",
                    mirror_words()
                ),
            ];
            if e.accel {
                if e.third_source != SignSource::Stated {
                    readings.push(
                        "an accelerometer reporting gravity rather than the specific force: `--accel-convention gravity`"
                            .to_string(),
                    );
                }
            } else if e.third_source == SignSource::Measured {
                readings.push(
                    "an accelerometer reporting gravity rather than the specific force (it told which way each held axis pointed): `--accel-convention gravity`"
                        .to_string(),
                );
            } else if e.third_source != SignSource::Stated {
                readings.push(
                    "one held axis (or all three) pointing up during its turn, not down as assumed: `--held-up AXES`"
                        .to_string(),
                );
            }
            let why = if ok {
                format!(
                    "with a proper magnetometer the field would point up (|I| = {inc_deg:.1} deg), and magcal assumes a proper magnetometer only in the northern hemisphere"
                )
            } else {
                small()
            };
            Err(Error::Conventions(format!(
                "the signs of the data are not settled: {why}. The data read as one of: {}. State two of --hemisphere, --mag-handedness and --accel-convention (or give --location)",
                readings.join("; ")
            )))
        }
    }
}

/// The signed axis permutation (any determinant, or only `det = want`)
/// nearest to `r`: the matrix `P` maximising `trace(Pᵀ r)`.
pub(crate) fn nearest_signed_permutation(r: &Matrix3<f64>, want: Option<f64>) -> Matrix3<f64> {
    const PERMS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut best: Option<(f64, Matrix3<f64>)> = None;
    for p in PERMS {
        for signs in 0..8u8 {
            let mut m = Matrix3::zeros();
            for i in 0..3 {
                m[(i, p[i])] = if signs & (1 << i) != 0 { -1.0 } else { 1.0 };
            }
            if want.is_some_and(|w| m.determinant() * w < 0.0) {
                continue;
            }
            let score = (m.transpose() * r).trace();
            if best.as_ref().is_none_or(|b| score > b.0) {
                best = Some((score, m));
            }
        }
    }
    best.expect("48 candidates").1
}

/// A signed axis permutation `p` (body = p · sensor) in words:
/// `"body (x, y, z) = sensor (-y, x, z)"`.
///
/// # Examples
/// ```
/// use nalgebra::Matrix3;
/// let p = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
/// assert_eq!(magcal_core::conventions::permutation_words(&p), "body (x, y, z) = sensor (y, x, -z)");
/// ```
pub fn permutation_words(p: &Matrix3<f64>) -> String {
    let names = ["x", "y", "z"];
    let terms: Vec<String> = (0..3)
        .map(|i| {
            let j = (0..3)
                .max_by(|&a, &b| p[(i, a)].abs().total_cmp(&p[(i, b)].abs()))
                .unwrap_or(i);
            format!("{}{}", if p[(i, j)] < 0.0 { "-" } else { "" }, names[j])
        })
        .collect();
    format!("body (x, y, z) = sensor ({})", terms.join(", "))
}

/// In words, the mirrored correction `t` (det < 0): the nearest signed
/// permutation of its rotation part.
pub fn mirrored_words(t: &Matrix3<f64>) -> String {
    let (_, r) = crate::export::left_polar(t);
    let r = if r.determinant() > 0.0 { -r } else { r };
    let words = crate::export::mirror_fix(&r);
    let p = nearest_signed_permutation(&r, Some(-1.0));
    // A single swap or negation in the user's terms.
    let names = ["mx", "my", "mz"];
    let mut extra = String::new();
    let diag: Vec<usize> = (0..3).filter(|&i| p[(i, i)] == -1.0).collect();
    let offdiag = (0..3).all(|i| p[(i, i)] == 0.0 || p[(i, i)] == 1.0);
    if diag.len() == 1 && (0..3).all(|i| p[(i, i)] != 0.0) {
        extra = format!("{} looks negated", names[diag[0]]);
    } else if offdiag {
        let moved: Vec<usize> = (0..3).filter(|&i| p[(i, i)] == 0.0).collect();
        if moved.len() == 2 && (0..3).all(|i| (0..3).all(|j| p[(i, j)] >= 0.0)) {
            extra = format!("{} and {} look swapped", names[moved[0]], names[moved[1]]);
        }
    }
    if extra.is_empty() {
        words
    } else {
        format!("{extra} ({words})")
    }
}

/// The report of settled signs.
pub(crate) fn report(
    s: &Settled,
    e: &Evidence,
    held: Vec<HeldAxis>,
    t: &Matrix3<f64>,
) -> ConventionsReport {
    ConventionsReport {
        mag_handedness: Handedness::from_sign(s.m),
        mag_handedness_from: s.m_from,
        hemisphere: Hemisphere::from_sign(s.h),
        hemisphere_from: s.h_from,
        accel_convention: e.accel.then(|| AccelConvention::from_sign(s.k)),
        accel_convention_from: e.accel.then_some(s.k_from),
        held_axes: held,
        data_sign: e.product,
        abs_inclination_deg: e.abs_inclination.to_degrees(),
        inclination_sigma_deg: e.sigma.to_degrees(),
        nearest_permutation: (t.determinant() < 0.0).then(|| mirrored_words(t)),
    }
}

/// The warning for a mirrored calibration.
pub(crate) fn mirrored_warning(rep: &ConventionsReport) -> Option<String> {
    rep.nearest_permutation.as_ref().map(|w| {
        format!(
            "the magnetometer is mirrored (det T < 0, {} {}): its axes form a left-handed frame — the nearest fix is {w}; the correction here is right for it, but --registers (the ADIS16480) and the ArduPilot and PX4 exports cannot carry it: fix the axes in the driver or wiring",
            rep.mag_handedness_from.as_str(),
            if rep.mag_handedness_from == SignSource::Derived {
                format!("from the hemisphere ({})", rep.hemisphere_from.as_str())
            } else {
                String::new()
            }
        )
    })
}

/// The turn-only methods' sign check (`paper`, `full`, `mle`): the sign of
/// the vertical component of the corrected field in each turn and `det T`
/// give the product; the settled signs give the diagonal sign matrix `G`
/// that makes the correction right (`T ← G T`).
///
/// `pointing` holds each held axis's pointing when known (from the
/// accelerometer: `+1` down); `None` assumes down.
#[allow(clippy::needless_range_loop)]
pub(crate) fn settle_turns(
    mag: &[[f64; 3]],
    labels: &[Option<Axis>],
    offset: &Vector3<f64>,
    t: &Matrix3<f64>,
    pointing: Option<[f64; 3]>,
    opts: &ConventionOptions,
) -> Result<(Matrix3<f64>, ConventionsReport)> {
    let mut sum = [0.0f64; 3];
    let mut sum_sq = [0.0f64; 3];
    let mut count = [0usize; 3];
    for (x, l) in mag.iter().zip(labels) {
        if let Some(a) = l {
            let v = t * (Vector3::from(*x) - offset);
            let n = v.norm();
            if n > 0.0 {
                let k = a.index();
                let c = v[k] / n;
                sum[k] += c;
                sum_sq[k] += c * c;
                count[k] += 1;
            }
        }
    }
    let mut iota = [1.0f64; 3];
    let mut abs_inc = 0.0;
    let mut var = 0.0;
    let mut turns = 0.0;
    for k in 0..3 {
        if count[k] < 2 {
            continue;
        }
        let n = count[k] as f64;
        let mean = sum[k] / n;
        let sd = ((sum_sq[k] / n - mean * mean).max(0.0) * n / (n - 1.0)).sqrt();
        iota[k] = if mean < 0.0 { -1.0 } else { 1.0 };
        let i = mean.abs().clamp(0.0, 1.0).asin();
        abs_inc += i;
        // σ of the mean's asin: σ_mean / cos I (a floor for a vertical field).
        let s = sd / n.sqrt() / i.cos().max(1e-3);
        var += s * s;
        turns += 1.0;
    }
    if turns == 0.0 {
        return Err(Error::MissingTurn { axis: Axis::Z });
    }
    abs_inc /= turns;
    let sigma = var.sqrt() / turns;
    let det = t.determinant();
    let det_sign = if det < 0.0 { -1.0 } else { 1.0 };
    let product = det_sign * iota[0] * iota[1] * iota[2];

    let accel_sign = opts.accel_convention.map_or(1.0, AccelConvention::sign);
    let (s, s_from) = match (&opts.held_axes_up, pointing) {
        (Some(up), _) => {
            let mut s = [1.0; 3];
            for a in up {
                s[a.index()] = -1.0;
            }
            (s, SignSource::Stated)
        }
        (None, Some(p)) => (p.map(|v| v * accel_sign), SignSource::Measured),
        (None, None) => ([1.0; 3], SignSource::Default),
    };
    let third = s[0] * s[1] * s[2];
    let e = Evidence {
        product,
        abs_inclination: abs_inc,
        sigma,
        third,
        // Pointings measured with a stated accelerometer convention are
        // as good as stated; with the default one they may be derived.
        third_source: if s_from == SignSource::Measured && opts.accel_convention.is_some() {
            SignSource::Stated
        } else {
            s_from
        },
        accel: false,
    };
    // Under the mirrored reading (north, as assumed held): G = diag(ι s).
    let mirror_t = Matrix3::from_diagonal(&Vector3::new(
        iota[0] * s[0],
        iota[1] * s[1],
        iota[2] * s[2],
    )) * t;
    let mirror_t = if mirror_t.determinant() < 0.0 {
        mirror_t
    } else {
        -mirror_t
    };
    let words = || mirrored_words(&mirror_t);
    let settled = settle(&e, opts, &words)?;
    let mut s = s;
    if settled.k != third && s_from != SignSource::Measured {
        // Derived: the held axes are the opposite product of what was
        // assumed — which axis, the data cannot tell.
        return Err(Error::Conventions(format!(
            "with a {} magnetometer in the {} hemisphere the data say that one held axis (or all three) pointed up during its turn, not down as {}: which one, the data cannot tell — state it with --held-up AXES (e.g. --held-up x)",
            Handedness::from_sign(settled.m).as_str(),
            Hemisphere::from_sign(settled.h).as_str(),
            if s_from == SignSource::Default {
                "assumed"
            } else {
                "given"
            },
        )));
    }
    if settled.k_from == SignSource::Derived {
        s = s.map(|v| -v);
    }
    let g = Matrix3::from_diagonal(&Vector3::new(
        iota[0] * settled.h * s[0],
        iota[1] * settled.h * s[1],
        iota[2] * settled.h * s[2],
    ));
    let fixed = g * t;
    if fixed.determinant() * settled.m < 0.0 {
        return Err(Error::Conventions(format!(
            "the correction's handedness (det T = {:.3}) does not match the {} magnetometer settled for it",
            fixed.determinant(),
            Handedness::from_sign(settled.m).as_str()
        )));
    }
    let held = Axis::ALL
        .iter()
        .map(|&a| HeldAxis {
            axis: a,
            pointing: if s[a.index()] > 0.0 { "down" } else { "up" }.to_string(),
            from: match s_from {
                SignSource::Default => SignSource::Assumed,
                other => other,
            },
        })
        .collect();
    let mut rep = report(&settled, &e, held, &fixed);
    if s_from == SignSource::Measured {
        let derived = settled.k_from == SignSource::Derived;
        rep.accel_convention = Some(AccelConvention::from_sign(if derived {
            -accel_sign
        } else {
            accel_sign
        }));
        rep.accel_convention_from = Some(if derived {
            SignSource::Derived
        } else if opts.accel_convention.is_some() {
            SignSource::Stated
        } else {
            SignSource::Default
        });
    }
    Ok((g, rep))
}

/// Applies the sign matrix `G` of [`settle_turns`] to a method's outcome:
/// `T ← G T`, the inclination's sign to the settled hemisphere, and the
/// covariance of `(x0, T)` to the flipped rows.
pub(crate) fn apply_sign_fix(
    out: &mut crate::methods::estimator::Outcome,
    g: &Matrix3<f64>,
    rep: &ConventionsReport,
) {
    out.t_unit = g * out.t_unit;
    let h = rep.hemisphere.sign();
    if let Some(i) = &mut out.inclination {
        *i = h * i.abs();
    }
    if let Some(c) = out.uncertainty.as_mut().and_then(|u| u.covariance.as_mut())
        && c.parameters.len() == 12
        && c.parameters[0] == "offset_x"
    {
        // offset (3) then T row-major: row i flips with g_i.
        let sign = |p: usize| {
            if p < 3 {
                1.0
            } else {
                g[((p - 3) / 3, (p - 3) / 3)]
            }
        };
        for (i, row) in c.matrix.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v *= sign(i) * sign(j);
            }
        }
    }
}

/// Which way each held axis pointed (`+1` down) during its labelled turn,
/// by the accelerometer (specific force: gravity is `−a`); `None` unless
/// every turn has a clear mean.
#[allow(clippy::needless_range_loop)]
pub(crate) fn pointing_from_accel(accel: &[[f64; 3]], labels: &[Option<Axis>]) -> Option<[f64; 3]> {
    let mut sum = [0.0f64; 3];
    let mut count = [0usize; 3];
    for (a, l) in accel.iter().zip(labels) {
        if let Some(axis) = l {
            let v = Vector3::from(*a);
            let n = v.norm();
            if n.is_finite() && n > 0.0 {
                sum[axis.index()] += -v[axis.index()] / n;
                count[axis.index()] += 1;
            }
        }
    }
    let mut p = [0.0; 3];
    for k in 0..3 {
        if count[k] == 0 {
            return None;
        }
        let m = sum[k] / count[k] as f64;
        if m.abs() < 0.5 {
            return None;
        }
        p[k] = m.signum();
    }
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(product: f64, third: f64, accel: bool) -> Evidence {
        Evidence {
            product,
            abs_inclination: 60f64.to_radians(),
            sigma: 0.001,
            third,
            third_source: SignSource::Default,
            accel,
        }
    }

    #[test]
    fn nothing_stated_assumes_proper_north_only_when_it_fits() {
        let o = ConventionOptions::default();
        let s = settle(&ev(1.0, 1.0, true), &o, &|| String::new()).unwrap();
        assert_eq!((s.m, s.h, s.k), (1.0, 1.0, 1.0));
        let e = settle(&ev(-1.0, 1.0, true), &o, &|| "swap".into()).unwrap_err();
        let t = e.to_string();
        assert!(t.contains("--hemisphere south"), "{t}");
        assert!(t.contains("swap"), "{t}");
        assert!(t.contains("--accel-convention gravity"), "{t}");
    }

    #[test]
    fn two_stated_derive_the_third() {
        let o = ConventionOptions {
            hemisphere: Some(Hemisphere::South),
            ..Default::default()
        };
        let s = settle(&ev(-1.0, 1.0, true), &o, &|| String::new()).unwrap();
        assert_eq!((s.m, s.h), (1.0, -1.0));
        let s = settle(&ev(1.0, 1.0, true), &o, &|| String::new()).unwrap();
        assert_eq!((s.m, s.h), (-1.0, -1.0));
        let o = ConventionOptions {
            hemisphere: Some(Hemisphere::North),
            mag_handedness: Some(Handedness::Proper),
            ..Default::default()
        };
        let s = settle(&ev(-1.0, 1.0, true), &o, &|| String::new()).unwrap();
        assert_eq!((s.k, s.k_from), (-1.0, SignSource::Derived));
    }

    #[test]
    fn a_small_inclination_is_refused_unless_both_are_stated() {
        let mut e = ev(1.0, 1.0, true);
        e.abs_inclination = 3f64.to_radians();
        let o = ConventionOptions::default();
        assert!(settle(&e, &o, &|| String::new()).is_err());
        let o = ConventionOptions {
            hemisphere: Some(Hemisphere::North),
            mag_handedness: Some(Handedness::Proper),
            ..Default::default()
        };
        assert!(settle(&e, &o, &|| String::new()).is_ok());
    }

    #[test]
    fn mirrored_words_name_a_swap_and_a_negation() {
        let swap = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        assert!(mirrored_words(&swap).contains("mx and my look swapped"));
        let neg = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert!(mirrored_words(&neg).contains("mz looks negated"));
    }
}
