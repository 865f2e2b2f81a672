//! What each subcommand does, called by `main.rs`.
//!
//! Errors are [`anyhow::Error`]s with context added at the I/O boundaries;
//! [`exit_code`] turns one into the process exit code.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use magcal_core::methods::{Options, calibrate as core_calibrate};
use magcal_core::simulate::{Distortion, EarthField, SimConfig, Simulation, Truth, simulate};
use nalgebra::Vector3;

use crate::cli::{CalibrateArgs, SimulateArgs};
use crate::csv_input::{self, InputError};
use crate::device::correction::{RegisterError, device_correction};
use crate::json::{
    AdisDoc, CalibrationDoc, FieldDoc, ModelDoc, ReductionDoc, TRUTH_SCHEMA, TruthCheck, TruthDoc,
    to_pretty,
};
use crate::log_input::CalibrationInput;
use crate::report::{self, Context};
use crate::sim_output;

/// Exit code: success.
pub const EXIT_OK: u8 = 0;
/// Exit code: the data cannot be calibrated.
pub const EXIT_DATA: u8 = 1;
/// Exit code: a usage or I/O error.
pub const EXIT_USAGE: u8 = 2;
/// Exit code: an internal error (a caught panic — a bug, please report it).
pub const EXIT_INTERNAL: u8 = 3;

/// The line printed for a panic: `magcal: internal error (please report
/// it): <message> at <file>:<line>`.
pub fn internal_error_message(info: &std::panic::PanicHookInfo<'_>) -> String {
    let payload = info.payload();
    let msg = payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string());
    let at = info
        .location()
        .map(|l| format!(" at {}:{}", l.file(), l.line()))
        .unwrap_or_default();
    format!("magcal: internal error (please report it, with the command and the input): {msg}{at}")
}

/// An error and its causes on one line, `outer: cause: root`, leaving out
/// a cause whose text the line already holds (an I/O error quoted by the
/// message that wraps it is printed once, not twice).
///
/// # Examples
/// ```
/// use anyhow::Context as _;
/// let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory (os error 2)");
/// let err = Err::<(), _>(io).context("reading x.csv").unwrap_err();
/// assert_eq!(
///     magcal_cli::commands::render_error(&err),
///     "reading x.csv: No such file or directory (os error 2)"
/// );
/// let quoted = anyhow::anyhow!("cannot open x.csv: No such file or directory (os error 2)")
///     .context("reading input");
/// assert_eq!(
///     magcal_cli::commands::render_error(&quoted),
///     "reading input: cannot open x.csv: No such file or directory (os error 2)"
/// );
/// ```
pub fn render_error(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if text.is_empty() || out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// A device that failed a check, or could not be reached, as a plain
/// error (the driver's error is generic over the bus).
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct DeviceFailure {
    /// What happened.
    pub message: String,
    /// Whether the device failed a check (identity, read-back, flash):
    /// exit code 1. Otherwise it is an I/O failure: exit code 2.
    pub verification: bool,
}

impl DeviceFailure {
    /// From a driver error.
    pub fn from_device<E: std::error::Error + 'static>(
        e: crate::device::adis16480::DeviceError<E>,
    ) -> Self {
        DeviceFailure {
            verification: e.is_verification_failure(),
            message: e.to_string(),
        }
    }
}

