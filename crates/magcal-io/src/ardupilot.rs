//! An ArduPilot DataFlash log (`.bin`) as calibration input: one compass's
//! field with the onboard correction undone, the IMU interpolated onto its
//! time stamps, the GPS location and date, and the stored calibration.
//!
//! # What the log holds and what is undone
//!
//! ArduPilot logs the compass field **after** its onboard correction, in
//! the vehicle's body frame. A driver's sample goes through
//! `AP_Compass_Backend::rotate_field` and then `correct_field`
//! (`libraries/AP_Compass/AP_Compass_Backend.cpp`):
//!
//! 1. `rotate_field`: the board's compile-time `MAG_BOARD_ORIENTATION`, the
//!    driver's own rotation, then `AHRS_ORIENTATION` (internal compass; its
//!    custom rotation when it is `ROTATION_CUSTOM`) or `COMPASS_ORIENTn`
//!    (external compass). None of this is undone: the first two are not in
//!    the log, and the body frame is where the IMU is logged and where
//!    ArduPilot's own calibrator collects its samples
//!    (`publish_raw_field` runs between the two functions).
//! 2. `correct_field` (ArduPilot 4.x): `m += COMPASS_OFSn`; `m *=
//!    COMPASS_SCALEn` when it lies in [1/1.5, 1.5] (`have_scale_factor`);
//!    `m = W m` with `W` the symmetric matrix of `COMPASS_DIAn` (diagonal)
//!    and `COMPASS_ODIn` (xy, xz, yz), skipped while the diagonals are zero;
//!    then `m += motor_offset`, which the log records as `MOfsX..Z`. The
//!    logged `MagX..Z` are that field cast to `int16` milligauss.
//!
//! This module undoes step 2 exactly:
//! `raw = W⁻¹ (logged − MOfs) / scale − OFS`, with the parameter values in
//! force at each record (a `PARM` logged mid-flight takes effect from
//! there). The result is the field ArduPilot's calibrator sees, in
//! milligauss, in the body frame.
//!
//! Versions: ArduPilot 3.x added the offsets and the motor offset *before*
//! the `DIA`/`ODI` matrix (`ArduPilot/ardupilot@00ed6bbc`) and had no
//! scale factor (added with `COMPASS_SCALE` in 4.x); releases before the
//! matrix (`ArduPilot/ardupilot@b9a5c47b`) applied the offsets and the motor
//! offset only. Without motor compensation (`MOfs` zero) and without
//! `COMPASS_SCALE` all of these coincide; when the log has a non-zero motor
//! offset, magcal assumes the current order and says so in a warning.
//!
//! # Which compass, which parameters
//!
//! The compass instances are `MAG`, `MAG2`, `MAG3` (or `MAG` with an `I`
//! column). `--compass N` picks instance `N` (0-based, like
//! `COMPASS_PRIMARY`); the default is `COMPASS_PRIMARY` when it has data,
//! else the first instance whose `COMPASS_USEn` is 1 and that has data.
//! The parameter set of instance `i` is found through its device id: when
//! the log has `COMPASS_PRIOn_ID` (ArduPilot 4.x), instance `i` is the
//! compass `COMPASS_PRIO(i+1)_ID` and its set the one whose `COMPASS_DEV_IDn`
//! equals it; otherwise set `i`. The choice is cross-checked against the
//! offsets the log records with every sample (`OfsX..Z`, truncated to
//! integers): a mismatch is an error, never a silent guess.

use std::collections::HashMap;

use nalgebra::{Matrix3, Vector3};

use crate::csv_input::Samples;
use crate::dataflash::{DataFlashError, Message, Parser};
use crate::dataflash_stream::StreamParser;
use crate::flight::{
    CompassInstance, FlightFormat, FlightLog, Location, StoredCalibration, UndoneCorrection,
};

/// Standard gravity, m/s² (ArduPilot's `GRAVITY_MSS`).
pub const GRAVITY_MSS: f64 = 9.80665;
/// The scale factor ArduPilot applies only within `[1/MAX, MAX]`
/// (`COMPASS_MAX_SCALE_FACTOR`).
pub const MAX_SCALE_FACTOR: f64 = 1.5;

/// Options of [`read`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// The compass instance (0-based); `None` for the default choice.
    pub compass: Option<usize>,
}

