//! The Earth's field at a location: the World Magnetic Model (WMM2020 and
//! WMM2025, through the `world_magnetic_model` crate) for the expected
//! field strength, inclination and declination, with their uncertainties.
//!
//! magcal uses it to settle the hemisphere ([`crate::conventions`]), to
//! check the measured inclination (a warning beyond
//! [`INCLINATION_TOLERANCE_DEG`]) and, when the magnetometer's unit is
//! known, the field strength (a warning beyond
//! [`STRENGTH_TOLERANCE`]; it catches µT-vs-gauss before `--registers`),
//! and reports the declination so that a true heading is one addition
//! away. Never a refusal on the model alone: indoor benches miss it
//! routinely. Outside the model's dates (2020–2029) it says so.

use crate::calibration::Calibration;
use crate::error::{Error, Result};

/// Inclination difference, degrees, beyond which the data and the model
/// disagree (a warning).
pub const INCLINATION_TOLERANCE_DEG: f64 = 5.0;

/// Relative field-strength difference beyond which the data and the model
/// disagree (a warning).
pub const STRENGTH_TOLERANCE: f64 = 0.15;

/// A place on the Earth (WGS 84).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GeoLocation {
    /// Latitude, degrees north (−90 … 90).
    pub latitude_deg: f64,
    /// Longitude, degrees east (−180 … 180).
    pub longitude_deg: f64,
    /// Height above the WGS 84 ellipsoid, m (mean sea level is close
    /// enough for the field).
    pub altitude_m: f64,
}

impl GeoLocation {
    /// Parses `LAT,LON[,ALT_M]` (degrees, degrees, metres).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for malformed or out-of-range numbers.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::earth_model::GeoLocation;
    /// let l = GeoLocation::parse("48.14,11.58,520").unwrap();
    /// assert_eq!((l.latitude_deg, l.longitude_deg, l.altitude_m), (48.14, 11.58, 520.0));
    /// assert!(GeoLocation::parse("91,0").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<Self> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let bad = || {
            Error::InvalidArgument(format!(
                "a location is LAT,LON[,ALT_M] in degrees and metres (e.g. 48.14,11.58,520), got '{s}'"
            ))
        };
        if !(2..=3).contains(&parts.len()) {
            return Err(bad());
        }
        let num = |t: &str| t.parse::<f64>().ok().filter(|v| v.is_finite());
        let lat = num(parts[0]).ok_or_else(bad)?;
        let lon = num(parts[1]).ok_or_else(bad)?;
        let alt = match parts.get(2) {
            Some(t) => num(t).ok_or_else(bad)?,
            None => 0.0,
        };
        GeoLocation::new(lat, lon, alt)
    }

    /// A checked location.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a latitude outside ±90°, a longitude
    /// outside ±180° or a non-finite number.
    pub fn new(latitude_deg: f64, longitude_deg: f64, altitude_m: f64) -> Result<Self> {
        if !(latitude_deg.abs() <= 90.0) {
            return Err(Error::InvalidArgument(format!(
                "latitude {latitude_deg} is outside -90..90 degrees"
            )));
        }
        if !(longitude_deg.abs() <= 180.0) {
            return Err(Error::InvalidArgument(format!(
                "longitude {longitude_deg} is outside -180..180 degrees"
            )));
        }
        if !altitude_m.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "altitude {altitude_m} is not a number of metres"
            )));
        }
        Ok(GeoLocation {
            latitude_deg,
            longitude_deg,
            altitude_m,
        })
    }
}

/// A calendar date (UTC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CalDate {
    /// Year.
    pub year: i32,
    /// Month, 1–12.
    pub month: u32,
    /// Day, 1–31.
    pub day: u32,
}

