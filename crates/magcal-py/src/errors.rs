//! The exception hierarchy under `magcal.MagcalError`, and the mapping from
//! every Rust error the bindings can meet.
//!
//! The pattern is polars': a local newtype per foreign error ([`CoreError`]
//! wraps [`magcal_core::Error`]) with `From<…> for PyErr`, so a binding
//! writes `core_fn(…).map_err(CoreError)?` and never builds an exception by
//! hand.
//!
//! ```text
//! MagcalError(Exception)
//! ├── RefusedError                the data cannot be calibrated
//! │   ├── InsufficientDataError   too few samples / turns / orientations
//! │   ├── DegenerateDataError     the data do not define an ellipsoid, a
//! │   │                           Cholesky pivot, inconsistent axes, saturation
//! │   ├── NonFiniteError(…, ValueError)   a NaN or infinite sample
//! │   └── NotConvergedError       a minimisation hit its limit
//! ├── UsageError(…, ValueError)   the call is wrong, not the data
//! │   └── InvalidArgumentError    an argument outside its domain,
//! │                               channels of different lengths
//! ├── LogFormatError              a CSV or log.bin that cannot be read
//! ├── DocumentError(…, ValueError)        not a magcal.calibration/1 JSON
//! ├── DeviceError                 the ADIS16480 / Bus Pirate side, register range
//! └── InternalError               a caught panic: a bug, please report it
//! ```
//!
//! `except magcal.RefusedError` skips files that cannot be calibrated
//! without hiding bugs (`InternalError`) or mistakes in the call
//! (`UsageError`). Every instance pickles (type, message, `kind`,
//! `details`).
//!
//! Every instance carries `kind` (the Rust variant's name, e.g.
//! `"TooFewSamples"`) and `details` (a dict of the variant's data).
//! Classes deriving from `ValueError` too can be caught either way.

use magcal_core::Error;
use magcal_io::adis16480::correction::RegisterError;
use magcal_io::csv_input::InputError;
use magcal_io::json::DocError;
use magcal_io::logfile::LogError;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

/// The exception classes, created once per interpreter.
pub struct Exceptions {
    /// `MagcalError`, the root.
    pub magcal: Py<PyType>,
    /// `InsufficientDataError`.
    pub insufficient: Py<PyType>,
    /// `DegenerateDataError`.
    pub degenerate: Py<PyType>,
    /// `NonFiniteError`.
    pub non_finite: Py<PyType>,
    /// `NotConvergedError`.
    pub not_converged: Py<PyType>,
    /// `InvalidArgumentError`.
    pub invalid_argument: Py<PyType>,
    /// `LogFormatError`.
    pub log_format: Py<PyType>,
    /// `DocumentError`.
    pub document: Py<PyType>,
    /// `DeviceError`.
    pub device: Py<PyType>,
    /// `RefusedError`, the base of the refusals.
    pub refused: Py<PyType>,
    /// `UsageError`, the base of the usage errors.
    pub usage: Py<PyType>,
    /// `InternalError`, a caught panic.
    pub internal: Py<PyType>,
}

static EXCEPTIONS: PyOnceLock<Exceptions> = PyOnceLock::new();

const MAGCAL_DOC: &str = "Base class of every error magcal raises on purpose.\n\n\
Attributes:\n    kind: the name of the Rust error variant, e.g. ``'TooFewSamples'``.\n    \
details: a dict of that variant's data (counts, indices, values).\n    \
code: the stable machine-readable code, e.g. ``'E001-too-few-samples'`` \
(docs/errors.md lists them).";

fn new_class<'py>(
    py: Python<'py>,
    name: &str,
    bases: &[&Bound<'py, PyAny>],
    doc: &str,
) -> PyResult<Py<PyType>> {
    let ns = PyDict::new(py);
    ns.set_item("__doc__", doc)?;
    ns.set_item("__module__", "magcal")?;
    let bases = PyTuple::new(py, bases)?;
    let cls = py
        .import("builtins")?
        .getattr("type")?
        .call1((name, bases, ns))?;
    Ok(cls.cast_into::<PyType>()?.unbind())
}

