//! The sign conventions and the Earth field model on the command line:
//! `--hemisphere`, `--mag-handedness`, `--accel-convention`, `--held-up`,
//! `--location` and `--date` ([`magcal_core::conventions`],
//! [`magcal_core::earth_model`]).

use anyhow::Result;
use clap::{Args, ValueEnum};
use magcal_core::Calibration;
use magcal_core::conventions::{
    AccelConvention, ConventionOptions, Handedness, Hemisphere, SignSource,
};
use magcal_core::earth_model::{self, CalDate, ExpectedField, GeoLocation};

/// `--hemisphere`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HemisphereArg {
    /// The field points down (inclination > 0).
    North,
    /// The field points up (inclination < 0).
    South,
}

/// `--mag-handedness`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HandednessArg {
    /// A right-handed triad (det T > 0).
    Proper,
    /// A left-handed triad: swapped or negated axes (det T < 0).
    Mirrored,
}

/// `--accel-convention`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AccelConventionArg {
    /// Specific force: +1 g pointing up at rest (the documented default).
    SpecificForce,
    /// Gravity: +1 g pointing down at rest.
    Gravity,
}

/// The sign and Earth-field options of `magcal calibrate` (docs/cli.md,
/// "Conventions and checks").
#[derive(Debug, Clone, Default, Args)]
pub struct ConventionArgs {
    /// The hemisphere (the sign of the vertical field): settles a mirrored
    /// magnetometer from a proper one in the other hemisphere. Also from
    /// --location or a flight log's GPS.
    #[arg(long, value_enum)]
    pub hemisphere: Option<HemisphereArg>,

    /// The magnetometer's handedness, when known: proper (right-handed) or
    /// mirrored (swapped or negated axes; det T < 0).
    #[arg(long, value_enum)]
    pub mag_handedness: Option<HandednessArg>,

    /// What the accelerometer reports at rest: specific-force (+1 g up,
    /// the default) or gravity (+1 g down).
    #[arg(long, value_enum)]
    pub accel_convention: Option<AccelConventionArg>,

    /// Turn-only methods: the body axes that pointed up during their turn
    /// (e.g. x, or x,z); the others pointed down. Default: measured by the
    /// accelerometer, else assumed down.
    #[arg(long, value_name = "AXES")]
    pub held_up: Option<String>,

    /// Where the recording was made, LAT,LON[,ALT_M] (degrees north,
    /// degrees east, metres): the World Magnetic Model's field there
    /// settles the hemisphere, checks the inclination (and the field
    /// strength when the unit is known) and gives the declination.
    #[arg(long, value_name = "LAT,LON[,ALT_M]", allow_hyphen_values = true)]
    pub location: Option<String>,

    /// The date for the model, YYYY-MM-DD (default: the recording's own —
    /// a log.bin's start time, a flight log's GPS date —, else today).
    #[arg(long, value_name = "YYYY-MM-DD")]
    pub date: Option<String>,
}

/// The model's field (or why there is none), where the location came
/// from, where the date came from.
pub type Model = (std::result::Result<ExpectedField, String>, String, String);

/// What the input tells about place, time and unit.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// A flight log's first GPS fix.
    pub gps: Option<GeoLocation>,
    /// The recording's own date.
    pub date: Option<CalDate>,
    /// The magnetometer's unit, when known (`"gauss"`, `"milligauss"`).
    pub unit: Option<String>,
}

impl Recording {
    /// A log.bin's: its start date; gauss for an ADIS16480 layout.
    pub fn from_log_header(h: &magcal_io::logfile::Header) -> Self {
        Recording {
            gps: None,
            date: (h.start_unix_ns > 0)
                .then(|| CalDate::from_unix_seconds(h.start_unix_ns.div_euclid(1_000_000_000))),
            unit: (h.layout == magcal_io::logfile::LAYOUT_ADIS16480).then(|| "gauss".to_string()),
        }
    }

    /// A flight log's: its first GPS fix and date, its unit.
    pub fn from_flight(f: &magcal_io::flight::FlightLog) -> Self {
        Recording {
            gps: f.location.and_then(|l| {
                GeoLocation::new(l.latitude_deg, l.longitude_deg, l.altitude_m.unwrap_or(0.0)).ok()
            }),
            date: f
                .date
                .map(|(year, month, day)| CalDate { year, month, day }),
            unit: Some(f.units.to_string()),
        }
    }
}

/// The options settled before a calibration, and the model for after.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The core's convention options.
    pub conventions: ConventionOptions,
    /// The model (or why there is none), where the location came from,
    /// where the date came from; `None` without a location.
    pub model: Option<Model>,
    /// The magnetometer's unit.
    pub unit: Option<String>,
}

