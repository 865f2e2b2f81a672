//! The result every method produces: an offset `x0` and a matrix `T` with
//! `x_c = T · (x − x0)` (paper eq. 3), plus a report of each step.

use nalgebra::{Matrix3, Vector3};

use crate::optimize::Termination;

/// Which calibration method produced a [`Calibration`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
#[non_exhaustive]
pub enum Method {
    /// The paper's three steps: ellipsoid + diag(U), misalignment angles,
    /// non-orthogonality (eq. 6–14).
    Paper,
    /// Full Cholesky factor and the alignment rotation in closed form from
    /// the turn planes (Wahba's problem; methods.md, `full`).
    Full,
    /// Maximum likelihood of the whole three-turn model, started from
    /// `full` (methods.md, `mle`).
    Mle,
    /// Accelerometer-aided alignment by the dot-product invariant
    /// (methods.md, `accel`); needs no turns.
    Accel,
    /// Hard iron only: `T = k·I` (MATLAB magcal's `eye`).
    Sphere,
    /// Axis-aligned ellipsoid: `T` diagonal (`diag`).
    Diag,
    /// Full ellipsoid with a symmetric `T = S^½` (`sym`).
    Sym,
    /// The best method the data support (see [`crate::methods::choose`]).
    Auto,
}

impl Method {
    /// Every method, in the order of the docs.
    pub const ALL: [Method; 8] = [
        Method::Auto,
        Method::Paper,
        Method::Full,
        Method::Mle,
        Method::Accel,
        Method::Sphere,
        Method::Diag,
        Method::Sym,
    ];

    /// The method's name as used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Full => "full",
            Method::Mle => "mle",
            Method::Accel => "accel",
            Method::Sphere => "sphere",
            Method::Diag => "diag",
            Method::Sym => "sym",
            Method::Auto => "auto",
        }
    }

    /// `true` for the methods that need the three labelled turns.
    pub fn needs_turns(self) -> bool {
        matches!(self, Method::Paper | Method::Full | Method::Mle)
    }

    /// Parses a method name.
    ///
    /// # Errors
    /// [`crate::Error::InvalidArgument`] naming the known methods.
    ///
    /// # Examples
    /// ```
    /// assert_eq!(magcal_core::Method::parse("paper").unwrap(), magcal_core::Method::Paper);
    /// assert_eq!(magcal_core::Method::parse("mle").unwrap().as_str(), "mle");
    /// assert!(magcal_core::Method::parse("magic").is_err());
    /// ```
    pub fn parse(name: &str) -> crate::Result<Method> {
        Method::ALL
            .into_iter()
            .find(|m| m.as_str() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.as_str()).collect();
                crate::Error::InvalidArgument(format!(
                    "unknown method '{name}': known methods are: {}",
                    names.join(", ")
                ))
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One named parameter of a step, for reports and JSON.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(untagged))]
pub enum ParamValue {
    /// A number.
    Scalar(f64),
    /// A vector.
    Vector(Vec<f64>),
    /// A matrix, as rows.
    Matrix(Vec<Vec<f64>>),
}

impl ParamValue {
    /// A 3-vector.
    pub fn vector3(v: &Vector3<f64>) -> Self {
        ParamValue::Vector(v.iter().copied().collect())
    }

    /// A 3×3 matrix, row-major (rows of the mathematical matrix, whatever
    /// nalgebra's column-major storage).
    pub fn matrix3(m: &Matrix3<f64>) -> Self {
        ParamValue::Matrix(matrix_rows(m).iter().map(|r| r.to_vec()).collect())
    }
}

/// The rows of a 3×3 matrix (`rows[i][j] = m[(i, j)]`).
///
/// # Examples
/// ```
/// let m = nalgebra::Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0);
/// assert_eq!(magcal_core::calibration::matrix_rows(&m)[0], [1.0, 2.0, 3.0]);
/// ```
pub fn matrix_rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

/// What one step of a method did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Step name: `"ellipsoid"`, `"misalignment"`, `"non_orthogonality"`.
    pub name: &'static str,
    /// The paper's equation numbers the step implements.
    pub equations: &'static str,
    /// The parameters the step estimated, in display order.
    pub parameters: Vec<(String, ParamValue)>,
    /// The functional J (eq. 11) before the step, if it applies.
    pub j_before: Option<f64>,
    /// The functional J (eq. 11) after the step, if it applies.
    pub j_after: Option<f64>,
    /// Minimiser iterations (0 for closed-form steps).
    pub iterations: usize,
    /// Objective evaluations (0 for closed-form steps).
    pub evaluations: usize,
    /// Why the minimiser stopped; `None` for closed-form steps.
    pub termination: Option<Termination>,
    /// Final gradient norm of the minimiser, if any.
    pub gradient_norm: Option<f64>,
}

