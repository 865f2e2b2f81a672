//! The stable JSON documents of the command line (documented field by
//! field in `docs/cli.md`).
//!
//! - [`CalibrationDoc`] (`"schema": "magcal.calibration/1"`), written by
//!   `magcal calibrate --json`.
//! - [`TruthDoc`] (`"schema": "magcal.truth/1"`), written by
//!   `magcal simulate --truth` and read by `magcal calibrate --truth`.
//!
//! Stability promise: within a schema version, fields may be added but are
//! never renamed, removed or changed in meaning. Readers ignore fields they
//! do not know.
//!
//! Matrices are always written as three rows of three numbers (row-major):
//! `matrix[i][j]` is the entry in row `i`, column `j` of the mathematical
//! matrix, whatever nalgebra's column-major storage.

use std::fmt;

use magcal_core::calibration::matrix_rows;
use magcal_core::{Calibration, Method, ParamValue, StepReport};
use nalgebra::{Matrix3, Vector3};
use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The `schema` value of a [`CalibrationDoc`].
pub const CALIBRATION_SCHEMA: &str = "magcal.calibration/1";

/// The `schema` value of a [`TruthDoc`].
pub const TRUTH_SCHEMA: &str = "magcal.truth/1";

/// A calibration as JSON: `x_c = matrix · (x − offset)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationDoc {
    /// Always [`CALIBRATION_SCHEMA`].
    pub schema: String,
    /// The method's name (`"paper"`).
    pub method: String,
    /// Hard-iron offset `x0`, in the input's units.
    pub offset: [f64; 3],
    /// Correction matrix `T`, row-major.
    pub matrix: [[f64; 3]; 3],
    /// Number of samples used.
    pub n_samples: usize,
    /// One entry per step, in the order they ran.
    pub steps: Vec<StepDoc>,
    /// Warnings for the user (the calibration is usable nonetheless).
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Comparison with a known truth (`calibrate --truth`), absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthCheck>,
    /// Quality figures, when the method computed them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<magcal_core::quality::Quality>,
    /// Uncertainty, when the method computed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<magcal_core::quality::Uncertainty>,
    /// How `--method auto` chose: every candidate and its outcome; absent
    /// for a method asked by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auto: Option<magcal_core::AutoReport>,
    /// The ADIS16480 register form (`calibrate --registers`), absent
    /// otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adis16480: Option<AdisDoc>,
    /// The input file, in the output of a batch (`magcal calibrate a.bin
    /// b.bin …`), absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// How a long log was condensed to fit in memory (consecutive records
    /// averaged in blocks), absent when every record was a sample.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reduction: Option<ReductionDoc>,
    /// What was read from a flight log (ArduPilot, PX4) and which onboard
    /// correction was undone; absent for other inputs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flight_log: Option<crate::flight::FlightLogDoc>,
    /// Where the calibration came from: the magcal version, the options,
    /// a hash of the input (`crate::provenance`); absent in documents
    /// written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<crate::provenance::ProvenanceDoc>,
    /// The sensor's identity when the input carries one (an ADIS16480's
    /// serial number, a flight log's device id); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<crate::provenance::SensorDoc>,
    /// For an ADIS16480 `log.bin`: the correction registers the device
    /// applied while the log was recorded and whether they were undone (the
    /// calibration is then of the raw sensor); absent for other inputs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_correction: Option<crate::log_input::CaptureCorrectionDoc>,
    /// How the magnetometer's handedness, the hemisphere and the
    /// accelerometer's sign were settled (stated, derived, assumed), with
    /// the nearest signed axis permutation of a mirrored magnetometer;
    /// absent for the methods that do not see heading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conventions: Option<magcal_core::conventions::ConventionsReport>,
    /// The World Magnetic Model's field at the location (`--location`, a
    /// flight log's GPS) and how the data compare; absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub earth_field: Option<magcal_core::earth_model::EarthFieldReport>,
    /// The predicted heading error with its breakdown: noise part, turn
    /// tilt part, residual widening, the level-turn and all-attitude
    /// measures and the assumptions used (docs/methods.md, "Predicted
    /// heading error"); absent when not computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_error: Option<magcal_core::methods::heading_error::HeadingErrorReport>,
    /// The per-turn hand wobble `σ_w` of `mle` (methods.md, "Turn-only ML
    /// with wobble"); absent for other methods.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wobble: Option<magcal_core::methods::mle::Wobble>,
    /// The prior of a MAP refinement (`--prior`) and how far each
    /// parameter group moved, in prior σ (methods.md, "Refining an earlier
    /// calibration"); absent without a prior.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<magcal_core::methods::prior::PriorReport>,
    /// Each of `warnings` with its stable code and severity, in the same
    /// order (`magcal_core::codes`; `docs/errors.md` lists the codes).
    #[serde(default)]
    pub warning_details: Vec<crate::codes::WarningDoc>,
    /// What the outlier screening rejected and where (fraction, index and
    /// time ranges, coherent groups and their joint test); absent in
    /// documents that predate it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub screening: Option<magcal_core::methods::screening::ScreeningReport>,
    /// Cross-validation scores of the ellipsoid models, the parameters
    /// the data determined and those held (with their Cramér–Rao σ), and
    /// a heading method's assumption check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_selection: Option<magcal_core::methods::selection::ModelSelection>,
    /// What the gyro check found: the unit (declared, measured or
    /// undetermined), the measured scale and its σ, the rotation to the
    /// magnetometer and the agreement with the accelerometer or the turn
    /// axes (`docs/cli.md`); absent without a gyro.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro: Option<magcal_core::methods::gyro::GyroReport>,
}