/// The exit code for an error: [`EXIT_DATA`] when the data cannot be
/// calibrated (any [`magcal_core::Error`] except
/// [`magcal_core::Error::InvalidArgument`] — including
/// [`magcal_core::Error::DataCondition`] —, a non-finite magnetometer
/// reading in the file, a correction that does not fit the ADIS16480's
/// registers) or when the device fails a verification (wrong PROD_ID, a
/// register that does not read back, a failed flash update),
/// [`EXIT_USAGE`] for everything else (unreadable files, malformed CSV,
/// JSON or log.bin, invalid arguments, serial I/O errors, a disconnected
/// device).
///
/// # Examples
/// ```
/// use magcal_cli::commands::exit_code;
/// let data = anyhow::Error::new(magcal_core::Error::PlanarData { ratio: 1e-4 }).context("calibrating");
/// assert_eq!(exit_code(&data), 1);
/// assert_eq!(exit_code(&anyhow::anyhow!("cannot write")), 2);
/// ```
pub fn exit_code(err: &anyhow::Error) -> u8 {
    for cause in err.chain() {
        if let Some(e) = cause.downcast_ref::<magcal_core::Error>() {
            return match e {
                magcal_core::Error::InvalidArgument(_) => EXIT_USAGE,
                _ => EXIT_DATA,
            };
        }
        if let Some(e) = cause.downcast_ref::<InputError>() {
            return e.exit_code();
        }
        if let Some(crate::logfile::LogError::NoRecords { .. }) =
            cause.downcast_ref::<crate::logfile::LogError>()
        {
            return EXIT_DATA;
        }
        if let Some(e) = cause.downcast_ref::<magcal_io::Error>() {
            return e.exit_code();
        }
        if let Some(e) = cause.downcast_ref::<magcal_core::export::ExportError>() {
            return if e.is_data_error() {
                EXIT_DATA
            } else {
                EXIT_USAGE
            };
        }
        if cause.downcast_ref::<RegisterError>().is_some() {
            return EXIT_DATA;
        }
        if let Some(e) = cause.downcast_ref::<DeviceFailure>() {
            return if e.verification {
                EXIT_DATA
            } else {
                EXIT_USAGE
            };
        }
    }
    EXIT_USAGE
}

fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// The core's [`Truth`] for a truth document (enough of it for the
/// heading-error metric, which needs the distortion, offset and field).
pub fn truth_from_doc(doc: &TruthDoc) -> Truth {
    let field = EarthField {
        strength: doc.field.strength,
        inclination_deg: doc.field.inclination_deg,
        declination_deg: doc.field.declination_deg,
    };
    Truth {
        distortion: doc.distortion_matrix(),
        offset: Vector3::from(doc.offset),
        field,
        field_ned: field.ned(),
        misalignment: None,
        non_orthogonality: None,
        scales: None,
        body_field: Vec::new(),
        attitude: Vec::new(),
    }
}

/// Compares `(offset, matrix)` with a truth: rms and largest heading error
/// over a level full turn.
pub fn truth_check(
    truth: &Truth,
    offset: &Vector3<f64>,
    matrix: &nalgebra::Matrix3<f64>,
) -> TruthCheck {
    let errors = truth.heading_errors_deg(offset, matrix);
    let max = errors.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    TruthCheck {
        heading_error_deg: truth.heading_error_deg(offset, matrix),
        max_heading_error_deg: Some(max),
    }
}

fn read_calibration(path: &Path) -> Result<magcal_core::Calibration> {
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    CalibrationDoc::from_json(&text)
        .and_then(|d| d.to_calibration())
        .with_context(|| format!("reading {}", path.display()))
}

/// `magcal compare a.json b.json`: the two calibrations on the samples of
/// the first's model of the sensor (`magcal_core::compare`); the report on
/// stdout (stderr with `--json -`), the JSON if asked.
///
/// # Errors
/// An unreadable file or one that is not a calibration document, no
/// inclination (the first calibration has none and `--inclination` is
/// missing), a singular matrix.
pub fn compare(args: &crate::cli::CompareArgs) -> Result<()> {
    let a = read_calibration(&args.first)?;
    let b = read_calibration(&args.second)?;
    let own = a.quality.as_ref().and_then(|q| q.inclination_deg);
    let Some(incl) = own.or(args.inclination) else {
        anyhow::bail!(
            "{} has no inclination of its own: give the field's with --inclination DEG",
            args.first.display()
        );
    };
    let c = magcal_core::compare::compare(&a, &b, incl)
        .with_context(|| "cannot compare the calibrations".to_string())?;
    let opt = |v: Option<f64>| v.map_or("none".to_string(), |v| format!("{v:.4} deg"));
    let text = format!(
        "compare: {} (model of the sensor) vs {}\n\
         field: strength {:.6}, inclination {:.2} deg\n\
         heading over a level turn: max {:.4} deg, rms {:.4} deg\n\
         angle over all attitudes:  max {:.4} deg, rms {:.4} deg\n\
         combined uncertainty (1 sigma): {}\n\
         verdict: {}\n",
        args.first.display(),
        args.second.display(),
        c.field_strength,
        c.inclination_deg,
        c.heading_max_deg,
        c.heading_rms_deg,
        c.angle_max_deg,
        c.angle_rms_deg,
        opt(c.combined_uncertainty_deg),
        c.verdict
    );
    let json = to_pretty(&serde_json::to_value(&c)?);
    emit(&args.json, text.as_bytes(), json.as_bytes())
}

