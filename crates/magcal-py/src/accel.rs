//! `calibrate_accel()` and `AccelCalibration`: the accelerometer
//! calibration from static poses (`magcal_core::accel_cal`), what
//! `magcal calibrate FILE --sensor accel` computes, and its ArduPilot and
//! PX4 exports (`magcal_core::export::accel`).

use std::path::PathBuf;

use magcal_core::accel_cal::{AccelCalibration, AccelModel, FACES, PoseOptions, face_of};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{Shape, f64_array, mat3_to_py, opt_rows, rows_to_py, vec3_to_py};
use crate::errors::{BinLogError, CoreError, CsvError, ExportErr, IoError};
use crate::fmt::{g, g_vec};

/// An accelerometer calibration: ``a_c = matrix @ (a - offset)``, with
/// ``|a_c| = gravity`` at rest.
///
/// Returned by :func:`calibrate_accel`. The same numbers as ``magcal
/// calibrate FILE --sensor accel``.
#[pyclass(frozen, module = "magcal._magcal", name = "AccelCalibration")]
pub struct PyAccelCalibration {
    /// The core's calibration.
    pub cal: AccelCalibration,
}

#[pymethods]
impl PyAccelCalibration {
    /// 'diagonal', 'symmetric' or 'six_face': the model fitted.
    #[getter]
    fn model(&self) -> &'static str {
        self.cal.model.as_str()
    }

    /// The offset ``b`` (subtracted), shape (3,), in the accelerometer's
    /// unit.
    #[getter]
    fn offset<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_to_py(py, &self.cal.offset).into_any()
    }

    /// The correction ``C``, shape (3, 3), row-major.
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(mat3_to_py(py, &self.cal.matrix)?.into_any())
    }

    /// The standard deviation of each offset component.
    #[getter]
    fn offset_sigma<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_to_py(py, &self.cal.offset_sigma).into_any()
    }

    /// The standard deviation of each entry of ``C`` (0 where the model
    /// fixes it).
    #[getter]
    fn matrix_sigma<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(mat3_to_py(py, &self.cal.matrix_sigma)?.into_any())
    }

    /// Gravity in the accelerometer's unit (9.80665 for m/s², 1 for g).
    #[getter]
    fn gravity(&self) -> f64 {
        self.cal.gravity
    }

    /// The accelerometer noise used (one sample, one axis).
    #[getter]
    fn noise(&self) -> f64 {
        self.cal.noise
    }

    /// Distinct orientations among the poses.
    #[getter]
    fn orientations(&self) -> usize {
        self.cal.orientations
    }

    /// Equations minus parameters (0: nothing left to judge the fit).
    #[getter]
    fn dof(&self) -> usize {
        self.cal.dof
    }

    /// RMS of the pose residuals, in the accelerometer's unit.
    #[getter]
    fn residual_rms(&self) -> f64 {
        self.cal.residual_rms
    }

    /// χ² per degree of freedom (None without one).
    #[getter]
    fn chi2_per_dof(&self) -> Option<f64> {
        self.cal.chi2_per_dof
    }

    /// Which models the poses support, in words.
    #[getter]
    fn supported(&self) -> &str {
        &self.cal.supported
    }

    /// Things the user should know.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.cal.warnings.clone()
    }

    /// The static poses found, in time order: dicts with ``start``,
    /// ``len``, ``mean``, ``std``, ``orientation``, ``face``,
    /// ``face_angle_deg`` and ``residual`` (the fields of the CLI's JSON).
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for p in &self.cal.poses {
            let d = PyDict::new(py);
            let (f, ang) = face_of(&p.mean);
            d.set_item("start", p.start)?;
            d.set_item("len", p.len)?;
            d.set_item("mean", p.mean.to_vec())?;
            d.set_item("std", p.std.to_vec())?;
            d.set_item("orientation", p.orientation)?;
            d.set_item("face", FACES[f])?;
            d.set_item("face_angle_deg", ang)?;
            d.set_item("residual", p.residual)?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// Applies the correction to (N, 3) or (3,) readings.
    fn apply<'py>(&self, py: Python<'py>, a: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let arr = f64_array(a, "a", Shape::Vec3OrRows3)?;
        let out: Vec<[f64; 3]> = arr.rows()?.iter().map(|r| self.cal.apply(r)).collect();
        if arr.shape().len() == 1 {
            Ok(vec3_to_py(py, &nalgebra::Vector3::from(out[0])).into_any())
        } else {
            Ok(rows_to_py(py, &out)?.into_any())
        }
    }

    /// The calibration in another tool's form, as ``magcal export`` writes
    /// it for an accelerometer calibration.
    ///
    /// Args:
    ///     fmt: 'ardupilot' (``INS_ACCOFFS_*`` — subtracted, unlike
    ///         ``COMPASS_OFS`` — and ``INS_ACCSCAL_*``, diagonal only) or
    ///         'px4' (``CAL_ACCn_*OFF``, ``*SCALE``).
    ///     imu: ArduPilot's accelerometer 0, 1 or 2; PX4's slot 0–3.
    ///     device_id: PX4's ``CAL_ACCn_ID`` (the sensor's device id), if
    ///         known.
    ///
    /// Returns:
    ///     str: the parameter file; a comment states what a diagonal form
    ///     drops.
    ///
    /// Raises:
    ///     InvalidArgumentError: an unknown format or slot, a reversed axis.
    #[pyo3(signature = (fmt, *, imu=0, device_id=None))]
    fn export(&self, fmt: &str, imu: usize, device_id: Option<u32>) -> PyResult<String> {
        use magcal_core::export::accel;
        match fmt {
            "ardupilot" => Ok(accel::ardupilot(&self.cal, imu).map_err(ExportErr)?),
            "px4" => Ok(accel::px4(&self.cal, imu, device_id).map_err(ExportErr)?),
            other => Err(PyValueError::new_err(format!(
                "'{other}' is not an accelerometer export: use 'ardupilot' or 'px4'"
            ))),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "AccelCalibration(model='{}', offset={}, gravity={}, orientations={}, residual_rms={})",
            self.cal.model.as_str(),
            g_vec(self.cal.offset.as_slice()),
            g(self.cal.gravity),
            self.cal.orientations,
            g(self.cal.residual_rms)
        )
    }
}

