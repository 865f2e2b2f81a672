//! Calibration methods, selectable by name ([`Method`]).
//!
//! - [`paper`] — the paper's three steps (eq. 6–14).
//! - [`functional`] — the functional J of eq. 11 the steps minimise.
//! - [`baseline`] — step 1 alone and the eigenvector variant (eq. 10), the
//!   paper's comparison baselines.
//! - [`full`] — full Cholesky + closed-form alignment (algorithm.md §6).
//! - [`mle`] — maximum likelihood of the three-turn model (§7).
//! - [`accel`] — accelerometer-aided alignment (§8).
//! - [`crate::fit::models`] — ellipsoid-only models `sphere`, `diag`, `sym`.
//! - [`detect`] — automatic turn detection; [`robust`] — outlier rejection;
//!   [`assess`] — quality report and uncertainty.
//!
//! [`calibrate`] runs any of them by [`Method`] with the same input, the
//! same robust fitting, the same report.

pub mod accel;
pub mod assess;
pub mod baseline;
pub mod channels;
pub mod detect;
pub mod full;
pub mod functional;
pub mod gyro;
pub mod heading_error;
pub mod mle;
pub mod paper;
pub mod prior;
pub mod robust;
pub mod screening;
pub mod selection;
pub mod time_stamps;

mod ellipsoid;
pub(crate) mod estimator;
mod pipeline;

pub use pipeline::check_saturation;

use crate::calibration::{AutoCandidate, AutoReport, Calibration, Method};
use crate::error::{Error, Result};
use crate::geometry::Axis;
use estimator::{Estimator, Outcome};
use pipeline::{calibrate_one, check_input, subset};

/// The data a method may use. Only `mag` is always required; each method
/// says what else it needs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Input<'a> {
    /// Raw magnetometer samples, any consistent unit.
    pub mag: &'a [[f64; 3]],
    /// Turn label per sample (`None`: not in a turn).
    pub turns: Option<&'a [Option<Axis>]>,
    /// Accelerometer per sample (any unit; direction is what counts).
    pub accel: Option<&'a [[f64; 3]]>,
    /// Gyroscope per sample, in rad/s or deg/s: [`calibrate`] settles
    /// the unit ([`gyro`], [`Options::gyro`]) and converts it to rad/s
    /// before any method sees it.
    pub gyro: Option<&'a [[f64; 3]]>,
    /// Time stamps, seconds.
    pub time: Option<&'a [f64]>,
    /// Where the samples came from, for messages in the input's own terms
    /// ([`channels::Origin`]; default: arrays, 0-based indices).
    pub origin: channels::Origin<'a>,
}

impl<'a> Input<'a> {
    /// Input with magnetometer samples only.
    pub fn new(mag: &'a [[f64; 3]]) -> Self {
        Input {
            mag,
            ..Input::default()
        }
    }

    /// Adds turn labels.
    pub fn with_turns(mut self, turns: &'a [Option<Axis>]) -> Self {
        self.turns = Some(turns);
        self
    }

    /// Adds an accelerometer.
    pub fn with_accel(mut self, accel: &'a [[f64; 3]]) -> Self {
        self.accel = Some(accel);
        self
    }

    /// Adds a gyro.
    pub fn with_gyro(mut self, gyro: &'a [[f64; 3]]) -> Self {
        self.gyro = Some(gyro);
        self
    }

    /// Adds time stamps (seconds).
    pub fn with_time(mut self, time: &'a [f64]) -> Self {
        self.time = Some(time);
        self
    }
}

/// Options of every method.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Options of [`Method::Paper`] (its `normalization` is overridden by
    /// [`Options::normalization`]).
    pub paper: paper::PaperOptions,
    /// Options of [`Method::Accel`].
    pub accel: accel::AccelOptions,
    /// Options of [`Method::Mle`].
    pub mle: mle::MleOptions,
    /// Output scale of every method.
    pub normalization: paper::Normalization,
    /// Robust fitting (outlier rejection, [`robust`]).
    pub robust: bool,
    /// Bootstrap runs for the uncertainty of methods without their own
    /// covariance (0: no uncertainty for them).
    pub bootstrap_runs: usize,
    /// What the user states about handedness, hemisphere and the
    /// accelerometer's sign ([`crate::conventions`]).
    pub conventions: crate::conventions::ConventionOptions,
    /// The predicted heading error's assumptions ([`heading_error`]).
    pub prediction: heading_error::PredictionOptions,
    /// Refining an earlier calibration: the MAP estimate with a prior
    /// ([`prior`]); none by default.
    pub prior: prior::PriorOptions,
    /// Model selection and observability ([`selection`]).
    pub selection: selection::SelectionOptions,
    /// The gyro's unit, declared or measured ([`gyro`]).
    pub gyro: gyro::GyroOptions,
}

