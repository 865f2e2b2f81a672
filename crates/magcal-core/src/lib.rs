//! # magcal-core
//!
//! Three-axis magnetometer calibration, with no I/O: the three-step method
//! of Gainutdinova & Emaletdinova ("Algorithm for correcting three-axis
//! magnetometer data"), implemented exactly, with the printed paper's errata
//! fixed as documented in `docs/algorithm.md`.
//!
//! - [`fit`] — step 1, the least-squares ellipsoid (eq. 6–8): a streaming
//!   accumulator of the normal equations and a batch QR solve.
//! - [`linalg`] — Cholesky `S = UᵀU` and the eigen baseline (eq. 9–10).
//! - [`optimize`] — a generic discrete Newton minimiser (eq. 12, 14).
//! - [`methods`] — the functional J (eq. 11), steps 2 and 3 and the
//!   pipeline that returns a [`Calibration`] (`x_c = T · (x − x0)`, eq. 3).
//! - [`export`] — the calibration in each tool's own convention (ArduPilot,
//!   PX4, MATLAB, C header, JSON).
//! - [`accel_cal`] — accelerometer calibration from static poses.
//! - [`simulate`] — a seeded simulator of the three-turn protocol with its
//!   ground truth (feature `simulate`, on by default).
//!
//! Samples are passed as `&[[f64; 3]]` so that NumPy arrays and file
//! readers feed the same functions without copies.

#![cfg_attr(docsrs, feature(doc_cfg))]

pub mod accel_cal;
pub mod calibration;
pub mod codes;
pub mod compare;
pub mod condense;
pub mod conventions;
pub mod coverage;
pub mod earth_model;
pub mod error;
pub mod export;
pub mod fit;
pub mod geometry;
pub mod interrupt;
pub mod linalg;
pub mod methods;
pub mod optimize;
pub mod quality;
pub mod reduce;
#[cfg(feature = "simulate")]
pub mod simulate;
pub mod stats;

pub use calibration::{AutoCandidate, AutoReport, Calibration, Method, ParamValue, StepReport};
pub use error::{Error, Result};
pub use geometry::Axis;

// The README's code blocks are compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;