impl CalDate {
    /// Parses `YYYY-MM-DD`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for anything else or a day that does not
    /// exist.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::earth_model::CalDate;
    /// assert_eq!(CalDate::parse("2026-03-15").unwrap().to_string(), "2026-03-15");
    /// assert!(CalDate::parse("2026-02-30").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || Error::InvalidArgument(format!("a date is YYYY-MM-DD, got '{s}'"));
        let p: Vec<&str> = s.trim().split('-').collect();
        if p.len() != 3 {
            return Err(bad());
        }
        let year: i32 = p[0].parse().map_err(|_| bad())?;
        let month: u32 = p[1].parse().map_err(|_| bad())?;
        let day: u32 = p[2].parse().map_err(|_| bad())?;
        let d = CalDate { year, month, day };
        d.to_time().map_err(|_| bad())?;
        Ok(d)
    }

    /// The date of a UNIX time (seconds since 1970-01-01, UTC).
    ///
    /// # Examples
    /// ```
    /// use magcal_core::earth_model::CalDate;
    /// assert_eq!(CalDate::from_unix_seconds(0).to_string(), "1970-01-01");
    /// assert_eq!(CalDate::from_unix_seconds(1_767_225_600).to_string(), "2026-01-01");
    /// ```
    pub fn from_unix_seconds(secs: i64) -> Self {
        // Howard Hinnant's days-to-civil.
        let z = secs.div_euclid(86_400) + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z - era * 146_097;
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
        let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
        let year = (yoe + era * 400 + i64::from(month <= 2)) as i32;
        CalDate { year, month, day }
    }

    /// Today (UTC, from the system clock).
    pub fn today() -> Self {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as i64);
        CalDate::from_unix_seconds(secs)
    }

    fn to_time(self) -> std::result::Result<world_magnetic_model::time::Date, String> {
        let month = u8::try_from(self.month)
            .ok()
            .and_then(|m| world_magnetic_model::time::Month::try_from(m).ok())
            .ok_or_else(|| format!("month {} does not exist", self.month))?;
        let day = u8::try_from(self.day).map_err(|_| format!("day {} does not exist", self.day))?;
        world_magnetic_model::time::Date::from_calendar_date(self.year, month, day)
            .map_err(|e| e.to_string())
    }
}

impl std::fmt::Display for CalDate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:04}-{:02}-{:02}", self.year, self.month, self.day)
    }
}

/// The model's field at a place and date.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ExpectedField {
    /// `"WMM2020"` or `"WMM2025"` (by the date).
    pub model: String,
    /// The place.
    pub location: GeoLocation,
    /// The date, `YYYY-MM-DD`.
    pub date: String,
    /// Total field strength F, nT.
    pub strength_nt: f64,
    /// Its 1σ uncertainty (the WMM error model), nT.
    pub strength_sigma_nt: f64,
    /// Inclination I (dip), degrees, positive down.
    pub inclination_deg: f64,
    /// Its 1σ uncertainty, degrees.
    pub inclination_sigma_deg: f64,
    /// Declination D, degrees east of true north.
    pub declination_deg: f64,
    /// Its 1σ uncertainty, degrees.
    pub declination_sigma_deg: f64,
    /// North, east and down components X, Y, Z, nT.
    pub ned_nt: [f64; 3],
}

/// The model's field at `location` on `date`.
///
/// # Errors
/// A message (not a refusal: the caller turns it into a warning) when the
/// model does not cover the date or the height.
///
/// # Examples
/// ```
/// use magcal_core::earth_model::{CalDate, GeoLocation, expected_field};
/// // NOAA's WMM2025 test value: 2025.0, 65 km, 43 N 93 E.
/// let f = expected_field(&GeoLocation::new(43.0, 93.0, 65_000.0).unwrap(), CalDate::parse("2025-01-01").unwrap()).unwrap();
/// assert!((f.declination_deg - 0.50).abs() < 0.01);
/// assert!((f.inclination_deg - 64.10).abs() < 0.01);
/// assert!((f.strength_nt - 55626.621348).abs() < 1.0);
/// ```
pub fn expected_field(
    location: &GeoLocation,
    date: CalDate,
) -> std::result::Result<ExpectedField, String> {
    use world_magnetic_model::GeomagneticField;
    use world_magnetic_model::uom::si::angle::degree;
    use world_magnetic_model::uom::si::f32::{Angle, Length};
    use world_magnetic_model::uom::si::length::meter;
    use world_magnetic_model::uom::si::magnetic_flux_density::nanotesla;
    let d = date.to_time()?;
    let f = GeomagneticField::new(
        Length::new::<meter>(location.altitude_m as f32),
        Angle::new::<degree>(location.latitude_deg as f32),
        Angle::new::<degree>(location.longitude_deg as f32),
        d,
    )
    .map_err(|e| match e {
        world_magnetic_model::Error::DateOutsideOfValidityRange { min_date, max_date } => format!(
            "the World Magnetic Model does not cover {date} (it covers {min_date} to {max_date})"
        ),
        other => format!("the World Magnetic Model cannot be evaluated there: {other}"),
    })?;
    let deg = |a: Angle| f64::from(a.get::<degree>());
    let nt = |b: world_magnetic_model::uom::si::f32::MagneticFluxDensity| {
        f64::from(b.get::<nanotesla>())
    };
    Ok(ExpectedField {
        model: if date.year >= 2025 {
            "WMM2025"
        } else {
            "WMM2020"
        }
        .to_string(),
        location: *location,
        date: date.to_string(),
        strength_nt: nt(f.f()),
        strength_sigma_nt: nt(f.f_uncertainty()),
        inclination_deg: deg(f.inclination()),
        inclination_sigma_deg: deg(f.inclination_uncertainty()),
        declination_deg: deg(f.declination()),
        declination_sigma_deg: deg(f.declination_uncertainty()),
        ned_nt: [nt(f.x()), nt(f.y()), nt(f.z())],
    })
}

