//! `Calibration`, its step reports, quality and uncertainty, and
//! `calibrate()` — `magcal_core::methods::calibrate` with the CLI's JSON
//! document (`magcal_io::json::CalibrationDoc`) as the serialised form.

use magcal_core::calibration::matrix_rows;
use magcal_core::methods::paper::Normalization;
use magcal_core::methods::{Input, Options, calibrate as core_calibrate};
use magcal_core::quality::{Quality, Uncertainty};
use magcal_core::{Calibration, Method, ParamValue};
use magcal_io::adis16480::correction::{Normalization as DeviceNormalization, device_correction};
use magcal_io::json::{AdisDoc, CalibrationDoc, StepDoc};
use nalgebra::Vector3;
use numpy::PyArrayMethods;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{
    Shape, f64_array, mat3_to_py, opt_rows, opt_turns, rows_to_py, serde_to_py, vec3_to_py,
};
use crate::errors::{CoreError, JsonDocError, RegError, guarded};
use crate::fmt::{g, g_rows, g_vec};

/// A calibration: ``x_c = matrix @ (x - offset)`` (paper eq. 3).
///
/// Returned by :func:`calibrate` and :meth:`Calibration.from_json`, or built
/// from an offset and a matrix of your own. ``to_json()`` writes the same
/// ``magcal.calibration/1`` document as ``magcal calibrate --json``.
#[pyclass(frozen, module = "magcal._magcal", name = "Calibration")]
pub struct PyCalibration {
    /// The core's calibration.
    pub cal: Calibration,
    /// Its JSON document (steps, and any sections read from a file).
    pub doc: CalibrationDoc,
}

impl PyCalibration {
    /// Wraps a core calibration.
    pub fn new(cal: Calibration) -> Self {
        let doc = CalibrationDoc::from_calibration(&cal);
        PyCalibration { cal, doc }
    }
}

/// Rebuilds a :class:`Calibration` from its ``magcal.calibration/1``
/// document — what unpickling a calibration calls (``Calibration.__reduce__``);
/// the same as :meth:`Calibration.from_json`.
///
/// Raises:
///     DocumentError: not such a document.
#[pyfunction]
pub fn _calibration_from_json(text: &str) -> PyResult<PyCalibration> {
    PyCalibration::from_json(text)
}

/// Parses the ADIS16480 normalisation: 's33', 'det' or a field strength.
fn device_normalization(obj: &Bound<'_, PyAny>) -> PyResult<DeviceNormalization> {
    if let Ok(s) = obj.extract::<String>() {
        DeviceNormalization::parse(&s).map_err(PyValueError::new_err)
    } else if let Ok(f) = obj.extract::<f64>() {
        DeviceNormalization::parse(&f.to_string()).map_err(PyValueError::new_err)
    } else {
        Err(PyTypeError::new_err(
            "normalization must be 's33', 'det' or a field strength in gauss",
        ))
    }
}

/// Parses a normalisation of the core's output scale.
fn normalization(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Normalization>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    if let Ok(s) = obj.extract::<String>() {
        return match s.as_str() {
            "preserve_volume" => Ok(Some(Normalization::PreserveVolume)),
            "unit_field" => Ok(Some(Normalization::UnitField)),
            other => Err(PyValueError::new_err(format!(
                "normalization '{other}' is not known: use 'preserve_volume' (|det T| = 1), 'unit_field' (|x_c| = 1) or a field strength (a positive number)"
            ))),
        };
    }
    match obj.extract::<f64>() {
        Ok(f) if f.is_finite() && f > 0.0 => Ok(Some(Normalization::FieldStrength(f))),
        Ok(f) => Err(PyValueError::new_err(format!(
            "normalization must be a positive field strength, got {f}"
        ))),
        Err(_) => Err(PyTypeError::new_err(
            "normalization must be 'preserve_volume', 'unit_field' or a positive number",
        )),
    }
}

/// Parses `normalization` (see [`normalization`]), with a default.
pub fn normalization_or(
    obj: Option<&Bound<'_, PyAny>>,
    default: Normalization,
) -> PyResult<Normalization> {
    Ok(normalization(obj)?.unwrap_or(default))
}

