//! PX4 ULog (`.ulg`) logs as calibration input ([`read`]).
//!
//! The magnetometer, in order of preference:
//!
//! 1. `sensor_mag` (the raw driver output, gauss, in the sensor's own
//!    frame, one instance per magnetometer with its `device_id`): read as
//!    it is, nothing undone.
//! 2. `vehicle_magnetometer.magnetometer_ga` (calibrated, body frame), or in
//!    older logs `sensor_combined.magnetometer_ga`: PX4's
//!    `calibration::Magnetometer::Correct()` is undone,
//!    `raw = S⁻¹ · Rᵀ · logged + offset`, with the `CAL_MAGn_*` slot whose
//!    `CAL_MAGn_ID` equals the topic's `device_id` (or, without one,
//!    `CAL_MAG_PRIME`) — PX4 finds the slot by device id, not by instance.
//!    `S` is the symmetric matrix of `CAL_MAGn_X/Y/ZSCALE` (diagonal) and
//!    `CAL_MAGn_X/Y/ZODIAG` (xy, xz, yz); `R` is `CAL_MAGn_ROT` for an
//!    external magnetometer (`CAL_MAGn_ROT` ≥ 0) or the board rotation
//!    (`SENS_BOARD_ROT`, then `SENS_BOARD_X/Y/Z_OFF`) for an internal one
//!    (`CAL_MAGn_ROT` = −1). The recovered field is in the sensor frame.
//!
//! The accelerometer and gyro come from `sensor_accel`/`sensor_gyro`
//! instance 0 (sensor frame) or else `sensor_combined` (body frame),
//! interpolated onto the magnetometer's time stamps; the location and date
//! from the first fix of `vehicle_gps_position` or `sensor_gps`.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::csv_input::Samples;
use crate::flight::{
    CompassInstance, FlightFormat, FlightLog, Location, StoredCalibration, UndoneCorrection,
};
use crate::ulog::{self, Topic, ULog, ULogError};

/// Standard gravity, m/s² (PX4's `CONSTANTS_ONE_G`).
pub const ONE_G: f64 = 9.80665;

/// Options of [`read`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// The magnetometer instance (`multi_id`, 0-based); `None` for the
    /// default (the one whose device id is `CAL_MAG_PRIME`, else the first).
    pub compass: Option<usize>,
}

/// Why a PX4 log cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Px4Error {
    /// The ULog file is malformed.
    #[error(transparent)]
    ULog(#[from] ULogError),
    /// No magnetometer topic with data.
    #[error(
        "the ULog has no magnetometer data (no sensor_mag, vehicle_magnetometer or sensor_combined.magnetometer_ga messages): log sensor_mag (SDLOG_PROFILE) and try again"
    )]
    NoCompass,
    /// The file ends inside a message before any magnetometer data.
    #[error(
        "the ULog is cut short: it ends inside a message after {bytes} bytes, before any magnetometer data"
    )]
    Truncated {
        /// The file's length.
        bytes: usize,
    },
    /// `--compass N` names an instance without data.
    #[error("compass {requested} has no data in this log; instances with data: {available:?}")]
    NoSuchCompass {
        /// The instance asked for.
        requested: usize,
        /// Instances with data.
        available: Vec<usize>,
    },
    /// No `CAL_MAGn_ID` equals the device id of the calibrated topic.
    #[error(
        "no CAL_MAGn_ID parameter equals device id {device_id}: the onboard calibration of {topic} cannot be undone"
    )]
    NoCalibration {
        /// The topic.
        topic: String,
        /// Its device id.
        device_id: u32,
    },
    /// A parameter the correction needs is missing, not finite, or has a
    /// value magcal cannot undo.
    #[error("parameter {name}: {reason}")]
    BadParameter {
        /// Parameter name.
        name: String,
        /// Why.
        reason: String,
    },
}

impl Px4Error {
    /// The exit code: 2 for a malformed file or a compass not in it, 1 when
    /// the log is readable but cannot be calibrated.
    pub fn exit_code(&self) -> u8 {
        match self {
            Px4Error::ULog(_) | Px4Error::Truncated { .. } | Px4Error::NoSuchCompass { .. } => 2,
            _ => 1,
        }
    }
}