fn create(py: Python<'_>) -> PyResult<Exceptions> {
    let exc = py.get_type::<PyException>().into_any();
    let value = py.get_type::<PyValueError>().into_any();
    let magcal = new_class(py, "MagcalError", &[&exc], MAGCAL_DOC)?;
    let root = magcal.bind(py).clone().into_any();
    let sub = |name: &str, doc: &str| new_class(py, name, &[&root], doc);
    let refused = sub(
        "RefusedError",
        "The data cannot be calibrated (the base of InsufficientDataError, \
         DegenerateDataError, NonFiniteError and NotConvergedError): catch it to skip a \
         log that cannot be calibrated without hiding a bug (InternalError) or a wrong \
         call (UsageError). The message says what to record instead.",
    )?;
    let usage = new_class(
        py,
        "UsageError",
        &[&root, &value],
        "The call is wrong, not the data: an argument outside its domain, options that \
         do not fit (also a ValueError).",
    )?;
    let refused_b = refused.bind(py).clone().into_any();
    let usage_b = usage.bind(py).clone().into_any();
    let refusal = |name: &str, doc: &str| new_class(py, name, &[&refused_b], doc);
    Ok(Exceptions {
        insufficient: refusal(
            "InsufficientDataError",
            "The data are not enough to calibrate: too few samples, a missing, short or \
             incomplete turn, too few static samples, gravity seen along too few directions, \
             or samples on a line or a plane. The message says what to record instead.",
        )?,
        degenerate: refusal(
            "DegenerateDataError",
            "The data do not define what the method needs: the fitted quadric is not an \
             ellipsoid, the design is rank-deficient, a matrix is not positive definite, the \
             turns do not fit right-handed body axes, the sensor saturated, or another data \
             condition (kind 'DataCondition': samples too large to accumulate, turns that \
             disagree on the vertical, a singular fitted correction).",
        )?,
        non_finite: new_class(
            py,
            "NonFiniteError",
            &[&refused_b, &value],
            "A sample holds NaN or an infinity (also a ValueError).",
        )?,
        not_converged: refusal(
            "NotConvergedError",
            "A minimisation stopped before any convergence test passed (its iteration limit).",
        )?,
        invalid_argument: new_class(
            py,
            "InvalidArgumentError",
            &[&usage_b],
            "An argument is outside its domain, or per-sample channels have different \
             lengths (a UsageError, so also a ValueError).",
        )?,
        log_format: sub(
            "LogFormatError",
            "A CSV or log.bin file does not have the documented format (the message names \
             the line or byte).",
        )?,
        document: new_class(
            py,
            "DocumentError",
            &[&root, &value],
            "Text that is not a magcal.calibration/1 JSON document (also a ValueError).",
        )?,
        device: sub(
            "DeviceError",
            "The ADIS16480 side: a correction that does not fit its registers, or a serial \
             or device failure.",
        )?,
        internal: sub(
            "InternalError",
            "magcal panicked: a bug, never the data's fault. Please report it with the call \
             and the input (details['panic'] holds the panic message).",
        )?,
        refused,
        usage,
        magcal,
    })
}

/// The exception classes (created on first use; the module creates them
/// at import).
///
/// # Errors
/// Only if the interpreter cannot create a class.
pub fn exceptions(py: Python<'_>) -> PyResult<&Exceptions> {
    EXCEPTIONS.get_or_try_init(py, || create(py))
}

/// Adds the classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let e = exceptions(py)?;
    for (name, cls) in [
        ("MagcalError", &e.magcal),
        ("InsufficientDataError", &e.insufficient),
        ("DegenerateDataError", &e.degenerate),
        ("NonFiniteError", &e.non_finite),
        ("NotConvergedError", &e.not_converged),
        ("InvalidArgumentError", &e.invalid_argument),
        ("LogFormatError", &e.log_format),
        ("DocumentError", &e.document),
        ("DeviceError", &e.device),
        ("RefusedError", &e.refused),
        ("UsageError", &e.usage),
        ("InternalError", &e.internal),
    ] {
        m.add(name, cls.bind(py))?;
    }
    Ok(())
}

