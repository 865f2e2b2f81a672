//! `magcal export` and `magcal apply`: a calibration in each tool's own
//! convention ([`magcal_core::export`]), and a calibration applied to a
//! log (corrected field, tilt-compensated and true heading) as CSV.
//!
//! The clap argument types live here, beside what the commands do, so
//! that `cli.rs` only names them.

use std::fmt::Write as _;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use clap::{Args, ValueEnum};
use magcal_core::Calibration;
use magcal_core::export::{self, ArduPilotFirmware, ExportOptions, FieldUnit, Format};
use nalgebra::Vector3;

use crate::json::CalibrationDoc;

/// Export targets (`--to`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportTo {
    /// ArduPilot .param: COMPASS_OFS/DIA/ODI/SCALE and the orientation.
    Ardupilot,
    /// PX4 / QGroundControl .params: CAL_MAGn_*.
    Px4,
    /// MATLAB code: A, b, expmfs for C = (D - b) * A.
    Matlab,
    /// C header: static const float arrays.
    CHeader,
    /// The magcal.calibration/1 JSON document.
    Json,
}

impl ExportTo {
    /// The core's format.
    pub fn format(self) -> Format {
        match self {
            ExportTo::Ardupilot => Format::ArduPilot,
            ExportTo::Px4 => Format::Px4,
            ExportTo::Matlab => Format::Matlab,
            ExportTo::CHeader => Format::CHeader,
            ExportTo::Json => Format::Json,
        }
    }
}

/// Arguments of `magcal export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The calibration: a JSON written by `magcal calibrate --json`.
    #[arg(value_name = "cal.json")]
    pub calibration: PathBuf,

    /// The tool to export for.
    #[arg(long, value_enum)]
    pub to: ExportTo,

    /// The compass in the tool's own numbering: ArduPilot 1-3 (default 1),
    /// PX4 slot 0-3 (default 0).
    #[arg(long, value_name = "N")]
    pub compass: Option<u8>,

    /// ArduPilot firmware version: 4.2 or later writes COMPASS_ORIENTn =
    /// 101/102 with CUST_ROTn_*, 4.1 or earlier COMPASS_ORIENTn = 100 with
    /// COMPASS_CUS_*.
    #[arg(long, value_name = "VERSION", default_value = "4.2", value_parser = parse_firmware)]
    pub firmware: ArduPilotFirmware,

    /// ArduPilot 4.2+: the custom-rotation slot (1 or 2), shared by
    /// AHRS_ORIENTATION and every compass.
    #[arg(long, value_name = "1|2", default_value_t = 1)]
    pub custom_slot: u8,

    /// The unit of the calibration's input (a log.bin is in gauss).
    #[arg(long, value_name = "gauss|mgauss|uT|nT", default_value = "gauss", value_parser = parse_unit)]
    pub units: FieldUnit,

    /// The compass is the board's internal one: its rotation cannot be
    /// carried (the file says what that costs in heading).
    #[arg(long)]
    pub internal: bool,

    /// PX4: the magnetometer's device id, written as CAL_MAGn_ID.
    #[arg(long, value_name = "ID")]
    pub device_id: Option<u32>,

    /// Inclination (dip) for the heading costs, degrees (default: the
    /// calibration's estimate, else 60).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub inclination: Option<f64>,

    /// Write to FILE instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

fn parse_firmware(s: &str) -> Result<ArduPilotFirmware, String> {
    ArduPilotFirmware::parse(s).map_err(|e| e.to_string())
}

fn parse_unit(s: &str) -> Result<FieldUnit, String> {
    FieldUnit::parse(s).map_err(|e| e.to_string())
}

/// Reads a `magcal.calibration/1` document.
///
/// # Errors
/// An unreadable file or a document that is not a calibration (exit 2).
pub fn read_calibration(path: &Path) -> Result<Calibration> {
    let text = fs::read_to_string(path)
        .with_context(|| format!("cannot read calibration {}", path.display()))?;
    let doc = CalibrationDoc::from_json(&text)
        .with_context(|| format!("reading calibration {}", path.display()))?;
    doc.to_calibration()
        .with_context(|| format!("reading calibration {}", path.display()))
}

fn write_out(out: Option<&Path>, text: &str) -> Result<()> {
    match out {
        Some(p) if p.as_os_str() != "-" => {
            fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))
        }
        _ => {
            let mut so = std::io::stdout().lock();
            so.write_all(text.as_bytes())
                .and_then(|()| so.flush())
                .context("cannot write to stdout")
        }
    }
}