/// Why an ArduPilot log cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ArduPilotError {
    /// The message stream is malformed.
    #[error(transparent)]
    DataFlash(#[from] DataFlashError),
    /// No compass messages at all.
    #[error(
        "the DataFlash log has no MAG messages: it holds no compass data (log with LOG_BITMASK including IMU/compass, or use a log from a flight with the compass enabled)"
    )]
    NoCompass,
    /// `--compass N` names an instance without data.
    #[error(
        "compass {requested} has no MAG data in this log; compasses with data: {}",
        list(available)
    )]
    NoSuchCompass {
        /// The instance asked for.
        requested: usize,
        /// Instances with data.
        available: Vec<usize>,
    },
    /// No instance is enabled (`COMPASS_USEn = 1`) and has data.
    #[error(
        "no compass is both enabled (COMPASS_USEn = 1) and logged; compasses with data: {}: choose one with --compass N",
        list(available)
    )]
    NoUsableCompass {
        /// Instances with data.
        available: Vec<usize>,
    },
    /// A parameter the correction needs is not in the log.
    #[error(
        "the log has no parameter {name}: the onboard correction of compass {instance} cannot be undone without it"
    )]
    MissingParameter {
        /// Parameter name.
        name: String,
        /// The compass instance.
        instance: usize,
    },
    /// A parameter is not a finite number, or its matrix is singular.
    #[error("parameter {name} = {value} cannot be undone: {reason}")]
    BadParameter {
        /// Parameter name(s).
        name: String,
        /// Its value.
        value: f64,
        /// Why.
        reason: &'static str,
    },
    /// The offsets logged with the samples match no parameter set.
    #[error(
        "compass {instance}: the offsets logged with its samples ({:.0}, {:.0}, {:.0} mG, record {record}) match no COMPASS_OFSn parameter set (parameter set {set}: {:.1}, {:.1}, {:.1} mG); the parameters in the log are not the ones the firmware applied, so the correction cannot be undone",
        logged[0], logged[1], logged[2], params[0], params[1], params[2]
    )]
    OffsetMismatch {
        /// The compass instance.
        instance: usize,
        /// The parameter set tried first.
        set: usize,
        /// The record (1-based, within the instance).
        record: usize,
        /// `OfsX..Z` as logged.
        logged: [f64; 3],
        /// `COMPASS_OFSn` of the set.
        params: [f64; 3],
    },
    /// The log's units for the magnetometer are not milligauss.
    #[error(
        "MAG column {column} is logged in unit '{unit}' × {multiplier}: magcal knows gauss only"
    )]
    UnexpectedUnit {
        /// Column.
        column: String,
        /// The unit's label.
        unit: String,
        /// The multiplier.
        multiplier: f64,
    },
}

impl ArduPilotError {
    /// The exit code: 2 for a malformed log or a compass that is not in it
    /// (usage), 1 when the log is readable but its data cannot be
    /// calibrated (no compass data, a correction that cannot be undone).
    pub fn exit_code(&self) -> u8 {
        match self {
            ArduPilotError::DataFlash(_)
            | ArduPilotError::NoSuchCompass { .. }
            | ArduPilotError::UnexpectedUnit { .. } => 2,
            _ => 1,
        }
    }
}

fn list(v: &[usize]) -> String {
    if v.is_empty() {
        return "none".into();
    }
    v.iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The suffix of parameter set `j` (`""`, `"2"`, `"3"`).
pub fn suffix(j: usize) -> String {
    if j == 0 {
        String::new()
    } else {
        (j + 1).to_string()
    }
}

/// One compass's correction parameters (milligauss).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompassParams {
    /// `COMPASS_OFSn_X..Z`.
    pub offset: [f64; 3],
    /// `COMPASS_DIAn_X..Z`.
    pub diagonals: [f64; 3],
    /// `COMPASS_ODIn_X..Z` (xy, xz, yz).
    pub offdiagonals: [f64; 3],
    /// `COMPASS_SCALEn`, when the log has it.
    pub scale: Option<f64>,
}

impl Default for CompassParams {
    fn default() -> Self {
        CompassParams {
            offset: [0.0; 3],
            diagonals: [1.0; 3],
            offdiagonals: [0.0; 3],
            scale: None,
        }
    }
}

impl CompassParams {
    /// The scale factor the firmware applies (`have_scale_factor`: within
    /// `[1/1.5, 1.5]`), else `None`.
    pub fn applied_scale(&self) -> Option<f64> {
        self.scale
            .filter(|s| (1.0 / MAX_SCALE_FACTOR..=MAX_SCALE_FACTOR).contains(s))
    }

    /// The soft-iron matrix `W` the firmware applies, `None` while the
    /// diagonals are all zero (the firmware then skips it).
    pub fn matrix(&self) -> Option<Matrix3<f64>> {
        let [dx, dy, dz] = self.diagonals;
        let [xy, xz, yz] = self.offdiagonals;
        (self.diagonals != [0.0; 3]).then(|| Matrix3::new(dx, xy, xz, xy, dy, yz, xz, yz, dz))
    }

    /// The whole correction as `corrected = A (raw − x0)`:
    /// `A = scale · W`, `x0 = −OFS` (motor compensation excluded).
    pub fn as_calibration(&self) -> (Vector3<f64>, Matrix3<f64>) {
        let w = self.matrix().unwrap_or_else(Matrix3::identity);
        let a = w * self.applied_scale().unwrap_or(1.0);
        (-Vector3::from(self.offset), a)
    }