/// Calibrates magnetometer samples with any of the core's methods.
///
/// Args:
///     mag: raw magnetometer samples, shape (N, 3), any consistent unit.
///         A C-contiguous float64 array is read in place (no copy); float32,
///         integer, F-ordered or strided arrays and nested lists are
///         converted to float64 first (one copy).
///     accel: accelerometer samples, shape (N, 3) (any unit; direction is
///         what counts), or None.
///     gyro: gyroscope samples, shape (N, 3), rad/s or deg/s (see
///         ``gyro_unit``), or None.
///     turns: one label per sample: 'x', 'y', 'z' for the turn about that
///         body axis, '' (or None) outside the turns. A list or a NumPy
///         string array.
///     time: time stamps, shape (N,), seconds, or None.
///     method: 'auto' (the best the data support), 'paper' (the paper's
///         three steps), 'full', 'mle', 'accel', 'sphere', 'diag' or 'sym'.
///     robust: reject outliers (default: True).
///     normalization: output scale: 'preserve_volume' (|det T| = 1, the
///         default: x_c stays in the input's units), 'unit_field' (|x_c| = 1)
///         or a field strength (|x_c| = that number).
///     bootstrap_runs: parametric bootstrap runs for the uncertainty of
///         methods without their own covariance (default: the core's, 16;
///         0 for none).
///     functional: 'range' (the paper's eq. 11, default) or 'variance' —
///         the functional J of the paper's steps 2 and 3.
///     condense: arrays longer than this many samples (default 32768) are
///         a recording averaged in blocks of consecutive samples first, as
///         a long log.bin is, when they are one: only when neighbouring
///         samples are less than 2 degrees apart, never across a change of
///         turn label (``magcal_core::condense``; docs/performance.md). The
///         result then says so: a warning, and the document's
///         ``reduction`` (``to_json()``). 0: never condense.
///     hemisphere: 'north' or 'south' (the sign of the vertical field).
///     mag_handedness: 'proper' or 'mirrored' (swapped or negated axes).
///     accel_convention: 'specific_force' (default: +1 g up at rest) or
///         'gravity'. Two of these three settle the third (docs/cli.md,
///         "Conventions and checks"); with none stated a proper
///         magnetometer is assumed only in the northern hemisphere.
///     held_up: the body axes ('x', 'y', 'z') that pointed up during their
///         turn (turn-only methods; default: measured or assumed down).
///     location: ``(lat, lon[, alt_m])`` or ``"LAT,LON[,ALT_M]"``: the World
///         Magnetic Model settles the hemisphere, checks the inclination
///         (and the field strength with ``mag_unit``) and gives the
///         declination (``Calibration.earth_field``).
///     date: ``"YYYY-MM-DD"`` for the model (default: today).
///     mag_unit: the magnetometer's unit ('gauss', 'milligauss', 'uT',
///         'nT') for the field-strength check.
///     turn_tilt: the tilt, degrees, allowed for each turn's axis from the
///         vertical in the predicted heading error of the turn-only methods
///         when no accelerometer measures it (default 1: hand-held turns;
///         a turntable: e.g. 0.05). See ``Calibration.heading_error``.
///     gyro_unit: 'rad/s' or 'deg/s', the unit of ``gyro``; None (default):
///         measured from the data when ``time`` is given, else undetermined
///         (the gyro's rate is then not used). A unit the data contradict
///         raises DegenerateDataError. See ``Calibration.gyro``.
///     prior: refine an earlier calibration, as ``magcal calibrate
///         --prior cal.json``: a :class:`Calibration` or the path of its
///         ``magcal.calibration/1`` JSON. The fit becomes the MAP estimate
///         with it as the prior, weighted by its ``uncertainty.covariance``
///         (or a stated default; docs/methods.md, "Refining an earlier
///         calibration"); the document (``to_json()``) then has a
///         ``prior`` section: how far each parameter group moved, in prior
///         standard deviations. None (default): the plain fit (the CLI's
///         ``--no-prior``). ``'log'`` (a flight log's stored calibration)
///         is for :func:`calibrate_files`: arrays carry none.
///
/// Returns:
///     Calibration: ``x_c = matrix @ (x - offset)``; its document
///     (``to_json()``) has a ``provenance`` with the SHA-256 of the samples.
///
/// Raises:
///     InsufficientDataError, DegenerateDataError, NonFiniteError,
///     NotConvergedError: the data cannot be calibrated (the message says
///     what to record instead).
///     InvalidArgumentError: an unknown method, channels of different
///     lengths, a method without the data it needs.
///     ValueError, TypeError: an argument of the wrong shape or type.
///
/// The GIL is released while the core works.
#[pyfunction]
#[pyo3(signature = (mag, *, accel=None, gyro=None, turns=None, time=None, method="auto", robust=None, normalization=None, bootstrap_runs=None, functional=None, hemisphere=None, mag_handedness=None, accel_convention=None, held_up=None, location=None, date=None, mag_unit=None, condense=None, turn_tilt=None, gyro_unit=None, prior=None))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate(
    py: Python<'_>,
    mag: &Bound<'_, PyAny>,
    accel: Option<&Bound<'_, PyAny>>,
    gyro: Option<&Bound<'_, PyAny>>,
    turns: Option<&Bound<'_, PyAny>>,
    time: Option<&Bound<'_, PyAny>>,
    method: &str,
    robust: Option<bool>,
    normalization: Option<&Bound<'_, PyAny>>,
    bootstrap_runs: Option<usize>,
    functional: Option<&str>,
    hemisphere: Option<&str>,
    mag_handedness: Option<&str>,
    accel_convention: Option<&str>,
    held_up: Option<Vec<String>>,
    location: Option<&Bound<'_, PyAny>>,
    date: Option<&str>,
    mag_unit: Option<&str>,
    condense: Option<usize>,
    turn_tilt: Option<f64>,
    gyro_unit: Option<&str>,
    prior: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyCalibration> {
    let method = Method::parse(method).map_err(CoreError)?;
    let mut opts = options(robust, normalization, bootstrap_runs, functional)?;
    opts.prior.prior = crate::prior_py::parse(prior)?
        .resolve("the arrays", None)
        .map_err(CoreError)?;
    let model = crate::conventions_py::prepare(
        &mut opts.conventions,
        hemisphere,
        mag_handedness,
        accel_convention,
        held_up,
        location,
        date,
    )?;
    if let Some(t) = turn_tilt {
        opts.prediction.turn_tilt_deg = t;
    }
    opts.gyro = gyro_options(gyro_unit, magcal_core::methods::channels::InputKind::Arrays)?;
    let mag = f64_array(mag, "mag", Shape::Rows3)?;
    let accel = opt_rows(accel, "accel")?;
    let gyro = opt_rows(gyro, "gyro")?;
    let time = match time {
        Some(t) if !t.is_none() => Some(f64_array(t, "time", Shape::Vector)?),
        _ => None,
    };
    let labels = opt_turns(turns, "turns")?;
    let mut input = Input::new(mag.rows()?);
    input.accel = accel.as_ref().map(|a| a.rows()).transpose()?;
    input.gyro = gyro.as_ref().map(|a| a.rows()).transpose()?;
    input.time = time.as_ref().map(|a| a.flat()).transpose()?;
    input.turns = labels.as_deref();
    let copts = magcal_core::condense::CondenseOptions {
        max_samples: condense.unwrap_or(magcal_core::condense::DEFAULT_MAX_SAMPLES),
        ..Default::default()
    };
    let (cal, condensed, hash) = crate::errors::detach_interruptible(py, || {
        let hash = magcal_io::provenance::samples_hash(input.mag, input.accel, input.gyro);
        let condensed = magcal_core::condense::condense(&input, &copts);
        let used = condensed.as_ref().map_or(input, |c| c.input());
        let mut cal = core_calibrate(method, &used, &opts)?;
        if let Some(c) = &condensed {
            cal.warnings.push(c.warning());
        }
        Ok((cal, condensed, hash))
    })?;
    let mut cal = cal;
    if let Some(m) = model {
        let (rep, warnings) = magcal_core::earth_model::compare(&cal, m.0, &m.1, &m.2, mag_unit);
        cal.warnings.extend(warnings);
        cal.earth_field = Some(rep);
    }
    let mut out = PyCalibration::new(cal);
    let mut o = magcal_io::provenance::core_options(method, &opts);
    o.insert("condense".into(), serde_json::json!(copts.max_samples));
    out.doc.provenance = Some(magcal_io::provenance::ProvenanceDoc::new(o, Some(hash)));
    out.doc.reduction = condensed.map(|c| magcal_io::json::ReductionDoc {
        records: c.samples as u64,
        block: c.block,
        blocks: c.mag.len(),
    });
    Ok(out)
}