/// Largest [`Options::bootstrap_runs`] accepted (each run is a full
/// calibration).
pub const MAX_BOOTSTRAP_RUNS: usize = 100_000;

impl Options {
    /// Checks the options before a run: `bootstrap_runs` at most
    /// [`MAX_BOOTSTRAP_RUNS`], the MLE's `max_iterations` at most
    /// [`crate::optimize::newton::MAX_ITERATIONS`], and the paper's Newton
    /// options valid for both its steps (3 and 6 parameters, so
    /// `typical_x` holds 0 or 1 value). [`calibrate`] calls it first.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the option.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::methods::Options;
    /// assert!(Options::default().validate().is_ok());
    /// let o = Options { bootstrap_runs: usize::MAX, ..Options::default() };
    /// assert!(o.validate().unwrap_err().to_string().contains("bootstrap_runs"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        if self.bootstrap_runs > MAX_BOOTSTRAP_RUNS {
            return Err(Error::InvalidArgument(format!(
                "bootstrap_runs must be at most {MAX_BOOTSTRAP_RUNS}, got {}",
                self.bootstrap_runs
            )));
        }
        let max_it = crate::optimize::newton::MAX_ITERATIONS;
        if self.mle.max_iterations > max_it {
            return Err(Error::InvalidArgument(format!(
                "the MLE's max_iterations must be at most {max_it}, got {}",
                self.mle.max_iterations
            )));
        }
        self.paper.newton.validate(3)?;
        self.paper.newton.validate(6)?;
        self.prediction.validate()
    }
}

impl Default for Options {
    fn default() -> Self {
        Options {
            paper: paper::PaperOptions::default(),
            accel: accel::AccelOptions::default(),
            mle: mle::MleOptions::default(),
            normalization: paper::Normalization::PreserveVolume,
            robust: true,
            bootstrap_runs: 16,
            conventions: crate::conventions::ConventionOptions::default(),
            prediction: heading_error::PredictionOptions::default(),
            prior: prior::PriorOptions::default(),
            selection: selection::SelectionOptions::default(),
            gyro: gyro::GyroOptions::default(),
        }
    }
}

/// What `auto` runs first: an accelerometer present → [`Method::Accel`];
/// turn labels, or a gyro from which [`detect`] can find the turns →
/// [`Method::Mle`]; `None` when only the ellipsoid models apply (then the
/// model is chosen by cross-validation among `sphere`, `diag`, `sym`,
/// [`rank_ellipsoid_models`]).
///
/// # Examples
/// ```
/// use magcal_core::methods::{Input, choose};
/// let mag = [[0.0; 3]; 4];
/// let accel = [[0.0, 0.0, -1.0]; 4];
/// assert_eq!(choose(&Input::new(&mag)), None);
/// assert_eq!(choose(&Input::new(&mag).with_accel(&accel)), Some(magcal_core::Method::Accel));
/// ```
pub fn choose(input: &Input<'_>) -> Option<Method> {
    if input.accel.is_some() {
        Some(Method::Accel)
    } else if input.turns.is_some() || input.gyro.is_some() {
        Some(Method::Mle)
    } else {
        None
    }
}

/// The [`Estimator`] of a method by name (`auto` is a choice among them,
/// see [`calibrate`]).
fn estimator(method: Method) -> Result<&'static dyn Estimator> {
    const SPHERE: ellipsoid::EllipsoidMethod = ellipsoid::EllipsoidMethod(Method::Sphere);
    const DIAG: ellipsoid::EllipsoidMethod = ellipsoid::EllipsoidMethod(Method::Diag);
    const SYM: ellipsoid::EllipsoidMethod = ellipsoid::EllipsoidMethod(Method::Sym);
    Ok(match method {
        Method::Paper => &paper::PaperMethod,
        Method::Full => &full::FullMethod,
        Method::Mle => &mle::MleMethod,
        Method::Accel => &accel::AccelMethod,
        Method::Sphere => &SPHERE,
        Method::Diag => &DIAG,
        Method::Sym => &SYM,
        Method::Auto => {
            return Err(Error::InvalidArgument(
                "'auto' is a choice among the methods, not a method to run".into(),
            ));
        }
    })
}

