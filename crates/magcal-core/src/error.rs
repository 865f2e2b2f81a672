//! The one error type of `magcal-core`.
//!
//! Every refusal says what is wrong with the data *and what to record
//! instead*: degenerate or insufficient data is refused, never fitted.

use crate::geometry::Axis;
use crate::optimize::Termination;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in `magcal-core`.
///
/// The variants carry the data needed to explain the problem; their
/// `Display` text is written for the person who recorded the data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Fewer samples than the model has unknowns.
    #[error(
        "only {got} samples, but {what} needs at least {need}: record more samples while turning the device through many directions"
    )]
    TooFewSamples {
        /// Samples supplied.
        got: usize,
        /// Samples needed.
        need: usize,
        /// What needed them.
        what: &'static str,
    },

    /// A sample holds NaN or an infinity.
    #[error(
        "sample {index} is not finite ({value}): remove or repair that sample (a dropped reading, a parse error) and run again"
    )]
    NonFiniteSample {
        /// Zero-based index of the sample in the input.
        index: usize,
        /// The offending component value.
        value: f64,
    },

    /// All samples lie close to one straight line.
    #[error(
        "all samples lie near one line (spread across it is {ratio:.2e} of the spread along it): the device was hardly turned — record full turns about three different axes"
    )]
    LinearData {
        /// Square root of the second to the largest covariance eigenvalue.
        ratio: f64,
    },

    /// All samples lie close to one plane.
    #[error(
        "all samples lie near one plane (thickness {ratio:.2e} of the spread): the device was only turned about one axis — add turns about the other two"
    )]
    PlanarData {
        /// Square root of the smallest to the largest covariance eigenvalue.
        ratio: f64,
    },

    /// The least-squares design matrix has (numerically) dependent columns.
    #[error(
        "the ellipsoid fit is rank-deficient (reciprocal condition number {rcond:.2e}): the samples do not pin down an ellipsoid — record turns about all three body axes"
    )]
    RankDeficient {
        /// Estimated reciprocal condition number of the design matrix.
        rcond: f64,
    },

    /// The fitted quadric is not an ellipsoid (S not positive definite, or
    /// an empty quadric).
    #[error(
        "the fitted surface is not an ellipsoid (eigenvalues of S: {eigenvalues:?}): too little coverage or outliers — record full turns about all three body axes, away from iron and electronics"
    )]
    NotAnEllipsoid {
        /// Eigenvalues of the fitted S (before the `1/u` scaling, so their
        /// sign is what matters).
        eigenvalues: [f64; 3],
    },

    /// A Cholesky factorisation met a non-positive pivot.
    #[error("matrix is not positive definite: Cholesky pivot {pivot} is {value:e}")]
    NotPositiveDefinite {
        /// Zero-based index of the failing pivot.
        pivot: usize,
        /// The value found under the square root.
        value: f64,
    },

    /// A turn-based method needs a turn that is not in the data.
    #[error(
        "no samples are labelled as the turn about body {axis}: record one full turn with the body {axis} axis held vertical and label its samples '{axis}' in the turn column"
    )]
    MissingTurn {
        /// The missing turn.
        axis: Axis,
    },

    /// A turn has too few samples.
    #[error(
        "the turn about body {axis} has only {got} samples, at least {need} are needed: record that turn again, more slowly or at a higher rate"
    )]
    TurnTooShort {
        /// The turn.
        axis: Axis,
        /// Samples in it.
        got: usize,
        /// Samples needed.
        need: usize,
    },

    /// A turn does not cover a full revolution.
    #[error(
        "the turn about body {axis} is not a full revolution (it leaves a gap of {gap_deg:.0} degrees): turn the device a full 360 degrees about its {axis} axis held vertical"
    )]
    IncompleteTurn {
        /// The turn.
        axis: Axis,
        /// Largest heading gap in the turn, degrees.
        gap_deg: f64,
    },

    /// The labels do not match the samples.
    #[error("{got} turn labels for {samples} samples: give one label (x, y, z or none) per sample")]
    LabelCount {
        /// Labels supplied.
        got: usize,
        /// Samples supplied.
        samples: usize,
    },

    /// A minimisation did not converge.
    #[error(
        "{step} did not converge ({termination} after {iterations} iterations, J = {cost:.3e}): {}",
        not_converged_advice(step)
    )]
    NotConverged {
        /// Which step.
        step: &'static str,
        /// Why the minimiser stopped.
        termination: Termination,
        /// Iterations made.
        iterations: usize,
        /// Objective value reached.
        cost: f64,
    },

    /// The turn planes cannot be mapped onto the body axes by a rotation.
    #[error(
        "the three turns do not fit a right-handed set of body axes (best alignment leaves {residual_deg:.1} degrees): the axes look left-handed or the turns are mislabelled — check the sensor's axis signs and which turn was made about which axis"
    )]
    AxesInconsistent {
        /// Largest angle between a rotated turn normal and its axis.
        residual_deg: f64,
    },

    /// A per-sample channel has the wrong length.
    #[error("{what} has {got} rows for {samples} magnetometer samples: give one row per sample")]
    LengthMismatch {
        /// The channel.
        what: &'static str,
        /// Rows supplied.
        got: usize,
        /// Magnetometer samples.
        samples: usize,
    },

    /// Too few samples where the accelerometer measures gravity alone.
    #[error(
        "only {got} of the samples are near-static (|a| within {tolerance_pct:.0} % of 1 g and a low turn rate), at least {need} are needed: hold the device still or turn it slowly in several orientations"
    )]
    NotStatic {
        /// Near-static samples found.
        got: usize,
        /// Needed.
        need: usize,
        /// The |a| tolerance, percent of g.
        tolerance_pct: f64,
    },

    /// Gravity was seen along too few body directions.
    #[error(
        "the accelerometer saw gravity along too few body directions (spread {ratio:.3}): the rotation about the unseen direction is not observable — record samples with the device tilted onto at least three different faces"
    )]
    GravityNotVaried {
        /// Square root of the smallest to largest eigenvalue of the scatter
        /// of the gravity directions.
        ratio: f64,
    },

    /// A component sticks at its extreme value: saturation or clipping.
    #[error(
        "{component} readings stick at {value} in {count} samples: the sensor saturated or the values were clipped — move away from magnets and iron (or lower the sensor's gain) and record again"
    )]
    Saturated {
        /// The component.
        component: Axis,
        /// The value it sticks at.
        value: f64,
        /// How many samples hold it.
        count: usize,
    },

    /// Too few distinct static poses for the accelerometer model.
    #[error(
        "only {got} distinct static poses, the accelerometer model needs at least {need}: {missing} — hold the device still in each missing orientation for a few seconds"
    )]
    TooFewPoses {
        /// Distinct orientations found.
        got: usize,
        /// Needed.
        need: usize,
        /// The missing orientations, in words.
        missing: String,
    },

    /// An argument is outside its domain (a programming or usage error that
    /// is reachable from user input).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),

    /// The data cannot be calibrated for a reason without a variant of its
    /// own (samples too large to accumulate, turns that disagree on the
    /// sign of the vertical, a singular fitted correction, an output scale
    /// that is not finite): exit code 1 in the CLI, like every refusal.
    #[error("{0}")]
    DataCondition(String),

    /// The signs of the data (the magnetometer's handedness, the
    /// hemisphere, the accelerometer's convention or the held axes'
    /// pointing) are not settled, or the statements contradict the data
    /// ([`crate::conventions`]): the message names every reading and the
    /// option that states it. Exit code 1; `auto` stops here rather than
    /// falling back.
    #[error("{0}")]
    Conventions(String),

    /// The host asked to stop a long computation (Ctrl-C, see
    /// [`crate::interrupt`]).
    #[error("interrupted")]
    Interrupted,
}

/// What to do when `step` did not converge: the ellipsoid-only refinement
/// sees no turns (its samples cover too few directions to fix the
/// ellipsoid); every other iterative step fits the turns.
fn not_converged_advice(step: &str) -> &'static str {
    if step.contains("ellipsoid") {
        "the samples do not determine an ellipsoid (too few directions visited, e.g. one turn about one axis) — record while turning the device through many directions"
    } else {
        "the turns are probably not about vertical axes or are mislabelled — check the turn labels and record the turns again"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The advice of a non-converged step fits the step: the ellipsoid
    /// refinement sees no turns, so it must not blame their labels.
    #[test]
    fn not_converged_advice_fits_the_step() {
        let e = |step| Error::NotConverged {
            step,
            termination: Termination::MaxIterations,
            iterations: 50,
            cost: 0.135,
        };
        let ell = e("the geometric ellipsoid refinement").to_string();
        assert!(ell.contains("do not determine an ellipsoid"), "{ell}");
        assert!(!ell.contains("turn labels"), "{ell}");
        let mle = e("the maximum-likelihood refinement").to_string();
        assert!(mle.contains("check the turn labels"), "{mle}");
    }
}