/// A PX4 `Rotation` enum value as a matrix (`get_rot_matrix`): 0–15 are
/// roll 0 or 180° then yaw in steps of 45° (`ROTATION_NONE` …
/// `ROTATION_ROLL_180_YAW_315`); other values are `None`.
pub fn rotation(n: i64) -> Option<Matrix3<f64>> {
    if !(0..16).contains(&n) {
        return None;
    }
    let roll = if n >= 8 { std::f64::consts::PI } else { 0.0 };
    let yaw = (n % 8) as f64 * std::f64::consts::FRAC_PI_4;
    Some(euler(roll, 0.0, yaw))
}

/// The direction cosine matrix of roll, pitch, yaw (rad), PX4's
/// `Dcmf(Eulerf(roll, pitch, yaw))` = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn euler(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let m = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    // Snap the exact multiples of 45° (cos 90° = 6e-17 → 0).
    m.map(|v| if v.abs() < 1e-15 { 0.0 } else { v })
}

/// One `CAL_MAGn_*` slot: `Correct(raw) = rotation · (scale · (raw − offset))`
/// (power compensation refused unless zero).
#[derive(Debug, Clone, PartialEq)]
pub struct MagCalibration {
    /// The slot `n`.
    pub slot: usize,
    /// `CAL_MAGn_ID`.
    pub device_id: u32,
    /// `CAL_MAGn_X/Y/ZOFF`, gauss.
    pub offset: Vector3<f64>,
    /// The scale matrix.
    pub scale: Matrix3<f64>,
    /// The rotation to the body frame.
    pub rotation: Matrix3<f64>,
    /// Which rotation, in words.
    pub rotation_source: String,
}

impl MagCalibration {
    /// PX4's correction of a raw reading.
    pub fn correct(&self, raw: [f64; 3]) -> [f64; 3] {
        let v = self.rotation * (self.scale * (Vector3::from(raw) - self.offset));
        [v.x, v.y, v.z]
    }
}

fn param(u: &ULog<'_>, name: &str) -> Result<f64, Px4Error> {
    let v = u.param(name).ok_or_else(|| Px4Error::BadParameter {
        name: name.into(),
        reason: "not in the log, but the correction cannot be undone without it".into(),
    })?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Px4Error::BadParameter {
            name: name.into(),
            reason: format!("{v} is not a finite number"),
        })
    }
}

/// The board rotation: `SENS_BOARD_ROT`, then the fine offsets
/// `SENS_BOARD_X/Y/Z_OFF` (degrees), `Dcm(Euler(offsets)) · rot`.
pub fn board_rotation(u: &ULog<'_>) -> Result<(Matrix3<f64>, String), Px4Error> {
    let r = param(u, "SENS_BOARD_ROT")?;
    let m = rotation(r as i64).ok_or_else(|| Px4Error::BadParameter {
        name: "SENS_BOARD_ROT".into(),
        reason: format!("rotation {r} is not one magcal undoes (0-15)"),
    })?;
    let off = |n: &str| u.param(n).unwrap_or(0.0).to_radians();
    let (x, y, z) = (
        off("SENS_BOARD_X_OFF"),
        off("SENS_BOARD_Y_OFF"),
        off("SENS_BOARD_Z_OFF"),
    );
    Ok((
        euler(x, y, z) * m,
        format!(
            "board rotation SENS_BOARD_ROT = {r} with SENS_BOARD_X/Y/Z_OFF = {:.3}, {:.3}, {:.3} deg",
            x.to_degrees(),
            y.to_degrees(),
            z.to_degrees()
        ),
    ))
}

/// The `CAL_MAGn_*` slot whose `CAL_MAGn_ID` is `device_id` (n = 0..3).
pub fn calibration_for(
    u: &ULog<'_>,
    device_id: u32,
    topic: &str,
) -> Result<MagCalibration, Px4Error> {
    let slot = (0..4)
        .find(|n| u.param(&format!("CAL_MAG{n}_ID")) == Some(device_id as f64))
        .ok_or_else(|| Px4Error::NoCalibration {
            topic: topic.into(),
            device_id,
        })?;
    let p = |s: &str| param(u, &format!("CAL_MAG{slot}_{s}"));
    let opt = |s: &str| u.param(&format!("CAL_MAG{slot}_{s}")).unwrap_or(0.0);
    let offset = Vector3::new(p("XOFF")?, p("YOFF")?, p("ZOFF")?);
    let (d, o) = (
        [p("XSCALE")?, p("YSCALE")?, p("ZSCALE")?],
        [opt("XODIAG"), opt("YODIAG"), opt("ZODIAG")],
    );
    let scale = Matrix3::new(d[0], o[0], o[1], o[0], d[1], o[2], o[1], o[2], d[2]);
    if u.param("CAL_MAG_COMP_TYP").unwrap_or(0.0) != 0.0
        && [opt("XCOMP"), opt("YCOMP"), opt("ZCOMP")]
            .iter()
            .any(|&c| c != 0.0)
    {
        return Err(Px4Error::BadParameter {
            name: format!("CAL_MAG{slot}_X/Y/ZCOMP"),
            reason: "a power (throttle/current) compensation is active; magcal does not undo it"
                .into(),
        });
    }
    let rot = p("ROT")?;
    let (rotation, rotation_source) = if rot < 0.0 {
        board_rotation(u)?
    } else {
        let m = rotation(rot as i64).ok_or_else(|| Px4Error::BadParameter {
            name: format!("CAL_MAG{slot}_ROT"),
            reason: format!("rotation {rot} is not one magcal undoes (0-15)"),
        })?;
        (
            m,
            format!("external-sensor rotation CAL_MAG{slot}_ROT = {rot}"),
        )
    };
    Ok(MagCalibration {
        slot,
        device_id,
        offset,
        scale,
        rotation,
        rotation_source,
    })
}