    /// Undoes the correction of one logged sample (milligauss): `raw =
    /// W⁻¹ (logged − motor_offset) / scale − OFS`.
    ///
    /// `winv` is `W⁻¹` (identity when the matrix is skipped).
    pub fn undo(&self, winv: &Matrix3<f64>, logged: [f64; 3], motor_offset: [f64; 3]) -> [f64; 3] {
        let v = winv * (Vector3::from(logged) - Vector3::from(motor_offset))
            / self.applied_scale().unwrap_or(1.0)
            - Vector3::from(self.offset);
        [v.x, v.y, v.z]
    }

    /// ArduPilot's `AP_Compass_Backend::correct_field` (4.x), applied to a
    /// body-frame field `raw` (milligauss) with the given motor offset, in
    /// the firmware's single precision. A transliteration kept as the
    /// independent oracle of [`undo`](Self::undo) and used by the
    /// simulated-log writer ([`write_simulated`]):
    ///
    /// ```text
    /// // ArduPilot libraries/AP_Compass/AP_Compass_Backend.cpp,
    /// // AP_Compass_Backend::correct_field, as of inertiallabs/ardupilot@6aca294a
    /// // (an ArduPilot 4.x tree):
    /// mag += offsets;
    /// if (_compass.have_scale_factor(i)) { mag *= state.scale_factor; }
    /// if (!diagonals.is_zero()) { mag = Matrix3f(dia.x, odi.x, odi.y,
    ///                                            odi.x, dia.y, odi.z,
    ///                                            odi.y, odi.z, dia.z) * mag; }
    /// mag += state.motor_offset;
    /// ```
    pub fn correct_field_f32(&self, raw: [f64; 3], motor_offset: [f64; 3]) -> [f32; 3] {
        let f = |v: [f64; 3]| v.map(|x| x as f32);
        let mut m = f(raw);
        let o = f(self.offset);
        for k in 0..3 {
            m[k] += o[k];
        }
        if let Some(s) = self.applied_scale() {
            let s = s as f32;
            m = m.map(|x| x * s);
        }
        if self.diagonals != [0.0; 3] {
            let d = f(self.diagonals);
            let od = f(self.offdiagonals);
            let rows = [
                [d[0], od[0], od[1]],
                [od[0], d[1], od[2]],
                [od[1], od[2], d[2]],
            ];
            m = rows.map(|r| r[0] * m[0] + r[1] * m[1] + r[2] * m[2]);
        }
        let mo = f(motor_offset);
        for k in 0..3 {
            m[k] += mo[k];
        }
        m
    }
}

fn param_set(
    params: &HashMap<String, f64>,
    j: usize,
) -> Result<CompassParams, (String, Option<f64>)> {
    let s = suffix(j);
    let get = |name: String| -> Result<f64, (String, Option<f64>)> {
        match params.get(&name) {
            Some(v) if v.is_finite() => Ok(*v),
            Some(v) => Err((name, Some(*v))),
            None => Err((name, None)),
        }
    };
    let xyz = |base: &str| -> Result<[f64; 3], (String, Option<f64>)> {
        Ok([
            get(format!("COMPASS_{base}{s}_X"))?,
            get(format!("COMPASS_{base}{s}_Y"))?,
            get(format!("COMPASS_{base}{s}_Z"))?,
        ])
    };
    let offset = xyz("OFS")?;
    // Logs from before the soft-iron matrix have no DIA/ODI: identity.
    let diagonals = if params.contains_key(&format!("COMPASS_DIA{s}_X")) {
        xyz("DIA")?
    } else {
        [1.0; 3]
    };
    let offdiagonals = if params.contains_key(&format!("COMPASS_ODI{s}_X")) {
        xyz("ODI")?
    } else {
        [0.0; 3]
    };
    let scale = match params.get(&format!("COMPASS_SCALE{s}")) {
        Some(v) if v.is_finite() => Some(*v),
        Some(v) => return Err((format!("COMPASS_SCALE{s}"), Some(*v))),
        None => None,
    };
    Ok(CompassParams {
        offset,
        diagonals,
        offdiagonals,
        scale,
    })
}

/// A magnetometer record.
#[derive(Debug, Clone, Copy)]
struct MagRec {
    instance: usize,
    t_us: u64,
    field: [f64; 3],
    ofs: [f64; 3],
    mofs: [f64; 3],
    /// Index into the parameter snapshots.
    snap: usize,
}

#[derive(Debug, Clone, Copy)]
struct ImuRec {
    instance: usize,
    t_us: u64,
    gyro: [f64; 3],
    accel: [f64; 3],
}