/// The `earth_field` key of the calibration document: the model and how
/// the data compare with it.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct EarthFieldReport {
    /// Where the location came from: `"stated"` (`--location`) or
    /// `"flight_log_gps"`.
    pub location_from: String,
    /// Where the date came from: `"stated"`, `"recording"` or `"today"`.
    pub date_from: String,
    /// The model's field, `None` when the model does not cover the date.
    pub expected: Option<ExpectedField>,
    /// Why there is no model field.
    pub unavailable: Option<String>,
    /// The inclination the calibration measured, degrees.
    pub measured_inclination_deg: Option<f64>,
    /// Measured minus model, degrees.
    pub inclination_difference_deg: Option<f64>,
    /// The magnetometer's unit, when known (`"gauss"`, …).
    pub unit: Option<String>,
    /// The field strength the data show, in that unit.
    pub measured_strength: Option<f64>,
    /// The model's strength in that unit.
    pub expected_strength: Option<f64>,
    /// Measured ÷ model.
    pub strength_ratio: Option<f64>,
}

/// The size of one `unit` in nT, for the units magcal reads (`gauss`,
/// `milligauss`, `uT`/`microtesla`, `nT`/`nanotesla`, `T`/`tesla`).
///
/// # Examples
/// ```
/// assert_eq!(magcal_core::earth_model::unit_in_nt("milligauss"), Some(100.0));
/// assert_eq!(magcal_core::earth_model::unit_in_nt("furlongs"), None);
/// ```
pub fn unit_in_nt(unit: &str) -> Option<f64> {
    match unit.trim().to_ascii_lowercase().as_str() {
        "gauss" | "g" => Some(1e5),
        "milligauss" | "mgauss" | "mg" => Some(100.0),
        "ut" | "µt" | "microtesla" => Some(1e3),
        "nt" | "nanotesla" => Some(1.0),
        "t" | "tesla" => Some(1e9),
        _ => None,
    }
}