/// The gyro's declared unit: `gyro_unit=`, else the format's (a log.bin
/// and flight logs hold rad/s), else none (measured from the data).
fn gyro_options(
    unit: Option<&str>,
    kind: magcal_core::methods::channels::InputKind,
) -> PyResult<magcal_core::methods::gyro::GyroOptions> {
    use magcal_core::methods::channels::InputKind;
    use magcal_core::methods::gyro::{GyroOptions, GyroUnit};
    Ok(match (unit, kind) {
        (Some(u), _) => GyroOptions {
            unit: Some(GyroUnit::parse(u).map_err(CoreError)?),
            declared_by: Some("gyro_unit=".into()),
        },
        (None, InputKind::LogBin | InputKind::FlightLog) => GyroOptions {
            unit: Some(GyroUnit::RadPerS),
            declared_by: Some(format!("{} format", kind.name())),
        },
        (None, _) => GyroOptions::default(),
    })
}

/// The core's options from the keyword arguments of [`calibrate`] and
/// [`calibrate_files`] (`None`: the default).
fn options(
    robust: Option<bool>,
    normalization: Option<&Bound<'_, PyAny>>,
    bootstrap_runs: Option<usize>,
    functional: Option<&str>,
) -> PyResult<Options> {
    let mut opts = Options::default();
    if let Some(r) = robust {
        opts.robust = r;
    }
    if let Some(n) = self::normalization(normalization)? {
        opts.normalization = n;
    }
    if let Some(b) = bootstrap_runs {
        opts.bootstrap_runs = b;
    }
    if let Some(f) = functional {
        opts.paper.form =
            magcal_core::methods::functional::FunctionalForm::parse(f).map_err(CoreError)?;
    }
    Ok(opts)
}

