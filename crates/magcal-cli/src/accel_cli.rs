//! `magcal calibrate --sensor accel`: accelerometer calibration from static
//! poses ([`magcal_core::accel_cal`]), its report and its JSON document
//! (schema `magcal.accel_calibration/1`), `--accel-cal` for the
//! magnetometer, and `magcal export` of an accelerometer calibration.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use anyhow::{Context as _, Result};
use magcal_core::accel_cal::{AccelCalibration, AccelModel, PoseOptions, calibrate_accel};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::cli::CalibrateArgs;
use crate::csv_input::Samples;

/// The schema of [`AccelDoc`].
pub const ACCEL_SCHEMA: &str = "magcal.accel_calibration/1";

/// One static pose in [`AccelDoc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseDoc {
    /// Index of its first sample (in the samples read: for a log.bin, the
    /// reduced blocks).
    pub start: usize,
    /// Samples in it.
    pub len: usize,
    /// Mean raw reading.
    pub mean: [f64; 3],
    /// Standard deviation of each axis.
    pub std: [f64; 3],
    /// Index of its distinct orientation.
    pub orientation: usize,
    /// The face its dominant axis names (e.g. "+z up (az ≈ +g)") and the
    /// angle to that axis, degrees.
    pub face: String,
    /// Angle between the reading and that axis, degrees.
    pub face_angle_deg: f64,
    /// Residual after the fit, in the accelerometer's unit.
    pub residual: f64,
}

/// The JSON document of an accelerometer calibration:
/// `a_c = matrix · (a − offset)`, `|a_c| = gravity` at rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccelDoc {
    /// [`ACCEL_SCHEMA`].
    pub schema: String,
    /// The input file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// diagonal, symmetric or six_face.
    pub model: AccelModel,
    /// Which models the poses support, in words.
    pub supported: String,
    /// Gravity in the accelerometer's unit.
    pub gravity: f64,
    /// The offset `b`, subtracted.
    pub offset: [f64; 3],
    /// The correction `C`, rows.
    pub matrix: [[f64; 3]; 3],
    /// σ of the offset.
    pub offset_sigma: [f64; 3],
    /// σ of each entry of `C` (0 where the model fixes it).
    pub matrix_sigma: [[f64; 3]; 3],
    /// Accelerometer noise used (one sample, one axis).
    pub noise: f64,
    /// Distinct orientations.
    pub orientations: usize,
    /// Equations minus parameters (0: nothing left to judge the fit).
    pub dof: usize,
    /// RMS pose residual.
    pub residual_rms: f64,
    /// χ² per degree of freedom (null without one).
    pub chi2_per_dof: Option<f64>,
    /// The static poses.
    pub poses: Vec<PoseDoc>,
    /// Warnings.
    pub warnings: Vec<String>,
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)]))
}

impl AccelDoc {
    /// From the core's result.
    pub fn from_calibration(cal: &AccelCalibration, source: Option<String>) -> Self {
        AccelDoc {
            schema: ACCEL_SCHEMA.into(),
            source,
            model: cal.model,
            supported: cal.supported.clone(),
            gravity: cal.gravity,
            offset: cal.offset.into(),
            matrix: rows(&cal.matrix),
            offset_sigma: cal.offset_sigma.into(),
            matrix_sigma: rows(&cal.matrix_sigma),
            noise: cal.noise,
            orientations: cal.orientations,
            dof: cal.dof,
            residual_rms: cal.residual_rms,
            chi2_per_dof: cal.chi2_per_dof,
            poses: cal
                .poses
                .iter()
                .map(|p| {
                    let (f, ang) = magcal_core::accel_cal::face_of(&p.mean);
                    PoseDoc {
                        start: p.start,
                        len: p.len,
                        mean: p.mean,
                        std: p.std,
                        orientation: p.orientation,
                        face: magcal_core::accel_cal::FACES[f].into(),
                        face_angle_deg: ang,
                        residual: p.residual,
                    }
                })
                .collect(),
            warnings: cal.warnings.clone(),
        }
    }