/// The instance of a `MAG`/`IMU`/`GPS`-like message: its `I` column, or
/// the digit of `NAME2`, `NAME3`.
fn instance_of(m: &Message<'_>, base: &str) -> Option<usize> {
    let name = m.name();
    if name == base {
        return Some(match m.format.column("I") {
            Some(i) => m.num(i)? as usize,
            None => 0,
        });
    }
    let rest = name.strip_prefix(base)?;
    match rest {
        "2" => Some(1),
        "3" => Some(2),
        _ => None,
    }
}

fn triple(m: &Message<'_>, cols: [&str; 3]) -> Result<[f64; 3], DataFlashError> {
    let mut out = [0.0; 3];
    for (k, c) in cols.iter().enumerate() {
        let i = m.format.require(c)?;
        out[k] = m.num(i).ok_or_else(|| DataFlashError::MissingColumn {
            message: m.name().to_string(),
            column: (*c).to_string(),
        })?;
    }
    Ok(out)
}

fn time_us(m: &Message<'_>) -> Result<u64, DataFlashError> {
    let i = m.format.require("TimeUS")?;
    m.u64(i).ok_or_else(|| DataFlashError::MissingColumn {
        message: m.name().to_string(),
        column: "TimeUS".into(),
    })
}

/// Days since 1970-01-01 → (year, month, day) (proleptic Gregorian), for
/// `z` within ±10⁹ days (clamped there: the callers pass GPS weeks and
/// UTC times already checked to lie before the year 10000).
pub fn civil_from_days(z: i64) -> (i32, u32, u32) {
    let z = z.clamp(-1_000_000_000, 1_000_000_000) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    ((y + i64::from(m <= 2)) as i32, m, d)
}

/// Days from 1970-01-01 to the GPS epoch 1980-01-06.
const GPS_EPOCH_DAYS: i64 = 3657;

/// The messages of a DataFlash log, in order: the in-memory [`Parser`] or
/// the [`StreamParser`] of a stream (the same messages either way).
trait Messages {
    fn next_message(&mut self) -> Option<Result<Message<'_>, DataFlashError>>;
    fn parse_stats(&self) -> crate::dataflash::ParseStats;
}

impl Messages for Parser<'_> {
    fn next_message(&mut self) -> Option<Result<Message<'_>, DataFlashError>> {
        self.next()
    }
    fn parse_stats(&self) -> crate::dataflash::ParseStats {
        self.stats()
    }
}

impl<R: std::io::Read> Messages for StreamParser<R> {
    fn next_message(&mut self) -> Option<Result<Message<'_>, DataFlashError>> {
        self.next()
    }
    fn parse_stats(&self) -> crate::dataflash::ParseStats {
        self.stats()
    }
}

/// Reads an ArduPilot DataFlash log held in memory.
///
/// # Errors
/// [`ArduPilotError`].
pub fn read(data: &[u8], opts: &ReadOptions) -> Result<FlightLog, ArduPilotError> {
    let mut p = Parser::new(data)?;
    read_messages(&mut p, opts)
}

/// Reads an ArduPilot DataFlash log from a stream (a file, a pipe,
/// standard input) without holding its bytes: the
/// [`StreamParser`](crate::dataflash_stream::StreamParser) yields the
/// messages [`read`] would see, so the result is the same, bit for bit.
/// What is kept is the records the result needs (each compass's `MAG`
/// records and the IMU's, decoded), not the log.
///
/// # Errors
/// The stream's read error (outer), or [`ArduPilotError`] (inner).
pub fn read_from<R: std::io::Read>(
    src: R,
    opts: &ReadOptions,
) -> std::io::Result<Result<FlightLog, ArduPilotError>> {
    let mut p = StreamParser::new(src);
    let r = read_messages(&mut p, opts);
    match p.take_io_error() {
        Some(e) => Err(e),
        None => Ok(r),
    }
}

