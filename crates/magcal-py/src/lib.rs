//! # magcal-py
//!
//! The `magcal._magcal` extension module of the `magcal` Python package
//! (built by maturin from the root `pyproject.toml`; the Python side is
//! `python/magcal/`, the stubs `python/magcal/_magcal.pyi`).
//!
//! Wrappers stay thin: convert, call the same Rust code as the CLI
//! (`magcal-core` for the maths, `magcal-io` for the file readers, the JSON
//! document, the ADIS16480 register conversion and the figures), convert
//! back. No maths happens in Python.
//!
//! - [`convert`] — NumPy in (zero-copy for C-contiguous float64) and out.
//! - [`errors`] — the exception hierarchy under `magcal.MagcalError` and
//!   the mapping of every Rust error (local newtypes, the polars pattern).
//! - [`calibration`] — `Calibration`, `calibrate()`.
//! - [`blocks`] — `fit_ellipsoid`, `cholesky_upper`, `discrete_newton`, the
//!   paper's steps one at a time.
//! - [`io`] — `read_log()` (CSV and log.bin).
//! - [`sim`] — `simulate()`.
//! - [`cli_entry`] — the `magcal` console command (`magcal._cli`): the
//!   CLI's code, without the device stack.
//! - [`plotting`] — the data behind `magcal.plot` and the SVG figure.
//!
//! Long computations release the GIL (`Python::detach`); panics never reach
//! Python as `PanicException` ([`errors::guarded`]).

pub mod accel;
pub mod blocks;
pub mod calibration;
pub mod cli_entry;
pub mod conventions_py;
pub mod convert;
pub mod errors;
mod fmt;
pub mod io;
pub mod plotting;
pub mod prior_py;
pub mod sim;

use pyo3::prelude::*;

/// Whether C-contiguous float64 input is read without a copy: returns
/// ``(copied, shape)`` for what ``calibrate`` and the other functions would
/// do with ``x`` as an (N, 3) argument. For tests and the curious.
#[pyfunction]
fn _input_copied(x: &Bound<'_, PyAny>) -> PyResult<(bool, Vec<usize>)> {
    let a = convert::f64_array(x, "x", convert::Shape::Rows3)?;
    Ok((a.copied, a.shape().to_vec()))
}

/// The magcal extension module: the Rust core behind the ``magcal`` package.
#[pymodule]
fn _magcal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The summary table's columns and warning separator, defined once in
    // magcal-io (`magcal.fleet.COLUMNS`, `--summary`).
    m.add(
        "SUMMARY_COLUMNS",
        pyo3::types::PyTuple::new(m.py(), magcal_io::summary::COLUMNS)?,
    )?;
    m.add(
        "SUMMARY_WARNING_SEPARATOR",
        magcal_io::summary::WARNING_SEPARATOR,
    )?;
    m.add_class::<calibration::PyCalibration>()?;
    m.add_class::<calibration::PyStep>()?;
    m.add_class::<calibration::PyQuality>()?;
    m.add_class::<calibration::PyUncertainty>()?;
    m.add_function(wrap_pyfunction!(calibration::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(calibration::calibrate_files, m)?)?;
    m.add_class::<accel::PyAccelCalibration>()?;
    m.add_function(wrap_pyfunction!(accel::calibrate_accel, m)?)?;
    m.add_function(wrap_pyfunction!(calibration::_calibration_from_json, m)?)?;
    m.add_class::<blocks::PyEllipsoidFit>()?;
    m.add_class::<blocks::PyNewtonOptions>()?;
    m.add_class::<blocks::PyNewtonResult>()?;
    m.add_class::<blocks::PyStep1>()?;
    m.add_class::<blocks::PyAngleStep>()?;
    m.add_class::<blocks::PyPaperResult>()?;
    m.add_function(wrap_pyfunction!(blocks::fit_ellipsoid, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::_time_fit_ellipsoid_in_rust, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::cholesky_upper, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::discrete_newton, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::paper_step1, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::paper_step2, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::paper_step3, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::paper_calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::paper_functional, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::rotation_from_angles, m)?)?;
    m.add_function(wrap_pyfunction!(blocks::non_orthogonality, m)?)?;
    m.add_class::<io::PyLogData>()?;
    m.add_function(wrap_pyfunction!(io::read_log, m)?)?;
    m.add_class::<sim::PySimulation>()?;
    m.add_class::<sim::PyTruth>()?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(plotting::calibration_stages, m)?)?;
    m.add_function(wrap_pyfunction!(plotting::coverage_map, m)?)?;
    m.add_function(wrap_pyfunction!(plotting::figure_svg, m)?)?;
    m.add_function(wrap_pyfunction!(plotting::judge_coverage, m)?)?;
    m.add_function(wrap_pyfunction!(plotting::residuals, m)?)?;
    m.add_function(wrap_pyfunction!(_input_copied, m)?)?;
    m.add_function(wrap_pyfunction!(cli_entry::_cli_main, m)?)?;
    Ok(())
}