/// (N, 3) samples.
type Rows = Vec<[f64; 3]>;

/// Accelerometer samples from a file, as `magcal calibrate FILE --sensor
/// accel` reads them: a CSV needs only `ax,ay,az` (and optionally
/// `gx,gy,gz`); a log.bin or a flight log is read as for the magnetometer.
fn read_accel(path: &std::path::Path) -> PyResult<(Rows, Option<Rows>)> {
    use magcal_io::input::{Detected, detect, read_for_calibration};
    let mut head = Vec::new();
    {
        use std::io::Read;
        let f = std::fs::File::open(path)?;
        f.take(magcal_io::input::SNIFF_LEN as u64)
            .read_to_end(&mut head)?;
    }
    let samples = if detect(&head) == Detected::Csv {
        magcal_io::csv_input::read_path_accel(path).map_err(CsvError)?
    } else {
        match read_for_calibration(path) {
            Ok(input) => input.samples().clone(),
            Err(magcal_io::Error::Open { source, .. }) => return Err(source.into()),
            Err(magcal_io::Error::Log(e)) => return Err(BinLogError(e).into()),
            Err(magcal_io::Error::Csv(e)) => return Err(CsvError(e).into()),
            Err(e) => return Err(IoError(e).into()),
        }
    };
    let Some(accel) = samples.accel else {
        return Err(PyValueError::new_err(format!(
            "{} has no accelerometer samples (ax, ay, az)",
            path.display()
        )));
    };
    Ok((accel, samples.gyro))
}

/// Calibrates an accelerometer from a record with static poses: what
/// ``magcal calibrate FILE --sensor accel`` does.
///
/// Each still pose gives one scalar equation ``|C (a - b)| = g``: six poses
/// determine offset and diagonal scale only (and leave nothing to judge the
/// fit), cross-axis terms need at least nine well-spread poses, and the six
/// faces of a box (assumed axis-aligned, as PX4 does) also give the
/// rotation. ``model='auto'`` fits the best the poses support; too few
/// distinct poses are refused, naming the missing orientations.
///
/// Args:
///     accel: (N, 3) accelerometer samples, or a file (str or os.PathLike:
///         a CSV with ``ax,ay,az`` columns, a log.bin, an ArduPilot or PX4
///         log).
///     gyro: (N, 3) gyro samples (rad/s), optional: poses must be still.
///         Read from the file when ``accel`` is one.
///     model: 'auto' (default), 'diagonal', 'symmetric' or 'six_face'.
///     gravity: gravity in the accelerometer's unit; None: 9.80665 when the
///         readings are near it, else 1 (a unit of g).
///     noise: the accelerometer noise (one sample, one axis); None:
///         estimated.
///     window: samples per steadiness window (default 25).
///
/// Returns:
///     AccelCalibration
///
/// Raises:
///     InsufficientDataError: too few poses for the model, naming the
///         missing orientations.
///     DegenerateDataError, NotConvergedError, NonFiniteError: the data
///         cannot be calibrated.
///     OSError, LogFormatError: the file cannot be read.
#[pyfunction]
#[pyo3(signature = (accel, *, gyro=None, model="auto", gravity=None, noise=None, window=None))]
pub fn calibrate_accel(
    py: Python<'_>,
    accel: &Bound<'_, PyAny>,
    gyro: Option<&Bound<'_, PyAny>>,
    model: &str,
    gravity: Option<f64>,
    noise: Option<f64>,
    window: Option<usize>,
) -> PyResult<PyAccelCalibration> {
    let mut opts = PoseOptions {
        model: AccelModel::parse(model).map_err(CoreError)?,
        gravity,
        noise,
        ..PoseOptions::default()
    };
    if let Some(w) = window {
        opts.window = w;
    }
    let path: Option<PathBuf> =
        if accel.is_instance_of::<pyo3::types::PyString>() || accel.hasattr("__fspath__")? {
            Some(accel.extract()?)
        } else {
            None
        };
    let (a, gy): (Rows, Option<Rows>) = match path {
        Some(p) => {
            if gyro.is_some_and(|g| !g.is_none()) {
                return Err(PyValueError::new_err(
                    "gyro comes from the file when accel is a path: do not pass it too",
                ));
            }
            read_accel(&p)?
        }
        None => {
            let a = f64_array(accel, "accel", Shape::Rows3)?;
            let g = opt_rows(gyro, "gyro")?;
            (
                a.rows()?.to_vec(),
                g.as_ref()
                    .map(|g| g.rows().map(<[[f64; 3]]>::to_vec))
                    .transpose()?,
            )
        }
    };
    let cal = crate::errors::detach_interruptible(py, || {
        magcal_core::accel_cal::calibrate_accel(&a, gy.as_deref(), &opts)
    })?;
    Ok(PyAccelCalibration { cal })
}