/// Runs one method on (a subset of) the input.
fn run(
    method: Method,
    input: &Input<'_>,
    labels: Option<&[Option<Axis>]>,
    opts: &Options,
) -> Result<Outcome> {
    estimator(method)?.run(input, labels, opts)
}

/// Runs `method` on `input`: the method itself, robust re-runs without the
/// outliers, the output scale, the quality report and the uncertainty.
///
/// Turn-based methods ([`Method::needs_turns`]) without a `turn` column
/// detect the turns from the accelerometer or gyro ([`detect`]). `auto`
/// runs the candidates of [`auto_candidates`] in order, each exactly as
/// when asked by name, and returns the first that does not refuse the
/// data, with every candidate's outcome in [`Calibration::auto`] and one
/// warning per refusal.
///
/// # Errors
/// The refusals of the method (for `auto`: the last candidate's, when all
/// refuse), plus [`Error::LengthMismatch`],
/// [`Error::NonFiniteSample`], [`Error::TooFewSamples`] and
/// [`Error::Saturated`] for the input.
///
/// # Examples
/// ```
/// use magcal_core::methods::{Input, Options, calibrate};
/// use magcal_core::simulate::{SimConfig, simulate};
/// let sim = simulate(&SimConfig::paper_protocol(3)).unwrap();
/// let input = Input::new(&sim.mag).with_turns(&sim.turns);
/// let cal = calibrate(magcal_core::Method::Auto, &input, &Options::default()).unwrap();
/// assert_eq!(cal.method, magcal_core::Method::Mle);
/// assert!(sim.truth.heading_error_deg(&cal.offset, &cal.matrix) < 0.05);
/// let q = cal.quality.as_ref().unwrap();
/// assert!((q.inclination_deg.unwrap() - 71.0).abs() < 0.1);
/// ```
pub fn calibrate(method: Method, input: &Input<'_>, opts: &Options) -> Result<Calibration> {
    opts.validate()?;
    check_input(input)?;
    // The optional channels' holes, then the gyro's unit: the methods see
    // the gyro in rad/s (or, undetermined, without its rate test).
    let mut warnings = channels::nonfinite_warnings(input);
    let mut prep = gyro::prepare(input.mag, input.gyro, input.time, &opts.gyro)?;
    let mut run_opts = None;
    let converted = prep.as_ref().and_then(|p| p.rad_s.clone());
    if let Some(p) = &mut prep {
        warnings.append(&mut p.warnings);
        if converted.is_none() {
            let mut o = opts.clone();
            o.accel.max_gyro_rate = f64::INFINITY;
            run_opts = Some(o);
        }
    }
    let run_input = Input {
        gyro: converted.as_deref().or(input.gyro),
        ..*input
    };
    let mut cal = calibrate_auto(method, &run_input, run_opts.as_ref().unwrap_or(opts))?;
    if let Some(mut p) = prep {
        if let Some(w) = gyro::compare(&mut p, &cal, input.mag) {
            warnings.push(w);
        }
        cal.gyro = Some(p.report);
    }
    warnings.append(&mut cal.warnings);
    cal.warnings = warnings;
    Ok(cal)
}

