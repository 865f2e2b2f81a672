//! PX4 / QGroundControl parameter file (`.params`: vehicle id, component
//! id, name, value, type — tab-separated).
//!
//! PX4 corrects a magnetometer in `calibration::Magnetometer::Correct()`
//! (`src/lib/sensor_calibration/Magnetometer.hpp`):
//! `m = R · (S · (x − OFF))`, gauss, with `OFF = CAL_MAGn_{X,Y,Z}OFF`
//! (offsets are *subtracted*), the symmetric `S` of diagonal
//! `CAL_MAGn_{X,Y,Z}SCALE` and off-diagonal `CAL_MAGn_{X,Y,Z}ODIAG`
//! (`S01, S02, S12`), and `R` the enumerated rotation `CAL_MAGn_ROT`
//! (external sensors; an internal one has `CAL_MAGn_ROT = −1` and follows
//! `SENS_BOARD_ROT`). The slot `n` is the one whose `CAL_MAGn_ID` is the
//! sensor's device id.
//!
//! magcal's `T` is written through the right polar decomposition
//! `T = R · S`: `S` exactly, `R` as the nearest of PX4's enumerated
//! rotations `R_e`. The rest, `R_e · Rᵀ` (a small misalignment, which no
//! enumerated rotation carries), is dropped and its heading cost stated.

use nalgebra::Matrix3;

use super::{
    Dropped, Export, ExportError, ExportOptions, Format, dropped, f32_text, left_polar,
    push_note_lines, refuse_mirrored,
};
use crate::Calibration;

/// PX4's enumerated rotations (`enum Rotation`, `rot_lookup[]` of
/// `src/lib/conversion/rotation.h`): `(name, roll, pitch, yaw)` in degrees;
/// the index is the `CAL_MAGn_ROT` value; the matrix is the Euler 321
/// `Dcmf(Eulerf(roll, pitch, yaw))`.
pub const ROTATIONS: [(&str, u16, u16, u16); 48] = [
    ("NONE", 0, 0, 0),
    ("YAW_45", 0, 0, 45),
    ("YAW_90", 0, 0, 90),
    ("YAW_135", 0, 0, 135),
    ("YAW_180", 0, 0, 180),
    ("YAW_225", 0, 0, 225),
    ("YAW_270", 0, 0, 270),
    ("YAW_315", 0, 0, 315),
    ("ROLL_180", 180, 0, 0),
    ("ROLL_180_YAW_45", 180, 0, 45),
    ("ROLL_180_YAW_90", 180, 0, 90),
    ("ROLL_180_YAW_135", 180, 0, 135),
    ("PITCH_180", 0, 180, 0),
    ("ROLL_180_YAW_225", 180, 0, 225),
    ("ROLL_180_YAW_270", 180, 0, 270),
    ("ROLL_180_YAW_315", 180, 0, 315),
    ("ROLL_90", 90, 0, 0),
    ("ROLL_90_YAW_45", 90, 0, 45),
    ("ROLL_90_YAW_90", 90, 0, 90),
    ("ROLL_90_YAW_135", 90, 0, 135),
    ("ROLL_270", 270, 0, 0),
    ("ROLL_270_YAW_45", 270, 0, 45),
    ("ROLL_270_YAW_90", 270, 0, 90),
    ("ROLL_270_YAW_135", 270, 0, 135),
    ("PITCH_90", 0, 90, 0),
    ("PITCH_270", 0, 270, 0),
    ("PITCH_180_YAW_90", 0, 180, 90),
    ("PITCH_180_YAW_270", 0, 180, 270),
    ("ROLL_90_PITCH_90", 90, 90, 0),
    ("ROLL_180_PITCH_90", 180, 90, 0),
    ("ROLL_270_PITCH_90", 270, 90, 0),
    ("ROLL_90_PITCH_180", 90, 180, 0),
    ("ROLL_270_PITCH_180", 270, 180, 0),
    ("ROLL_90_PITCH_270", 90, 270, 0),
    ("ROLL_180_PITCH_270", 180, 270, 0),
    ("ROLL_270_PITCH_270", 270, 270, 0),
    ("ROLL_90_PITCH_180_YAW_90", 90, 180, 90),
    ("ROLL_90_YAW_270", 90, 0, 270),
    ("ROLL_90_PITCH_68_YAW_293", 90, 68, 293),
    ("PITCH_315", 0, 315, 0),
    ("ROLL_90_PITCH_315", 90, 315, 0),
    ("ROLL_270_YAW_180", 270, 0, 180),
    ("ROLL_270_YAW_270", 270, 0, 270),
    ("PITCH_90_YAW_180", 0, 90, 180),
    ("PITCH_9_YAW_180", 0, 9, 180),
    ("PITCH_45", 0, 45, 0),
    ("ROLL_270_YAW_225", 270, 0, 225),
    ("ROLL_270_YAW_315", 270, 0, 315),
];

/// The matrix of PX4 rotation `index` (see [`ROTATIONS`]).
///
/// # Panics
/// If `index` is not below `ROTATIONS.len()`.
pub fn rotation_matrix(index: usize) -> Matrix3<f64> {
    let (_, r, p, y) = ROTATIONS[index];
    crate::geometry::rotation_from_angles([r, p, y].map(|d| f64::from(d).to_radians()))
}

/// The enumerated rotation nearest to `r` (largest `trace(R_eᵀ · r)`).
pub fn nearest_rotation(r: &Matrix3<f64>) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for i in 0..ROTATIONS.len() {
        // ROLL_90_PITCH_68_YAW_293 is an approximate board rotation: never
        // the nearest by accident of rounding.
        let score = (rotation_matrix(i).transpose() * r).trace();
        if score > best.1 + 1e-12 {
            best = (i, score);
        }
    }
    best.0
}