/// The interpolated triple at `t` of a (time, value) series sorted by time.
fn interp(series: &[(u64, [f64; 3])], t: u64) -> Option<[f64; 3]> {
    let j = series.partition_point(|x| x.0 <= t);
    if j == 0 {
        return None;
    }
    let a = series[j - 1];
    if a.0 == t {
        return Some(a.1);
    }
    let b = *series.get(j)?;
    let w = (t - a.0) as f64 / (b.0 - a.0) as f64;
    Some([0, 1, 2].map(|i| a.1[i] + w * (b.1[i] - a.1[i])))
}

fn series(t: &Topic<'_>, cols: [&str; 3], scale: f64) -> Option<Vec<(u64, [f64; 3])>> {
    let ts = t.timestamps()?;
    let c: Vec<Vec<f64>> = cols.iter().map(|c| t.column(c)).collect::<Option<_>>()?;
    let mut v: Vec<(u64, [f64; 3])> = (0..ts.len())
        .map(|i| (ts[i], [c[0][i] * scale, c[1][i] * scale, c[2][i] * scale]))
        .filter(|(_, x)| x.iter().all(|v| v.is_finite()))
        .collect();
    v.sort_by_key(|x| x.0);
    (v.len() >= 2).then_some(v)
}

fn first_fix(u: &ULog<'_>) -> (Option<Location>, Option<(i32, u32, u32)>) {
    for name in ["vehicle_gps_position", "sensor_gps"] {
        for t in u.instances(name) {
            let (lat, lon, alt, s) = if let Some(l) = t.column("latitude_deg") {
                (
                    l,
                    t.column("longitude_deg"),
                    t.column("altitude_msl_m"),
                    1.0,
                )
            } else if let Some(l) = t.column("lat") {
                (l, t.column("lon"), t.column("alt"), 1e-7)
            } else {
                continue;
            };
            let Some(lon) = lon else { continue };
            let fix = t.column("fix_type");
            let utc = t.column("time_utc_usec");
            for i in 0..lat.len() {
                let ok = fix.as_ref().is_none_or(|f| f[i] >= 3.0);
                let (la, lo) = (lat[i] * s, lon[i] * s);
                if ok && la.is_finite() && lo.is_finite() && (la != 0.0 || lo != 0.0) {
                    let alt_m = alt
                        .as_ref()
                        .map(|a| if s == 1.0 { a[i] } else { a[i] * 1e-3 });
                    let date = utc
                        .as_ref()
                        .map(|u| u[i])
                        // µs since 1970, before the year 10000 (a damaged
                        // field is no date).
                        .filter(|&u| u > 0.0 && u < 253_402_300_800e6)
                        .map(|u| crate::ardupilot::civil_from_days((u / 86_400e6).floor() as i64));
                    return (
                        Some(Location {
                            latitude_deg: la,
                            longitude_deg: lo,
                            altitude_m: alt_m.filter(|a| a.is_finite()),
                        }),
                        date,
                    );
                }
            }
        }
    }
    (None, None)
}

/// Which magnetometer topic was read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// `sensor_mag` (raw).
    SensorMag,
    /// `vehicle_magnetometer` (calibrated).
    VehicleMagnetometer,
    /// `sensor_combined.magnetometer_ga` (calibrated, older logs).
    SensorCombined,
}