/// Parses `--held-up x,z`.
///
/// # Errors
/// A label that is not x, y or z.
pub fn parse_axes(s: &str) -> Result<Vec<magcal_core::Axis>> {
    let mut out = Vec::new();
    for part in s.split(',') {
        match magcal_core::Axis::parse_label(part) {
            Ok(Some(a)) => out.push(a),
            Ok(None) => {}
            Err(bad) => anyhow::bail!("--held-up: '{bad}' is not a body axis (x, y or z)"),
        }
    }
    Ok(out)
}

/// The location and date for the model: `--location` or the flight log's
/// GPS; `--date`, the recording's own, or today.
///
/// # Errors
/// A malformed `--location` or `--date` (usage, exit 2).
pub fn model_for(
    location: Option<&str>,
    date: Option<&str>,
    rec: &Recording,
) -> Result<Option<Model>> {
    let (loc, loc_from) = match location {
        Some(s) => (GeoLocation::parse(s)?, "stated"),
        None => match rec.gps {
            Some(g) => (g, "flight_log_gps"),
            None => return Ok(None),
        },
    };
    let (d, d_from) = match date {
        Some(s) => (CalDate::parse(s)?, "stated"),
        None => match rec.date {
            Some(d) => (d, "recording"),
            None => (CalDate::today(), "today"),
        },
    };
    Ok(Some((
        earth_model::expected_field(&loc, d),
        loc_from.to_string(),
        d_from.to_string(),
    )))
}

/// Settles what can be settled before a calibration.
///
/// # Errors
/// Malformed options (usage, exit 2).
pub fn prepare(args: &ConventionArgs, rec: &Recording) -> Result<Prepared> {
    let mut c = ConventionOptions {
        hemisphere: args.hemisphere.map(|h| match h {
            HemisphereArg::North => Hemisphere::North,
            HemisphereArg::South => Hemisphere::South,
        }),
        mag_handedness: args.mag_handedness.map(|m| match m {
            HandednessArg::Proper => Handedness::Proper,
            HandednessArg::Mirrored => Handedness::Mirrored,
        }),
        accel_convention: args.accel_convention.map(|a| match a {
            AccelConventionArg::SpecificForce => AccelConvention::SpecificForce,
            AccelConventionArg::Gravity => AccelConvention::Gravity,
        }),
        ..Default::default()
    };
    if let Some(s) = &args.held_up {
        c.held_axes_up = Some(parse_axes(s)?);
    }
    let model = model_for(args.location.as_deref(), args.date.as_deref(), rec)?;
    if c.hemisphere.is_none()
        && let Some((Ok(f), loc_from, _)) = &model
    {
        // Near the magnetic equator the model's sign is not a statement.
        if f.inclination_deg.abs() >= 5.0 {
            c.hemisphere = Some(Hemisphere::from_sign(f.inclination_deg));
            c.hemisphere_source = Some(if loc_from == "stated" {
                SignSource::Location
            } else {
                SignSource::FlightLogGps
            });
        }
    } else if let (Some(h), Some((Ok(f), _, _))) = (c.hemisphere, &model)
        && f.inclination_deg.abs() >= 5.0
        && Hemisphere::from_sign(f.inclination_deg) != h
    {
        anyhow::bail!(
            "--hemisphere {} contradicts the location (the model's inclination there is {:.1} deg): give one of them",
            h.as_str(),
            f.inclination_deg
        );
    }
    Ok(Prepared {
        conventions: c,
        model,
        unit: rec.unit.clone(),
    })
}

/// After a calibration: the model comparison (`earth_field`, warnings).
pub fn finish(cal: &mut Calibration, prepared: &Prepared) {
    if let Some((model, loc_from, date_from)) = &prepared.model {
        let (rep, warnings) = earth_model::compare(
            cal,
            model.clone(),
            loc_from,
            date_from,
            prepared.unit.as_deref(),
        );
        cal.warnings.extend(warnings);
        cal.earth_field = Some(rep);
    }
}

/// Refuses `--registers` for a mirrored correction (det T < 0): the
/// ADIS16480's matrix is applied as it is, but a left-handed sensor is a
/// driver or wiring fault to fix, not a correction to flash.
///
/// # Errors
/// [`magcal_core::Error::Conventions`] (exit 1) naming the permutation.
pub fn refuse_mirrored_registers(cal: &Calibration) -> Result<()> {
    if cal.matrix.determinant() < 0.0 {
        let words = magcal_core::conventions::mirrored_words(&cal.matrix);
        return Err(magcal_core::Error::Conventions(format!(
            "the correction is mirrored (det T = {:.4}): the ADIS16480's registers cannot represent a left-handed sensor — fix the axes in the driver or the wiring ({words}), record again and calibrate",
            cal.matrix.determinant()
        ))
        .into());
    }
    Ok(())
}