fn read_truth(path: &Path) -> Result<Truth> {
    let text = fs::read_to_string(path)
        .with_context(|| format!("cannot read truth file {}", path.display()))?;
    let doc = TruthDoc::from_json(&text)
        .with_context(|| format!("reading truth file {}", path.display()))?;
    Ok(truth_from_doc(&doc))
}

/// The samples of a calibration input (CSV, log.bin, flight log).
struct Loaded {
    recording: crate::conventions_cli::Recording,
    samples: csv_input::Samples,
    log: Option<String>,
    reduction: Option<(ReductionDoc, String)>,
    flight: Option<Box<magcal_io::flight::FlightLog>>,
    /// The SHA-256 of the input's bytes.
    hash: magcal_io::provenance::InputHash,
    /// The sensor's identity, when the input has one.
    sensor: Option<magcal_io::provenance::SensorDoc>,
    capture_correction: Option<magcal_io::log_input::CaptureCorrectionDoc>,
    /// Further warnings of the input (a log.bin's skipped non-finite
    /// records).
    warnings: Vec<String>,
}

fn load(path: &Path, compass: Option<usize>) -> Result<Loaded> {
    // A log.bin is streamed: a long log is condensed into block means on
    // the way in (magcal_core::reduce), so memory stays bounded. The format
    // is detected from the content (also for '-', standard input).
    let opts = magcal_io::input::ReadOptions {
        compass,
        ..Default::default()
    };
    let (input, hash) = magcal_io::provenance::read_for_calibration_hashed(path, &opts)
        .with_context(|| format!("reading {}", path.display()))?;
    let sensor = magcal_io::provenance::SensorDoc::of_input(&input);
    anyhow::ensure!(
        compass.is_none() || matches!(input, CalibrationInput::Flight(_)),
        "--compass chooses a flight log's compass, but {} is not a flight log",
        path.display()
    );
    Ok(match input {
        CalibrationInput::Log(l) => {
            let reduction = l.reduction_warning().map(|w| {
                let doc = ReductionDoc {
                    records: l.records,
                    block: l.block,
                    blocks: l.samples.len(),
                };
                (doc, w)
            });
            Loaded {
                recording: crate::conventions_cli::Recording::from_log_header(&l.header),
                log: Some(l.summary()),
                capture_correction: l.capture_correction_doc(),
                warnings: l
                    .non_finite_warning()
                    .into_iter()
                    .chain(l.damage_warning())
                    .collect(),
                samples: l.samples,
                reduction,
                flight: None,
                hash,
                sensor,
            }
        }
        CalibrationInput::Csv(samples) => Loaded {
            recording: Default::default(),
            reduction: samples.condensed.map(|c| {
                let doc = ReductionDoc {
                    records: c.rows,
                    block: c.block,
                    blocks: samples.len(),
                };
                (doc, c.warning(samples.len()))
            }),
            samples,
            log: None,
            flight: None,
            hash,
            sensor,
            capture_correction: None,
            warnings: Vec::new(),
        },
        CalibrationInput::Flight(f) => Loaded {
            recording: crate::conventions_cli::Recording::from_flight(&f),
            log: Some(f.summary()),
            samples: f.samples.clone(),
            reduction: None,
            flight: Some(f),
            hash,
            sensor,
            capture_correction: None,
            warnings: Vec::new(),
        },
    })
}