/// A log condensed into block means (`magcal_core::reduce`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReductionDoc {
    /// Valid records read.
    pub records: u64,
    /// Records per block (the last block may hold fewer).
    pub block: usize,
    /// Blocks, i.e. the samples the method saw (`n_samples` counts those
    /// the method kept).
    pub blocks: usize,
}

/// The ADIS16480 register form of a calibration (`"adis16480"`), by the
/// assumed device equation `m_out = (I + S) m_raw + H`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdisDoc {
    /// The device equation assumed, in words.
    pub assumption: String,
    /// `"s33"`, `"det"` or `"field_strength"`.
    pub normalization: String,
    /// The scale `k` applied to `matrix`.
    pub scale: f64,
    /// `I + S = k T`, row-major, before quantisation (the paper's eq. 13
    /// form).
    pub correction_matrix: [[f64; 3]; 3],
    /// `H = −k T x0`, gauss, before quantisation.
    pub hard_iron_gauss: [f64; 3],
    /// HARD_IRON_X, _Y, _Z codes (signed, 0.1 mgauss each).
    pub hard_iron_codes: [i16; 3],
    /// SOFT_IRON_S11 … S33 codes, row-major (signed, 1/32768 each).
    pub soft_iron_codes: [[i16; 3]; 3],
    /// The 12 registers in write order: name, page, address and the code
    /// as a 16-bit hex word.
    pub registers: Vec<RegisterDoc>,
}

/// One register of an [`AdisDoc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegisterDoc {
    /// e.g. `"HARD_IRON_X"`.
    pub name: String,
    /// Page (2).
    pub page: u8,
    /// Byte address within the page, e.g. `"0x28"`.
    pub address: String,
    /// The word written, e.g. `"0xFB2E"`.
    pub word: String,
    /// The signed code.
    pub code: i16,
}

/// The text of [`AdisDoc::assumption`].
pub const ADIS_ASSUMPTION: &str = "m_out = (I + S) m_raw + H; S_ij = code_ij / 32768; H_i = code_i * 1e-4 gauss (assumed, see docs/device.md)";

impl AdisDoc {
    /// The document of a device correction.
    pub fn from_correction(d: &crate::adis16480::correction::DeviceCorrection) -> Self {
        let regs = crate::adis16480::regs::CORRECTION;
        let words = d.codes.words();
        let named = d.codes.named();
        AdisDoc {
            assumption: ADIS_ASSUMPTION.to_string(),
            normalization: d.normalization.as_str().to_string(),
            scale: d.scale,
            correction_matrix: matrix_rows(&d.matrix),
            hard_iron_gauss: [
                d.hard_iron_gauss.x,
                d.hard_iron_gauss.y,
                d.hard_iron_gauss.z,
            ],
            hard_iron_codes: d.codes.hard_iron,
            soft_iron_codes: d.codes.soft_iron,
            registers: regs
                .iter()
                .zip(words)
                .zip(named)
                .map(|((r, w), (_, code))| RegisterDoc {
                    name: r.name.to_string(),
                    page: r.page,
                    address: format!("0x{:02X}", r.addr),
                    word: format!("0x{w:04X}"),
                    code,
                })
                .collect(),
        }
    }

