//! The `prior=` argument of `calibrate()` and `calibrate_files()`:
//! refining an earlier calibration (docs/methods.md, "Refining an earlier
//! calibration"), as `magcal calibrate --prior cal.json|log` does.
//!
//! `prior=None` (the default) is the plain fit, as the CLI without
//! `--prior` (or with `--no-prior`); a [`PyCalibration`] or the path of a
//! `magcal.calibration/1` document is the prior with its
//! `uncertainty.covariance` (or the stated default); `"log"` is a flight
//! log's stored calibration (`calibrate_files` only: arrays carry none).

use magcal_core::methods::prior::Prior;
use magcal_io::flight::FlightLog;
use magcal_io::json::CalibrationDoc;
use nalgebra::{Matrix3, Vector3};
use pyo3::exceptions::{PyOSError, PyTypeError};
use pyo3::prelude::*;

use crate::calibration::PyCalibration;
use crate::errors::JsonDocError;

/// The `prior=` value that names a flight log's stored calibration.
pub const LOG: &str = "log";

/// What `prior=` asked for.
#[derive(Debug, Clone, Default)]
pub enum PriorArg {
    /// No prior: the plain fit.
    #[default]
    None,
    /// A calibration (given, or read from its document).
    Fixed(Prior),
    /// Each flight log's stored calibration.
    Log,
}

/// Parses `prior=`: None, a Calibration, `"log"` or a path (str or
/// os.PathLike) of a calibration document.
///
/// # Errors
/// `TypeError` for another type, `OSError` for an unreadable file,
/// `DocumentError` for an invalid document.
pub fn parse(prior: Option<&Bound<'_, PyAny>>) -> PyResult<PriorArg> {
    let Some(obj) = prior.filter(|p| !p.is_none()) else {
        return Ok(PriorArg::None);
    };
    if let Ok(c) = obj.extract::<PyRef<'_, PyCalibration>>() {
        return Ok(PriorArg::Fixed(Prior::from_calibration(
            &c.cal,
            "Calibration",
        )));
    }
    if obj.extract::<String>().is_ok_and(|s| s == LOG) {
        return Ok(PriorArg::Log);
    }
    let path = if obj.is_instance_of::<pyo3::types::PyString>() || obj.hasattr("__fspath__")? {
        obj.extract::<std::path::PathBuf>()?
    } else {
        return Err(PyTypeError::new_err(format!(
            "prior must be a Calibration, the path of its JSON document, 'log' or None, not {}",
            obj.get_type().name()?
        )));
    };
    let text = std::fs::read_to_string(&path).map_err(|e| {
        PyOSError::new_err(format!("cannot read the prior {}: {e}", path.display()))
    })?;
    let doc = CalibrationDoc::from_json(&text).map_err(JsonDocError)?;
    let cal = doc.to_calibration().map_err(JsonDocError)?;
    Ok(PriorArg::Fixed(Prior::from_calibration(
        &cal,
        &path.display().to_string(),
    )))
}

/// Whether a stored calibration is the autopilot's default (offset 0,
/// identity matrix): a compass never calibrated (as the CLI's check).
fn is_uncalibrated(f: &FlightLog) -> bool {
    f.stored.offset == [0.0; 3]
        && f.stored.matrix == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

impl PriorArg {
    /// The prior for an input: `flight` when it is a flight log, `name`
    /// for the messages.
    ///
    /// # Errors
    /// [`magcal_core::Error::InvalidArgument`] for `"log"` with an input
    /// that is not a flight log, or whose stored calibration is the
    /// autopilot's default (the CLI's refusals of `--prior log`).
    pub fn resolve(
        &self,
        name: &str,
        flight: Option<&FlightLog>,
    ) -> Result<Option<Prior>, magcal_core::Error> {
        match self {
            PriorArg::None => Ok(None),
            PriorArg::Fixed(p) => Ok(Some(p.clone())),
            PriorArg::Log => {
                let Some(f) = flight else {
                    return Err(magcal_core::Error::InvalidArgument(format!(
                        "prior='log' uses a flight log's stored calibration, but {name} is not a flight log (give a Calibration or the path of its JSON)"
                    )));
                };
                if is_uncalibrated(f) {
                    return Err(magcal_core::Error::InvalidArgument(format!(
                        "prior='log': the stored calibration of {name} is the autopilot's default (offset 0, identity): the compass was never calibrated, there is no prior to use"
                    )));
                }
                Ok(Some(Prior {
                    offset: Vector3::from(f.stored.offset),
                    matrix: Matrix3::from_fn(|r, c| f.stored.matrix[r][c]),
                    covariance: None,
                    source: format!("{LOG} (stored calibration, {})", f.correction.parameter_set),
                }))
            }
        }
    }
}
