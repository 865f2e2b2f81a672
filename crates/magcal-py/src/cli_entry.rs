//! The `magcal` console command of the Python package: `magcal._cli:main`
//! calls [`_cli_main`] with `sys.argv`, which runs the CLI's own `main`
//! (`magcal_cli::entry`), built without its `device` feature — no serial
//! port, no signal handling linked into the extension; the device
//! subcommands exit 2 naming `cargo install --path crates/magcal-cli`.

use std::ffi::OsString;

use pyo3::prelude::*;

/// Runs the ``magcal`` command line with ``argv`` (``sys.argv``: the program
/// name first) and returns its exit code; the GIL is released meanwhile.
/// What ``magcal`` installed by ``pip install .`` runs.
#[pyfunction]
pub fn _cli_main(py: Python<'_>, argv: Vec<OsString>) -> u8 {
    py.detach(move || magcal_cli::entry::main_with_args(argv))
}
