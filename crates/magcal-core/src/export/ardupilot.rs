//! ArduPilot `.param` (`NAME,VALUE` lines, loadable by Mission Planner,
//! MAVProxy and pymavlink's `mavparm`).
//!
//! ArduPilot corrects a compass in two stages (`AP_Compass_Backend`,
//! `libraries/AP_Compass/AP_Compass_Backend.cpp`):
//!
//! 1. `rotate_field`: the field as the driver delivers it is rotated by the
//!    compass orientation — for an **external** compass `COMPASS_ORIENTn`
//!    (an enumerated rotation, or a custom one: `100` = `COMPASS_CUS_ROLL/
//!    PIT/YAW` before 4.2, `101`/`102` = `CUST_ROT1_*`/`CUST_ROT2_*` since
//!    4.2, `m = from_euler(roll, pitch, yaw) · m`, Euler 321 in degrees); an
//!    **internal** compass ignores `COMPASS_ORIENTn` and follows the
//!    board's `AHRS_ORIENTATION` instead;
//! 2. `correct_field`: `m += OFS` (offsets are *added*), `m *= SCALE`
//!    (only when `1/1.5 ≤ SCALE ≤ 1.5`), `m = M · m` with the symmetric
//!    `M = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z,
//!    DIA_Z]]`; units milligauss.
//!
//! So `m = M · SCALE · (R · x + OFS)`. magcal's `x_c = T · (x − x0)` is
//! written through the left polar decomposition `T = P · R` (`P`
//! symmetric): `R` → the orientation, `OFS = −R · x0`, `SCALE · M = P`.
//! An internal compass cannot carry `R`: it gets the right decomposition
//! `T = R · S`, `OFS = −x0`, `SCALE · M = S`, and the file says what the
//! dropped `R` costs in heading.

use nalgebra::Matrix3;

use super::{
    ArduPilotFirmware, Dropped, Export, ExportError, ExportOptions, Format, dropped, f32_text,
    left_polar, push_note_lines, refuse_mirrored,
};
use crate::Calibration;

/// ArduPilot's `COMPASS_MAX_SCALE_FACTOR` (`COMPASS_MIN_SCALE_FACTOR` is
/// its inverse): a `COMPASS_SCALE` outside is ignored by `correct_field`.
pub const MAX_SCALE_FACTOR: f64 = 1.5;

/// ArduPilot's default `COMPASS_OFFS_MAX` (milligauss): longer offsets fail
/// the arming check.
pub const OFFSETS_MAX_DEFAULT: f64 = 1800.0;

/// A rotation smaller than this (radians) is written as `COMPASS_ORIENT = 0`.
const NO_ROTATION: f64 = 1e-12;

/// The parameter values of one compass, before formatting.
#[derive(Debug, Clone, PartialEq)]
pub struct ArduPilotParams {
    /// `(name, value)` in file order.
    pub values: Vec<(String, f64)>,
    /// What was dropped.
    pub dropped: Vec<Dropped>,
    /// Remarks (written as comments).
    pub notes: Vec<String>,
}

fn suffix(compass: u8) -> String {
    if compass == 1 {
        String::new()
    } else {
        compass.to_string()
    }
}