    /// Back to the core's type (the poses' residuals and faces are kept
    /// as written).
    pub fn to_calibration(&self) -> AccelCalibration {
        let m = |r: &[[f64; 3]; 3]| Matrix3::from_fn(|i, j| r[i][j]);
        AccelCalibration {
            model: self.model,
            offset: Vector3::from(self.offset),
            matrix: m(&self.matrix),
            offset_sigma: Vector3::from(self.offset_sigma),
            matrix_sigma: m(&self.matrix_sigma),
            gravity: self.gravity,
            noise: self.noise,
            poses: self
                .poses
                .iter()
                .map(|p| magcal_core::accel_cal::Pose {
                    start: p.start,
                    len: p.len,
                    mean: p.mean,
                    std: p.std,
                    orientation: p.orientation,
                    residual: p.residual,
                })
                .collect(),
            orientations: self.orientations,
            dof: self.dof,
            residual_rms: self.residual_rms,
            chi2_per_dof: self.chi2_per_dof,
            supported: self.supported.clone(),
            warnings: self.warnings.clone(),
        }
    }
}

/// `true` when the JSON text is an accelerometer calibration.
pub fn is_accel_doc(text: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| {
            v.get("schema")
                .and_then(|s| s.as_str())
                .map(|s| s == ACCEL_SCHEMA)
        })
        .unwrap_or(false)
}

/// Reads a `magcal.accel_calibration/1` document.
///
/// # Errors
/// An unreadable file or another document (exit 2).
pub fn read_accel_calibration(path: &Path) -> Result<AccelCalibration> {
    let text = fs::read_to_string(path)
        .with_context(|| format!("cannot read accelerometer calibration {}", path.display()))?;
    anyhow::ensure!(
        is_accel_doc(&text),
        "{} is not an accelerometer calibration (schema {ACCEL_SCHEMA}, written by `magcal calibrate --sensor accel --json`)",
        path.display()
    );
    let doc: AccelDoc = serde_json::from_str(&text)
        .with_context(|| format!("reading accelerometer calibration {}", path.display()))?;
    let cal = doc.to_calibration();
    anyhow::ensure!(
        cal.offset
            .iter()
            .chain(cal.matrix.iter())
            .all(|v| v.is_finite())
            && cal.matrix.determinant().abs() > 0.0,
        "{}: the accelerometer correction is not finite or is singular",
        path.display()
    );
    Ok(cal)
}

/// Corrects the accelerometer column of `samples` in place
/// (`--accel-cal`).
///
/// # Errors
/// The samples have no accelerometer column (exit 2).
pub fn correct_accel(samples: &mut Samples, cal: &AccelCalibration, path: &Path) -> Result<()> {
    let accel = samples.accel.as_mut().with_context(|| {
        format!(
            "--accel-cal was given but {} has no accelerometer readings (ax, ay, az)",
            path.display()
        )
    })?;
    for a in accel.iter_mut() {
        *a = cal.apply(a);
    }
    // A calibration in another unit (m/s² on readings in g) would be
    // silently wrong: the corrected readings must be about `gravity`.
    let mut norms: Vec<f64> = accel.iter().map(|a| Vector3::from(*a).norm()).collect();
    norms.sort_by(f64::total_cmp);
    if let Some(&med) = norms.get(norms.len() / 2) {
        anyhow::ensure!(
            (med / cal.gravity - 1.0).abs() <= 0.3,
            "the accelerometer calibration (gravity {}) does not fit the readings of {}: their median |a| after correction is {med:.4} — the calibration is for another unit or another sensor",
            cal.gravity,
            path.display()
        );
    }
    Ok(())
}

/// The pose options of `calibrate --sensor accel`.
pub fn pose_options(args: &CalibrateArgs) -> Result<PoseOptions> {
    let model = AccelModel::parse(&args.accel_model)?;
    Ok(PoseOptions {
        model,
        gravity: args.gravity,
        noise: args.accel_noise,
        window: args.pose_window,
        gyro_to_rad: args.gyro_unit.map(|u| match u {
            crate::cli::GyroUnitArg::RadPerS => 1.0,
            crate::cli::GyroUnitArg::DegPerS => std::f64::consts::PI / 180.0,
        }),
        ..PoseOptions::default()
    })
}

