//! # magcal-cli
//!
//! The library behind the `magcal` command: the human report, the ADIS16480
//! device layer, the capture loop, the emulator and the subcommands. The
//! file formats (CSV, `log.bin`, the JSON documents, the figures) are
//! magcal-io's, re-exported here under their old paths.
//! `main.rs` only parses the command line, dispatches and turns errors into
//! exit codes.
//!
//! - [`cli`] — the command line (clap derive; the doc comments are the help).
//! - [`csv_input`] — reading magnetometer logs from CSV.
//! - [`logfile`] — the crash-safe `log.bin` container (writer and reader).
//! - [`log_input`] — a `log.bin` as calibration input, turns labelled.
//! - [`json`] — the `magcal.calibration/1` and `magcal.truth/1` documents.
//! - [`report`] — the human-readable calibration report.
//! - [`sim_output`] — writing a simulated log as CSV.
//! - [`device`] — the Bus Pirate transport, the ADIS16480 driver and the
//!   register conversion (reusable by other front ends).
//! - [`guide`] — following the three-turn protocol from accelerometer and
//!   gyro.
//! - [`capture`] — the capture loop.
//! - [`guide_view`], [`guide_tui`] — the live guide of a capture: what it
//!   shows (pure) and how it is drawn (ratatui).
//! - [`verdict`] — whether a recording will calibrate, by calibrating it.
//! - [`emulator`] — a Bus Pirate and ADIS16480 on a pseudo-terminal.
//! - [`export_cli`] — `magcal export` and `magcal apply`.
//! - [`batch`] — provenance, the progress bar and the `--summary` table
//!   of a batch.
//! - [`entry`] — `main`: parse, dispatch, the exit code (shared by the
//!   binary and the Python package's `magcal` command).
//! - [`commands`], `device_commands` — what each subcommand does, and the
//! - [`conventions_cli`] — the sign conventions and the Earth field model.
//! - [`commands`], [`device_commands`] — what each subcommand does, and the
//!   exit codes.
//! - [`error_codes`] — the stable code of an error (`docs/errors.md`).
//!
//! The user-facing references are `docs/cli.md`, `docs/device.md` and
//! `docs/log-format.md`.

pub mod accel_cli;
pub mod batch;
pub mod capture;
pub mod cli;
pub mod commands;
pub mod conventions_cli;
pub mod device;
#[cfg(feature = "device")]
pub mod device_commands;
#[cfg(feature = "device")]
pub mod emulator;
pub mod entry;
pub mod error_codes;
pub mod export_cli;
pub mod guide;
pub mod guide_tui;
pub mod guide_view;
pub mod prior_cli;
pub mod report;
pub mod verdict;

// The file formats live in magcal-io (shared with the Python package); they
// keep their paths under magcal_cli.
pub use magcal_io::{csv_input, json, log_input, logfile, plot, sim_output};