/// [`calibrate`] on the checked input, the gyro in rad/s.
fn calibrate_auto(method: Method, input: &Input<'_>, opts: &Options) -> Result<Calibration> {
    if method != Method::Auto {
        return calibrate_method(method, input, opts);
    }
    let mut candidates = Vec::new();
    let mut refusals = Vec::new();
    let mut chosen: Option<Calibration> = None;
    // `mle` set aside for the `full` after it ([`wobble_passes_over`]),
    // with its index in `candidates`: it stands if `full` refuses.
    let mut passed_over: Option<(usize, Calibration)> = None;
    // The ellipsoid ranking once: the candidates' order and the report's.
    let (ranked, ranking_cv) = ellipsoid_ranking(input, opts.robust, opts.selection.hold_threshold);
    for m in candidates_from(input, &ranked) {
        if let Some(c) = &chosen {
            candidates.push(AutoCandidate {
                method: m,
                outcome: "not_run".into(),
                reason: Some(format!("'{}' came first and was chosen", c.method)),
            });
            continue;
        }
        match calibrate_method(m, input, opts) {
            Ok(cal) => {
                if let Some(why) = wobble_passes_over(&cal) {
                    candidates.push(AutoCandidate {
                        method: m,
                        outcome: "passed_over".into(),
                        reason: Some(why),
                    });
                    passed_over = Some((candidates.len() - 1, cal));
                    continue;
                }
                candidates.push(AutoCandidate {
                    method: m,
                    outcome: "chosen".into(),
                    reason: None,
                });
                let mut cal = cal;
                if let Some((_, mle)) = passed_over.take() {
                    let w = mle.wobble.as_ref();
                    let worst = w
                        .map(|w| w.turns.iter().map(|t| t.sigma_w_deg).fold(0.0, f64::max))
                        .unwrap_or(0.0);
                    cal.warnings.insert(
                        0,
                        format!(
                            "auto: 'mle' found significant hand wobble (sigma_w up to {worst:.2} deg): '{}' was chosen instead, which fits the shape from the field magnitude alone and is not pulled by the wobble (docs/accuracy.md, Hand wobble)",
                            cal.method
                        ),
                    );
                }
                chosen = Some(cal);
            }
            // Ctrl-C ends `auto`, not just the candidate that was running;
            // so do unsettled signs (every method would be as wrong).
            Err(e) if crate::interrupt::requested() => return Err(e),
            Err(e @ Error::Conventions(_)) => return Err(e),
            Err(e) => {
                candidates.push(AutoCandidate {
                    method: m,
                    outcome: "refused".into(),
                    reason: Some(e.to_string()),
                });
                refusals.push((m, e));
                // The method passed over stands when the one after it
                // refuses.
                if let Some((i, cal)) = passed_over.take() {
                    candidates[i].outcome = "chosen".into();
                    candidates[i].reason = None;
                    chosen = Some(cal);
                }
            }
        }
    }
    let Some(mut cal) = chosen else {
        // Every candidate refused: every reason, in order (the first is
        // usually the real one), unless they are one reason or one is a
        // usage error.
        let same = refusals
            .windows(2)
            .all(|w| w[0].1.to_string() == w[1].1.to_string());
        if !same
            && !refusals
                .iter()
                .any(|(_, e)| matches!(e, Error::InvalidArgument(_) | Error::Interrupted))
        {
            let all: Vec<String> = refusals
                .iter()
                .map(|(m, e)| format!("'{m}': {e}"))
                .collect();
            return Err(Error::DataCondition(format!(
                "no method could calibrate the data; each candidate of 'auto' refused, in order: {}",
                all.join("; ")
            )));
        }
        return Err(refusals
            .pop()
            .map(|(_, e)| e)
            .unwrap_or(Error::InvalidArgument(
                "auto has no candidate to run".into(),
            )));
    };
    let mut warnings: Vec<String> = refusals
        .iter()
        .map(|(m, e)| format!("auto: candidate '{m}' refused ({e})"))
        .collect();
    if !refusals.is_empty() {
        warnings.push(format!("auto: fell back to '{}'", cal.method));
    }
    warnings.append(&mut cal.warnings);
    cal.warnings = warnings;
    cal.auto = Some(AutoReport { candidates });
    if let Some(ms) = &mut cal.model_selection {
        ms.ranking = Some(ranked.iter().map(|m| m.as_str().to_string()).collect());
        ms.ranking_cv = Some(ranking_cv);
    }
    Ok(cal)
}

/// Why `auto` sets a successful `mle` aside for the `full` after it: its
/// turns wobble significantly (`wobble.weighted`). Over 200 simulated
/// seeds of every hand-wobble case of docs/accuracy.md ("Hand wobble"),
/// `mle` with its turns sharing one weight is level with `full` (0.990–1.006
/// × its mean heading error, every paired difference within 1.8 standard
/// errors); with every turn also tilted 2°, which no turn-only method
/// observes, `full` — the shape from the field magnitude alone, the
/// alignment from the turn planes — was 2–13 % more accurate (measured
/// before the turns shared one weight). On clean turns `mle` is not
/// weighted, reaches the Cramér–Rao bound and stays.
fn wobble_passes_over(cal: &Calibration) -> Option<String> {
    let w = cal.wobble.as_ref().filter(|w| w.weighted)?;
    (cal.method == Method::Mle).then(|| {
        let turns: Vec<String> = w
            .turns
            .iter()
            .filter(|t| t.significant)
            .map(|t| format!("{} {:.2} deg", t.axis, t.sigma_w_deg))
            .collect();
        format!(
            "significant hand wobble (sigma_w: {}): 'full' is at least as accurate then and is tried next",
            turns.join(", ")
        )
    })
}

