//! `magcal`: the command-line switchboard. Everything lives in the
//! `magcal_cli` library; [`magcal_cli::entry`] parses, dispatches and turns
//! the error into an exit code (0 success, 1 the data cannot be calibrated
//! or the device failed a verification, 2 usage or I/O error, 3 an internal
//! error — a caught panic, a bug to report).

use std::process::ExitCode;

fn main() -> ExitCode {
    ExitCode::from(magcal_cli::entry::main_with_args(std::env::args_os()))
}