/// What `auto` did with one of its candidate methods.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AutoCandidate {
    /// The candidate, run exactly as `--method X` runs it.
    pub method: Method,
    /// `"chosen"`, `"refused"` (the method refused the data: see `reason`)
    /// or `"not_run"` (an earlier candidate was chosen).
    pub outcome: String,
    /// The refusal's message for `"refused"`; `None` otherwise.
    pub reason: Option<String>,
}

/// How `auto` chose its method: every candidate, in the order tried.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AutoReport {
    /// The candidates in order of preference (see
    /// [`crate::methods::auto_candidates`]).
    pub candidates: Vec<AutoCandidate>,
}

/// A calibration: `x_c = matrix · (x − offset)`.
///
/// # Examples
/// ```
/// use magcal_core::{Calibration, Method};
/// use nalgebra::{Matrix3, Vector3};
/// let cal = Calibration::new(
///     Method::Paper,
///     Vector3::new(1.0, 2.0, 3.0),
///     Matrix3::new(2.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 1.0),
/// );
/// assert_eq!(cal.apply([2.0, 3.0, 5.0]), [2.0, 2.0, 2.0]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The method that produced it.
    pub method: Method,
    /// Hard-iron offset `x0`, in input units.
    pub offset: Vector3<f64>,
    /// Correction matrix `T` (paper's `[A] = [C]⁻¹`).
    pub matrix: Matrix3<f64>,
    /// Samples used.
    pub n_samples: usize,
    /// Per-step reports, in order.
    pub steps: Vec<StepReport>,
    /// Warnings for the user (never errors: those are refused outright).
    pub warnings: Vec<String>,
    /// Quality figures, when the method computed them.
    pub quality: Option<crate::quality::Quality>,
    /// Uncertainty, when the method computed it.
    pub uncertainty: Option<crate::quality::Uncertainty>,
    /// How `auto` chose the method (`None` for a method asked by name).
    pub auto: Option<AutoReport>,
    /// How the handedness, hemisphere and accelerometer sign were settled
    /// (`None` for the methods that do not see heading).
    pub conventions: Option<crate::conventions::ConventionsReport>,
    /// The Earth field model at the location, and how the data compare
    /// ([`crate::earth_model`]; `None` without a location).
    pub earth_field: Option<crate::earth_model::EarthFieldReport>,
    /// The predicted heading error with its breakdown (noise, turn tilt,
    /// residual widening; two measures), when the method computed it.
    pub heading_error: Option<crate::methods::heading_error::HeadingErrorReport>,
    /// The per-turn hand wobble of `mle` (`None` for other methods).
    pub wobble: Option<crate::methods::mle::Wobble>,
    /// The prior of a MAP refinement and its pull per parameter group
    /// (`None` without a prior).
    pub prior: Option<crate::methods::prior::PriorReport>,
    /// What the outlier screening rejected and where
    /// ([`crate::methods::screening`]).
    pub screening: Option<crate::methods::screening::ScreeningReport>,
    /// Out-of-sample evidence for the model and which parameters the data
    /// determined ([`crate::methods::selection`]).
    pub model_selection: Option<crate::methods::selection::ModelSelection>,
    /// What the gyro check found (unit, frame; `None` without a gyro).
    pub gyro: Option<crate::methods::gyro::GyroReport>,
}

impl Calibration {
    /// A calibration with no step reports.
    pub fn new(method: Method, offset: Vector3<f64>, matrix: Matrix3<f64>) -> Self {
        Calibration {
            method,
            offset,
            matrix,
            n_samples: 0,
            steps: Vec::new(),
            warnings: Vec::new(),
            quality: None,
            uncertainty: None,
            auto: None,
            conventions: None,
            earth_field: None,
            heading_error: None,
            wobble: None,
            prior: None,
            screening: None,
            model_selection: None,
            gyro: None,
        }
    }

    /// Corrects one raw sample: `T · (x − x0)`.
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let v = self.matrix * (Vector3::from(x) - self.offset);
        [v.x, v.y, v.z]
    }

    /// Corrects a slice of raw samples into `out` (same length).
    ///
    /// # Errors
    /// [`crate::Error::InvalidArgument`] if the lengths differ.
    pub fn apply_into(&self, xs: &[[f64; 3]], out: &mut [[f64; 3]]) -> crate::Result<()> {
        if xs.len() != out.len() {
            return Err(crate::Error::InvalidArgument(format!(
                "output has {} rows for {} samples",
                out.len(),
                xs.len()
            )));
        }
        for (o, x) in out.iter_mut().zip(xs) {
            *o = self.apply(*x);
        }
        Ok(())
    }

    /// Corrects a slice of raw samples into a new vector.
    pub fn apply_all(&self, xs: &[[f64; 3]]) -> Vec<[f64; 3]> {
        xs.iter().map(|x| self.apply(*x)).collect()
    }

    /// The step report named `name`, if present.
    pub fn step(&self, name: &str) -> Option<&StepReport> {
        self.steps.iter().find(|s| s.name == name)
    }
}