/// `magcal export`.
///
/// # Errors
/// [`magcal_core::export::ExportError`] (a mirrored correction for
/// ArduPilot or PX4: exit 1; a bad option: exit 2) or I/O.
pub fn export_cmd(args: &ExportArgs) -> Result<()> {
    if fs::read_to_string(&args.calibration).is_ok_and(|t| crate::accel_cli::is_accel_doc(&t)) {
        let cal = crate::accel_cli::read_accel_calibration(&args.calibration)?;
        let text = crate::accel_cli::export_text(&cal, args.to, args.compass, args.device_id)
            .with_context(|| format!("exporting {}", args.calibration.display()))?;
        return write_out(args.out.as_deref(), &text);
    }
    let cal = read_calibration(&args.calibration)?;
    let opts = ExportOptions {
        compass: args.compass,
        firmware: args.firmware,
        custom_rotation_slot: args.custom_slot,
        units: args.units,
        internal: args.internal,
        device_id: args.device_id,
        inclination_deg: args.inclination,
    };
    let e = export::export(&cal, args.to.format(), &opts).with_context(|| {
        format!(
            "exporting {} for {}",
            args.calibration.display(),
            args.to.format()
        )
    })?;
    for d in &e.dropped {
        eprintln!(
            "magcal: {} cannot carry {} ({:.4} deg): up to {:.4} deg of heading over a level turn, {:.4} deg over all attitudes (inclination {:.1} deg)",
            e.format,
            d.what,
            d.angle_deg,
            d.cost.level_turn_deg,
            d.cost.all_attitudes_deg,
            d.cost.inclination_deg
        );
    }
    write_out(args.out.as_deref(), &e.text)
}

/// Arguments of `magcal apply`.
#[derive(Debug, Args)]
pub struct ApplyArgs {
    /// The calibration: a JSON written by `magcal calibrate --json`.
    #[arg(value_name = "cal.json")]
    pub calibration: PathBuf,

    /// The log to correct: a log.bin or a CSV (mx,my,mz; t and ax,ay,az
    /// optional), detected from the first bytes.
    #[arg(value_name = "IN")]
    pub input: PathBuf,

    /// Magnetic declination, degrees east: adds a true_heading_deg column.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub declination: Option<f64>,

    /// Where the log was recorded, LAT,LON[,ALT_M]: the declination from
    /// the World Magnetic Model (adds true_heading_deg). Without it (and
    /// without --declination) a flight log's GPS fix, else the
    /// calibration's own earth_field, is used.
    #[arg(long, value_name = "LAT,LON[,ALT_M]", allow_hyphen_values = true)]
    pub location: Option<String>,

    /// The date for the model, YYYY-MM-DD (default: the log's own, else
    /// today).
    #[arg(long, value_name = "YYYY-MM-DD")]
    pub date: Option<String>,