/// The parameter values of one slot, before formatting.
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Params {
    /// `(name, value, MAVLink type: 6 = INT32, 9 = REAL32)` in file order.
    pub values: Vec<(String, f64, u8)>,
    /// What was dropped.
    pub dropped: Vec<Dropped>,
    /// Remarks (written as comments).
    pub notes: Vec<String>,
}

/// The parameters for `cal` (see the module doc).
///
/// # Errors
/// [`ExportError::Mirrored`] when `det T < 0`,
/// [`ExportError::InvalidArgument`] for a slot outside 0–3.
pub fn params(cal: &Calibration, opts: &ExportOptions) -> Result<Px4Params, ExportError> {
    refuse_mirrored(cal, "PX4")?;
    let n = opts.compass.unwrap_or(0);
    if n > 3 {
        return Err(ExportError::InvalidArgument(format!(
            "PX4 has magnetometer calibration slots CAL_MAG0 to CAL_MAG3, not {n}: use --compass 0 to 3"
        )));
    }
    let k = opts.units.in_gauss();
    let (p, r) = left_polar(&cal.matrix);
    let s = r.transpose() * p * r;
    let s = (s + s.transpose()) * 0.5;
    let inc = opts.inclination(cal);
    let mut notes = Vec::new();
    let mut dropped_parts = Vec::new();
    let rot_value: f64;
    if opts.internal {
        rot_value = -1.0;
        if crate::geometry::rotation_angle(&r) > 1e-12 {
            dropped_parts.push(dropped(
                "the rotation R of T = R·S (misalignment of the magnetometer to the board): an internal magnetometer has CAL_MAGn_ROT = -1 and follows SENS_BOARD_ROT".into(),
                r.transpose(),
                inc.0,
            ));
        }
    } else {
        let e = nearest_rotation(&r);
        rot_value = e as f64;
        let d = rotation_matrix(e) * r.transpose();
        if crate::geometry::rotation_angle(&d) > 1e-12 {
            dropped_parts.push(dropped(
                format!(
                    "the rotation R of T = R·S beyond the nearest enumerated rotation ROTATION_{} ({e}): PX4 carries a rotation only as one of its enumerated rotations, a small rotation cannot be carried",
                    ROTATIONS[e].0
                ),
                d,
                inc.0,
            ));
        }
    }
    let x0 = cal.offset * k;
    let mut values: Vec<(String, f64, u8)> = Vec::new();
    match opts.device_id {
        Some(id) => values.push((format!("CAL_MAG{n}_ID"), f64::from(id), 6)),
        None => notes.push(format!(
            "no --device-id given: CAL_MAG{n}_ID is not written; PX4 applies slot {n} only to the sensor whose device id CAL_MAG{n}_ID already holds"
        )),
    }
    for (i, a) in ["X", "Y", "Z"].iter().enumerate() {
        values.push((format!("CAL_MAG{n}_{a}OFF"), x0[i], 9));
    }
    for (i, a) in ["X", "Y", "Z"].iter().enumerate() {
        values.push((format!("CAL_MAG{n}_{a}SCALE"), s[(i, i)], 9));
    }
    for (a, (i, j)) in ["X", "Y", "Z"].iter().zip([(0, 1), (0, 2), (1, 2)]) {
        values.push((format!("CAL_MAG{n}_{a}ODIAG"), s[(i, j)], 9));
    }
    values.push((format!("CAL_MAG{n}_ROT"), rot_value, 6));
    if !opts.internal {
        notes.push(
            "CAL_MAGn_ROT is used for an external magnetometer only: export an internal one with --internal (CAL_MAGn_ROT = -1, rotation dropped)".into(),
        );
    }
    Ok(Px4Params {
        values,
        dropped: dropped_parts,
        notes,
    })
}

/// The `.params` file (see the module doc).
///
/// # Errors
/// As [`params`].
pub fn export(cal: &Calibration, opts: &ExportOptions) -> Result<Export, ExportError> {
    let p = params(cal, opts)?;
    let n = opts.compass.unwrap_or(0);
    let kind = if opts.internal {
        "internal"
    } else {
        "external"
    };
    let mut t = String::new();
    t.push_str(&format!(
        "# magcal calibration for PX4, CAL_MAG{n} ({kind}); method {}\n",
        cal.method
    ));
    t.push_str("# PX4 calibration::Magnetometer::Correct(): m = R * (S * (x - OFF)), gauss,\n");
    t.push_str("#   S = [[XSCALE, XODIAG, YODIAG], [XODIAG, YSCALE, ZODIAG], [YODIAG, ZODIAG, ZSCALE]], R = CAL_MAGn_ROT.\n");
    t.push_str(&format!(
        "# magcal: x_c = T * (x - x0) = R * S * (x - x0), input in {}: OFF = x0 (offsets are subtracted).\n",
        opts.units.as_str()
    ));
    push_note_lines(&mut t, &p.notes, &p.dropped, opts.inclination(cal));
    t.push_str("#\n# Vehicle-Id Component-Id Name Value Type\n");
    for (name, v, ty) in &p.values {
        let value = if *ty == 6 {
            format!("{}", *v as i64)
        } else {
            f32_text(*v)
        };
        t.push_str(&format!("1\t1\t{name}\t{value}\t{ty}\n"));
    }
    Ok(Export {
        format: Format::Px4,
        text: t,
        dropped: p.dropped,
        notes: p.notes,
    })
}