/// Calibrates many logs (log.bin or CSV files) in parallel on every core,
/// the GIL released: what ``magcal calibrate a.bin b.bin …`` does, for a
/// fleet pipeline. Each file is read as ``magcal calibrate`` reads it (a
/// long log.bin is streamed and condensed into block means, so memory
/// stays bounded) and calibrated with the same options as
/// :func:`calibrate`. Each result's document (``to_json()``) has the
/// CLI's ``source``, ``provenance`` (with the SHA-256 of the file's bytes),
/// ``sensor``, ``reduction`` and ``flight_log``.
///
/// Args:
///     paths: the files: str or os.PathLike, or binary file-like objects
///         (anything with ``read()`` returning bytes — e.g. what
///         ``fsspec.open(url).open()`` returns; read whole, with the GIL,
///         before the calibrations start). Any number.
///     method, robust, normalization, bootstrap_runs, functional,
///         turn_tilt, gyro_unit: as for :func:`calibrate` (a log.bin and
///         flight logs hold rad/s unless ``gyro_unit`` says otherwise).
///     prior: as for :func:`calibrate`, the same prior for every file; or
///         ``'log'``: each flight log's stored calibration (``magcal
///         calibrate --prior log``; a file that is not a flight log, or
///         whose compass was never calibrated, is refused with
///         InvalidArgumentError).
///     errors: 'raise' (default): raise the first file's error (in the order
///         given) after all have run; 'return': put the exception in that
///         file's place in the list instead.
///     progress: None, a callable ``progress(done, total)`` called as each
///         file finishes (from the calibrating threads, with the GIL), or a
///         tqdm-like object whose ``update(1)`` is called instead (e.g.
///         ``tqdm(total=len(paths))``). An exception it raises stops the
///         batch and is raised.
///
/// Returns:
///     list: one :class:`Calibration` (or, with ``errors='return'``, an
///     exception) per path, in the order given.
///
/// Raises:
///     OSError, LogFormatError, MagcalError: as :func:`read_log` and
///         :func:`calibrate`, for the first file that failed.
#[pyfunction]
#[pyo3(signature = (paths, *, method="auto", robust=None, normalization=None, bootstrap_runs=None, functional=None, errors="raise", progress=None, turn_tilt=None, gyro_unit=None, prior=None))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate_files(
    py: Python<'_>,
    paths: Vec<Bound<'_, PyAny>>,
    method: &str,
    robust: Option<bool>,
    normalization: Option<&Bound<'_, PyAny>>,
    bootstrap_runs: Option<usize>,
    functional: Option<&str>,
    errors: &str,
    progress: Option<Bound<'_, PyAny>>,
    turn_tilt: Option<f64>,
    gyro_unit: Option<&str>,
    prior: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<Py<PyAny>>> {
    let prior = crate::prior_py::parse(prior)?;
    if let Some(u) = gyro_unit {
        magcal_core::methods::gyro::GyroUnit::parse(u).map_err(CoreError)?;
    }
    let raise = match errors {
        "raise" => true,
        "return" => false,
        other => {
            return Err(PyValueError::new_err(format!(
                "errors='{other}' is not known: use 'raise' or 'return'"
            )));
        }
    };
    let method = Method::parse(method).map_err(CoreError)?;
    let mut opts = options(robust, normalization, bootstrap_runs, functional)?;
    if let Some(t) = turn_tilt {
        opts.prediction.turn_tilt_deg = t;
    }
    let sources = paths
        .iter()
        .enumerate()
        .map(|(i, p)| FileSource::from_py(p, i))
        .collect::<PyResult<Vec<_>>>()?;
    let total = sources.len();
    let progress = progress.filter(|p| !p.is_none()).map(|p| {
        let tqdm = p.hasattr("update").unwrap_or(false);
        (p.unbind(), tqdm)
    });
    let done = std::sync::atomic::AtomicUsize::new(0);
    let progress_err: std::sync::Mutex<Option<PyErr>> = std::sync::Mutex::new(None);
    let results: Vec<Result<PyCalibration, FileFailure>> =
        crate::errors::detach_cancellable(py, |cancel| {
            use rayon::prelude::*;
            use std::sync::atomic::Ordering;
            sources
                .par_iter()
                .map(|src| {
                    if cancel.load(Ordering::Relaxed) {
                        return Err(FileFailure::Calibrate(crate::errors::Failure::Core(
                            magcal_core::Error::Interrupted,
                        )));
                    }
                    let flag = cancel.clone();
                    let r = magcal_core::interrupt::with_check(
                        move || flag.load(Ordering::Relaxed),
                        || calibrate_source(src, method, &opts, gyro_unit, &prior),
                    );
                    let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                    if let Some((cb, tqdm)) = &progress {
                        let called = Python::attach(|py| {
                            if *tqdm {
                                cb.call_method1(py, "update", (1,)).map(drop)
                            } else {
                                cb.call1(py, (n, total)).map(drop)
                            }
                        });
                        if let Err(e) = called {
                            cancel.store(true, Ordering::Relaxed);
                            if let Ok(mut slot) = progress_err.lock() {
                                slot.get_or_insert(e);
                            }
                        }
                    }
                    r
                })
                .collect()
        })?;
    if let Some(e) = progress_err.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut out = Vec::with_capacity(results.len());
    for (src, r) in sources.iter().zip(results) {
        match r {
            Ok(cal) => out.push(Py::new(py, cal)?.into_any()),
            Err(f) => {
                let err = f.into_py_err(py, &src.name);
                if raise {
                    return Err(err);
                }
                out.push(err.into_value(py).into_any());
            }
        }
    }
    Ok(out)
}

/// One input of [`calibrate_files`]: a path, or the bytes of a file-like
/// object.
struct FileSource {
    /// The path, or the object's `path` / `name` attribute (`<stream N>`
    /// without one).
    name: String,
    /// The path to read, for a path.
    path: Option<std::path::PathBuf>,
    /// The bytes read, for a file-like object.
    bytes: Vec<u8>,
}

impl FileSource {
    fn from_py(obj: &Bound<'_, PyAny>, index: usize) -> PyResult<Self> {
        if obj.hasattr("read")? {
            let data = obj.call_method0("read")?;
            let bytes: Vec<u8> = data
                .cast::<pyo3::types::PyBytes>()
                .map_err(|_| {
                    PyTypeError::new_err(format!(
                        "paths[{index}].read() returned {}, not bytes: open the file in binary mode ('rb')",
                        data.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                    ))
                })?
                .as_bytes()
                .to_vec();
            let name = ["path", "name"]
                .iter()
                .find_map(|a| {
                    obj.getattr(*a)
                        .ok()
                        .filter(|v| !v.is_none())
                        .and_then(|v| v.str().ok().map(|s| s.to_string()))
                })
                .unwrap_or_else(|| format!("<stream {index}>"));
            return Ok(FileSource {
                name,
                path: None,
                bytes,
            });
        }
        let path: std::path::PathBuf = obj.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "paths[{index}] must be a str, an os.PathLike or a binary file-like object, not {}",
                obj.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        Ok(FileSource {
            name: path.display().to_string(),
            path: Some(path),
            bytes: Vec::new(),
        })
    }
}

/// Why one file of [`calibrate_files`] failed (turned into a Python
/// exception with the GIL held).
enum FileFailure {
    Read(magcal_io::log_input::CalibrationInputError),
    Calibrate(crate::errors::Failure),
}

impl FileFailure {
    fn into_py_err(self, py: Python<'_>, name: &str) -> PyErr {
        use magcal_io::log_input::CalibrationInputError as E;
        let err: PyErr = match self {
            FileFailure::Read(E::Open { source, .. }) => source.into(),
            FileFailure::Read(E::Log(e)) => crate::errors::BinLogError(e).into(),
            FileFailure::Read(E::Csv(e)) => crate::errors::CsvError(e).into(),
            FileFailure::Read(e) => crate::errors::IoError(e).into(),
            FileFailure::Calibrate(f) => f.into(),
        };
        let _ = err
            .value(py)
            .call_method1("add_note", (format!("while calibrating {name}"),));
        err
    }
}

