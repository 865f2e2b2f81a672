//! The one-line verdict that ends `magcal capture`: will this recording
//! calibrate? Not a guess from the guide's counts — the calibration is run
//! on the file just written, by the same code and with the same defaults
//! as `magcal calibrate FILE --method M` (the arguments are parsed by the
//! same command line), so the verdict's exit code is the one `calibrate`
//! gives on the same log.

use std::path::Path;

use clap::Parser as _;

use crate::cli::{Cli, Command};
use crate::commands::{calibrate_quietly, exit_code, render_error};

/// The outcome of calibrating a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verdict {
    /// The exit code `magcal calibrate` gives on the log (0: it
    /// calibrates).
    pub exit_code: u8,
    /// The method that produced the calibration (`Some` when it
    /// calibrates).
    pub method: Option<String>,
    /// Why it does not calibrate, and what to record instead.
    pub reason: Option<String>,
    /// The method asked for.
    pub asked: String,
}

impl Verdict {
    /// Whether the recording calibrates.
    pub fn calibrates(&self) -> bool {
        self.exit_code == 0
    }

    /// The verdict line, e.g. `"verdict: log.bin will calibrate (method
    /// accel; magcal calibrate log.bin --method auto exits 0)"`.
    pub fn line(&self, path: &Path) -> String {
        let cmd = format!(
            "magcal calibrate {} --method {}",
            path.display(),
            self.asked
        );
        match (&self.method, &self.reason) {
            (Some(m), _) if self.calibrates() => format!(
                "verdict: {} will calibrate (method {m}; `{cmd}` exits 0)",
                path.display()
            ),
            (_, reason) => format!(
                "verdict: {} will NOT calibrate (`{cmd}` exits {}): {}",
                path.display(),
                self.exit_code,
                reason.as_deref().unwrap_or("unknown reason")
            ),
        }
    }
}

/// Calibrates `path` with `method` as `magcal calibrate` would.
pub fn verdict(path: &Path, method: &str) -> Verdict {
    let asked = method.to_string();
    let parsed = Cli::try_parse_from([
        std::ffi::OsStr::new("magcal"),
        "calibrate".as_ref(),
        path.as_os_str(),
        "--method".as_ref(),
        method.as_ref(),
    ]);
    let args = match parsed {
        Ok(Cli {
            command: Command::Calibrate(a),
        }) => a,
        Ok(_) => {
            return Verdict {
                exit_code: 2,
                method: None,
                reason: Some("the calibrate command line did not parse as calibrate".into()),
                asked,
            };
        }
        Err(e) => {
            return Verdict {
                exit_code: 2,
                method: None,
                reason: Some(e.to_string().trim().to_string()),
                asked,
            };
        }
    };
    match calibrate_quietly(path, &args) {
        Ok(m) => Verdict {
            exit_code: 0,
            method: Some(m),
            reason: None,
            asked,
        },
        Err(e) => Verdict {
            exit_code: exit_code(&e),
            method: None,
            reason: Some(render_error(&e)),
            asked,
        },
    }
}
