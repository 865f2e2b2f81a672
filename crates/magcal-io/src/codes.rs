//! The stable codes of magcal-io's errors and the JSON form of a coded
//! warning: [`Error::code`], [`WarningDoc`]. The tables are
//! [`magcal_core::codes`]; `docs/errors.md` lists them.

use serde::{Deserialize, Serialize};

use crate::Error;
use magcal_core::codes::{Warning, error_code, variant_name};

/// The variants of magcal-io's errors that only wrap another error: a code
/// is the innermost variant's.
pub const WRAPPERS: &[&str] = &[
    "LogWrite",
    "Document",
    "Register",
    "ArduPilot",
    "Px4",
    "DataFlash",
    "ULog",
];

impl Error {
    /// The error's stable code (`magcal_core::codes::ERROR_CODES`).
    ///
    /// # Examples
    /// ```
    /// let e: magcal_io::Error = magcal_io::csv_input::InputError::NoHeader.into();
    /// assert_eq!(e.code(), "E102-csv-no-header");
    /// ```
    pub fn code(&self) -> &'static str {
        match self {
            Error::Csv(e) => input_error_code(e),
            Error::Log(e) => log_error_code(e),
            Error::Document(crate::json::DocError::Core(e)) => e.code(),
            e => {
                let debug = format!("{e:?}");
                error_code(variant_name(&debug, WRAPPERS), &e.to_string())
            }
        }
    }
}

/// The code of a CSV reader's error.
pub fn input_error_code(e: &crate::csv_input::InputError) -> &'static str {
    let debug = format!("{e:?}");
    error_code(variant_name(&debug, &[]), &e.to_string())
}

/// The code of a log.bin reader's error.
pub fn log_error_code(e: &crate::logfile::LogError) -> &'static str {
    let debug = format!("{e:?}");
    error_code(variant_name(&debug, &[]), &e.to_string())
}

/// A warning in the calibration document (`warning_details`): its stable
/// code, its severity (`"info"` or `"warning"`) and its message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WarningDoc {
    /// The stable code, e.g. `"W005-outliers-rejected"`.
    pub code: String,
    /// `"info"` or `"warning"`.
    pub severity: String,
    /// The message, as in `warnings`.
    pub message: String,
}

impl From<Warning> for WarningDoc {
    fn from(w: Warning) -> Self {
        WarningDoc {
            code: w.code.to_string(),
            severity: w.severity.as_str().to_string(),
            message: w.message,
        }
    }
}

/// The [`WarningDoc`] of every warning, in order.
pub fn warning_docs(warnings: &[String]) -> Vec<WarningDoc> {
    warnings
        .iter()
        .map(|m| Warning::classify(m).into())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::csv_input::InputError;
    use crate::logfile::LogError;

    #[test]
    fn io_errors_have_their_codes() {
        let e: Error = InputError::NoDataRows { header_line: 1 }.into();
        assert_eq!(e.code(), "E101-csv-no-data-rows");
        let e: Error = LogError::NoRecords {
            corrupt: 0,
            non_finite: 0,
            first_non_finite: None,
            truncated_bytes: 0,
        }
        .into();
        assert_eq!(e.code(), "E204-log-no-records");
        let e = Error::Open {
            path: "x".into(),
            source: std::io::Error::from_raw_os_error(2),
        };
        assert_eq!(e.code(), "E901-not-found");
        let e = Error::UnknownFormat { head: "00".into() };
        assert_eq!(e.code(), "E905-unknown-format");
        let e: Error =
            crate::json::DocError::Core(magcal_core::Error::InvalidArgument("m".into())).into();
        assert_eq!(e.code(), "E031-invalid-argument");
        let e: Error = crate::csv_input::read(&[b'm', b'x', 0xFF, b'\n'][..])
            .unwrap_err()
            .into();
        assert_eq!(e.code(), "E110-csv-not-utf8");
    }

    #[test]
    fn warning_docs_keep_order_and_message() {
        let w = warning_docs(&["auto: fell back to 'full'".into(), "new".into()]);
        assert_eq!(w[0].code, "W004-auto-fallback");
        assert_eq!(w[0].severity, "info");
        assert_eq!(w[1].code, "W000-unclassified");
        assert_eq!(w[1].message, "new");
    }
}
