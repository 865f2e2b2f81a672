//! `read_log()`: the samples of a `log.bin` (from `magcal capture`) or a CSV
//! file, read by the readers the CLI uses (`magcal_io::log_input`,
//! `magcal_io::csv_input`) — the format is detected from the first bytes,
//! as `magcal calibrate` does.

use std::path::PathBuf;

use magcal_core::Axis;
use magcal_io::csv_input::Samples;
use magcal_io::log_input;
use magcal_io::logfile::{Header, ReadStats};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{json_to_py, rows_to_py, slice_to_py, turns_to_py};
use crate::errors::BinLogError;

/// The samples of a log file, column by column (from :func:`read_log`).
#[pyclass(frozen, module = "magcal._magcal", name = "LogData")]
pub struct PyLogData {
    samples: Samples,
    format: &'static str,
    path: PathBuf,
    metadata: Py<PyDict>,
}

#[pymethods]
impl PyLogData {
    /// Magnetometer samples, shape (N, 3), in the file's units (gauss for an
    /// ADIS16480 log.bin).
    #[getter]
    fn mag<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows_to_py(py, &self.samples.mag)
    }

    /// Accelerometer samples, shape (N, 3), or None if the file has none.
    #[getter]
    fn accel<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        self.samples
            .accel
            .as_deref()
            .map(|a| rows_to_py(py, a))
            .transpose()
    }

    /// Gyroscope samples, shape (N, 3) (rad/s for a log.bin), or None.
    #[getter]
    fn gyro<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        self.samples
            .gyro
            .as_deref()
            .map(|a| rows_to_py(py, a))
            .transpose()
    }

    /// Time stamps, shape (N,), seconds, or None.
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.samples.time.as_deref().map(|t| slice_to_py(py, t))
    }

    /// Turn labels, an array of 'x', 'y', 'z' or '' (dtype '<U1'), or None:
    /// the CSV's ``turn`` column, or for a log.bin the turns found from the
    /// accelerometer and gyro.
    #[getter]
    fn turns<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.samples
            .turns
            .as_deref()
            .map(|t: &[Option<Axis>]| turns_to_py(py, t))
            .transpose()
    }

    /// Where each sample came from: the file line (CSV, 1-based) or the
    /// record's sequence number + 1 (log.bin), shape (N,).
    #[getter]
    fn lines<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        PyArray1::from_slice(py, &self.samples.lines)
    }

    /// 'csv', 'log.bin' or 'ardupilot'.
    #[getter]
    fn format(&self) -> &'static str {
        self.format
    }

    /// The path read (a pathlib.Path).
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// What the file says about itself: for a CSV ``ignored_columns``; for a
    /// log.bin the header (``device``, ``prod_id``, ``serial_num``,
    /// ``rate_hz``, ``start_unix_ns``, the free ``metadata``) and the
    /// reader's ``stats`` (records, corrupt, truncated_bytes,
    /// sequence_gaps, resyncs, summary).
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> Bound<'py, PyDict> {
        self.metadata.bind(py).clone()
    }

    fn __len__(&self) -> usize {
        self.samples.len()
    }

    fn __repr__(&self) -> String {
        let s = &self.samples;
        let mut channels = vec!["mag"];
        if s.accel.is_some() {
            channels.push("accel");
        }
        if s.gyro.is_some() {
            channels.push("gyro");
        }
        if s.time.is_some() {
            channels.push("time");
        }
        if s.turns.is_some() {
            channels.push("turns");
        }
        format!(
            "LogData(format='{}', path='{}', samples={}, channels=[{}])",
            self.format,
            self.path.display(),
            s.len(),
            channels
                .iter()
                .map(|c| format!("'{c}'"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

fn header_dict<'py>(
    py: Python<'py>,
    h: &Header,
    stats: &ReadStats,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("device", h.device_description())?;
    d.set_item("version_minor", h.version_minor)?;
    d.set_item("layout", h.layout)?;
    d.set_item("prod_id", h.prod_id)?;
    d.set_item("firm_rev", h.firm_rev)?;
    d.set_item("serial_num", h.serial_num)?;
    d.set_item("dec_rate", h.dec_rate)?;
    d.set_item("start_unix_ns", h.start_unix_ns)?;
    d.set_item("rate_hz", h.rate_hz)?;
    d.set_item(
        "metadata",
        json_to_py(py, &serde_json::Value::Object(h.metadata.clone()))?,
    )?;
    let st = PyDict::new(py);
    st.set_item("records", stats.records)?;
    st.set_item("corrupt", stats.corrupt)?;
    st.set_item("truncated_bytes", stats.truncated_bytes)?;
    st.set_item("sequence_gaps", stats.sequence_gaps)?;
    st.set_item("resyncs", stats.resyncs)?;
    st.set_item("summary", stats.summary())?;
    d.set_item("stats", st)?;
    Ok(d)
}

/// Reads the samples of a log file: a ``log.bin`` written by
/// ``magcal capture``, an ArduPilot DataFlash ``.bin`` (the compass field
/// with the onboard correction undone, in milligauss), a PX4 ULog ``.ulg``
/// (raw ``sensor_mag`` in gauss, or the ``CAL_MAGn`` correction undone;
/// format ``"px4"``) — for both ``metadata`` is the JSON document's
/// ``flight_log`` — or a CSV with a header row (``mx,my,mz`` required;
/// ``t``, ``ax,ay,az``, ``gx,gy,gz``, ``turn`` optional — docs/cli.md). The
/// format is detected from the first bytes, and the readers the CLI uses (magcal-io) do the
/// work, so Python and ``magcal calibrate`` see the same samples.
///
/// A ``log.bin`` recorded while the ADIS16480 applied its correction
/// registers (recorded in its header since log.bin 1.1) has them undone: the
/// samples are the raw sensor's (``metadata['correction_undone']``).
///
/// Args:
///     path: the file (str or os.PathLike).
///     compass: a flight log's compass instance (0, 1, 2, …), as
///         ``magcal calibrate --compass N``; None: the autopilot's primary
///         compass. Only for ArduPilot and PX4 logs.
///
/// Returns:
///     LogData: ``mag``, ``accel``, ``gyro``, ``time``, ``turns``, ``lines``
///     and ``metadata``. Feed it to :func:`calibrate` as
///     ``calibrate(log.mag, accel=log.accel, gyro=log.gyro, turns=log.turns)``.
///
/// Raises:
///     FileNotFoundError, OSError: the file cannot be opened or read.
///     LogFormatError: the file does not have the documented format (the
///         message names the line, or what is wrong with the log.bin).
///     NonFiniteError: a CSV magnetometer value is NaN or infinite.
#[pyfunction]
#[pyo3(signature = (path, *, compass=None))]
pub fn read_log(py: Python<'_>, path: PathBuf, compass: Option<usize>) -> PyResult<PyLogData> {
    let not_flight = || {
        pyo3::exceptions::PyValueError::new_err(format!(
            "compass={} chooses a flight log's compass, but {} is not an ArduPilot or PX4 log",
            compass.unwrap_or(0),
            path.display()
        ))
    };
    let is_bin = log_input::is_log_file(&path).map_err(|e| {
        let err: PyErr = e.into();
        let _ = err
            .value(py)
            .setattr("filename", path.display().to_string());
        err
    })?;
    if is_bin {
        if compass.is_some() {
            return Err(not_flight());
        }
        let p = path.clone();
        let log = py
            .detach(move || log_input::read_path(&p))
            .map_err(BinLogError)?;
        let metadata = header_dict(py, &log.header, &log.stats)?;
        metadata.set_item("correction_undone", log.correction_undone)?;
        let metadata = metadata.unbind();
        Ok(PyLogData {
            samples: log.samples,
            format: "log.bin",
            path,
            metadata,
        })
    } else {
        let p = path.clone();
        let opts = magcal_io::input::ReadOptions {
            compass,
            ..Default::default()
        };
        let input = py
            .detach(move || magcal_io::input::read_for_calibration_with(&p, &opts))
            .map_err(crate::errors::IoError)?;
        if compass.is_some() && !matches!(input, magcal_io::input::CalibrationInput::Flight(_)) {
            return Err(not_flight());
        }
        match input {
            magcal_io::input::CalibrationInput::Flight(f) => {
                // The flight log's document (what was undone, the stored
                // calibration, location, date) is the metadata.
                let doc = serde_json::to_value(f.doc())
                    .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
                let metadata = json_to_py(py, &doc)?.cast_into::<PyDict>()?.unbind();
                Ok(PyLogData {
                    format: match f.format {
                        magcal_io::flight::FlightFormat::ArduPilot => "ardupilot",
                        magcal_io::flight::FlightFormat::Px4 => "px4",
                    },
                    samples: f.samples,
                    path,
                    metadata,
                })
            }
            other => {
                let samples = other.samples().clone();
                let metadata = PyDict::new(py);
                metadata.set_item("ignored_columns", samples.ignored_columns.clone())?;
                Ok(PyLogData {
                    samples,
                    format: "csv",
                    path,
                    metadata: metadata.unbind(),
                })
            }
        }
    }
}