fn read_messages<P: Messages>(p: &mut P, opts: &ReadOptions) -> Result<FlightLog, ArduPilotError> {
    let mut params: HashMap<String, f64> = HashMap::new();
    let mut snapshots: Vec<HashMap<String, f64>> = Vec::new();
    let mut snap_dirty = true;
    let mut mags: Vec<MagRec> = Vec::new();
    let mut imus: Vec<ImuRec> = Vec::new();
    let mut location: Option<Location> = None;
    let mut date: Option<(i32, u32, u32)> = None;
    let mut firmware: Option<String> = None;
    // FMTU: type → (units, multipliers); UNIT id → label; MULT id → value.
    let mut fmtu: HashMap<u8, (String, String)> = HashMap::new();
    let mut unit_labels: HashMap<u8, String> = HashMap::new();
    let mut mults: HashMap<u8, f64> = HashMap::new();
    let mut mag_types: Vec<(u8, std::sync::Arc<crate::dataflash::Format>)> = Vec::new();

    while let Some(m) = p.next_message() {
        let m = m?;
        match m.name() {
            "PARM" => {
                let (Some(ni), Some(vi)) = (m.format.column("Name"), m.format.column("Value"))
                else {
                    continue;
                };
                if let (Some(name), Some(v)) = (m.text(ni), m.num(vi)) {
                    if name.starts_with("COMPASS_") && params.get(&name) != Some(&v) {
                        snap_dirty = true;
                    }
                    params.insert(name, v);
                }
            }
            "MSG" => {
                if firmware.is_none()
                    && let Some(t) = m.format.column("Message").and_then(|i| m.text(i))
                    && t.starts_with("Ardu")
                {
                    firmware = Some(t);
                }
            }
            "FMTU" => {
                if let (Some(t), Some(u), Some(mu)) = (
                    m.get("FmtType").and_then(|v| v.as_f64()),
                    m.format.column("UnitIds").and_then(|i| m.text(i)),
                    m.format.column("MultIds").and_then(|i| m.text(i)),
                ) {
                    fmtu.insert(t as u8, (u, mu));
                }
            }
            "UNIT" => {
                if let (Some(id), Some(l)) = (
                    m.get("Id").and_then(|v| v.as_f64()),
                    m.format.column("Label").and_then(|i| m.text(i)),
                ) {
                    unit_labels.insert(id as i64 as u8, l);
                }
            }
            "MULT" => {
                if let (Some(id), Some(v)) = (
                    m.get("Id").and_then(|v| v.as_f64()),
                    m.get("Mult").and_then(|v| v.as_f64()),
                ) {
                    mults.insert(id as i64 as u8, v);
                }
            }
            _ => {}
        }
        if let Some(inst) = instance_of(&m, "MAG") {
            if snap_dirty {
                snapshots.push(params.clone());
                snap_dirty = false;
            }
            if !mag_types.iter().any(|(t, _)| *t == m.format.type_id) {
                mag_types.push((m.format.type_id, m.format.clone()));
            }
            mags.push(MagRec {
                instance: inst,
                t_us: time_us(&m)?,
                field: triple(&m, ["MagX", "MagY", "MagZ"])?,
                ofs: triple(&m, ["OfsX", "OfsY", "OfsZ"])?,
                mofs: triple(&m, ["MOfsX", "MOfsY", "MOfsZ"])?,
                snap: snapshots.len() - 1,
            });
        } else if let Some(inst) = instance_of(&m, "IMU") {
            imus.push(ImuRec {
                instance: inst,
                t_us: time_us(&m)?,
                gyro: triple(&m, ["GyrX", "GyrY", "GyrZ"])?,
                accel: triple(&m, ["AccX", "AccY", "AccZ"])?,
            });
        } else if let Some(_inst) = instance_of(&m, "GPS") {
            if location.is_none()
                && m.get("Status")
                    .and_then(|v| v.as_f64())
                    .is_some_and(|s| s >= 3.0)
                && let (Some(lat), Some(lng)) = (
                    m.get("Lat").and_then(|v| v.as_f64()),
                    m.get("Lng").and_then(|v| v.as_f64()),
                )
            {
                location = Some(Location {
                    latitude_deg: lat,
                    longitude_deg: lng,
                    altitude_m: m.get("Alt").and_then(|v| v.as_f64()),
                });
                if let (Some(wk), Some(ms)) = (
                    m.get("GWk").and_then(|v| v.as_f64()),
                    m.get("GMS").and_then(|v| v.as_f64()),
                ) && wk > 0.0
                    // GWk is a uint16 week, GMS the milliseconds into it;
                    // a field out of that range (a damaged log) is no date.
                    && wk <= f64::from(u16::MAX)
                    && (0.0..604_800_000.0).contains(&ms)
                {
                    let days = GPS_EPOCH_DAYS + (wk as i64) * 7 + (ms as i64) / 86_400_000;
                    date = Some(civil_from_days(days));
                }
            }
        }
    }
    let stats = p.parse_stats();

    // Units: with FMTU, MagX must be gauss × a multiplier.
    let mut to_mg = 1.0;
    for (t, f) in &mag_types {
        if let Some((units, mu)) = fmtu.get(t) {
            let i = f.require("MagX")?;
            let (u, mc) = (
                units.as_bytes().get(i).copied(),
                mu.as_bytes().get(i).copied(),
            );
            let label = u
                .and_then(|c| unit_labels.get(&c))
                .cloned()
                .unwrap_or_default();
            let mult = mc.and_then(|c| mults.get(&c)).copied().unwrap_or(f64::NAN);
            if label != "Gauss" && u != Some(b'G') {
                return Err(ArduPilotError::UnexpectedUnit {
                    column: "MagX".into(),
                    unit: label,
                    multiplier: mult,
                });
            }
            if mult.is_finite() && mult > 0.0 {
                to_mg = mult / 1e-3;
            }
        }
    }

    let mut available: Vec<usize> = mags.iter().map(|r| r.instance).collect();
    available.sort_unstable();
    available.dedup();
    if available.is_empty() {
        return Err(ArduPilotError::NoCompass);
    }
    let instance = match opts.compass {
        Some(n) if available.contains(&n) => n,
        Some(n) => {
            return Err(ArduPilotError::NoSuchCompass {
                requested: n,
                available,
            });
        }
        None => {
            let primary = params
                .get("COMPASS_PRIMARY")
                .map(|v| *v as usize)
                .filter(|p| available.contains(p));
            match primary {
                Some(p) => p,
                None => *available
                    .iter()
                    .find(|&&i| {
                        params
                            .get(&format!("COMPASS_USE{}", suffix(i)))
                            .is_none_or(|v| *v == 1.0)
                    })
                    .ok_or_else(|| ArduPilotError::NoUsableCompass {
                        available: available.clone(),
                    })?,
            }
        }
    };

    // Parameter set by device id.
    let dev_of_set = |j: usize| params.get(&format!("COMPASS_DEV_ID{}", suffix(j))).copied();
    let prio = params
        .get(&format!("COMPASS_PRIO{}_ID", instance + 1))
        .copied();
    let first_set = match prio {
        Some(dev) => (0..3)
            .find(|&j| dev_of_set(j) == Some(dev))
            .unwrap_or(instance),
        None => instance,
    };
    let recs: Vec<&MagRec> = mags.iter().filter(|r| r.instance == instance).collect();
    let resolve = |j: usize| -> Result<Vec<CompassParams>, ArduPilotError> {
        snapshots
            .iter()
            .map(|s| {
                param_set(s, j).map_err(|(name, v)| match v {
                    None => ArduPilotError::MissingParameter { name, instance },
                    Some(value) => ArduPilotError::BadParameter {
                        name,
                        value,
                        reason: "not a finite number",
                    },
                })
            })
            .collect()
    };
    // The logged offsets are `(int16_t)` casts of the parameters.
    let matches = |sets: &[CompassParams]| -> Option<(usize, [f64; 3], [f64; 3])> {
        recs.iter().enumerate().find_map(|(k, r)| {
            let o = sets[r.snap].offset;
            let ok = (0..3).all(|a| (o[a].trunc() - r.ofs[a]).abs() <= 1.0);
            (!ok).then_some((k + 1, r.ofs, o))
        })
    };
    let mut warnings = Vec::new();
    let mut set = first_set;
    let mut sets = resolve(set);
    let mismatch = match &sets {
        Ok(s) => matches(s),
        Err(_) => None,
    };
    if let Some((record, logged, po)) = mismatch {
        let alt: Vec<(usize, Vec<CompassParams>)> = (0..3)
            .filter(|&j| j != set)
            .filter_map(|j| resolve(j).ok().map(|s| (j, s)))
            .filter(|(_, s)| matches(s).is_none())
            .collect();
        if let [(j, s)] = alt.as_slice() {
            warnings.push(format!(
                "compass {instance}: its logged offsets match parameter set COMPASS_OFS{} rather than COMPASS_OFS{}; that set was used",
                suffix(*j),
                suffix(set)
            ));
            set = *j;
            sets = Ok(s.clone());
        } else {
            return Err(ArduPilotError::OffsetMismatch {
                instance,
                set,
                record,
                logged,
                params: po,
            });
        }
    }
    let sets = sets?;
    let mut winvs = Vec::with_capacity(sets.len());
    for s in &sets {
        let w = s.matrix().unwrap_or_else(Matrix3::identity);
        let inv = w
            .try_inverse()
            .filter(|_| w.determinant().abs() > 1e-9)
            .ok_or_else(|| ArduPilotError::BadParameter {
                name: format!("COMPASS_DIA{0}/COMPASS_ODI{0}", suffix(set)),
                value: w.determinant(),
                reason: "the soft-iron matrix is singular (its determinant is shown)",
            })?;
        winvs.push(inv);
    }

    // IMU: the lowest instance with data, interpolated onto the mag times.
    let imu_inst = imus.iter().map(|r| r.instance).min();
    let mut imu: Vec<&ImuRec> = imus
        .iter()
        .filter(|r| Some(r.instance) == imu_inst)
        .collect();
    // (A log's IMU is in time order; a damaged one need not be.)
    imu.sort_by_key(|r| r.t_us);
    let mut s = Samples {
        kind: magcal_core::methods::channels::InputKind::FlightLog,
        ..Samples::default()
    };
    let mut accel = Vec::new();
    let mut gyro = Vec::new();
    let mut time = Vec::new();
    let mut dropped = 0usize;
    let mut motor = false;
    for (k, r) in recs.iter().enumerate() {
        let interp = if imu.is_empty() {
            None
        } else {
            let j = imu.partition_point(|x| x.t_us <= r.t_us);
            if j == 0 || (j == imu.len() && imu[j - 1].t_us != r.t_us) {
                dropped += 1;
                continue;
            }
            let a = imu[j - 1];
            let b = imu.get(j).copied().unwrap_or(a);
            let span = b.t_us.saturating_sub(a.t_us) as f64;
            let w = if span > 0.0 {
                r.t_us.saturating_sub(a.t_us) as f64 / span
            } else {
                0.0
            };
            let lerp = |x: [f64; 3], y: [f64; 3]| [0, 1, 2].map(|i| x[i] + w * (y[i] - x[i]));
            Some((lerp(a.accel, b.accel), lerp(a.gyro, b.gyro)))
        };
        let field = r.field.map(|v| v * to_mg);
        let mofs = r.mofs.map(|v| v * to_mg);
        if mofs != [0.0; 3] {
            motor = true;
        }
        s.mag.push(sets[r.snap].undo(&winvs[r.snap], field, mofs));
        s.lines.push(k as u64 + 1);
        time.push(r.t_us as f64 * 1e-6);
        if let Some((a, g)) = interp {
            accel.push(a.map(|v| v / GRAVITY_MSS));
            gyro.push(g);
        }
    }
    if dropped > 0 {
        warnings.push(format!(
            "{dropped} of compass {instance}'s {} samples lie outside the IMU's time span and were left out",
            recs.len()
        ));
    }
    if motor {
        warnings.push(format!(
            "compass {instance}: the log records a motor compensation (MOfsX..Z); it was subtracted after the soft-iron matrix, the order of ArduPilot 4.x ({}; 3.x firmware applied it before the matrix)",
            firmware.as_deref().unwrap_or("firmware version not in the log")
        ));
    }
    if snapshots.len() > 1 && sets.windows(2).any(|w| w[0] != w[1]) {
        warnings.push(format!(
            "compass {instance}'s calibration parameters change during the log; each sample was undone with the values in force when it was logged"
        ));
    }
    s.time = Some(time);
    if !imu.is_empty() {
        s.accel = Some(accel);
        s.gyro = Some(gyro);
        s.turns = magcal_core::methods::detect::detect_turns(
            &s.mag,
            s.accel.as_deref(),
            s.gyro.as_deref(),
        )
        .ok()
        .filter(|d| !d.turns.is_empty())
        .map(|d| d.labels);
    }

    let last = *sets.last().expect("one snapshot per record at least");
    let (x0, a) = last.as_calibration();
    let sfx = suffix(set);
    let mut undone = vec![format!("COMPASS_OFS{sfx}_X..Z offsets")];
    if let Some(sc) = last.applied_scale() {
        undone.push(format!("COMPASS_SCALE{sfx} = {sc}"));
    }
    if last.matrix().is_some() {
        undone.push(format!(
            "the COMPASS_DIA{sfx}/COMPASS_ODI{sfx} soft-iron matrix"
        ));
    }
    undone.push(if motor {
        "the logged motor compensation MOfsX..Z".to_string()
    } else {
        "no motor compensation (MOfsX..Z are zero)".to_string()
    });
    let instances = available
        .iter()
        .map(|&i| CompassInstance {
            instance: i,
            records: mags.iter().filter(|r| r.instance == i).count(),
            device_id: dev_of_set(i).map(|v| v as u32),
        })
        .collect();
    Ok(FlightLog {
        format: FlightFormat::ArduPilot,
        samples: s,
        units: "milligauss",
        instance,
        device_id: dev_of_set(set).map(|v| v as u32),
        instances,
        correction: UndoneCorrection {
            description: format!(
                "ArduPilot correct_field undone: raw = W^-1 (logged - MOfs) / scale - OFS, with {}; the board/AHRS/COMPASS_ORIENT rotations (rotate_field) are kept: the field is in the body frame",
                undone.join(", ")
            ),
            parameter_set: format!("COMPASS_*{sfx}"),
            offset: last.offset,
            scale: last.applied_scale(),
            matrix: crate::flight::rows(&last.matrix().unwrap_or_else(Matrix3::identity)),
            motor_compensation: motor,
            frame: "body (after rotate_field)".into(),
        },
        stored: StoredCalibration {
            offset: [x0.x, x0.y, x0.z],
            matrix: crate::flight::rows(&a),
        },
        location,
        date,
        firmware,
        warnings,
        skipped_bytes: stats.skipped_bytes,
        truncated: stats.truncated,
        dropped,
    })
}