    /// The register codes.
    pub fn codes(&self) -> crate::adis16480::correction::RegisterCodes {
        crate::adis16480::correction::RegisterCodes {
            hard_iron: self.hard_iron_codes,
            soft_iron: self.soft_iron_codes,
        }
    }
}

/// What one step did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepDoc {
    /// Step name: `"ellipsoid"`, `"misalignment"`, `"non_orthogonality"`.
    pub name: String,
    /// The paper's equations the step implements, e.g. `"eq. 11-12"`.
    pub equations: String,
    /// The parameters the step estimated: name → number, vector (array) or
    /// matrix (array of rows), in the step's display order.
    pub parameters: Parameters,
    /// The functional J (eq. 11) before the step; `null` when it does not
    /// apply.
    pub j_before: Option<f64>,
    /// The functional J after the step; `null` when it does not apply.
    pub j_after: Option<f64>,
    /// Minimiser iterations (0 for a closed-form step).
    pub iterations: usize,
    /// Objective evaluations (0 for a closed-form step).
    pub evaluations: usize,
    /// Why the minimiser stopped (`"gradient_tolerance"`, …); `null` for a
    /// closed-form step.
    pub termination: Option<String>,
    /// Whether the minimiser met a convergence test; `null` for a
    /// closed-form step.
    #[serde(default)]
    pub converged: Option<bool>,
    /// Final gradient norm of the minimiser; `null` for a closed-form step.
    pub gradient_norm: Option<f64>,
}

/// The result of comparing a calibration with a known truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthCheck {
    /// Calibration-induced heading error, degrees rms over a level full
    /// turn (one heading per degree), noise-free.
    pub heading_error_deg: f64,
    /// Largest absolute heading error over that turn, degrees.
    #[serde(default)]
    pub max_heading_error_deg: Option<f64>,
}

/// Named step parameters, kept in order; a JSON object.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Parameters(pub Vec<(String, ParamValue)>);

impl Serialize for Parameters {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Parameters {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Parameters;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an object of named parameters")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Parameters, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, ParamValue>()? {
                    out.push((k, v));
                }
                Ok(Parameters(out))
            }
        }
        d.deserialize_map(V)
    }
}

impl StepDoc {
    /// The JSON view of one step report.
    pub fn from_report(step: &StepReport) -> Self {
        StepDoc {
            name: step.name.to_string(),
            equations: step.equations.to_string(),
            parameters: Parameters(step.parameters.clone()),
            j_before: step.j_before,
            j_after: step.j_after,
            iterations: step.iterations,
            evaluations: step.evaluations,
            termination: step.termination.map(|t| t.as_str().to_string()),
            converged: step.termination.map(|t| t.is_converged()),
            gradient_norm: step.gradient_norm,
        }
    }
}

/// An error reading a document back.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DocError {
    /// Not JSON, or not the expected shape.
    #[error("not a valid {what} document: {source}")]
    Json {
        /// Which document was expected.
        what: &'static str,
        /// The parser's reason.
        source: serde_json::Error,
    },
    /// The `schema` field is not the expected one.
    #[error("the document's schema is '{found}', expected '{expected}'")]
    Schema {
        /// The schema found.
        found: String,
        /// The schema expected.
        expected: &'static str,
    },
    /// The method is unknown.
    #[error(transparent)]
    Core(#[from] magcal_core::Error),
}