/// Which class an error maps to.
#[derive(Debug, Clone, Copy)]
pub enum Class {
    /// `MagcalError` itself (variants added to the core later).
    Magcal,
    /// `InsufficientDataError`.
    Insufficient,
    /// `DegenerateDataError`.
    Degenerate,
    /// `NonFiniteError`.
    NonFinite,
    /// `NotConvergedError`.
    NotConverged,
    /// `InvalidArgumentError`.
    InvalidArgument,
    /// `LogFormatError`.
    LogFormat,
    /// `DocumentError`.
    Document,
    /// `DeviceError`.
    Device,
    /// `InternalError`.
    Internal,
}

/// One datum of an error, for `details`.
#[derive(Debug, Clone)]
pub enum Detail {
    /// A count or index.
    Int(u64),
    /// A number.
    Float(f64),
    /// A name or text.
    Text(String),
    /// A vector.
    Floats(Vec<f64>),
}

impl<'py> IntoPyObject<'py> for Detail {
    type Target = PyAny;
    type Output = Bound<'py, PyAny>;
    type Error = PyErr;

    fn into_pyobject(self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(match self {
            Detail::Int(v) => v.into_pyobject(py)?.into_any(),
            Detail::Float(v) => v.into_pyobject(py)?.into_any(),
            Detail::Text(v) => v.into_pyobject(py)?.into_any(),
            Detail::Floats(v) => v.into_pyobject(py)?.into_any(),
        })
    }
}

/// Builds the exception instance: `cls(message)` with `kind`, `details`
/// and `code` set (the code looked up from `kind` and the message,
/// `magcal_core::codes::error_code`).
pub fn make_err(class: Class, kind: &str, message: String, details: Vec<(&str, Detail)>) -> PyErr {
    let code = magcal_core::codes::error_code(kind, &message);
    make_err_coded(class, kind, code, message, details)
}

/// As [`make_err`], with the code given.
pub fn make_err_coded(
    class: Class,
    kind: &str,
    code: &str,
    message: String,
    details: Vec<(&str, Detail)>,
) -> PyErr {
    Python::attach(|py| match build(py, class, kind, code, message, details) {
        Ok(e) | Err(e) => e,
    })
}

fn build(
    py: Python<'_>,
    class: Class,
    kind: &str,
    code: &str,
    message: String,
    details: Vec<(&str, Detail)>,
) -> PyResult<PyErr> {
    let e = exceptions(py)?;
    let cls = match class {
        Class::Magcal => &e.magcal,
        Class::Insufficient => &e.insufficient,
        Class::Degenerate => &e.degenerate,
        Class::NonFinite => &e.non_finite,
        Class::NotConverged => &e.not_converged,
        Class::InvalidArgument => &e.invalid_argument,
        Class::LogFormat => &e.log_format,
        Class::Document => &e.document,
        Class::Device => &e.device,
        Class::Internal => &e.internal,
    };
    let inst = cls.bind(py).call1((message,))?;
    inst.setattr("kind", kind)?;
    inst.setattr("code", code)?;
    let d = PyDict::new(py);
    for (k, v) in details {
        d.set_item(k, v)?;
    }
    inst.setattr("details", d)?;
    Ok(PyErr::from_value(inst))
}

/// A [`magcal_core::Error`] on its way to Python.
#[derive(Debug)]
pub struct CoreError(pub Error);

impl From<Error> for CoreError {
    fn from(e: Error) -> Self {
        CoreError(e)
    }
}