/// Reads a PX4 ULog held in `data`.
///
/// # Errors
/// [`Px4Error`].
pub fn read(data: &[u8], opts: &ReadOptions) -> Result<FlightLog, Px4Error> {
    let u = ulog::parse(data)?;
    read_whole(&u, data.len(), opts)
}

/// The topics [`read`] uses: all a streamed read ([`read_from`]) keeps.
pub const TOPICS: [&str; 7] = [
    "sensor_mag",
    "vehicle_magnetometer",
    "sensor_combined",
    "sensor_accel",
    "sensor_gyro",
    "vehicle_gps_position",
    "sensor_gps",
];

/// Reads a PX4 ULog from a stream (a file, a pipe, standard input)
/// without holding its bytes: [`ulog::parse_from`] keeps only the data of
/// the [`TOPICS`], so the result is [`read`]'s, bit for bit, in memory
/// that grows with those topics, not with the log.
///
/// # Errors
/// The stream's read error (outer), or [`Px4Error`] (inner).
pub fn read_from<R: std::io::Read>(
    src: R,
    opts: &ReadOptions,
) -> std::io::Result<Result<FlightLog, Px4Error>> {
    let s = match ulog::parse_from(src, &|name| TOPICS.contains(&name))? {
        Ok(s) => s,
        Err(e) => return Ok(Err(e.into())),
    };
    Ok(read_whole(&s.view(), s.bytes as usize, opts))
}

/// [`read_parsed`] on a whole file of `bytes` bytes: a file cut short
/// before any magnetometer data says so.
fn read_whole(u: &ULog<'_>, bytes: usize, opts: &ReadOptions) -> Result<FlightLog, Px4Error> {
    match read_parsed(u, opts, None) {
        Err(Px4Error::NoCompass) if u.truncated => Err(Px4Error::Truncated { bytes }),
        r => r,
    }
}