impl CalibrationDoc {
    /// The document for a calibration.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::{Calibration, Method};
    /// use nalgebra::{Matrix3, Vector3};
    /// let m = Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0);
    /// let cal = Calibration::new(Method::Paper, Vector3::new(0.1, 0.2, 0.3), m);
    /// let doc = magcal_io::json::CalibrationDoc::from_calibration(&cal);
    /// assert_eq!(doc.matrix[0], [1.0, 2.0, 3.0]); // row-major
    /// assert_eq!(doc.offset, [0.1, 0.2, 0.3]);
    /// ```
    pub fn from_calibration(cal: &Calibration) -> Self {
        CalibrationDoc {
            schema: CALIBRATION_SCHEMA.to_string(),
            method: cal.method.as_str().to_string(),
            offset: [cal.offset.x, cal.offset.y, cal.offset.z],
            matrix: matrix_rows(&cal.matrix),
            n_samples: cal.n_samples,
            steps: cal.steps.iter().map(StepDoc::from_report).collect(),
            warnings: cal.warnings.clone(),
            truth: None,
            quality: cal.quality.clone(),
            uncertainty: cal.uncertainty.clone(),
            auto: cal.auto.clone(),
            adis16480: None,
            source: None,
            reduction: None,
            flight_log: None,
            provenance: None,
            sensor: None,
            capture_correction: None,
            conventions: cal.conventions.clone(),
            earth_field: cal.earth_field.clone(),
            heading_error: cal.heading_error.clone(),
            wobble: cal.wobble.clone(),
            prior: cal.prior.clone(),
            warning_details: crate::codes::warning_docs(&cal.warnings),
            screening: cal.screening.clone(),
            model_selection: cal.model_selection.clone(),
            gyro: cal.gyro.clone(),
        }
    }

    /// The calibration back: method, offset, matrix, sample count and
    /// warnings (the step reports are not rebuilt).
    ///
    /// # Errors
    /// [`DocError::Core`] for an unknown method.
    pub fn to_calibration(&self) -> Result<Calibration, DocError> {
        let method = Method::parse(&self.method)?;
        let mut cal = Calibration::new(
            method,
            Vector3::from(self.offset),
            matrix_from_rows(&self.matrix),
        );
        cal.n_samples = self.n_samples;
        cal.warnings = self.warnings.clone();
        cal.quality = self.quality.clone();
        cal.uncertainty = self.uncertainty.clone();
        cal.auto = self.auto.clone();
        cal.conventions = self.conventions.clone();
        cal.earth_field = self.earth_field.clone();
        cal.heading_error = self.heading_error.clone();
        cal.wobble = self.wobble.clone();
        cal.prior = self.prior.clone();
        cal.screening = self.screening.clone();
        cal.model_selection = self.model_selection.clone();
        cal.gyro = self.gyro.clone();
        Ok(cal)
    }

    /// Pretty-printed JSON (see [`to_pretty`]), with a final newline.
    pub fn to_json_pretty(&self) -> String {
        to_pretty(&serde_json::to_value(self).expect("a CalibrationDoc always serialises"))
    }

    /// Parses and checks a document.
    ///
    /// # Errors
    /// [`DocError::Json`] if it is not a calibration document,
    /// [`DocError::Schema`] if its schema is not [`CALIBRATION_SCHEMA`].
    ///
    /// # Examples
    /// ```
    /// use magcal_io::json::CalibrationDoc;
    /// use magcal_core::{Calibration, Method};
    /// use nalgebra::{Matrix3, Vector3};
    /// let cal = Calibration::new(Method::Paper, Vector3::new(1.0, 2.0, 3.0), Matrix3::identity());
    /// let text = CalibrationDoc::from_calibration(&cal).to_json_pretty();
    /// let back = CalibrationDoc::from_json(&text)?.to_calibration()?;
    /// assert_eq!(back, cal);
    /// # Ok::<(), magcal_io::json::DocError>(())
    /// ```
    pub fn from_json(text: &str) -> Result<Self, DocError> {
        let doc: CalibrationDoc = serde_json::from_str(text).map_err(|source| DocError::Json {
            what: CALIBRATION_SCHEMA,
            source,
        })?;
        check_schema(&doc.schema, CALIBRATION_SCHEMA)?;
        Ok(doc)
    }
}