/// The class, variant name and data of a core error.
pub fn classify(e: &Error) -> (Class, &'static str, Vec<(&'static str, Detail)>) {
    use Detail::{Float, Floats, Int, Text};
    let int = |v: usize| Int(v as u64);
    let axis = |a: &magcal_core::Axis| Text(a.as_str().to_string());
    match e {
        Error::TooFewSamples { got, need, what } => (
            Class::Insufficient,
            "TooFewSamples",
            vec![
                ("got", int(*got)),
                ("need", int(*need)),
                ("what", Text((*what).to_string())),
            ],
        ),
        Error::NonFiniteSample { index, value } => (
            Class::NonFinite,
            "NonFiniteSample",
            vec![("index", int(*index)), ("value", Float(*value))],
        ),
        Error::LinearData { ratio } => (
            Class::Insufficient,
            "LinearData",
            vec![("ratio", Float(*ratio))],
        ),
        Error::PlanarData { ratio } => (
            Class::Insufficient,
            "PlanarData",
            vec![("ratio", Float(*ratio))],
        ),
        Error::RankDeficient { rcond } => (
            Class::Degenerate,
            "RankDeficient",
            vec![("rcond", Float(*rcond))],
        ),
        Error::NotAnEllipsoid { eigenvalues } => (
            Class::Degenerate,
            "NotAnEllipsoid",
            vec![("eigenvalues", Floats(eigenvalues.to_vec()))],
        ),
        Error::NotPositiveDefinite { pivot, value } => (
            Class::Degenerate,
            "NotPositiveDefinite",
            vec![("pivot", int(*pivot)), ("value", Float(*value))],
        ),
        Error::MissingTurn { axis: a } => {
            (Class::Insufficient, "MissingTurn", vec![("axis", axis(a))])
        }
        Error::TurnTooShort { axis: a, got, need } => (
            Class::Insufficient,
            "TurnTooShort",
            vec![("axis", axis(a)), ("got", int(*got)), ("need", int(*need))],
        ),
        Error::IncompleteTurn { axis: a, gap_deg } => (
            Class::Insufficient,
            "IncompleteTurn",
            vec![("axis", axis(a)), ("gap_deg", Float(*gap_deg))],
        ),
        Error::LabelCount { got, samples } => (
            Class::InvalidArgument,
            "LabelCount",
            vec![("got", int(*got)), ("samples", int(*samples))],
        ),
        Error::NotConverged {
            step,
            termination,
            iterations,
            cost,
        } => (
            Class::NotConverged,
            "NotConverged",
            vec![
                ("step", Text((*step).to_string())),
                ("termination", Text(termination.as_str().to_string())),
                ("iterations", int(*iterations)),
                ("cost", Float(*cost)),
            ],
        ),
        Error::AxesInconsistent { residual_deg } => (
            Class::Degenerate,
            "AxesInconsistent",
            vec![("residual_deg", Float(*residual_deg))],
        ),
        Error::LengthMismatch { what, got, samples } => (
            Class::InvalidArgument,
            "LengthMismatch",
            vec![
                ("what", Text((*what).to_string())),
                ("got", int(*got)),
                ("samples", int(*samples)),
            ],
        ),
        Error::NotStatic {
            got,
            need,
            tolerance_pct,
        } => (
            Class::Insufficient,
            "NotStatic",
            vec![
                ("got", int(*got)),
                ("need", int(*need)),
                ("tolerance_pct", Float(*tolerance_pct)),
            ],
        ),
        Error::GravityNotVaried { ratio } => (
            Class::Insufficient,
            "GravityNotVaried",
            vec![("ratio", Float(*ratio))],
        ),
        Error::TooFewPoses { got, need, missing } => (
            Class::Insufficient,
            "TooFewPoses",
            vec![
                ("got", int(*got)),
                ("need", int(*need)),
                ("missing", Text(missing.clone())),
            ],
        ),
        Error::Saturated {
            component,
            value,
            count,
        } => (
            Class::Degenerate,
            "Saturated",
            vec![
                ("component", axis(component)),
                ("value", Float(*value)),
                ("count", int(*count)),
            ],
        ),
        Error::InvalidArgument(msg) => (
            Class::InvalidArgument,
            "InvalidArgument",
            vec![("reason", Text(msg.clone()))],
        ),
        Error::DataCondition(msg) => (
            Class::Degenerate,
            "DataCondition",
            vec![("reason", Text(msg.clone()))],
        ),
        Error::Conventions(msg) => (
            Class::Degenerate,
            "Conventions",
            vec![("reason", Text(msg.clone()))],
        ),
        Error::Interrupted => (Class::Magcal, "Interrupted", vec![]),
        // `Error` is #[non_exhaustive]: a variant added to the core later
        // is still a MagcalError, with its Debug text as the only detail.
        #[allow(unreachable_patterns)]
        other => (
            Class::Magcal,
            "Other",
            vec![("debug", Text(format!("{other:?}")))],
        ),
    }
}

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        let (class, kind, details) = classify(&e.0);
        make_err(class, kind, e.0.to_string(), details)
    }
}

/// A CSV reading error on its way to Python.
#[derive(Debug)]
pub struct CsvError(pub InputError);