/// The human report.
pub fn render(cal: &AccelCalibration, source: &str) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "magcal accelerometer calibration of {source}");
    let _ = writeln!(
        t,
        "  {} static poses, {} distinct orientations (noise {:.3e}, gravity {})",
        cal.poses.len(),
        cal.orientations,
        cal.noise,
        cal.gravity
    );
    let _ = writeln!(t, "  the poses support: {}", cal.supported);
    let _ = writeln!(
        t,
        "  model fitted: {}  (a_c = C (a - b))",
        cal.model.as_str()
    );
    let _ = writeln!(t, "  offset b        σ");
    for i in 0..3 {
        let _ = writeln!(
            t,
            "    {}  {:+.6}  {:.2e}",
            ["x", "y", "z"][i],
            cal.offset[i],
            cal.offset_sigma[i]
        );
    }
    let _ = writeln!(t, "  matrix C (σ)");
    for i in 0..3 {
        let row: Vec<String> = (0..3)
            .map(|j| {
                format!(
                    "{:+.6} ({:.1e})",
                    cal.matrix[(i, j)],
                    cal.matrix_sigma[(i, j)]
                )
            })
            .collect();
        let _ = writeln!(t, "    {}", row.join("  "));
    }
    match cal.chi2_per_dof {
        Some(c) => {
            let _ = writeln!(
                t,
                "  residual RMS {:.3e} over {} degrees of freedom (χ²/dof {:.2})",
                cal.residual_rms, cal.dof, c
            );
        }
        None => {
            let _ = writeln!(
                t,
                "  residual RMS {:.3e}: no degree of freedom, nothing is left to judge the fit",
                cal.residual_rms
            );
        }
    }
    let _ = writeln!(t, "  poses (face, samples, residual):");
    for (k, p) in cal.poses.iter().enumerate() {
        let (f, ang) = magcal_core::accel_cal::face_of(&p.mean);
        let _ = writeln!(
            t,
            "    #{:<3} from {:>7}  {:>6} samples  {} ({:.0}° off)  orientation {}  residual {:+.3e}",
            k,
            p.start,
            p.len,
            magcal_core::accel_cal::FACES[f],
            ang,
            p.orientation,
            p.residual
        );
    }
    for w in &cal.warnings {
        let _ = writeln!(t, "  warning: {w}");
    }
    t
}

/// `magcal calibrate --sensor accel` for one file: the report and the
/// document.
///
/// # Errors
/// Unreadable input, no accelerometer column (exit 2), poses that do not
/// support a model (exit 1).
pub fn calibrate_file(
    path: &Path,
    samples: &Samples,
    args: &CalibrateArgs,
) -> Result<(String, AccelDoc)> {
    let accel = samples.accel.as_deref().with_context(|| {
        format!(
            "{} has no accelerometer readings (ax, ay, az): --sensor accel needs them",
            path.display()
        )
    })?;
    let opts = pose_options(args)?;
    let cal = calibrate_accel(accel, samples.gyro.as_deref(), &opts)
        .with_context(|| format!("cannot calibrate the accelerometer of {}", path.display()))?;
    let source = path.display().to_string();
    Ok((
        render(&cal, &source),
        AccelDoc::from_calibration(&cal, Some(source)),
    ))
}

/// `magcal export` of an accelerometer calibration (ardupilot or px4).
///
/// # Errors
/// Another target (exit 2), a calibration the firmware cannot hold.
pub fn export_text(
    cal: &AccelCalibration,
    to: crate::export_cli::ExportTo,
    slot: Option<u8>,
    device_id: Option<u32>,
) -> Result<String> {
    use crate::export_cli::ExportTo;
    use magcal_core::export::accel;
    Ok(match to {
        // ArduPilot numbers IMUs 1-3 here, as the compasses.
        ExportTo::Ardupilot => {
            let n = slot.unwrap_or(1);
            anyhow::ensure!(
                (1..=3).contains(&n),
                "ArduPilot accelerometers are 1-3, not {n}"
            );
            accel::ardupilot(cal, usize::from(n - 1))?
        }
        ExportTo::Px4 => accel::px4(cal, usize::from(slot.unwrap_or(0)), device_id)?,
        ExportTo::Json => crate::json::to_pretty(&serde_json::to_value(
            AccelDoc::from_calibration(cal, None),
        )?),
        other => anyhow::bail!(
            "an accelerometer calibration exports to ardupilot, px4 or json, not {other:?}"
        ),
    })
}
