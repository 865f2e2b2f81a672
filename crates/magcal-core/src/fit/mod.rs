//! Step 1: the least-squares ellipsoid (paper eq. 6–8, with the corrected
//! design row of algorithm.md §2).

pub mod cv;
pub mod cv_held;
pub mod ellipsoid;
mod kernel;
pub mod models;

pub use ellipsoid::{
    AUTO_QR_BELOW_RCOND, EllipsoidAccumulator, EllipsoidFit, PARALLEL_CHUNK, Solver, fit_ellipsoid,
    fit_ellipsoid_auto, fit_ellipsoid_streaming, fit_ellipsoid_with,
};
pub use models::{EllipsoidModel, ModelFit, fit_model, select_model};