/// Reads and calibrates one input, with the document the CLI writes for it
/// (source, provenance, sensor, reduction, flight log).
fn calibrate_source(
    src: &FileSource,
    method: Method,
    opts: &Options,
    gyro_unit: Option<&str>,
    prior: &crate::prior_py::PriorArg,
) -> Result<PyCalibration, FileFailure> {
    use magcal_io::input::{CalibrationInput, ReadOptions};
    use magcal_io::provenance::{SensorDoc, read_for_calibration_hashed, read_stream_hashed};
    let ropts = ReadOptions::default();
    let (input, hash) = match &src.path {
        Some(p) => read_for_calibration_hashed(p, &ropts),
        None => read_stream_hashed(src.bytes.as_slice(), &ropts),
    }
    .map_err(FileFailure::Read)?;
    let mut opts = opts.clone();
    // The unit was checked before the files were read.
    opts.gyro = gyro_options(gyro_unit, input.samples().kind).unwrap_or_default();
    let flight = match &input {
        CalibrationInput::Flight(f) => Some(f.as_ref()),
        _ => None,
    };
    opts.prior.prior = prior
        .resolve(&src.name, flight)
        .map_err(|e| FileFailure::Calibrate(crate::errors::Failure::Core(e)))?;
    let opts = &opts;
    let mut cal = guarded(|| core_calibrate(method, &input.samples().input(), opts))
        .map_err(FileFailure::Calibrate)?;
    cal.warnings.extend(input.warnings());
    let mut out = PyCalibration::new(cal);
    out.doc.source = Some(src.name.clone());
    out.doc.provenance = Some(magcal_io::provenance::ProvenanceDoc::new(
        magcal_io::provenance::core_options(method, opts),
        Some(hash),
    ));
    out.doc.sensor = SensorDoc::of_input(&input);
    match &input {
        CalibrationInput::Log(l) if l.block > 1 => {
            out.doc.reduction = Some(magcal_io::json::ReductionDoc {
                records: l.records,
                block: l.block,
                blocks: l.samples.len(),
            });
        }
        CalibrationInput::Flight(f) => out.doc.flight_log = Some(f.doc()),
        _ => {}
    }
    Ok(out)
}

fn param_to_py<'py>(py: Python<'py>, v: &ParamValue) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        ParamValue::Scalar(s) => s.into_pyobject(py)?.into_any(),
        ParamValue::Vector(items) => crate::convert::slice_to_py(py, items).into_any(),
        ParamValue::Matrix(rows) => {
            if rows
                .iter()
                .all(|r| r.len() == rows.first().map_or(0, Vec::len))
            {
                let flat: Vec<f64> = rows.iter().flatten().copied().collect();
                let cols = rows.first().map_or(0, Vec::len);
                numpy::PyArray1::from_vec(py, flat)
                    .reshape([rows.len(), cols])?
                    .into_any()
            } else {
                PyList::new(py, rows)?.into_any()
            }
        }
    })
}

/// What one step of a method did (an entry of ``Calibration.steps``; the
/// JSON document's ``steps``).
#[pyclass(frozen, module = "magcal._magcal", name = "Step")]
pub struct PyStep {
    step: StepDoc,
}

#[pymethods]
impl PyStep {
    /// Step name: 'ellipsoid', 'misalignment', 'non_orthogonality', … .
    #[getter]
    fn name(&self) -> &str {
        &self.step.name
    }

    /// The paper's equations (or algorithm.md sections) the step implements.
    #[getter]
    fn equations(&self) -> &str {
        &self.step.equations
    }

    /// The parameters the step estimated, in display order: name → float,
    /// or a NumPy array for vectors (n,) and matrices (rows, columns).
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.step.parameters.0 {
            d.set_item(k, param_to_py(py, v)?)?;
        }
        Ok(d)
    }

    /// The functional J (eq. 11) before the step, or None.
    #[getter]
    fn j_before(&self) -> Option<f64> {
        self.step.j_before
    }

    /// The functional J (eq. 11) after the step, or None.
    #[getter]
    fn j_after(&self) -> Option<f64> {
        self.step.j_after
    }

    /// Minimiser iterations (0 for a closed-form step).
    #[getter]
    fn iterations(&self) -> usize {
        self.step.iterations
    }

    /// Objective evaluations (0 for a closed-form step).
    #[getter]
    fn evaluations(&self) -> usize {
        self.step.evaluations
    }

    /// Why the minimiser stopped ('gradient_tolerance', …), or None for a
    /// closed-form step.
    #[getter]
    fn termination(&self) -> Option<&str> {
        self.step.termination.as_deref()
    }

    /// Whether the minimiser met a convergence test, or None.
    #[getter]
    fn converged(&self) -> Option<bool> {
        self.step.converged
    }

    /// The minimiser's final gradient norm, or None.
    #[getter]
    fn gradient_norm(&self) -> Option<f64> {
        self.step.gradient_norm
    }

    /// The step as the JSON document's dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        serde_to_py(py, &self.step)
    }

    fn __repr__(&self) -> String {
        let mut s = format!(
            "Step(name='{}', equations='{}'",
            self.step.name, self.step.equations
        );
        if let Some(j) = self.step.j_after {
            s.push_str(&format!(", j_after={}", g(j)));
        }
        if let Some(t) = &self.step.termination {
            s.push_str(&format!(
                ", iterations={}, termination='{t}'",
                self.step.iterations
            ));
        }
        s.push(')');
        s
    }
}