impl From<CsvError> for PyErr {
    fn from(e: CsvError) -> PyErr {
        let msg = e.0.to_string();
        match e.0 {
            InputError::Open { path, source } => {
                // FileNotFoundError / PermissionError / … as Python would.
                let os: PyErr = source.into();
                Python::attach(|py| {
                    let v = os.value(py);
                    let _ = v.setattr("filename", path.display().to_string());
                });
                os
            }
            InputError::Read(source) => source.into(),
            InputError::NonFiniteMag {
                line,
                column,
                value,
            } => make_err(
                Class::NonFinite,
                "NonFiniteMag",
                msg,
                vec![
                    ("line", Detail::Int(line)),
                    ("column", Detail::Text(column.to_string())),
                    ("value", Detail::Float(value)),
                ],
            ),
            InputError::BadNumber { line, column, text } => make_err(
                Class::LogFormat,
                "BadNumber",
                msg,
                vec![
                    ("line", Detail::Int(line)),
                    ("column", Detail::Text(column.to_string())),
                    ("text", Detail::Text(text)),
                ],
            ),
            InputError::BadTurn { line, text } => make_err(
                Class::LogFormat,
                "BadTurn",
                msg,
                vec![("line", Detail::Int(line)), ("text", Detail::Text(text))],
            ),
            InputError::RaggedRow {
                line,
                expected,
                found,
            } => make_err(
                Class::LogFormat,
                "RaggedRow",
                msg,
                vec![
                    ("line", Detail::Int(line)),
                    ("expected", Detail::Int(expected)),
                    ("found", Detail::Int(found)),
                ],
            ),
            InputError::MissingColumns { missing, found } => make_err(
                Class::LogFormat,
                "MissingColumns",
                msg,
                vec![
                    ("missing", Detail::Text(missing.join(","))),
                    ("found", Detail::Text(found.join(","))),
                ],
            ),
            InputError::DuplicateColumn { name, line } => make_err(
                Class::LogFormat,
                "DuplicateColumn",
                msg,
                vec![
                    ("name", Detail::Text(name.to_string())),
                    ("line", Detail::Int(line)),
                ],
            ),
            InputError::NotUtf8 { line, field } => make_err(
                Class::LogFormat,
                "NotUtf8",
                msg,
                vec![("line", Detail::Int(line)), ("field", Detail::Int(field))],
            ),
            InputError::NoHeader => make_err(Class::LogFormat, "NoHeader", msg, vec![]),
            InputError::NoDataRows { header_line } => make_err(
                Class::Insufficient,
                "NoDataRows",
                msg,
                vec![("header_line", Detail::Int(header_line))],
            ),
            #[allow(unreachable_patterns)]
            other => make_err(
                Class::LogFormat,
                "Csv",
                msg,
                vec![("debug", Detail::Text(format!("{other:?}")))],
            ),
        }
    }
}

/// A `log.bin` reading error on its way to Python.
#[derive(Debug)]
pub struct BinLogError(pub LogError);

impl From<BinLogError> for PyErr {
    fn from(e: BinLogError) -> PyErr {
        let e = match e.0 {
            LogError::Io(source) => return source.into(),
            other => other,
        };
        let msg = e.to_string();
        let kind = match &e {
            LogError::NotALog => "NotALog",
            LogError::TruncatedHeader { .. } => "TruncatedHeader",
            LogError::UnsupportedVersion { .. } => "UnsupportedVersion",
            LogError::BadHeader(_) => "BadHeader",
            LogError::NoRecords { .. } => "NoRecords",
            LogError::UnknownLayout { .. } => "UnknownLayout",
            LogError::Io(_) => "Io",
            #[allow(unreachable_patterns)]
            _ => "LogBin",
        };
        // A log with no records is readable but has nothing to calibrate.
        let class = if kind == "NoRecords" {
            Class::Insufficient
        } else {
            Class::LogFormat
        };
        make_err(
            class,
            kind,
            msg,
            vec![("debug", Detail::Text(format!("{e:?}")))],
        )
    }
}

/// An ADIS16480 register conversion error on its way to Python.
#[derive(Debug)]
pub struct RegError(pub RegisterError);