/// Writes a simulation as an ArduPilot DataFlash log, as the firmware
/// would have logged it: the parameters of compass 0 (`params`, milligauss)
/// as `PARM` messages (`COMPASS_PRIMARY` 0, `COMPASS_USE` 1), then per
/// sample an `IMU` (accelerometer in m/s², gyro in rad/s) and a `MAG`
/// whose `MagX..Z` are the simulated raw field (gauss → milligauss) after
/// the firmware's correction ([`CompassParams::correct_field_f32`], no
/// motor compensation), cast to `int16` as the firmware does, with
/// `OfsX..Z` the truncated offsets. Sample `i` is stamped `i / rate_hz`
/// (plus one second). The end-to-end test input of the DataFlash path:
/// simulate → onboard correction → log → magcal.
///
/// # Errors
/// A failed write.
pub fn write_simulated<W: std::io::Write>(
    mut w: W,
    sim: &magcal_core::simulate::Simulation,
    params: &CompassParams,
    rate_hz: f64,
) -> std::io::Result<()> {
    use crate::dataflash::{FMT_TYPE, HEAD1, HEAD2};
    fn fmt_msg(t: u8, len: u8, name: &str, format: &str, cols: &str) -> Vec<u8> {
        let mut b = vec![HEAD1, HEAD2, FMT_TYPE, t, len];
        let pad = |s: &str, n: usize| {
            let mut v = s.as_bytes().to_vec();
            v.resize(n, 0);
            v
        };
        b.extend(pad(name, 4));
        b.extend(pad(format, 16));
        b.extend(pad(cols, 64));
        b
    }
    const PARM: u8 = 129;
    const IMU: u8 = 130;
    const MAG: u8 = 131;
    w.write_all(&fmt_msg(
        FMT_TYPE,
        89,
        "FMT",
        "BBnNZ",
        "Type,Length,Name,Format,Columns",
    ))?;
    w.write_all(&fmt_msg(PARM, 31, "PARM", "QNf", "TimeUS,Name,Value"))?;
    w.write_all(&fmt_msg(
        IMU,
        35,
        "IMU",
        "Qffffff",
        "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
    ))?;
    w.write_all(&fmt_msg(
        MAG,
        29,
        "MAG",
        "Qhhhhhhhhh",
        "TimeUS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ",
    ))?;
    let parm = |w: &mut W, name: &str, v: f64| -> std::io::Result<()> {
        let mut b = vec![HEAD1, HEAD2, PARM];
        b.extend(0u64.to_le_bytes());
        let mut n = name.as_bytes().to_vec();
        n.resize(16, 0);
        b.extend(n);
        b.extend((v as f32).to_le_bytes());
        w.write_all(&b)
    };
    parm(&mut w, "COMPASS_PRIMARY", 0.0)?;
    parm(&mut w, "COMPASS_USE", 1.0)?;
    for (k, a) in ["X", "Y", "Z"].iter().enumerate() {
        parm(&mut w, &format!("COMPASS_OFS_{a}"), params.offset[k])?;
        parm(&mut w, &format!("COMPASS_DIA_{a}"), params.diagonals[k])?;
        parm(&mut w, &format!("COMPASS_ODI_{a}"), params.offdiagonals[k])?;
    }
    if let Some(s) = params.scale {
        parm(&mut w, "COMPASS_SCALE", s)?;
    }
    // Round-trip the parameters through f32 as the log stores them.
    let stored = CompassParams {
        offset: params.offset.map(|v| f64::from(v as f32)),
        diagonals: params.diagonals.map(|v| f64::from(v as f32)),
        offdiagonals: params.offdiagonals.map(|v| f64::from(v as f32)),
        scale: params.scale.map(|v| f64::from(v as f32)),
    };
    let ofs_log = stored.offset.map(|v| v as i16);
    for i in 0..sim.len() {
        let t_us = 1_000_000 + (i as f64 / rate_hz * 1e6).round() as u64;
        let mut b = vec![HEAD1, HEAD2, IMU];
        b.extend(t_us.to_le_bytes());
        for v in sim.gyro[i] {
            b.extend((v as f32).to_le_bytes());
        }
        for v in sim.accel[i] {
            b.extend(((v * GRAVITY_MSS) as f32).to_le_bytes());
        }
        w.write_all(&b)?;
        let out = stored.correct_field_f32(sim.mag[i].map(|v| v * 1000.0), [0.0; 3]);
        let mut b = vec![HEAD1, HEAD2, MAG];
        b.extend(t_us.to_le_bytes());
        // (int16_t) of the corrected field, as the firmware logs it.
        for v in out {
            b.extend((v as i16).to_le_bytes());
        }
        for v in ofs_log {
            b.extend(v.to_le_bytes());
        }
        b.extend([0u8; 6]);
        w.write_all(&b)?;
    }
    w.flush()
}
