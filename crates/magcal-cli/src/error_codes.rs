//! The stable code of a CLI error ([`error_code`]): what the batch JSON's
//! error documents carry in `code`. The tables are
//! [`magcal_core::codes`]; `docs/errors.md` lists them.

use magcal_core::codes::{UNCLASSIFIED_ERROR, error_code as code_of, variant_name};

use crate::commands::DeviceFailure;
#[cfg(feature = "device")]
use crate::device::buspirate::BusPirateError;

/// A device failure's code, from its message (the driver's error is
/// generic over the bus, so [`DeviceFailure`] keeps only the text).
const DEVICE_FRAGMENTS: &[(&str, &str)] = &[
    (
        "(PROD_ID 0x4065), which has no magnetometer",
        "NoMagnetometer",
    ),
    ("unexpected PROD_ID", "UnknownProduct"),
    ("reads back 0x", "VerifyMismatch"),
    ("the flash update failed", "FlashFailed"),
    ("the flash counter did not move", "FlashCounterUnchanged"),
    ("no Bus Pirate answered", "NoBusPirate"),
    ("the Bus Pirate refused", "Refused"),
    ("no reply in time", "Timeout"),
    ("garbled reply", "Desync"),
    ("does not go quiet", "Noisy"),
    ("disconnected", "Disconnected"),
];

/// The stable code of the first cause in `err`'s chain that has one
/// (`E907-usage` for an error of the command line itself, e.g. a missing
/// file name or a wrong option value, `E904-read-error` for any other I/O
/// error, [`UNCLASSIFIED_ERROR`] otherwise).
///
/// # Examples
/// ```
/// let e = anyhow::Error::new(magcal_core::Error::PlanarData { ratio: 1e-4 }).context("calibrating");
/// assert_eq!(magcal_cli::error_codes::error_code(&e), "E003-planar-data");
/// ```
pub fn error_code(err: &anyhow::Error) -> &'static str {
    for cause in err.chain() {
        if let Some(e) = cause.downcast_ref::<magcal_core::Error>() {
            return e.code();
        }
        if let Some(e) = cause.downcast_ref::<magcal_io::Error>() {
            return e.code();
        }
        if let Some(e) = cause.downcast_ref::<magcal_io::csv_input::InputError>() {
            return magcal_io::codes::input_error_code(e);
        }
        if let Some(e) = cause.downcast_ref::<magcal_io::logfile::LogError>() {
            return magcal_io::codes::log_error_code(e);
        }
        if let Some(e) = cause.downcast_ref::<magcal_io::json::DocError>() {
            if let magcal_io::json::DocError::Core(c) = e {
                return c.code();
            }
            let d = format!("{e:?}");
            return code_of(variant_name(&d, &[]), &e.to_string());
        }
        if let Some(e) = cause.downcast_ref::<magcal_io::adis16480::correction::RegisterError>() {
            let d = format!("{e:?}");
            return code_of(variant_name(&d, &[]), &e.to_string());
        }
        if let Some(e) = cause.downcast_ref::<magcal_core::export::ExportError>() {
            let d = format!("{e:?}");
            return code_of(variant_name(&d, &[]), &e.to_string());
        }
        #[cfg(feature = "device")]
        if let Some(e) = cause.downcast_ref::<BusPirateError>() {
            let d = format!("{e:?}");
            return code_of(variant_name(&d, &[]), &e.to_string());
        }
        if let Some(e) = cause.downcast_ref::<DeviceFailure>() {
            return DEVICE_FRAGMENTS
                .iter()
                .find(|(f, _)| e.message.contains(f))
                .map_or(UNCLASSIFIED_ERROR, |(_, kind)| code_of(kind, ""));
        }
        if let Some(e) = cause.downcast_ref::<std::io::Error>() {
            return match e.kind() {
                std::io::ErrorKind::NotFound => code_of("Open", "No such file"),
                std::io::ErrorKind::IsADirectory => code_of("Open", "Is a directory"),
                _ => code_of("Io", ""),
            };
        }
    }
    UNCLASSIFIED_ERROR
}

/// The JSON document of a file that could not be calibrated: `source`,
/// `error` (the message), `code`, `severity` (`"error"`) and `exit_code`.
pub fn error_document(path: &std::path::Path, err: &anyhow::Error) -> serde_json::Value {
    serde_json::json!({
        "source": path.display().to_string(),
        "error": crate::commands::render_error(err),
        "code": error_code(err),
        "severity": "error",
        "exit_code": crate::commands::exit_code(err),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_of_the_chain() {
        let e = anyhow::Error::new(magcal_io::csv_input::InputError::NoHeader).context("reading x");
        assert_eq!(error_code(&e), "E102-csv-no-header");
        let e = anyhow::Error::new(DeviceFailure {
            message: "unexpected PROD_ID 0x1234: not an ADIS16480".into(),
            verification: true,
        });
        assert_eq!(error_code(&e), "E508-device-unknown-product");
        let e = anyhow::Error::new(std::io::Error::from_raw_os_error(21));
        assert_eq!(error_code(&e), "E902-is-a-directory");
        assert_eq!(error_code(&anyhow::anyhow!("x")), UNCLASSIFIED_ERROR);
    }
}