/// Compares a calibration with the model: the report and its warnings
/// (inclination beyond [`INCLINATION_TOLERANCE_DEG`], strength beyond
/// [`STRENGTH_TOLERANCE`] when `unit` is known). `model` is the result of
/// [`expected_field`] (an `Err` becomes the "not covered" note).
pub fn compare(
    cal: &Calibration,
    model: std::result::Result<ExpectedField, String>,
    location_from: &str,
    date_from: &str,
    unit: Option<&str>,
) -> (EarthFieldReport, Vec<String>) {
    let mut warnings = Vec::new();
    let q = cal.quality.as_ref();
    let measured_inc = q.and_then(|q| q.inclination_deg);
    let mut rep = EarthFieldReport {
        location_from: location_from.to_string(),
        date_from: date_from.to_string(),
        expected: None,
        unavailable: None,
        measured_inclination_deg: measured_inc,
        inclination_difference_deg: None,
        unit: unit.map(str::to_string),
        measured_strength: None,
        expected_strength: None,
        strength_ratio: None,
    };
    let f = match model {
        Ok(f) => f,
        Err(why) => {
            warnings.push(format!("earth field: {why}: no model check"));
            rep.unavailable = Some(why);
            return (rep, warnings);
        }
    };
    let heading_seen = !matches!(
        cal.method,
        crate::Method::Sphere | crate::Method::Diag | crate::Method::Sym
    );
    if let Some(m) = measured_inc.filter(|_| heading_seen) {
        let d = m - f.inclination_deg;
        rep.inclination_difference_deg = Some(d);
        if d.abs() > INCLINATION_TOLERANCE_DEG {
            warnings.push(format!(
                "the measured inclination {m:.1} deg differs from the model's {:.1} deg ({} at {:.4}, {:.4}, {}) by {d:+.1} deg: nearby iron, a wrong location, or wrong signs",
                f.inclination_deg, f.model, f.location.latitude_deg, f.location.longitude_deg, f.date
            ));
        }
    }
    if let (Some(u), Some(q)) = (unit, q)
        && let Some(per) = unit_in_nt(u)
    {
        let expected = f.strength_nt / per;
        let ratio = q.field_strength / expected;
        rep.measured_strength = Some(q.field_strength);
        rep.expected_strength = Some(expected);
        rep.strength_ratio = Some(ratio);
        if (ratio - 1.0).abs() > STRENGTH_TOLERANCE {
            warnings.push(format!(
                "the measured field strength {:.6} {u} is {ratio:.3} times the model's {expected:.6} {u} ({:.0} nT): nearby iron, or the magnetometer's unit is not {u} (check before writing registers)",
                q.field_strength, f.strength_nt
            ));
        }
    }
    rep.expected = Some(f);
    (rep, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NOAA's WMM2025 test values (WMM2025_TestValues.txt, NCEI): decimal
    /// year, height km, latitude, longitude, D, I (degrees, published to
    /// 0.01), F (nT).
    const NOAA: [(f64, f64, f64, f64, f64, f64, f64); 8] = [
        (2025.0, 28.0, 89.0, -121.0, -99.77, 88.47, 56214.419888),
        (2025.0, 48.0, 80.0, -96.0, -29.91, 87.77, 55665.134163),
        (2025.0, 65.0, 43.0, 93.0, 0.50, 64.10, 55626.621348),
        (2025.0, 51.0, -33.0, 109.0, -5.49, -67.50, 57054.752538),
        (2025.5, 6.0, -36.0, -137.0, 20.28, -52.11, 41280.516301),
        (2026.5, 14.0, 0.0, 80.0, -3.10, -17.15, 41327.424134),
        (2027.5, 0.0, -13.0, -59.0, -17.49, -15.26, 23220.406233),
        (2029.5, 77.0, -18.0, 138.0, 4.45, -47.55, 47186.021876),
    ];

    fn date_of(year: f64) -> CalDate {
        let y = year.floor() as i32;
        let days = if (y % 4 == 0 && y % 100 != 0) || y % 400 == 0 {
            366.0
        } else {
            365.0
        };
        let jan1 = (y as i64 - 1970) * 365 + ((y as i64 - 1969) / 4);
        let day = ((year - year.floor()) * days).round() as i64;
        CalDate::from_unix_seconds((jan1 + day) * 86_400)
    }

    #[test]
    fn wmm2025_matches_noaa_test_values() {
        for (year, h_km, lat, lon, d, i, f) in NOAA {
            let loc = GeoLocation::new(lat, lon, h_km * 1000.0).unwrap();
            let m = expected_field(&loc, date_of(year)).unwrap();
            assert_eq!(m.model, "WMM2025");
            // Published to 0.01 degrees: 0.005 of rounding plus f32.
            assert!(
                (m.declination_deg - d).abs() <= 0.01,
                "{year} {lat} {lon}: D {} vs {d}",
                m.declination_deg
            );
            assert!(
                (m.inclination_deg - i).abs() <= 0.01,
                "{year} {lat} {lon}: I {} vs {i}",
                m.inclination_deg
            );
            assert!(
                (m.strength_nt - f).abs() <= 1.0,
                "{year} {lat} {lon}: F {} vs {f}",
                m.strength_nt
            );
        }
    }

    #[test]
    fn outside_the_model_says_so() {
        let loc = GeoLocation::new(48.0, 11.0, 0.0).unwrap();
        let e = expected_field(&loc, CalDate::parse("2035-06-01").unwrap()).unwrap_err();
        assert!(e.contains("does not cover 2035-06-01"), "{e}");
    }

    #[test]
    fn decimal_years_map_to_their_day() {
        assert_eq!(date_of(2025.0).to_string(), "2025-01-01");
        assert_eq!(date_of(2025.5).to_string(), "2025-07-03");
    }
}