/// The candidates of `auto`, in order of preference: `accel` and `mle`
/// when [`choose`] says the data support them, each turn-only `mle`
/// followed by `full` (its fallback when it refuses, and its replacement
/// when its turns wobble, [`wobble_passes_over`]), then the ellipsoid models
/// ranked by [`rank_ellipsoid_models`]. `auto` runs them in this order,
/// each exactly as it runs when asked by name, and reports the first that
/// does not refuse the data.
///
/// # Examples
/// ```
/// use magcal_core::Method;
/// use magcal_core::methods::{Input, Options, auto_candidates};
/// let mag: Vec<[f64; 3]> = (0..200).map(|i| {
///     let (t, z) = (i as f64 * 2.4, 1.0 - 2.0 * (i as f64 + 0.5) / 200.0);
///     let r = (1.0 - z * z).sqrt();
///     [r * t.cos(), r * t.sin(), z]
/// }).collect();
/// let c = auto_candidates(&Input::new(&mag), &Options::default());
/// assert_eq!(c[0], Method::Sphere); // a sphere: the fewest parameters win the tie
/// assert_eq!(c.len(), 3);
/// ```
pub fn auto_candidates(input: &Input<'_>, opts: &Options) -> Vec<Method> {
    let (ranked, _) = ellipsoid_ranking(input, opts.robust, opts.selection.hold_threshold);
    candidates_from(input, &ranked)
}

/// [`auto_candidates`] with the ellipsoid models already ranked.
fn candidates_from(input: &Input<'_>, ranked: &[Method]) -> Vec<Method> {
    let mut c = match choose(input) {
        Some(Method::Accel) => vec![Method::Accel, Method::Mle, Method::Full],
        Some(Method::Mle) => vec![Method::Mle, Method::Full],
        Some(m) => vec![m],
        None => Vec::new(),
    };
    c.extend_from_slice(ranked);
    c
}

/// The ellipsoid-model selection of `auto`: `sphere`, `diag` and `sym`
/// ranked by out-of-sample evidence ([`selection::rank`]: 5-fold
/// cross-validation of the field-magnitude residual, the simplest model
/// within one standard error of the best first; a model some fold cannot
/// determine comes last) of the models as they are fitted — with the
/// shape parameters the coverage does not determine held
/// ([`selection::rank_held`]) — on the samples the screening keeps
/// ([`screening`], when `robust`).
pub fn rank_ellipsoid_models(mag: &[[f64; 3]], robust: bool) -> Vec<Method> {
    ellipsoid_ranking(
        &Input::new(mag),
        robust,
        crate::fit::models::observability::HOLD_THRESHOLD,
    )
    .0
}

/// [`rank_ellipsoid_models`] with the input's time stamps (blocks of
/// [`crate::fit::cv::BLOCK_SECONDS`]) and the evidence.
fn ellipsoid_ranking(
    input: &Input<'_>,
    robust: bool,
    threshold: f64,
) -> (Vec<Method>, crate::fit::cv::CvReport) {
    let mag = input.mag;
    let keep = if robust {
        screening::screen(mag, input.time)
            .map(|s| s.keep)
            .unwrap_or_else(|_| vec![true; mag.len()])
    } else {
        vec![true; mag.len()]
    };
    let xs = subset(mag, &keep);
    let time = input.time.map(|t| subset(t, &keep));
    selection::rank_held(&xs, time.as_deref(), threshold)
}

/// One method by name: the method, its robust loop, scale, quality and
/// uncertainty, its warnings.
fn calibrate_method(method: Method, input: &Input<'_>, opts: &Options) -> Result<Calibration> {
    let mut warnings = Vec::new();
    let detects = method.needs_turns()
        && (input.accel.is_some() || input.gyro.is_some())
        && input.turns.is_none_or(|t| {
            let have = channels::labelled_axes(t);
            have.len() < 3
        });
    let mut cal = calibrate_one(method, input, opts, &mut warnings)
        .map_err(|e| channels::in_input_terms(e, input.origin.kind, detects))?;
    warnings.append(&mut cal.warnings);
    cal.warnings = warnings;
    Ok(cal)
}