impl From<RegError> for PyErr {
    fn from(e: RegError) -> PyErr {
        let msg = e.0.to_string();
        match e.0 {
            RegisterError::OutOfRange {
                register,
                value,
                code,
                ..
            } => make_err(
                Class::Device,
                "OutOfRange",
                msg,
                vec![
                    ("register", Detail::Text(register.to_string())),
                    ("value", Detail::Float(value)),
                    ("code", Detail::Float(code)),
                ],
            ),
            RegisterError::BadScale {
                normalization,
                scale,
            } => make_err(
                Class::Device,
                "BadScale",
                msg,
                vec![
                    ("normalization", Detail::Text(normalization.to_string())),
                    ("scale", Detail::Float(scale)),
                ],
            ),
            #[allow(unreachable_patterns)]
            other => make_err(
                Class::Device,
                "Register",
                msg,
                vec![("debug", Detail::Text(format!("{other:?}")))],
            ),
        }
    }
}

/// A calibration document error on its way to Python.
#[derive(Debug)]
pub struct JsonDocError(pub DocError);

impl From<JsonDocError> for PyErr {
    fn from(e: JsonDocError) -> PyErr {
        match e.0 {
            DocError::Core(core) => CoreError(core).into(),
            DocError::Schema { found, expected } => make_err(
                Class::Document,
                "Schema",
                format!("the document's schema is '{found}', expected '{expected}'"),
                vec![
                    ("found", Detail::Text(found)),
                    ("expected", Detail::Text(expected.to_string())),
                ],
            ),
            other => make_err(Class::Document, "Json", other.to_string(), vec![]),
        }
    }
}

/// What can go wrong inside a guarded core call: a refusal, or a panic
/// (a bug), which must not reach Python as `PanicException` (a
/// `BaseException` that `except Exception` misses).
#[derive(Debug)]
pub enum Failure {
    /// The core's refusal.
    Core(Error),
    /// A panic, with its message.
    Panic(String),
}

impl From<Failure> for PyErr {
    fn from(f: Failure) -> PyErr {
        match f {
            Failure::Core(e) => CoreError(e).into(),
            Failure::Panic(msg) => make_err(
                Class::Internal,
                "InternalError",
                format!("internal error in magcal (please report it): {msg}"),
                vec![("panic", Detail::Text(msg))],
            ),
        }
    }
}

/// Runs a core call, turning a panic into [`Failure::Panic`]. Safe to run
/// without the GIL.
pub fn guarded<T>(f: impl FnOnce() -> Result<T, Error>) -> Result<T, Failure> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r.map_err(Failure::Core),
        Err(payload) => Err(Failure::Panic(panic_message(payload.as_ref()))),
    }
}

/// Runs an infallible core call, turning a panic into [`Failure::Panic`].
pub fn guarded_ok<T>(f: impl FnOnce() -> T) -> Result<T, Failure> {
    guarded(|| Ok(f()))
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// Runs a long core call without the GIL, with Ctrl-C working: the core's
/// [`magcal_core::interrupt`] check is `py.check_signals()` (taken with
/// the GIL at most every 50 ms), and the `KeyboardInterrupt` (or whatever
/// a signal handler raised) is raised once the call has unwound, whatever
/// it returned.
///
/// # Errors
/// The signal handler's exception, else the call's [`Failure`].
pub fn detach_interruptible<T: Send>(
    py: Python<'_>,
    f: impl FnOnce() -> Result<T, Error> + Send,
) -> PyResult<T> {
    // Signal handlers run on the main thread only (`check_signals` is a
    // no-op elsewhere): from another thread, just release the GIL.
    if !on_main_thread(py) {
        return Ok(py.detach(|| guarded(f))?);
    }
    let raised: std::sync::Arc<std::sync::Mutex<Option<PyErr>>> = Default::default();
    let slot = raised.clone();
    let r = py.detach(move || {
        magcal_core::interrupt::with_check(
            move || {
                Python::attach(|py| match py.check_signals() {
                    Ok(()) => false,
                    Err(e) => {
                        if let Ok(mut s) = slot.lock() {
                            *s = Some(e);
                        }
                        true
                    }
                })
            },
            || guarded(f),
        )
    });
    if let Some(e) = raised.lock().ok().and_then(|mut s| s.take()) {
        return Err(e);
    }
    Ok(r?)
}

/// Runs `f` on another thread without the GIL while this thread checks for
/// signals every 50 ms; on one, `cancel` is set (the work should check it
/// and stop, e.g. through [`magcal_core::interrupt::with_check`]) and the
/// signal handler's exception is returned once the work has ended.
///
/// # Errors
/// The signal handler's exception.
pub fn detach_cancellable<T: Send>(
    py: Python<'_>,
    f: impl FnOnce(&std::sync::Arc<std::sync::atomic::AtomicBool>) -> T + Send,
) -> PyResult<T> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let cancel = std::sync::Arc::new(AtomicBool::new(false));
    let (out, raised) = py.detach(|| {
        std::thread::scope(|s| {
            let work = s.spawn(|| f(&cancel));
            let mut raised = None;
            while !work.is_finished() {
                std::thread::sleep(magcal_core::interrupt::CHECK_INTERVAL);
                if raised.is_none()
                    && let Err(e) = Python::attach(|py| py.check_signals())
                {
                    raised = Some(e);
                    cancel.store(true, Ordering::Relaxed);
                }
            }
            (work.join(), raised)
        })
    });
    if let Some(e) = raised {
        return Err(e);
    }
    match out {
        Ok(v) => Ok(v),
        Err(payload) => Err(Failure::Panic(panic_message(payload.as_ref())).into()),
    }
}

