//! # magcal-io
//!
//! magcal's file formats, shared by the `magcal` command (magcal-cli) and
//! the Python package (magcal-py):
//!
//! - [`csv_input`] — reading magnetometer logs from CSV; [`csv_stream`]
//!   the same in bounded memory (long inputs condensed into block means).
//! - [`logfile`] — the crash-safe `log.bin` container (writer and reader).
//! - [`log_input`] — a `log.bin` as calibration input, turns labelled, and
//!   the one reader of calibration inputs ([`log_input::read_for_calibration`]).
//! - [`input`] — the format of a calibration input detected from its
//!   content, from a file or a pipe ([`input::read_for_calibration`]).
//! - [`dataflash`], [`ardupilot`] — ArduPilot DataFlash logs, the compass
//!   field with the onboard correction undone ([`flight`]).
//! - [`ulog`], [`px4`] — PX4 ULog logs, `sensor_mag` raw or the
//!   `CAL_MAGn` correction undone ([`flight`]).
//! - [`json`] — the `magcal.calibration/1` and `magcal.truth/1` documents.
//! - [`sim_output`] — writing a simulated log as CSV or log.bin.
//! - [`plot`] — the SVG figures.
//! - [`adis16480`] — the ADIS16480's register map, scales and sample words,
//!   and the assumed correction equation with its register codes (pure
//!   arithmetic; the driver is in magcal-cli).
//!
//! Every error is a variant of [`Error`] (one per format), with the exit
//! code it calls for ([`Error::exit_code`]).
//!
//! The user-facing references are `docs/cli.md` and `docs/log-format.md`.

pub mod adis16480;
pub mod ardupilot;
pub mod codes;
pub mod csv_input;
pub mod csv_stream;
pub mod dataflash;
pub mod dataflash_stream;
pub mod error;
pub mod flight;
pub mod input;
pub mod json;
pub mod log_input;
pub mod logfile;
pub mod plot;
pub mod provenance;
pub mod px4;
pub mod sim_output;
pub mod summary;
pub mod ulog;

pub use error::Error;