/// Pretty-prints JSON with objects and arrays indented by two spaces, but
/// arrays of numbers (vectors, and each row of a matrix) kept on one line,
/// with a final newline. Numbers are written as serde_json writes them (the
/// shortest text that reads back to the same `f64`).
///
/// # Examples
/// ```
/// let v = serde_json::json!({"offset": [1.0, 2.5, -3.0], "m": [[1, 0], [0, 1]], "s": [{"a": null}]});
/// let expected = r#"{
///   "offset": [1.0, 2.5, -3.0],
///   "m": [
///     [1, 0],
///     [0, 1]
///   ],
///   "s": [
///     {
///       "a": null
///     }
///   ]
/// }
/// "#;
/// assert_eq!(magcal_io::json::to_pretty(&v), expected);
/// ```
pub fn to_pretty(value: &serde_json::Value) -> String {
    let mut out = String::new();
    write_pretty(&mut out, value, 0);
    out.push('\n');
    out
}

fn is_inline(value: &serde_json::Value) -> bool {
    match value {
        serde_json::Value::Array(items) => items.iter().all(|v| !(v.is_array() || v.is_object())),
        _ => false,
    }
}

fn write_pretty(out: &mut String, value: &serde_json::Value, depth: usize) {
    use serde_json::Value;
    let pad = |out: &mut String, d: usize| out.extend(std::iter::repeat_n("  ", d));
    match value {
        Value::Array(items) if items.is_empty() => out.push_str("[]"),
        Value::Object(map) if map.is_empty() => out.push_str("{}"),
        Value::Array(items) if is_inline(value) => {
            out.push('[');
            for (i, v) in items.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write_pretty(out, v, depth);
            }
            out.push(']');
        }
        Value::Array(items) => {
            out.push_str("[\n");
            for (i, v) in items.iter().enumerate() {
                pad(out, depth + 1);
                write_pretty(out, v, depth + 1);
                out.push_str(if i + 1 < items.len() { ",\n" } else { "\n" });
            }
            pad(out, depth);
            out.push(']');
        }
        Value::Object(map) => {
            out.push_str("{\n");
            for (i, (k, v)) in map.iter().enumerate() {
                pad(out, depth + 1);
                out.push_str(&Value::String(k.clone()).to_string());
                out.push_str(": ");
                write_pretty(out, v, depth + 1);
                out.push_str(if i + 1 < map.len() { ",\n" } else { "\n" });
            }
            pad(out, depth);
            out.push('}');
        }
        scalar => out.push_str(&scalar.to_string()),
    }
}

fn check_schema(found: &str, expected: &'static str) -> Result<(), DocError> {
    if found == expected {
        Ok(())
    } else {
        Err(DocError::Schema {
            found: found.to_string(),
            expected,
        })
    }
}

/// The matrix whose rows are `rows` (inverse of
/// [`magcal_core::calibration::matrix_rows`]).
///
/// # Examples
/// ```
/// let m = magcal_io::json::matrix_from_rows(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]);
/// assert_eq!(m[(0, 2)], 3.0);
/// assert_eq!(m[(2, 0)], 7.0);
/// ```
pub fn matrix_from_rows(rows: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| rows[i][j])
}

/// The Earth field of a simulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FieldDoc {
    /// Total field strength `F`, gauss.
    pub strength: f64,
    /// Inclination (dip), degrees, positive when the field points down.
    pub inclination_deg: f64,
    /// Declination, degrees, positive east.
    pub declination_deg: f64,
}

/// The ground truth of a simulated log, as JSON (`magcal simulate
/// --truth`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthDoc {
    /// Always [`TRUTH_SCHEMA`].
    pub schema: String,
    /// The simulator's seed.
    pub seed: u64,
    /// Hard-iron offset `x0`, gauss.
    pub offset: [f64; 3],
    /// Distortion `C` of the model `x = C x_c + x0` (paper eq. 2), row-major.
    pub distortion: [[f64; 3]; 3],
    /// The true correction `T = C⁻¹`, row-major: the ideal `matrix` of a
    /// calibration.
    pub correction: [[f64; 3]; 3],
    /// The Earth field.
    pub field: FieldDoc,
    /// Standard deviation of the magnetometer noise, gauss.
    pub noise_sigma: f64,
    /// Magnetometer quantisation step, gauss; `null` for none.
    pub quantization: Option<f64>,
    /// Number of samples.
    pub n_samples: usize,
    /// The parameters the distortion was built from, when it was given as
    /// a model (absent for a plain matrix).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelDoc>,
}