    /// Write the CSV to FILE instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Tilt-compensated heading (radians, `[0, 2π)`) from the corrected field
/// `m` and the accelerometer `f` (specific force: reads +1 g up at rest),
/// both in the body frame (x forward, y right, z down); `None` when the
/// accelerometer reads zero or the field is vertical.
///
/// The earth axes in body coordinates are `D = −f/|f|`, `E = D × m`
/// (normalised), `N = E × D`; the heading of body x is `atan2(E_x, N_x)`.
///
/// # Examples
/// ```
/// use nalgebra::Vector3;
/// // level, facing east: the horizontal field points to the body's left
/// let h = magcal_cli::export_cli::tilt_heading(&Vector3::new(0.0, -0.2, 0.45), &Vector3::new(0.0, 0.0, -1.0)).unwrap();
/// assert!((h.to_degrees() - 90.0).abs() < 1e-9);
/// ```
pub fn tilt_heading(m: &Vector3<f64>, f: &Vector3<f64>) -> Option<f64> {
    let fnorm = f.norm();
    if !(fnorm > 0.0) {
        return None;
    }
    let d = -f / fnorm;
    let e = d.cross(m);
    if !(e.norm() > 1e-12 * m.norm().max(1e-300)) {
        return None;
    }
    let e = e.normalize();
    let n = e.cross(&d);
    Some(e.x.atan2(n.x).rem_euclid(std::f64::consts::TAU))
}

/// `magcal apply`: writes CSV with `t` (when the input has it), the raw
/// `mx,my,mz`, the corrected `mcx,mcy,mcz`, and with an accelerometer
/// `heading_deg` (tilt-compensated, magnetic, `[0, 360)`) and with
/// `--declination` `true_heading_deg`.
///
/// # Errors
/// An unreadable calibration or input (exit 2).
pub fn apply_cmd(args: &ApplyArgs) -> Result<()> {
    let cal = read_calibration(&args.calibration)?;
    if let Some(d) = args.declination {
        anyhow::ensure!(
            d.is_finite() && d.abs() <= 180.0,
            "--declination {d}: give degrees east between -180 and 180"
        );
    }
    let (mut samples, rec) = read_all_with_recording(&args.input)?;
    let declination = match args.declination {
        Some(d) => Some(d),
        None => match crate::conventions_cli::model_for(
            args.location.as_deref(),
            args.date.as_deref(),
            &rec,
        )? {
            Some((Ok(f), _, _)) => {
                eprintln!(
                    "magcal apply: declination {:+.2} deg ({} at {:.4}, {:.4}, {}; 1 sigma {:.2} deg)",
                    f.declination_deg,
                    f.model,
                    f.location.latitude_deg,
                    f.location.longitude_deg,
                    f.date,
                    f.declination_sigma_deg
                );
                Some(f.declination_deg)
            }
            Some((Err(why), _, _)) => {
                eprintln!("magcal apply: {why}: no true heading");
                None
            }
            None => cal
                .earth_field
                .as_ref()
                .and_then(|e| e.expected.as_ref())
                .map(|f| f.declination_deg),
        },
    };
    // An accelerometer that reports gravity (as settled by the
    // calibration) reads the opposite of the specific force.
    if cal
        .conventions
        .as_ref()
        .and_then(|c| c.accel_convention)
        .is_some_and(|a| a == magcal_core::conventions::AccelConvention::Gravity)
        && let Some(a) = samples.accel.as_mut()
    {
        a.iter_mut().for_each(|v| *v = v.map(|c| -c));
    }
    let text = apply_csv(&cal, &samples, declination);
    write_out(args.out.as_deref(), &text)
}

/// Reads every sample of a log.bin, CSV or flight log (no block
/// reduction), with what it tells about place and date.
///
/// # Errors
/// The readers' errors, with the path.
pub fn read_all_with_recording(
    path: &Path,
) -> Result<(crate::csv_input::Samples, crate::conventions_cli::Recording)> {
    let is_log = crate::log_input::is_log_file(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    if is_log {
        let l = crate::log_input::read_path(path)
            .with_context(|| format!("reading {}", path.display()))?;
        let rec = crate::conventions_cli::Recording::from_log_header(&l.header);
        return Ok((l.samples, rec));
    }
    Ok(
        match magcal_io::input::read_for_calibration(path)
            .with_context(|| format!("reading {}", path.display()))?
        {
            magcal_io::input::CalibrationInput::Flight(f) => {
                let rec = crate::conventions_cli::Recording::from_flight(&f);
                (f.samples, rec)
            }
            magcal_io::input::CalibrationInput::Csv(s) => (s, Default::default()),
            magcal_io::input::CalibrationInput::Log(l) => {
                let rec = crate::conventions_cli::Recording::from_log_header(&l.header);
                (l.samples, rec)
            }
        },
    )
}

/// Reads every sample of a log.bin or CSV (no block reduction).
///
/// # Errors
/// The readers' errors, with the path.
pub fn read_all(path: &Path) -> Result<crate::csv_input::Samples> {
    let is_log = crate::log_input::is_log_file(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    Ok(if is_log {
        crate::log_input::read_path(path)
            .with_context(|| format!("reading {}", path.display()))?
            .samples
    } else {
        crate::csv_input::read_path(path).with_context(|| format!("reading {}", path.display()))?
    })
}

/// The CSV of [`apply_cmd`] for already read samples.
pub fn apply_csv(
    cal: &Calibration,
    samples: &crate::csv_input::Samples,
    declination_deg: Option<f64>,
) -> String {
    let mut out = String::new();
    let has_t = samples.time.is_some();
    let accel = samples.accel.as_ref();
    let mut header: Vec<&str> = Vec::new();
    if has_t {
        header.push("t");
    }
    header.extend(["mx", "my", "mz", "mcx", "mcy", "mcz"]);
    if accel.is_some() {
        header.push("heading_deg");
        if declination_deg.is_some() {
            header.push("true_heading_deg");
        }
    }
    let _ = writeln!(
        out,
        "# magcal apply: mc = T * (m - x0), method {}",
        cal.method
    );
    if accel.is_none() {
        let _ = writeln!(
            out,
            "# no accelerometer in the input: no heading (a level heading would be wrong when tilted)"
        );
    }
    out.push_str(&header.join(","));
    out.push('\n');
    for (i, m) in samples.mag.iter().enumerate() {
        let mc = cal.apply(*m);
        let mut row: Vec<String> = Vec::new();
        if let Some(t) = &samples.time {
            row.push(format!("{:.6}", t[i]));
        }
        row.extend(m.iter().map(|v| format!("{v}")));
        row.extend(mc.iter().map(|v| format!("{v:.9}")));
        if let Some(a) = accel {
            match tilt_heading(&Vector3::from(mc), &Vector3::from(a[i])) {
                Some(h) => {
                    let hd = h.to_degrees();
                    row.push(format!("{hd:.4}"));
                    if let Some(d) = declination_deg {
                        row.push(format!("{:.4}", (hd + d).rem_euclid(360.0)));
                    }
                }
                None => {
                    row.push(String::new());
                    if declination_deg.is_some() {
                        row.push(String::new());
                    }
                }
            }
        }
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}