/// Quality figures of a calibration (``Calibration.quality``).
#[pyclass(frozen, module = "magcal._magcal", name = "Quality")]
pub struct PyQuality {
    q: Quality,
}

#[pymethods]
impl PyQuality {
    /// Relative rms of ``|x_c|`` about its mean (0 for a perfect sphere).
    #[getter]
    fn residual_rms(&self) -> f64 {
        self.q.residual_rms
    }

    /// Mean ``|x_c|``, output units.
    #[getter]
    fn field_strength(&self) -> f64 {
        self.q.field_strength
    }

    /// Estimated inclination (dip), degrees, or None if not observable.
    #[getter]
    fn inclination_deg(&self) -> Option<f64> {
        self.q.inclination_deg
    }

    /// Spread (max − min) of the inclination seen in the three turns,
    /// degrees (0 ideally), or None.
    #[getter]
    fn inclination_spread_deg(&self) -> Option<f64> {
        self.q.inclination_spread_deg
    }

    /// Samples rejected as outliers by the robust fit.
    #[getter]
    fn rejected_outliers(&self) -> usize {
        self.q.rejected_outliers
    }

    /// Samples used by the method (after rejection).
    #[getter]
    fn samples_used(&self) -> usize {
        self.q.samples_used
    }

    /// Condition number of the normal matrix of the final fit.
    #[getter]
    fn condition_number(&self) -> f64 {
        self.q.condition_number
    }

    /// Sphere coverage of the corrected samples: a dict with ``fraction``,
    /// ``bins_hit``, ``bins_total`` and ``missing_directions``.
    #[getter]
    fn coverage<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        serde_to_py(py, &self.q.coverage)
    }

    /// Per-turn figures: a list of dicts (``axis``, ``samples``, ``j``,
    /// ``inclination_deg``, ``tilt_deg``), empty without turns.
    #[getter]
    fn turns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        serde_to_py(py, &self.q.turns)
    }

    /// Turns found by automatic detection: a list of dicts (``axis``,
    /// ``pointing``, ``start``, ``end``, ``revolution_deg``, ``source``).
    #[getter]
    fn detected_turns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        serde_to_py(py, &self.q.detected_turns)
    }

    /// Everything, as the JSON document's ``quality`` dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        serde_to_py(py, &self.q)
    }

    fn __repr__(&self) -> String {
        format!(
            "Quality(residual_rms={}, field_strength={}, inclination_deg={}, coverage={}, rejected_outliers={})",
            g(self.q.residual_rms),
            g(self.q.field_strength),
            self.q.inclination_deg.map_or("None".into(), g),
            g(self.q.coverage.fraction),
            self.q.rejected_outliers
        )
    }
}

/// Uncertainty of a calibration (``Calibration.uncertainty``).
#[pyclass(frozen, module = "magcal._magcal", name = "Uncertainty")]
pub struct PyUncertainty {
    u: Uncertainty,
}

#[pymethods]
impl PyUncertainty {
    /// Estimated noise standard deviation per component, input units.
    #[getter]
    fn noise_sigma(&self) -> f64 {
        self.u.noise_sigma
    }

    /// Standard errors of the offset components, shape (3,), input units.
    #[getter]
    fn offset_std<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        vec3_to_py(py, &Vector3::from(self.u.offset_std))
    }

    /// Standard errors of the matrix entries, shape (3, 3), row-major.
    #[getter]
    fn matrix_std<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        rows_to_py(py, &self.u.matrix_std)
    }

    /// Standard error of the inclination, degrees, or None.
    #[getter]
    fn inclination_std_deg(&self) -> Option<f64> {
        self.u.inclination_std_deg
    }

    /// Predicted rms heading error of a level full turn (1σ), degrees, or
    /// None when heading is not observable from the data.
    #[getter]
    fn predicted_heading_error_deg(&self) -> Option<f64> {
        self.u.predicted_heading_error_deg
    }

    /// How the numbers were obtained: 'fisher' or 'bootstrap'.
    #[getter]
    fn basis(&self) -> &str {
        &self.u.basis
    }

    /// Everything, as the JSON document's ``uncertainty`` dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        serde_to_py(py, &self.u)
    }

    fn __repr__(&self) -> String {
        format!(
            "Uncertainty(basis='{}', noise_sigma={}, offset_std={}, predicted_heading_error_deg={})",
            self.u.basis,
            g(self.u.noise_sigma),
            g_vec(&self.u.offset_std),
            self.u.predicted_heading_error_deg.map_or("None".into(), g)
        )
    }
}

