//! The `magcal` command's `main`: parse the command line, dispatch, turn
//! the error into an exit code (0 success, 1 the data cannot be calibrated
//! or the device failed a verification, 2 usage or I/O error, 3 an
//! internal error — a caught panic, a bug to report).
//!
//! Shared by the binary (`src/main.rs`) and the Python package's `magcal`
//! console command (`magcal._magcal._cli_main`), which is built without the
//! `device` feature: there the device subcommands exit 2 and name
//! `cargo install --path crates/magcal-cli`.

use std::ffi::OsString;

use clap::Parser;

use crate::cli::{Cli, Command};
use crate::{commands, export_cli};

/// The message of a device subcommand in a `magcal` built without the
/// `device` feature (the Python package's command).
pub const NO_DEVICE: &str = "this magcal command (from the Python package) has no device support: \
     capture, write, read-registers and emulate need the serial port; install the full command \
     with `cargo install --path crates/magcal-cli` (from a clone of the repository)";

/// Runs one parsed command.
///
/// # Errors
/// The subcommand's error.
pub fn run(cli: &Cli) -> anyhow::Result<()> {
    // Test hook: proves that a panic exits with EXIT_INTERNAL (see
    // crates/magcal-cli/tests/cli.rs). Not documented for users.
    if std::env::var_os("MAGCAL_TEST_PANIC").is_some() {
        panic!("MAGCAL_TEST_PANIC is set");
    }
    match &cli.command {
        Command::Calibrate(args) => commands::calibrate(args),
        Command::Simulate(args) => commands::simulate_cmd(args),
        Command::Compare(args) => commands::compare(args),
        Command::Export(args) => export_cli::export_cmd(args),
        Command::Apply(args) => export_cli::apply_cmd(args),
        #[cfg(feature = "device")]
        Command::Capture(args) => crate::device_commands::capture(args),
        #[cfg(feature = "device")]
        Command::Write(args) => crate::device_commands::write(args),
        #[cfg(feature = "device")]
        Command::ReadRegisters(args) => crate::device_commands::read_registers(args),
        #[cfg(feature = "device")]
        Command::Emulate(args) => crate::device_commands::emulate(args),
        #[cfg(not(feature = "device"))]
        Command::Capture(_)
        | Command::Write(_)
        | Command::ReadRegisters(_)
        | Command::Emulate(_) => {
            anyhow::bail!(NO_DEVICE)
        }
    }
}

/// The whole command: parses `args` (the first is the program name),
/// runs it and returns the exit code, having printed the report, the help
/// or the error. A panic prints one line and returns
/// [`commands::EXIT_INTERNAL`].
pub fn main_with_args<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version print to stdout and exit 0; usage
            // errors print to stderr and exit 2.
            let _ = e.print();
            return u8::try_from(e.exit_code()).unwrap_or(commands::EXIT_USAGE);
        }
    };
    // A panic is a bug: one clear line (with where it happened) instead of
    // Rust's default report, and its own exit code.
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        eprintln!("{}", commands::internal_error_message(info));
    }));
    let code = match std::panic::catch_unwind(|| run(&cli)) {
        Ok(Ok(())) => commands::EXIT_OK,
        Ok(Err(err)) => {
            eprintln!("magcal: {}", commands::render_error(&err));
            commands::exit_code(&err)
        }
        Err(_) => commands::EXIT_INTERNAL,
    };
    std::panic::set_hook(previous);
    code
}
