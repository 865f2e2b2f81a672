//! The sign-convention and Earth-field keyword arguments of `calibrate`
//! (`hemisphere=`, `mag_handedness=`, `accel_convention=`, `held_up=`,
//! `location=`, `date=`).

use magcal_core::conventions::{
    AccelConvention, ConventionOptions, Handedness, Hemisphere, SignSource,
};
use magcal_core::earth_model::{self, CalDate, ExpectedField, GeoLocation};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::errors::CoreError;

/// The model's field (or why none), where the location and date came from.
pub type Model = (Result<ExpectedField, String>, String, String);

/// Fills `conv` from the keyword arguments; returns the model when a
/// location is given (its hemisphere settles the sign unless stated).
///
/// # Errors
/// `InvalidArgumentError` for an unknown value, `ValueError` for a
/// malformed location.
pub fn prepare(
    conv: &mut ConventionOptions,
    hemisphere: Option<&str>,
    mag_handedness: Option<&str>,
    accel_convention: Option<&str>,
    held_up: Option<Vec<String>>,
    location: Option<&Bound<'_, PyAny>>,
    date: Option<&str>,
) -> PyResult<Option<Model>> {
    conv.hemisphere = hemisphere
        .map(Hemisphere::parse)
        .transpose()
        .map_err(CoreError)?;
    conv.mag_handedness = mag_handedness
        .map(Handedness::parse)
        .transpose()
        .map_err(CoreError)?;
    conv.accel_convention = accel_convention
        .map(AccelConvention::parse)
        .transpose()
        .map_err(CoreError)?;
    if let Some(axes) = held_up {
        let mut out = Vec::new();
        for a in axes {
            match magcal_core::Axis::parse_label(&a) {
                Ok(Some(axis)) => out.push(axis),
                _ => {
                    return Err(PyValueError::new_err(format!(
                        "held_up: '{a}' is not a body axis ('x', 'y' or 'z')"
                    )));
                }
            }
        }
        conv.held_axes_up = Some(out);
    }
    let Some(loc) = location.filter(|l| !l.is_none()) else {
        return Ok(None);
    };
    let loc = if let Ok(s) = loc.extract::<String>() {
        GeoLocation::parse(&s).map_err(CoreError)?
    } else {
        let v: Vec<f64> = loc.extract().map_err(|_| {
            PyValueError::new_err("location: give (lat, lon[, alt_m]) or 'LAT,LON[,ALT_M]'")
        })?;
        if !(2..=3).contains(&v.len()) {
            return Err(PyValueError::new_err(
                "location: give (lat, lon[, alt_m]) or 'LAT,LON[,ALT_M]'",
            ));
        }
        GeoLocation::new(v[0], v[1], v.get(2).copied().unwrap_or(0.0)).map_err(CoreError)?
    };
    let (d, d_from) = match date {
        Some(s) => (CalDate::parse(s).map_err(CoreError)?, "stated"),
        None => (CalDate::today(), "today"),
    };
    let model = earth_model::expected_field(&loc, d);
    if let Ok(f) = &model
        && f.inclination_deg.abs() >= 5.0
    {
        let h = Hemisphere::from_sign(f.inclination_deg);
        match conv.hemisphere {
            None => {
                conv.hemisphere = Some(h);
                conv.hemisphere_source = Some(SignSource::Location);
            }
            Some(stated) if stated != h => {
                return Err(CoreError(magcal_core::Error::InvalidArgument(format!(
                    "hemisphere='{}' contradicts the location (the model's inclination there is {:.1} deg): give one of them",
                    stated.as_str(),
                    f.inclination_deg
                )))
                .into());
            }
            Some(_) => {}
        }
    }
    Ok(Some((model, "stated".to_string(), d_from.to_string())))
}