/// The gyro's declared unit: `--gyro-unit`, else the format's (a log.bin
/// and flight logs hold rad/s), else none (measured from the data).
fn gyro_options(
    arg: Option<crate::cli::GyroUnitArg>,
    kind: magcal_core::methods::channels::InputKind,
) -> magcal_core::methods::gyro::GyroOptions {
    use magcal_core::methods::channels::InputKind;
    use magcal_core::methods::gyro::{GyroOptions, GyroUnit};
    match (arg, kind) {
        (Some(u), _) => GyroOptions {
            unit: Some(u.unit()),
            declared_by: Some("--gyro-unit".into()),
        },
        (None, InputKind::LogBin | InputKind::FlightLog) => GyroOptions {
            unit: Some(GyroUnit::RadPerS),
            declared_by: Some(format!("{} format", kind.name())),
        },
        (None, _) => GyroOptions::default(),
    }
}

/// One input's calibration: the report text and the JSON document.
struct Outcome {
    text: String,
    doc: CalibrationDoc,
}

fn calibrate_file(path: &Path, args: &CalibrateArgs, truth: Option<&Truth>) -> Result<Outcome> {
    let Loaded {
        recording,
        mut samples,
        log,
        reduction,
        flight,
        hash,
        sensor,
        capture_correction,
        warnings: input_warnings,
    } = load(path, args.compass)?;
    let is_log = log.is_some();
    if let Some(p) = &args.accel_cal {
        let acal = crate::accel_cli::read_accel_calibration(p)?;
        crate::accel_cli::correct_accel(&mut samples, &acal, path)?;
    }

    let prepared = crate::conventions_cli::prepare(&args.conventions, &recording)?;
    let mut opts = Options {
        conventions: prepared.conventions.clone(),
        ..Options::default()
    };
    opts.paper.form = args.functional.form();
    opts.prediction.turn_tilt_deg = args.turn_tilt;
    opts.prior.prior = crate::prior_cli::prior_for(args, path, flight.as_deref())?;
    opts.robust = !args.no_robust;
    opts.gyro = gyro_options(args.gyro_unit, samples.kind);
    let mut cal = core_calibrate(args.method.method(), &samples.input(), &opts)
        .with_context(|| format!("cannot calibrate {}", path.display()))?;
    crate::conventions_cli::finish(&mut cal, &prepared);
    let reduction = reduction.map(|(doc, warning)| {
        cal.warnings.push(warning);
        doc
    });
    if let Some(f) = &flight {
        cal.warnings.extend(f.warnings.iter().cloned());
    }
    cal.warnings.extend(input_warnings);

    let adis = if args.registers {
        crate::conventions_cli::refuse_mirrored_registers(&cal)
            .with_context(|| format!("cannot give registers for {}", path.display()))?;
        let mean = mean_magnitude(&cal, &samples.mag);
        Some(
            device_correction(&cal.offset, &cal.matrix, args.normalize, mean).with_context(
                || {
                    format!(
                        "the calibration of {} does not fit the ADIS16480's registers",
                        path.display()
                    )
                },
            )?,
        )
    } else {
        None
    };

    let check = truth.map(|t| truth_check(t, &cal.offset, &cal.matrix));
    let ctx = Context {
        source: Some(path.display().to_string()),
        functional: Some(args.functional.form().as_str().to_string()),
        ignored_columns: samples.ignored_columns.clone(),
        truth: check.clone(),
        log,
        adis: adis.clone(),
    };
    let mut text = report::render(&cal, &ctx);
    text.push_str(&crate::prior_cli::report_lines(
        &cal,
        flight.as_deref(),
        args,
    ));
    let mut doc = CalibrationDoc::from_calibration(&cal);
    doc.truth = check;
    doc.adis16480 = adis.as_ref().map(AdisDoc::from_correction);
    doc.reduction = reduction;
    doc.flight_log = flight.as_ref().map(|f| f.doc());
    doc.provenance = Some(crate::batch::provenance(args, &opts, hash));
    doc.sensor = sensor;
    doc.capture_correction = capture_correction;
    if let Some(p) = &args.plot {
        let opts = crate::plot::FigureOptions {
            method: doc.method.clone(),
            // A log.bin holds gauss; a CSV any consistent unit.
            unit: is_log.then(|| "gauss".to_string()),
            source: Some(path.display().to_string()),
        };
        crate::plot::calibration_figure_svg(&samples.mag, &doc, samples.turns.as_deref(), &opts, p)
            .with_context(|| format!("cannot draw {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(Outcome { text, doc })
}

/// Calibrates one file exactly as `magcal calibrate FILE` with `args` does,
/// printing and writing nothing: the method that produced the calibration,
/// or the error, whose [`exit_code`] is the command's (the verdict at the
/// end of `magcal capture`).
///
/// # Errors
/// As [`calibrate`].
pub fn calibrate_quietly(path: &Path, args: &CalibrateArgs) -> Result<String> {
    calibrate_file(path, args, None).map(|o| o.doc.method)
}

/// `magcal calibrate`: read the log (log.bin or CSV), calibrate, print the
/// report (stdout, or stderr when the JSON goes to stdout) and write the
/// JSON if asked.
///
/// Several files are calibrated in parallel on every core (a batch): the
/// reports are printed in the order given, and the JSON is an array with
/// one document per file (`source` names it; a file that failed has
/// `source` and `error` only). One failed file does not stop the others;
/// the exit code is then that of the first failure.
///
/// # Errors
/// Unreadable or malformed input, data that cannot be calibrated, a
/// correction that does not fit the registers (`--registers`), a failed
/// write.
pub fn calibrate(args: &CalibrateArgs) -> Result<()> {
    // Read the truth first: a wrong path should not cost a calibration.
    if args.sensor == crate::cli::SensorArg::Accel {
        anyhow::ensure!(
            args.summary.is_none(),
            "--summary is a table of magnetometer calibrations: not with --sensor accel"
        );
        return calibrate_accel(args);
    }
    let truth = args.truth.as_deref().map(read_truth).transpose()?;
    if let [path] = args.files.as_slice() {
        let outcome = calibrate_file(path, args, truth.as_ref());
        if let Some(s) = &args.summary {
            let row = outcome.as_ref().map(|o| &o.doc).map_err(render_error);
            crate::batch::write_summary(s, &[(path.display().to_string(), row)])?;
        }
        let Outcome { text, doc } = match outcome {
            Ok(o) => o,
            Err(e) => {
                // The refusal as a JSON document too, for scripts (the
                // error on stderr as always).
                if let Some(p) = &args.json {
                    let doc = crate::error_codes::error_document(path, &e);
                    let _ = emit(&Some(p.clone()), b"", to_pretty(&doc).as_bytes());
                }
                return Err(e);
            }
        };
        return emit(&args.json, text.as_bytes(), doc.to_json_pretty().as_bytes());
    }
    anyhow::ensure!(
        args.plot.is_none() && args.truth.is_none(),
        "--plot and --truth take one input file; calibrate the files one at a time to use them"
    );
    use rayon::prelude::*;
    let progress = crate::batch::Progress::new(args.files.len());
    let outcomes: Vec<Result<Outcome>> = args
        .files
        .par_iter()
        .map(|p| {
            let r = calibrate_file(p, args, None);
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    if let Some(s) = &args.summary {
        let rows: Vec<_> = args
            .files
            .iter()
            .zip(&outcomes)
            .map(|(p, o)| {
                let row = o.as_ref().map(|o| &o.doc).map_err(render_error);
                (p.display().to_string(), row)
            })
            .collect();
        crate::batch::write_summary(s, &rows)?;
    }
    let mut text = String::new();
    let mut docs = Vec::new();
    let mut first_err = None;
    for (path, outcome) in args.files.iter().zip(outcomes) {
        let name = path.display().to_string();
        text.push_str(&format!("==> {name} <==\n"));
        match outcome {
            Ok(Outcome { text: t, mut doc }) => {
                text.push_str(&t);
                doc.source = Some(name);
                docs.push(serde_json::to_value(&doc)?);
            }
            Err(e) => {
                text.push_str(&format!("magcal: {}\n", render_error(&e)));
                docs.push(crate::error_codes::error_document(path, &e));
                first_err.get_or_insert(e);
            }
        }
        text.push('\n');
    }
    let json = to_pretty(&serde_json::Value::Array(docs.clone()));
    emit(&args.json, text.as_bytes(), json.as_bytes())?;
    match first_err {
        Some(e) => Err(e.context(format!(
            "{} of {} files could not be calibrated",
            docs.iter().filter(|d| d.get("error").is_some()).count(),
            docs.len()
        ))),
        None => Ok(()),
    }
}

/// `magcal calibrate --sensor accel`: one file, the accelerometer.
fn calibrate_accel(args: &CalibrateArgs) -> Result<()> {
    anyhow::ensure!(
        args.plot.is_none() && args.truth.is_none() && !args.registers && args.accel_cal.is_none(),
        "--plot, --truth, --registers and --accel-cal are magnetometer options: not with --sensor accel"
    );
    let [path] = args.files.as_slice() else {
        anyhow::bail!("--sensor accel takes one input file");
    };
    // A CSV needs no magnetometer columns here; any other format (detected
    // from the content, as for the magnetometer) is read as usual.
    let head = read_head(path).with_context(|| format!("reading {}", path.display()))?;
    let samples = if magcal_io::input::detect(&head) == magcal_io::input::Detected::Csv {
        csv_input::read_path_accel(path).with_context(|| format!("reading {}", path.display()))?
    } else {
        load(path, args.compass)?.samples
    };
    let (text, doc) = crate::accel_cli::calibrate_file(path, &samples, args)?;
    let json = to_pretty(&serde_json::to_value(&doc)?);
    emit(&args.json, text.as_bytes(), json.as_bytes())
}

/// The first [`magcal_io::input::SNIFF_LEN`] bytes of a file (fewer for a
/// shorter one): what its format is detected from.
fn read_head(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|source| InputError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let mut head = Vec::with_capacity(magcal_io::input::SNIFF_LEN);
    f.take(magcal_io::input::SNIFF_LEN as u64)
        .read_to_end(&mut head)?;
    Ok(head)
}

/// Prints the report and writes the JSON where `--json` says.
fn emit(json: &Option<PathBuf>, text: &[u8], doc: &[u8]) -> Result<()> {
    match json {
        Some(p) if is_stdout(p) => {
            write_stdout(doc)?;
            io::stderr()
                .write_all(text)
                .context("cannot write to stderr")?;
        }
        Some(p) => {
            fs::write(p, doc).with_context(|| format!("cannot write {}", p.display()))?;
            write_stdout(text)?;
        }
        None => write_stdout(text)?,
    }
    Ok(())
}

/// Mean `|T (x − x0)|` over the samples.
fn mean_magnitude(cal: &magcal_core::Calibration, xs: &[[f64; 3]]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.iter()
        .map(|x| (cal.matrix * (Vector3::from(*x) - cal.offset)).norm())
        .sum::<f64>()
        / xs.len() as f64
}

fn write_stdout(bytes: &[u8]) -> Result<()> {
    let mut out = io::stdout().lock();
    out.write_all(bytes)
        .and_then(|()| out.flush())
        .context("cannot write to stdout")
}

/// The simulator configuration for `magcal simulate` and its arguments.
///
/// # Errors
/// A non-finite or negative `--noise` / `--lsb`.
pub fn sim_config(args: &SimulateArgs) -> Result<SimConfig> {
    let mut cfg = SimConfig::paper_protocol(args.seed);
    if let Some(sigma) = args.noise {
        anyhow::ensure!(
            sigma.is_finite() && sigma >= 0.0,
            "--noise must be a finite number >= 0 (gauss), got {sigma}"
        );
        cfg.noise_sigma = sigma;
    }
    if let Some(lsb) = args.lsb {
        anyhow::ensure!(
            lsb.is_finite() && lsb >= 0.0,
            "--lsb must be a finite number >= 0 (gauss; 0 for none), got {lsb}"
        );
        cfg.quantization = (lsb > 0.0).then_some(lsb);
    }
    if let Some(n) = args.samples_per_turn {
        for t in &mut cfg.turns {
            t.samples = n;
        }
    }
    if let Some(r) = args.rate {
        anyhow::ensure!(
            r.is_finite() && r > 0.0,
            "--rate must be a positive number (Hz), got {r}"
        );
        cfg.rate_hz = r;
    }
    Ok(cfg)
}

/// The command line that regenerates a simulated log (written into its
/// comment lines; the output path is left as `FILE.csv`).
pub fn regenerate_command(args: &SimulateArgs) -> String {
    let mut cmd = format!("magcal simulate --seed {}", args.seed);
    if let Some(s) = args.noise {
        cmd.push_str(&format!(" --noise {s}"));
    }
    if let Some(l) = args.lsb {
        cmd.push_str(&format!(" --lsb {l}"));
    }
    if let Some(n) = args.samples_per_turn {
        cmd.push_str(&format!(" --samples-per-turn {n}"));
    }
    if let Some(r) = args.rate {
        cmd.push_str(&format!(" --rate {r}"));
    }
    cmd.push_str(" --out FILE.csv");
    cmd
}

/// The comment lines at the top of a simulated log.
pub fn sim_comments(args: &SimulateArgs, cfg: &SimConfig, sim: &Simulation) -> Vec<String> {
    let quant = match cfg.quantization {
        Some(q) => format!("quantised to {q} G"),
        None => "not quantised".to_string(),
    };
    vec![
        "magcal simulated log: the paper's three-turn protocol (SimConfig::paper_protocol)".to_string(),
        format!("regenerate: {}", regenerate_command(args)),
        format!(
            "seed {}; {} samples at {} Hz; turns about body z, y, x; magnetometer noise {} G rms, {quant}",
            cfg.seed,
            sim.len(),
            cfg.rate_hz,
            cfg.noise_sigma
        ),
        "units: t s; mx,my,mz gauss; ax,ay,az g (specific force: a resting board reads 1 g up); gx,gy,gz rad/s"
            .to_string(),
        "turn: the body axis held vertical during the sample's turn (x, y or z)".to_string(),
    ]
}

/// The truth document of a simulation.
pub fn truth_doc(cfg: &SimConfig, sim: &Simulation) -> TruthDoc {
    let t = &sim.truth;
    let rows = magcal_core::calibration::matrix_rows;
    let model = match &cfg.distortion {
        Distortion::Model {
            scales,
            misalignment_deg,
            non_orthogonality,
        } => Some(ModelDoc {
            scales: *scales,
            misalignment_deg: *misalignment_deg,
            non_orthogonality: *non_orthogonality,
        }),
        Distortion::Matrix(_) => None,
    };
    TruthDoc {
        schema: TRUTH_SCHEMA.to_string(),
        seed: cfg.seed,
        offset: [t.offset.x, t.offset.y, t.offset.z],
        distortion: rows(&t.distortion),
        correction: rows(&t.correction()),
        field: FieldDoc {
            strength: t.field.strength,
            inclination_deg: t.field.inclination_deg,
            declination_deg: t.field.declination_deg,
        },
        noise_sigma: cfg.noise_sigma,
        quantization: cfg.quantization,
        n_samples: sim.len(),
        model,
    }
}

/// `magcal simulate`: simulate and write the CSV (and the truth JSON).
///
/// # Errors
/// Invalid options, a failed write.
pub fn simulate_cmd(args: &SimulateArgs) -> Result<()> {
    let cfg = sim_config(args)?;
    let sim = simulate(&cfg).context("cannot simulate")?;
    let comments = sim_comments(args, &cfg, &sim);
    if args.out.extension().is_some_and(|e| e == "bin") {
        let file = fs::File::create(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        sim_output::write_log_bin(file, &sim, cfg.rate_hz)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
    } else if is_stdout(&args.out) {
        sim_output::write_csv(io::BufWriter::new(io::stdout().lock()), &sim, &comments)
            .context("cannot write to stdout")?;
    } else {
        let file = fs::File::create(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        sim_output::write_csv(io::BufWriter::new(file), &sim, &comments)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
    }
    if let Some(p) = &args.truth {
        let doc = truth_doc(&cfg, &sim);
        fs::write(p, doc.to_json_pretty())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use magcal_core::calibration::matrix_rows;

    fn args(seed: u64) -> SimulateArgs {
        SimulateArgs {
            seed,
            out: "x.csv".into(),
            truth: None,
            noise: None,
            lsb: None,
            samples_per_turn: None,
            rate: None,
        }
    }

    #[test]
    fn regenerate_command_lists_options() {
        assert_eq!(
            regenerate_command(&args(2026)),
            "magcal simulate --seed 2026 --out FILE.csv"
        );
        let a = SimulateArgs {
            noise: Some(0.001),
            lsb: Some(0.0),
            samples_per_turn: Some(100),
            ..args(1)
        };
        assert_eq!(
            regenerate_command(&a),
            "magcal simulate --seed 1 --noise 0.001 --lsb 0 --samples-per-turn 100 --out FILE.csv"
        );
        let cfg = sim_config(&a).unwrap();
        assert_eq!(cfg.noise_sigma, 0.001);
        assert_eq!(cfg.quantization, None);
        assert!(cfg.turns.iter().all(|t| t.samples == 100));
        assert!(
            sim_config(&SimulateArgs {
                noise: Some(-1.0),
                ..args(1)
            })
            .is_err()
        );
        assert!(
            sim_config(&SimulateArgs {
                lsb: Some(f64::NAN),
                ..args(1)
            })
            .is_err()
        );
    }

    #[test]
    fn truth_doc_round_trips_to_the_same_metric() {
        let a = SimulateArgs {
            samples_per_turn: Some(30),
            ..args(5)
        };
        let cfg = sim_config(&a).unwrap();
        let sim = simulate(&cfg).unwrap();
        let doc = truth_doc(&cfg, &sim);
        assert_eq!(doc.correction, matrix_rows(&sim.truth.correction()));
        let back = truth_from_doc(&TruthDoc::from_json(&doc.to_json_pretty()).unwrap());
        let t = &sim.truth;
        let m = nalgebra::Matrix3::identity();
        let o = t.offset;
        assert!((back.heading_error_deg(&o, &m) - t.heading_error_deg(&o, &m)).abs() < 1e-12);
        let perfect = truth_check(&back, &t.offset, &t.correction());
        assert!(perfect.heading_error_deg < 1e-9);
        assert!(perfect.max_heading_error_deg.unwrap() < 1e-9);
    }

    #[test]
    fn exit_codes() {
        let e = anyhow::Error::new(magcal_core::Error::MissingTurn {
            axis: magcal_core::Axis::X,
        })
        .context("a")
        .context("b");
        assert_eq!(exit_code(&e), EXIT_DATA);
        let e = anyhow::Error::new(magcal_core::Error::InvalidArgument("x".into()));
        assert_eq!(exit_code(&e), EXIT_USAGE);
        // A data condition without a variant of its own is a refusal.
        let e = anyhow::Error::new(magcal_core::Error::DataCondition("x".into()));
        assert_eq!(exit_code(&e), EXIT_DATA);
        let e = anyhow::Error::new(InputError::NoHeader).context("reading");
        assert_eq!(exit_code(&e), EXIT_USAGE);
        let e = anyhow::Error::new(InputError::NonFiniteMag {
            line: 3,
            column: "mz",
            value: f64::NAN,
        });
        assert_eq!(exit_code(&e), EXIT_DATA);
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        assert_eq!(exit_code(&anyhow::Error::new(io)), EXIT_USAGE);
    }
}