/// [`read`] on a parsed file, optionally forcing the topic (`None`: the
/// module's order of preference).
///
/// # Errors
/// [`Px4Error`].
pub fn read_parsed(
    u: &ULog<'_>,
    opts: &ReadOptions,
    force: Option<Source>,
) -> Result<FlightLog, Px4Error> {
    let candidates = [
        (Source::SensorMag, "sensor_mag", ["x", "y", "z"]),
        (
            Source::VehicleMagnetometer,
            "vehicle_magnetometer",
            [
                "magnetometer_ga[0]",
                "magnetometer_ga[1]",
                "magnetometer_ga[2]",
            ],
        ),
        (
            Source::SensorCombined,
            "sensor_combined",
            [
                "magnetometer_ga[0]",
                "magnetometer_ga[1]",
                "magnetometer_ga[2]",
            ],
        ),
    ];
    let (source, name, cols, topics) = candidates
        .iter()
        .filter(|c| force.is_none_or(|f| f == c.0))
        .map(|c| {
            let ts: Vec<&Topic<'_>> = u
                .instances(c.1)
                .into_iter()
                .filter(|t| t.format.field(c.2[0]).is_some())
                .collect();
            (c.0, c.1, c.2, ts)
        })
        .find(|c| !c.3.is_empty())
        .ok_or(Px4Error::NoCompass)?;
    let dev = |t: &Topic<'_>| -> Option<u32> {
        t.column("device_id")
            .and_then(|c| c.first().copied())
            .filter(|v| v.is_finite() && *v >= 0.0)
            .map(|v| v as u32)
    };
    let prime = u.param("CAL_MAG_PRIME").map(|v| v as u32);
    let available: Vec<usize> = topics.iter().map(|t| t.multi_id as usize).collect();
    let topic = match opts.compass {
        Some(n) => {
            topics
                .iter()
                .find(|t| t.multi_id as usize == n)
                .ok_or(Px4Error::NoSuchCompass {
                    requested: n,
                    available: available.clone(),
                })?
        }
        None => topics
            .iter()
            .find(|t| prime.is_some() && dev(t) == prime)
            .unwrap_or(&topics[0]),
    };
    let instance = topic.multi_id as usize;
    let device_id = dev(topic).or(if source == Source::SensorMag {
        None
    } else {
        prime
    });
    let mut warnings = Vec::new();
    let cal = match device_id {
        Some(d) => match calibration_for(u, d, name) {
            Ok(c) => Some(c),
            Err(e) if source == Source::SensorMag => {
                warnings.push(format!("no stored calibration offered: {e}"));
                None
            }
            Err(e) => return Err(e),
        },
        None if source == Source::SensorMag => None,
        None => {
            return Err(Px4Error::BadParameter {
                name: "CAL_MAG_PRIME".into(),
                reason: format!(
                    "{name} carries no device_id and the log has no CAL_MAG_PRIME: the calibration slot is unknown"
                ),
            });
        }
    };
    let undo = match (&cal, source) {
        (Some(c), Source::VehicleMagnetometer | Source::SensorCombined) => {
            let s_inv = c
                .scale
                .try_inverse()
                .filter(|_| c.scale.determinant().abs() > 1e-9)
                .ok_or_else(|| Px4Error::BadParameter {
                    name: format!("CAL_MAG{}_X/Y/ZSCALE, X/Y/ZODIAG", c.slot),
                    reason: "the scale matrix is singular".into(),
                })?;
            Some(s_inv * c.rotation.transpose())
        }
        _ => None,
    };

    let ts = topic.timestamps().ok_or(Px4Error::NoCompass)?;
    let c: Vec<Vec<f64>> = cols
        .iter()
        .map(|n| topic.column(n))
        .collect::<Option<_>>()
        .ok_or(Px4Error::NoCompass)?;

    // IMU: sensor_accel/sensor_gyro 0 (sensor frame), else sensor_combined.
    let raw_imu = u
        .topic("sensor_accel", 0)
        .and_then(|a| series(a, ["x", "y", "z"], 1.0 / ONE_G))
        .zip(
            u.topic("sensor_gyro", 0)
                .and_then(|g| series(g, ["x", "y", "z"], 1.0)),
        );
    let comb = || {
        let t = u.topic("sensor_combined", 0)?;
        series(
            t,
            [
                "accelerometer_m_s2[0]",
                "accelerometer_m_s2[1]",
                "accelerometer_m_s2[2]",
            ],
            1.0 / ONE_G,
        )
        .zip(series(
            t,
            ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"],
            1.0,
        ))
    };
    // The IMU whose time span covers more of the magnetometer's: the raw
    // sensor_accel/sensor_gyro on a tie (same frame as sensor_mag).
    let (t0, t1) = (
        ts.iter().copied().min().unwrap_or(0),
        ts.iter().copied().max().unwrap_or(0),
    );
    type Imu = Option<(Vec<(u64, [f64; 3])>, Vec<(u64, [f64; 3])>)>;
    let overlap = |v: &Imu| -> Option<u64> {
        v.as_ref().map(|(a, g)| {
            let lo = a[0].0.max(g[0].0).max(t0);
            let hi = a[a.len() - 1].0.min(g[g.len() - 1].0).min(t1);
            hi.saturating_sub(lo)
        })
    };
    let combined = comb();
    let from_raw = match (overlap(&raw_imu), overlap(&combined)) {
        (Some(r), Some(c)) => r >= c,
        (r, _) => r.is_some(),
    };
    let (imu, imu_name) = if from_raw {
        (
            raw_imu,
            "sensor_accel/sensor_gyro instance 0 (sensor frame)",
        )
    } else {
        (combined, "sensor_combined (body frame)")
    };

    let mut s = Samples {
        kind: magcal_core::methods::channels::InputKind::FlightLog,
        ..Samples::default()
    };
    let (mut accel, mut gyro, mut time) = (Vec::new(), Vec::new(), Vec::new());
    let mut dropped = 0usize;
    let mut non_finite = 0usize;
    for i in 0..ts.len() {
        let v = [c[0][i], c[1][i], c[2][i]];
        let ai = match &imu {
            Some((a, g)) => match interp(a, ts[i]).zip(interp(g, ts[i])) {
                Some(x) => Some(x),
                None => {
                    dropped += 1;
                    continue;
                }
            },
            None => None,
        };
        let raw = match &undo {
            Some(m) => {
                let r = m * Vector3::from(v) + cal.as_ref().map(|c| c.offset).unwrap_or_default();
                [r.x, r.y, r.z]
            }
            None => v,
        };
        if !raw.iter().all(|x| x.is_finite()) {
            non_finite += 1;
            continue;
        }
        s.mag.push(raw);
        s.lines.push(i as u64 + 1);
        time.push(ts[i] as f64 * 1e-6);
        if let Some((a, g)) = ai {
            accel.push(a);
            gyro.push(g);
        }
    }
    if non_finite > 0 {
        warnings.push(format!(
            "{non_finite} of {name} {instance}'s {} magnetometer readings are not finite (NaN or infinite, logged or after undoing the correction) and were left out",
            ts.len()
        ));
    }
    if dropped > 0 {
        warnings.push(format!(
            "{dropped} of {name} {instance}'s {} samples lie outside the IMU's time span ({imu_name}) and were left out",
            ts.len()
        ));
    }
    s.time = Some(time);
    if imu.is_some() {
        s.accel = Some(accel);
        s.gyro = Some(gyro);
        if source == Source::SensorMag && !from_raw {
            warnings.push("the accelerometer and gyro are sensor_combined's, in the body frame; the magnetometer is sensor_mag, in its sensor frame".into());
        }
        s.turns = magcal_core::methods::detect::detect_turns(
            &s.mag,
            s.accel.as_deref(),
            s.gyro.as_deref(),
        )
        .ok()
        .filter(|d| !d.turns.is_empty())
        .map(|d| d.labels);
    }
    if undo.is_some() && u.changed_params.iter().any(|p| p.1.starts_with("CAL_MAG")) {
        warnings.push("CAL_MAG parameters change during the log; the initial values were used to undo the correction".into());
    }

    let (correction, stored) = match (&cal, &undo) {
        (Some(c), Some(_)) => (
            UndoneCorrection {
                description: format!(
                    "PX4 calibration::Magnetometer::Correct undone on {name}: raw = S^-1 R^T logged + offset, with CAL_MAG{0}_X/Y/ZOFF, the CAL_MAG{0}_X/Y/ZSCALE + X/Y/ZODIAG matrix S and the {1} (slot CAL_MAG{0} by CAL_MAG{0}_ID = {2}); no power compensation",
                    c.slot, c.rotation_source, c.device_id
                ),
                parameter_set: format!("CAL_MAG{}_*", c.slot),
                offset: [c.offset.x, c.offset.y, c.offset.z],
                scale: None,
                matrix: crate::flight::rows(&c.scale),
                motor_compensation: false,
                frame: "sensor (before the CAL_MAGn_ROT / board rotation)".into(),
            },
            StoredCalibration {
                offset: [c.offset.x, c.offset.y, c.offset.z],
                matrix: crate::flight::rows(&c.scale),
            },
        ),
        _ => (
            UndoneCorrection {
                description: "none: raw sensor_mag".into(),
                parameter_set: cal
                    .as_ref()
                    .map(|c| format!("CAL_MAG{}_* (not applied to sensor_mag)", c.slot))
                    .unwrap_or_else(|| "none".into()),
                offset: [0.0; 3],
                scale: None,
                matrix: crate::flight::rows(&Matrix3::identity()),
                motor_compensation: false,
                frame: "sensor (raw sensor_mag)".into(),
            },
            StoredCalibration {
                offset: cal
                    .as_ref()
                    .map(|c| [c.offset.x, c.offset.y, c.offset.z])
                    .unwrap_or([0.0; 3]),
                matrix: crate::flight::rows(
                    &cal.as_ref()
                        .map(|c| c.scale)
                        .unwrap_or_else(Matrix3::identity),
                ),
            },
        ),
    };
    let (location, date) = first_fix(u);
    let firmware = match (u.info_str("sys_name"), u.info_str("ver_sw")) {
        (Some(a), Some(b)) => Some(format!("{a} {b}")),
        (a, b) => a.or(b),
    };
    Ok(FlightLog {
        format: FlightFormat::Px4,
        samples: s,
        units: "gauss",
        instance,
        device_id,
        instances: topics
            .iter()
            .map(|t| CompassInstance {
                instance: t.multi_id as usize,
                records: t.data.len(),
                device_id: dev(t),
            })
            .collect(),
        correction,
        stored,
        location,
        date,
        firmware,
        warnings,
        skipped_bytes: 0,
        truncated: u.truncated,
        dropped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PX4's `rotations.h`: `ROTATION_YAW_90` = 2, `ROTATION_YAW_180` = 4,
    /// `ROTATION_ROLL_180` = 8, `ROTATION_PITCH_180` = 12 (= roll 180, yaw 180).
    #[test]
    fn rotations_match_px4_enum() {
        let m = |r: [[f64; 3]; 3]| Matrix3::from_row_slice(&r.concat());
        assert_eq!(rotation(0), Some(Matrix3::identity()));
        assert_eq!(
            rotation(2),
            Some(m([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
        );
        assert_eq!(
            rotation(4),
            Some(m([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]))
        );
        assert_eq!(
            rotation(8),
            Some(m([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]))
        );
        assert_eq!(
            rotation(12),
            Some(m([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]))
        );
        assert_eq!(rotation(16), None);
        assert_eq!(rotation(-1), None);
    }
}