/// The parameters for `cal` (see the module doc).
///
/// # Errors
/// [`ExportError::Mirrored`] when `det T < 0`,
/// [`ExportError::InvalidArgument`] for a compass outside 1–3 or a
/// custom-rotation slot outside 1–2.
pub fn params(cal: &Calibration, opts: &ExportOptions) -> Result<ArduPilotParams, ExportError> {
    refuse_mirrored(cal, "ArduPilot")?;
    let n = opts.compass.unwrap_or(1);
    if !(1..=3).contains(&n) {
        return Err(ExportError::InvalidArgument(format!(
            "ArduPilot compass {n} does not exist: use --compass 1, 2 or 3"
        )));
    }
    let slot = opts.custom_rotation_slot;
    if !(1..=2).contains(&slot) {
        return Err(ExportError::InvalidArgument(format!(
            "ArduPilot has custom-rotation slots 1 and 2, not {slot}"
        )));
    }
    let sfx = suffix(n);
    let k = opts.units.in_gauss() * 1000.0; // input unit → milligauss
    let x0 = cal.offset * k;
    let (p, r) = left_polar(&cal.matrix);
    let inc = opts.inclination(cal);
    let mut notes = Vec::new();
    let mut dropped_parts = Vec::new();

    let (sym, ofs, rotation): (Matrix3<f64>, _, Option<Matrix3<f64>>) = if opts.internal {
        let s = r.transpose() * p * r;
        let s = (s + s.transpose()) * 0.5;
        if crate::geometry::rotation_angle(&r) > NO_ROTATION {
            dropped_parts.push(dropped(
                "the rotation R of T = P·R (misalignment of the compass to the body): an internal compass ignores COMPASS_ORIENT and follows AHRS_ORIENTATION, which rotates the IMU too".into(),
                r.transpose(),
                inc.0,
            ));
        }
        (s, -x0, None)
    } else {
        let rot = (crate::geometry::rotation_angle(&r) > NO_ROTATION).then_some(r);
        (p, -(r * x0), rot)
    };

    // SCALE · M = sym, with SCALE = cbrt(det) when ArduPilot accepts it.
    let det = sym.determinant();
    let mut scale = det.cbrt();
    if !(1.0 / MAX_SCALE_FACTOR..=MAX_SCALE_FACTOR).contains(&scale) {
        notes.push(format!(
            "the matrix scales the field by {scale:.4}, outside ArduPilot's COMPASS_SCALE range [{:.4}, {MAX_SCALE_FACTOR}]: it is carried by DIA/ODI and COMPASS_SCALE = 1",
            1.0 / MAX_SCALE_FACTOR
        ));
        scale = 1.0;
    }
    let m = sym / scale;

    let mut values: Vec<(String, f64)> = Vec::new();
    for (i, a) in ["X", "Y", "Z"].iter().enumerate() {
        values.push((format!("COMPASS_OFS{sfx}_{a}"), ofs[i]));
    }
    for (i, a) in ["X", "Y", "Z"].iter().enumerate() {
        values.push((format!("COMPASS_DIA{sfx}_{a}"), m[(i, i)]));
    }
    for (a, (i, j)) in ["X", "Y", "Z"].iter().zip([(0, 1), (0, 2), (1, 2)]) {
        values.push((format!("COMPASS_ODI{sfx}_{a}"), m[(i, j)]));
    }
    values.push((format!("COMPASS_SCALE{sfx}"), scale));

    if let Some(r) = rotation {
        let [roll, pitch, yaw] = crate::geometry::angles_from_rotation(&r);
        let back = crate::geometry::rotation_from_angles([roll, pitch, yaw]);
        if (back - r).norm() > 1e-9 {
            return Err(ExportError::InvalidArgument(format!(
                "the compass rotation is at pitch {:.3} deg, where ArduPilot's Euler angles are ambiguous: rotate the sensor axes in the driver instead",
                pitch.to_degrees()
            )));
        }
        let deg = [roll, pitch, yaw].map(f64::to_degrees);
        match opts.firmware {
            ArduPilotFirmware::V4_2 => {
                values.push((format!("COMPASS_ORIENT{sfx}"), 100.0 + f64::from(slot)));
                values.push(("CUST_ROT_ENABLE".into(), 1.0));
                for (name, v) in ["ROLL", "PITCH", "YAW"].iter().zip(deg) {
                    values.push((format!("CUST_ROT{slot}_{name}"), v));
                }
                notes.push(format!(
                    "custom rotation slot {slot} (CUST_ROT{slot}_*) is shared by AHRS_ORIENTATION and every COMPASS_ORIENTn that is {}: only two custom rotations exist on the vehicle; make sure no other user of slot {slot} needs another rotation (use --custom-slot {} otherwise)",
                    100 + slot,
                    3 - slot
                ));
            }
            ArduPilotFirmware::Legacy => {
                values.push((format!("COMPASS_ORIENT{sfx}"), 100.0));
                for (name, v) in ["ROLL", "PIT", "YAW"].iter().zip(deg) {
                    values.push((format!("COMPASS_CUS_{name}"), v));
                }
                notes.push(
                    "before 4.2 there is one custom compass rotation (COMPASS_CUS_*), shared by every external compass with COMPASS_ORIENTn = 100".into(),
                );
            }
        }
        notes.push(
            "COMPASS_ORIENTn replaces the orientation ArduPilot detected: x is the field as the driver delivers it (after its built-in rotation), as magcal saw it".into(),
        );
    } else if !opts.internal {
        values.push((format!("COMPASS_ORIENT{sfx}"), 0.0));
    }
    if !opts.internal {
        notes.push(
            "an internal compass ignores COMPASS_ORIENTn (it follows AHRS_ORIENTATION): export an internal compass with --internal, which drops the rotation and says what that costs".into(),
        );
    }
    if ofs.norm() > OFFSETS_MAX_DEFAULT {
        notes.push(format!(
            "the offsets are {:.0} mgauss long, over ArduPilot's default COMPASS_OFFS_MAX = {OFFSETS_MAX_DEFAULT}: arming fails unless COMPASS_OFFS_MAX is raised",
            ofs.norm()
        ));
    }
    Ok(ArduPilotParams {
        values,
        dropped: dropped_parts,
        notes,
    })
}

/// The `.param` file (see the module doc).
///
/// # Errors
/// As [`params`].
pub fn export(cal: &Calibration, opts: &ExportOptions) -> Result<Export, ExportError> {
    let p = params(cal, opts)?;
    let n = opts.compass.unwrap_or(1);
    let generation = match opts.firmware {
        ArduPilotFirmware::V4_2 => "4.2 and later",
        ArduPilotFirmware::Legacy => "4.1 and earlier",
    };
    let kind = if opts.internal {
        "internal"
    } else {
        "external"
    };
    let mut t = String::new();
    t.push_str(&format!(
        "# magcal calibration for ArduPilot ({generation}), compass {n} ({kind}); method {}\n",
        cal.method
    ));
    t.push_str(
        "# ArduPilot: rotate_field then correct_field: m = M * SCALE * (R * x + OFS), mgauss,\n",
    );
    t.push_str("#   R = COMPASS_ORIENT, M = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]].\n");
    t.push_str(&format!(
        "# magcal: x_c = T * (x - x0) = P * R * (x - x0), input in {}: OFS = -R * x0 (offsets are added), SCALE * M = P.\n",
        opts.units.as_str()
    ));
    push_note_lines(&mut t, &p.notes, &p.dropped, opts.inclination(cal));
    for (name, v) in &p.values {
        t.push_str(&format!("{name},{}\n", f32_text(*v)));
    }
    Ok(Export {
        format: Format::ArduPilot,
        text: t,
        dropped: p.dropped,
        notes: p.notes,
    })
}