/// The sensor model `C = diag(scales) · R_m · Q_m` of a simulation
/// (algorithm.md §1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModelDoc {
    /// Scale factors `r_x, r_y, r_z`.
    pub scales: [f64; 3],
    /// Misalignment angles of the sensor triad (`R_m = Rz(a3)·Ry(a2)·Rx(a1)`),
    /// degrees.
    pub misalignment_deg: [f64; 3],
    /// Off-diagonal terms `q12 q13 q21 q23 q31 q32` of `Q_m`.
    pub non_orthogonality: [f64; 6],
}

impl TruthDoc {
    /// Pretty-printed JSON (see [`to_pretty`]), with a final newline.
    pub fn to_json_pretty(&self) -> String {
        to_pretty(&serde_json::to_value(self).expect("a TruthDoc always serialises"))
    }

    /// Parses and checks a document.
    ///
    /// # Errors
    /// [`DocError::Json`] if it is not a truth document,
    /// [`DocError::Schema`] if its schema is not [`TRUTH_SCHEMA`].
    pub fn from_json(text: &str) -> Result<Self, DocError> {
        let doc: TruthDoc = serde_json::from_str(text).map_err(|source| DocError::Json {
            what: TRUTH_SCHEMA,
            source,
        })?;
        check_schema(&doc.schema, TRUTH_SCHEMA)?;
        Ok(doc)
    }

    /// The distortion `C` as a matrix.
    pub fn distortion_matrix(&self) -> Matrix3<f64> {
        matrix_from_rows(&self.distortion)
    }

    /// The Earth field's NED vector `F · [cos I cos D, cos I sin D, sin I]`.
    pub fn field_ned(&self) -> Vector3<f64> {
        let (si, ci) = self.field.inclination_deg.to_radians().sin_cos();
        let (sd, cd) = self.field.declination_deg.to_radians().sin_cos();
        self.field.strength * Vector3::new(ci * cd, ci * sd, si)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use magcal_core::optimize::Termination;

    pub(crate) fn sample_calibration() -> Calibration {
        let mut cal = Calibration::new(
            Method::Paper,
            Vector3::new(0.12, -0.08, 0.045),
            Matrix3::new(1.0, 0.01, -0.02, 0.03, 1.02, 0.04, -0.05, 0.06, 0.99),
        );
        cal.n_samples = 2160;
        cal.steps = vec![
            StepReport {
                name: "ellipsoid",
                equations: "eq. 6-8",
                parameters: vec![
                    (
                        "offset".into(),
                        ParamValue::Vector(vec![0.12, -0.08, 0.045]),
                    ),
                    ("scale".into(), ParamValue::Vector(vec![1.0, 1.02, 0.99])),
                ],
                j_before: None,
                j_after: Some(1.5e-3),
                iterations: 0,
                evaluations: 0,
                termination: None,
                gradient_norm: None,
            },
            StepReport {
                name: "misalignment",
                equations: "eq. 11-12",
                parameters: vec![
                    (
                        "theta".into(),
                        ParamValue::Vector(vec![0.026, -0.035, 0.044]),
                    ),
                    ("rms".into(), ParamValue::Scalar(0.5)),
                    (
                        "rotation".into(),
                        ParamValue::matrix3(&Matrix3::new(
                            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0,
                        )),
                    ),
                ],
                j_before: Some(1.5e-3),
                j_after: Some(2.25e-6),
                iterations: 5,
                evaluations: 140,
                termination: Some(Termination::GradientTolerance),
                gradient_norm: Some(3.0e-11),
            },
        ];
        cal.warnings = vec!["a warning".into()];
        cal
    }

    #[test]
    fn schema_fields_and_shapes() {
        let cal = sample_calibration();
        let doc = CalibrationDoc::from_calibration(&cal);
        let v: serde_json::Value = serde_json::from_str(&doc.to_json_pretty()).unwrap();
        assert_eq!(v["schema"], "magcal.calibration/1");
        assert_eq!(v["method"], "paper");
        assert_eq!(v["n_samples"], 2160);
        assert_eq!(v["offset"].as_array().unwrap().len(), 3);
        let rows = v["matrix"].as_array().unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[1], serde_json::json!([0.03, 1.02, 0.04])); // row-major
        assert!(v.get("truth").is_none());
        let steps = v["steps"].as_array().unwrap();
        assert_eq!(steps.len(), 2);
        let s0 = &steps[0];
        assert_eq!(s0["name"], "ellipsoid");
        assert!(s0["j_before"].is_null());
        assert_eq!(s0["j_after"], 1.5e-3);
        assert!(s0["termination"].is_null());
        assert!(s0["converged"].is_null());
        assert!(s0["gradient_norm"].is_null());
        assert_eq!(s0["iterations"], 0);
        let s1 = &steps[1];
        assert_eq!(s1["termination"], "gradient_tolerance");
        assert_eq!(s1["converged"], true);
        assert_eq!(s1["evaluations"], 140);
        let p = s1["parameters"].as_object().unwrap();
        assert_eq!(p["theta"], serde_json::json!([0.026, -0.035, 0.044]));
        assert_eq!(p["rms"], 0.5);
        assert_eq!(p["rotation"][2], serde_json::json!([7.0, 8.0, 9.0]));
        assert_eq!(v["warnings"], serde_json::json!(["a warning"]));
    }

