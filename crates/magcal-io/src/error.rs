//! [`Error`]: the one error type of magcal-io, every reader's and writer's
//! error as a variant, with the exit code it calls for.

use std::path::PathBuf;

use crate::adis16480::correction::RegisterError;
use crate::ardupilot::ArduPilotError;
use crate::csv_input::InputError;
use crate::json::DocError;
use crate::logfile::{LogError, WriteError};
use crate::px4::Px4Error;

/// Everything magcal-io can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file cannot be opened or its first bytes read.
    #[error("cannot open {}: {source}", path.display())]
    Open {
        /// The file (`-` for standard input).
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A CSV that cannot be read.
    #[error(transparent)]
    Csv(#[from] InputError),
    /// A `log.bin` that cannot be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// A `log.bin` that cannot be written.
    #[error(transparent)]
    LogWrite(#[from] WriteError),
    /// A JSON document that is not the expected schema.
    #[error(transparent)]
    Document(#[from] DocError),
    /// A correction that does not fit the ADIS16480's registers.
    #[error(transparent)]
    Register(#[from] RegisterError),
    /// An ArduPilot DataFlash log that cannot be read or undone.
    #[error(transparent)]
    ArduPilot(#[from] ArduPilotError),
    /// A PX4 ULog that cannot be read or undone.
    #[error(transparent)]
    Px4(#[from] Px4Error),
    /// A file whose first bytes are none of the formats magcal reads.
    #[error(
        "not a format magcal reads (its first bytes are {head}): give a CSV with a header row, a log.bin from magcal capture or an ArduPilot DataFlash .bin or a PX4 ULog .ulg"
    )]
    UnknownFormat {
        /// The first bytes, in hex.
        head: String,
    },
    /// A format magcal recognises but cannot read yet.
    #[error(
        "this is a {format} file, which magcal recognises but does not read yet: convert it to CSV"
    )]
    UnsupportedFormat {
        /// The format's name.
        format: &'static str,
    },
}

impl Error {
    /// The process exit code this error calls for: 1 when the data cannot
    /// be calibrated (a non-finite reading, a correction that does not fit
    /// the registers), 2 for input that cannot be read or does not have its
    /// documented format.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Csv(e) => e.exit_code(),
            Error::Register(_) => 1,
            Error::Log(crate::logfile::LogError::NoRecords { .. }) => 1,
            Error::ArduPilot(e) => e.exit_code(),
            Error::Px4(e) => e.exit_code(),
            _ => 2,
        }
    }

    /// The error with `path` in place of the `-` a stream reader gives an
    /// [`Error::Open`].
    pub fn with_path(self, path: &std::path::Path) -> Self {
        match self {
            Error::Open { source, .. } => Error::Open {
                path: path.to_path_buf(),
                source,
            },
            e => e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_and_messages() {
        let e: Error = InputError::NoHeader.into();
        assert_eq!(e.exit_code(), 2);
        let e: Error = InputError::NonFiniteMag {
            line: 3,
            column: "mx",
            value: f64::NAN,
        }
        .into();
        assert_eq!(e.exit_code(), 1);
        assert_eq!(
            e.to_string(),
            InputError::NonFiniteMag {
                line: 3,
                column: "mx",
                value: f64::NAN
            }
            .to_string()
        );
        let e = Error::Open {
            path: "x.csv".into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "gone"),
        };
        assert_eq!(e.exit_code(), 2);
        assert_eq!(e.to_string(), "cannot open x.csv: gone");
    }

    /// A CSV-layer error is printed once, not once more as its own source.
    #[test]
    fn csv_layer_error_has_no_duplicate_source() {
        let e = crate::csv_input::read(&[b'm', b'x', 0xFF, b'\n'][..]).unwrap_err();
        assert!(
            matches!(e, InputError::NotUtf8 { line: 1, field: 1 }),
            "{e:?}"
        );
        assert!(std::error::Error::source(&e).is_none());
        let e: Error = e.into();
        assert!(
            e.to_string().contains("utf-8") || e.to_string().contains("UTF-8"),
            "{e}"
        );
    }
}