/// Whether the calling thread is Python's main thread (where signal
/// handlers run).
fn on_main_thread(py: Python<'_>) -> bool {
    (|| -> PyResult<bool> {
        let threading = py.import("threading")?;
        let current = threading.call_method0("current_thread")?;
        let main = threading.call_method0("main_thread")?;
        Ok(current.is(&main))
    })()
    .unwrap_or(false)
}

/// A magcal-io error that is not a CSV or log.bin one (a flight log, an
/// unknown format): `LogFormatError`, or `InsufficientDataError` when the
/// log is readable but its data cannot be calibrated (exit code 1).
pub struct IoError(pub magcal_io::Error);

impl From<IoError> for PyErr {
    fn from(e: IoError) -> PyErr {
        let e = match e.0 {
            magcal_io::Error::Open { source, .. } => return source.into(),
            magcal_io::Error::Csv(c) => return CsvError(c).into(),
            magcal_io::Error::Log(l) => return BinLogError(l).into(),
            other => other,
        };
        let kind = match &e {
            magcal_io::Error::ArduPilot(_) => "ArduPilot",
            magcal_io::Error::Px4(_) => "Px4",
            magcal_io::Error::UnknownFormat { .. } => "UnknownFormat",
            magcal_io::Error::UnsupportedFormat { .. } => "UnsupportedFormat",
            _ => "Io",
        };
        let class = if e.exit_code() == 1 {
            Class::Insufficient
        } else {
            Class::LogFormat
        };
        make_err_coded(
            class,
            kind,
            e.code(),
            e.to_string(),
            vec![("debug", Detail::Text(format!("{e:?}")))],
        )
    }
}

/// An export refusal on its way to Python: a mirrored correction is a
/// `DegenerateDataError`, a bad option an `InvalidArgumentError`.
#[derive(Debug)]
pub struct ExportErr(pub magcal_core::export::ExportError);

impl From<ExportErr> for PyErr {
    fn from(e: ExportErr) -> PyErr {
        use magcal_core::export::ExportError;
        let msg = e.0.to_string();
        match e.0 {
            ExportError::Mirrored { target, det, fix } => make_err(
                Class::Degenerate,
                "Mirrored",
                msg,
                vec![
                    ("target", Detail::Text(target.to_string())),
                    ("det", Detail::Float(det)),
                    ("fix", Detail::Text(fix)),
                ],
            ),
            ExportError::InvalidArgument(reason) => make_err(
                Class::InvalidArgument,
                "InvalidArgument",
                msg,
                vec![("reason", Detail::Text(reason))],
            ),
            #[allow(unreachable_patterns)]
            other => make_err(
                Class::Magcal,
                "Other",
                msg,
                vec![("debug", Detail::Text(format!("{other:?}")))],
            ),
        }
    }
}