    #[test]
    fn parameters_keep_their_order() {
        let doc = CalibrationDoc::from_calibration(&sample_calibration());
        let text = doc.to_json_pretty();
        let (a, b, c) = (
            text.find("\"theta\"").unwrap(),
            text.find("\"rms\"").unwrap(),
            text.find("\"rotation\"").unwrap(),
        );
        assert!(a < b && b < c);
    }

    #[test]
    fn round_trip() {
        let cal = sample_calibration();
        let mut doc = CalibrationDoc::from_calibration(&cal);
        doc.truth = Some(TruthCheck {
            heading_error_deg: 0.25,
            max_heading_error_deg: Some(0.5),
        });
        let text = doc.to_json_pretty();
        let back = CalibrationDoc::from_json(&text).unwrap();
        assert_eq!(back, doc);
        let cal2 = back.to_calibration().unwrap();
        assert_eq!(cal2.offset, cal.offset);
        assert_eq!(cal2.matrix, cal.matrix);
        assert_eq!(cal2.method, cal.method);
        assert_eq!(cal2.n_samples, cal.n_samples);
        assert_eq!(cal2.warnings, cal.warnings);
    }

    #[test]
    fn readers_ignore_unknown_fields_and_check_schema() {
        let cal = Calibration::new(Method::Paper, Vector3::zeros(), Matrix3::identity());
        let mut v = serde_json::to_value(CalibrationDoc::from_calibration(&cal)).unwrap();
        v["future_field"] = serde_json::json!({"x": 1});
        assert!(CalibrationDoc::from_json(&v.to_string()).is_ok());
        v["schema"] = "magcal.calibration/9".into();
        let err = CalibrationDoc::from_json(&v.to_string()).unwrap_err();
        assert!(matches!(err, DocError::Schema { .. }), "{err}");
        assert!(CalibrationDoc::from_json("{").is_err());
        v["schema"] = CALIBRATION_SCHEMA.into();
        v["method"] = "magic".into();
        let doc = CalibrationDoc::from_json(&v.to_string()).unwrap();
        assert!(matches!(doc.to_calibration(), Err(DocError::Core(_))));
    }

    #[test]
    fn truth_doc_round_trip() {
        let doc = TruthDoc {
            schema: TRUTH_SCHEMA.into(),
            seed: 7,
            offset: [0.1, 0.2, 0.3],
            distortion: [[1.0, 2.0, 3.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            correction: [[1.0, -2.0, -3.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            field: FieldDoc {
                strength: 0.5,
                inclination_deg: 90.0,
                declination_deg: 0.0,
            },
            noise_sigma: 5e-4,
            quantization: None,
            n_samples: 10,
            model: Some(ModelDoc {
                scales: [1.0, 1.1, 0.9],
                misalignment_deg: [1.0, 2.0, 3.0],
                non_orthogonality: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5],
            }),
        };
        let back = TruthDoc::from_json(&doc.to_json_pretty()).unwrap();
        assert_eq!(back, doc);
        assert_eq!(back.distortion_matrix()[(0, 2)], 3.0);
        assert!((back.field_ned() - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-15);
        assert!(TruthDoc::from_json("{\"schema\":\"magcal.calibration/1\"}").is_err());
    }
}