#[pymethods]
impl PyCalibration {
    /// A calibration from an offset (3,) and a matrix (3, 3):
    /// ``x_c = matrix @ (x - offset)``; ``method`` names the method that
    /// produced them ('paper', 'full', …).
    #[new]
    #[pyo3(signature = (offset, matrix, method))]
    fn py_new(
        offset: &Bound<'_, PyAny>,
        matrix: &Bound<'_, PyAny>,
        method: &str,
    ) -> PyResult<Self> {
        let method = Method::parse(method).map_err(CoreError)?;
        let offset = f64_array(offset, "offset", Shape::Vec3)?.vector3()?;
        let matrix = f64_array(matrix, "matrix", Shape::Mat3)?.matrix3()?;
        if offset.iter().chain(matrix.iter()).any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(
                "offset and matrix must hold finite numbers",
            ));
        }
        Ok(PyCalibration::new(Calibration::new(method, offset, matrix)))
    }

    /// The method that produced the calibration ('paper', 'mle', …).
    #[getter]
    fn method(&self) -> &'static str {
        self.cal.method.as_str()
    }

    /// Hard-iron offset ``x0``, shape (3,), in the input's units.
    #[getter]
    fn offset<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        vec3_to_py(py, &self.cal.offset)
    }

    /// Correction matrix ``T``, shape (3, 3), row-major:
    /// ``x_c = matrix @ (x - offset)``.
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        mat3_to_py(py, &self.cal.matrix)
    }

    /// Number of samples the calibration was computed from.
    #[getter]
    fn n_samples(&self) -> usize {
        self.cal.n_samples
    }

    /// What each step did, in order (list of :class:`Step`).
    #[getter]
    fn steps(&self) -> Vec<PyStep> {
        self.doc
            .steps
            .iter()
            .map(|s| PyStep { step: s.clone() })
            .collect()
    }

    /// Warnings for the user (the calibration is usable nonetheless).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.cal.warnings.clone()
    }

    /// Quality figures (:class:`Quality`), or None when not computed.
    #[getter]
    fn quality(&self) -> Option<PyQuality> {
        self.cal.quality.clone().map(|q| PyQuality { q })
    }

    /// Uncertainty (:class:`Uncertainty`), or None when not computed.
    #[getter]
    fn uncertainty(&self) -> Option<PyUncertainty> {
        self.cal.uncertainty.clone().map(|u| PyUncertainty { u })
    }

    /// How the handedness, hemisphere and accelerometer sign were settled
    /// (the JSON's ``conventions`` dict), or None.
    #[getter]
    fn conventions<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.cal
            .conventions
            .as_ref()
            .map(|c| crate::convert::serde_to_py(py, c))
            .transpose()
    }

    /// The World Magnetic Model's field at the location and how the data
    /// compare (the JSON's ``earth_field`` dict), or None.
    #[getter]
    fn earth_field<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.cal
            .earth_field
            .as_ref()
            .map(|c| crate::convert::serde_to_py(py, c))
            .transpose()
    }

    /// The predicted heading error with its breakdown, as a dict (the
    /// JSON's ``heading_error``: ``level_turn_deg``, ``all_attitudes_deg``
    /// — None when heading is not observable —, ``noise``, ``tilt``,
    /// ``widening``, ``turn_tilts``, ``assumptions`` …), or None when not
    /// computed.
    #[getter]
    fn heading_error<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.doc
            .heading_error
            .as_ref()
            .map(|h| serde_to_py(py, h))
            .transpose()
    }

    /// What the gyro check found, as a dict (the JSON ``gyro``: ``unit``,
    /// ``how``, ``scale``, ``scale_sigma``, ``rotation_to_magnetometer``,
    /// ``agrees``, ``flipped_axes``, …), or None without a gyro.
    #[getter]
    fn gyro<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.cal
            .gyro
            .as_ref()
            .map(|g| crate::convert::serde_to_py(py, g))
            .transpose()
    }

    /// Corrects raw samples: ``matrix @ (x - offset)`` for one sample of
    /// shape (3,) or for each row of an (N, 3) array; the result has the
    /// shape of ``x``. C-contiguous float64 input is read in place.
    fn apply<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let a = f64_array(x, "x", Shape::Vec3OrRows3)?;
        if a.shape().len() == 1 {
            let v = a.vector3()?;
            let out = self.cal.apply([v.x, v.y, v.z]);
            return Ok(vec3_to_py(py, &Vector3::from(out)).into_any());
        }
        let rows = a.rows()?;
        let cal = &self.cal;
        let out = py.detach(|| cal.apply_all(rows));
        Ok(rows_to_py(py, &out)?.into_any())
    }

    /// The calibration in another tool's own convention, as the text of
    /// the file that tool loads (``magcal export``; docs/cli.md).
    ///
    /// Args:
    ///     fmt: ``"ardupilot"``, ``"px4"``, ``"matlab"``, ``"c-header"`` or
    ///         ``"json"``.
    ///     compass: the compass in the tool's numbering (ArduPilot 1-3,
    ///         PX4 slot 0-3).
    ///     firmware: ArduPilot version, ``"4.2"`` (or later) or ``"4.1"``.
    ///     custom_slot: ArduPilot 4.2+ custom-rotation slot, 1 or 2.
    ///     units: the calibration's input unit: ``"gauss"``, ``"mgauss"``,
    ///         ``"uT"`` or ``"nT"``.
    ///     internal: the board's internal compass (its rotation is dropped).
    ///     device_id: PX4 ``CAL_MAGn_ID``.
    ///     inclination: dip for the heading costs, degrees.
    ///
    /// Returns:
    ///     The file's text. What a target cannot carry is stated in its
    ///     comments (``NOTE: DROPPED``).
    ///
    /// Raises:
    ///     DegenerateDataError: a mirrored correction (det T < 0) for
    ///         ArduPilot or PX4 (the message names the axis permutation).
    ///     InvalidArgumentError: an unknown format or an option out of range.
    #[pyo3(signature = (fmt, *, compass=None, firmware="4.2", custom_slot=1, units="gauss", internal=false, device_id=None, inclination=None))]
    #[allow(clippy::too_many_arguments)]
    fn export(
        &self,
        fmt: &str,
        compass: Option<u8>,
        firmware: &str,
        custom_slot: u8,
        units: &str,
        internal: bool,
        device_id: Option<u32>,
        inclination: Option<f64>,
    ) -> PyResult<String> {
        use magcal_core::export::{self, ArduPilotFirmware, ExportOptions, FieldUnit, Format};
        let ex = crate::errors::ExportErr;
        let format = Format::parse(fmt).map_err(ex)?;
        let opts = ExportOptions {
            compass,
            firmware: ArduPilotFirmware::parse(firmware).map_err(ex)?,
            custom_rotation_slot: custom_slot,
            units: FieldUnit::parse(units).map_err(ex)?,
            internal,
            device_id,
            inclination_deg: inclination,
        };
        Ok(export::export(&self.cal, format, &opts).map_err(ex)?.text)
    }

    /// The ADIS16480 register form of the calibration, by the assumed device
    /// equation ``m_out = (I + S) m_raw + H`` (docs/device.md; the one
    /// implementation is the CLI's): the same dict as the ``adis16480``
    /// section of ``magcal calibrate --registers --json``.
    ///
    /// The offset must be in gauss (the ADIS16480's unit).
    ///
    /// Args:
    ///     normalization: how ``T`` is scaled before it becomes ``I + S``:
    ///         's33' (``1 + s33 = 1``, the paper's eq. 13; default), 'det'
    ///         (as calibrated) or a field strength in gauss (the device then
    ///         reads that strength; needs ``quality``). None means 's33'.
    ///
    /// Returns:
    ///     dict with ``normalization``, ``scale``, ``correction_matrix``,
    ///     ``hard_iron_gauss``, ``hard_iron_codes``, ``soft_iron_codes`` and
    ///     ``registers`` (name, page, address, word, code in write order).
    ///
    /// Raises:
    ///     DeviceError: a value does not fit its 16-bit register (nothing is
    ///     clipped), or the scale is not positive.
    #[pyo3(signature = (normalization=None))]
    fn adis16480_registers<'py>(
        &self,
        py: Python<'py>,
        normalization: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let norm = if let Some(normalization) = normalization.filter(|n| !n.is_none()) {
            device_normalization(normalization)?
        } else {
            DeviceNormalization::S33
        };
        let mean = self.cal.quality.as_ref().map(|q| q.field_strength);
        if matches!(norm, DeviceNormalization::FieldStrength(_)) && mean.is_none() {
            return Err(PyValueError::new_err(
                "a field-strength normalisation needs the calibration's quality figures (its mean |x_c|); this calibration has none",
            ));
        }
        let d = device_correction(
            &self.cal.offset,
            &self.cal.matrix,
            norm,
            mean.unwrap_or(f64::NAN),
        )
        .map_err(RegError)?;
        serde_to_py(py, &AdisDoc::from_correction(&d))
    }

    /// The calibration as JSON, schema ``magcal.calibration/1`` — the
    /// document ``magcal calibrate --json`` writes (docs/cli.md).
    fn to_json(&self) -> String {
        self.doc.to_json_pretty()
    }

    /// Reads a ``magcal.calibration/1`` document (from ``to_json()`` or
    /// ``magcal calibrate --json``).
    ///
    /// Raises:
    ///     DocumentError: not such a document.
    ///     InvalidArgumentError: an unknown method name.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<PyCalibration> {
        let doc = CalibrationDoc::from_json(text).map_err(JsonDocError)?;
        let cal = doc.to_calibration().map_err(JsonDocError)?;
        Ok(PyCalibration { cal, doc })
    }

    /// Did this sensor's calibration change? Compares this calibration with
    /// ``other`` on raw samples generated from this one's model of the
    /// sensor (its inverse correction of a field at its strength and
    /// inclination), corrected by both — ``magcal compare a.json b.json``.
    ///
    /// Args:
    ///     other: the other :class:`Calibration` of the same sensor.
    ///     inclination_deg: the field's inclination, degrees, used only
    ///         when this calibration has none of its own.
    ///
    /// Returns:
    ///     dict with ``inclination_deg``, ``field_strength``,
    ///     ``heading_max_deg`` and ``heading_rms_deg`` (a level full turn),
    ///     ``angle_max_deg`` and ``angle_rms_deg`` (all attitudes),
    ///     ``combined_uncertainty_deg`` and ``exceeds_uncertainty`` (None
    ///     when either has no predicted heading error) and ``verdict``.
    ///
    /// Raises:
    ///     InvalidArgumentError: no inclination (neither this calibration's
    ///         nor ``inclination_deg``), or a singular matrix.
    #[pyo3(signature = (other, inclination_deg=None))]
    fn compare<'py>(
        &self,
        py: Python<'py>,
        other: &Bound<'py, PyCalibration>,
        inclination_deg: Option<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let own = self.cal.quality.as_ref().and_then(|q| q.inclination_deg);
        let incl = own.or(inclination_deg).unwrap_or(f64::NAN);
        let c =
            magcal_core::compare::compare(&self.cal, &other.get().cal, incl).map_err(CoreError)?;
        serde_to_py(py, &c)
    }

    /// Pickle support (so a calibration can leave a worker process:
    /// multiprocessing, Dask, Ray, Spark): the calibration is rebuilt by
    /// ``magcal._magcal._calibration_from_json`` from its JSON document,
    /// which holds every field (numbers written to round-trip exactly).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let rebuild = py
            .import("magcal._magcal")?
            .getattr("_calibration_from_json")?;
        Ok((rebuild, (self.doc.to_json_pretty(),)))
    }

    fn __repr__(&self) -> String {
        let c = &self.cal;
        let mut s = format!(
            "Calibration(method='{}', offset={}, matrix={}, n_samples={}",
            c.method.as_str(),
            g_vec(c.offset.as_slice()),
            g_rows(&matrix_rows(&c.matrix)),
            c.n_samples
        );
        if let Some(q) = &c.quality {
            s.push_str(&format!(", residual_rms={}", g(q.residual_rms)));
        }
        if let Some(e) = c
            .uncertainty
            .as_ref()
            .and_then(|u| u.predicted_heading_error_deg)
        {
            s.push_str(&format!(", predicted_heading_error_deg={}", g(e)));
        }
        s.push_str(&format!(
            ", steps={}, warnings={})",
            self.doc.steps.len(),
            c.warnings.len()
        ));
        s
    }
}
