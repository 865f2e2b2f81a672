//! A seeded simulator of the paper's calibration protocol, with its ground
//! truth (algorithm.md §1 and §7).
//!
//! The device is turned through full revolutions, each about one body axis
//! held vertical (the three turns of steps 2 and 3), optionally followed by
//! free tumbling. Every sample is generated from the sensor model of paper
//! eq. 2,
//!
//! ```text
//! x = C x_c + x0 + n,     x_c = Rᵀ m_ned,
//! ```
//!
//! with `R` the body-to-NED attitude, `m_ned` the Earth field, `C` the
//! distortion, `x0` the hard-iron offset and `n` white Gaussian noise,
//! optionally quantised to the sensor's LSB. An accelerometer (specific force,
//! in g) and a gyroscope (body angular rate, rad/s) on the same board are
//! simulated too.
//!
//! Frames (algorithm.md §1): body x forward, y right, z down; world
//! North-East-Down. Heading is positive clockwise seen from above.
//!
//! # Reproducibility
//!
//! All randomness comes from [`rand_chacha::ChaCha8Rng`] seeded with
//! [`SimConfig::seed`], so a seed gives the same output on every platform
//! (up to the last-ulp rounding of the platform's `sin`, `cos` and `exp`). The
//! motion (start headings, speed profiles, tilt axes, tumbling) and the
//! sensor noise are drawn from two separate ChaCha streams of the same seed,
//! and every noise value is drawn whatever its standard deviation: with the
//! same seed, [`SimConfig::paper_protocol`] and [`SimConfig::noise_free`]
//! produce exactly the same motion, and changing one noise level does not
//! change the realisation of the others.

use std::f64::consts::{PI, TAU};

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, UnitSphere};

#[path = "simulate_wobble.rs"]
mod wobble;
pub use wobble::WobbleSpec;

use crate::error::{Error, Result};
use crate::geometry::{
    Axis, heading, non_orthogonality, rot_x, rot_y, rot_z, rotation_from_angles, wrap_angle,
};

/// The local Earth magnetic field.
///
/// Its NED vector is `strength · [cos I cos D, cos I sin D, sin I]`
/// (I inclination or dip, positive down; D declination, positive east).
///
/// # Examples
/// ```
/// use magcal_core::simulate::EarthField;
/// let f = EarthField::default(); // 0.5 G, I = 71°, D = 0°
/// let m = f.ned();
/// assert!((m.norm() - 0.5).abs() < 1e-15);
/// assert!((m.z - 0.5 * 71f64.to_radians().sin()).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct EarthField {
    /// Total field strength `F` (any unit; the paper's data are in gauss).
    pub strength: f64,
    /// Inclination (dip) `I`, degrees, positive when the field points down.
    pub inclination_deg: f64,
    /// Declination `D`, degrees, positive east of true north.
    pub declination_deg: f64,
}

impl EarthField {
    /// The field in the North-East-Down frame:
    /// `strength · [cos I cos D, cos I sin D, sin I]`.
    pub fn ned(&self) -> Vector3<f64> {
        let (si, ci) = self.inclination_deg.to_radians().sin_cos();
        let (sd, cd) = self.declination_deg.to_radians().sin_cos();
        self.strength * Vector3::new(ci * cd, ci * sd, si)
    }
}

impl Default for EarthField {
    /// 0.5 gauss, inclination 71°, declination 0° (the paper's site).
    fn default() -> Self {
        EarthField {
            strength: 0.5,
            inclination_deg: 71.0,
            declination_deg: 0.0,
        }
    }
}

/// The sensor distortion `C` in `x = C x_c + x0` (paper eq. 2).
///
/// # Examples
/// ```
/// use magcal_core::simulate::Distortion;
/// use nalgebra::Matrix3;
/// let d = Distortion::Model {
///     scales: [1.0, 2.0, 3.0],
///     misalignment_deg: [0.0; 3],
///     non_orthogonality: [0.0; 6],
/// };
/// assert_eq!(d.matrix(), Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 2.0, 3.0)));
/// assert_eq!(Distortion::Matrix(Matrix3::identity()).matrix(), Matrix3::identity());
/// ```
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Distortion {
    /// `C = diag(scales) · R_m · Q_m`, with
    /// `R_m = Rz(a3) · Ry(a2) · Rx(a1)` built by
    /// [`rotation_from_angles`] from
    /// `misalignment_deg` (degrees, converted to radians), and
    /// `Q_m` = [`non_orthogonality`](fn@crate::geometry::non_orthogonality)
    /// (unit diagonal, off-diagonal `q12 q13 q21 q23 q31 q32`).
    Model {
        /// Scale factors `r_x, r_y, r_z`.
        scales: [f64; 3],
        /// Misalignment angles `a1, a2, a3` of the sensor triad, degrees.
        misalignment_deg: [f64; 3],
        /// Off-diagonal terms `q12 q13 q21 q23 q31 q32` of `Q_m`.
        non_orthogonality: [f64; 6],
    },
    /// Any invertible 3×3 matrix `C`.
    Matrix(Matrix3<f64>),
}

impl Distortion {
    /// The matrix `C`.
    pub fn matrix(&self) -> Matrix3<f64> {
        match self {
            Distortion::Model {
                scales,
                misalignment_deg,
                non_orthogonality: q,
            } => {
                let diag = Matrix3::from_diagonal(&Vector3::from(*scales));
                diag * misalignment_rotation(misalignment_deg) * non_orthogonality(*q)
            }
            Distortion::Matrix(m) => *m,
        }
    }
}

fn misalignment_rotation(deg: &[f64; 3]) -> Matrix3<f64> {
    rotation_from_angles([
        deg[0].to_radians(),
        deg[1].to_radians(),
        deg[2].to_radians(),
    ])
}

/// Which way the held body axis points during a turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Pointing {
    /// The axis points down (towards NED +z).
    Down,
    /// The axis points up (towards NED −z).
    Up,
}

impl Pointing {
    /// `+1.0` for [`Pointing::Down`], `−1.0` for [`Pointing::Up`]: the sign
    /// `s_k` of the `mle` model (methods.md), so that the held body component of the true
    /// field is `s_k · F sin I`.
    pub fn sign(self) -> f64 {
        match self {
            Pointing::Down => 1.0,
            Pointing::Up => -1.0,
        }
    }
}

/// One full turn (exactly 360° of heading) about a body axis held vertical.
///
/// The heading over the turn is
/// `ψ(s) = ψ0 + 2π s + unevenness · (sin(2π s + φ) − sin φ)` for
/// `s = j / samples`, `j = 0 … samples − 1`, with a random start heading
/// `ψ0` and phase `φ` per turn: the turning speed varies by
/// `± unevenness` about its mean, stays positive, and the turn ends one mean
/// step short of where it started.
///
/// With a tilt, the held axis is off vertical by `tilt_deg`, about a
/// horizontal axis drawn at random and fixed relative to the turntable for
/// the turn (the attitude is `rot_z(ψ) · Tilt · A`, see [`base_attitude`]):
/// the rotation is still about the true vertical, and the held axis sweeps a
/// cone about it.
///
/// # Examples
/// ```
/// use magcal_core::{Axis, simulate::{Pointing, TurnSpec}};
/// let t = TurnSpec::new(Axis::Y, 360);
/// assert_eq!(t.pointing, Pointing::Down);
/// assert_eq!((t.tilt_deg, t.unevenness), (0.0, 0.0));
/// ```
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TurnSpec {
    /// The body axis held vertical.
    pub axis: Axis,
    /// Whether that axis points down or up.
    pub pointing: Pointing,
    /// Number of samples in the turn (at least 2).
    pub samples: usize,
    /// Angle of the held axis off vertical, degrees.
    pub tilt_deg: f64,
    /// Relative variation of the turning speed, in `[0, 1)`.
    pub unevenness: f64,
}

impl TurnSpec {
    /// A turn about `axis` pointing down, untilted, at constant speed.
    pub fn new(axis: Axis, samples: usize) -> Self {
        TurnSpec {
            axis,
            pointing: Pointing::Down,
            samples,
            tilt_deg: 0.0,
            unevenness: 0.0,
        }
    }
}

/// Base attitude (body-to-NED) of a turn: the rotation `A` with
/// `A e_k = [0, 0, ±1]` (down for [`Pointing::Down`], up for
/// [`Pointing::Up`]).
///
/// Down: z → identity, x → `rot_y(−90°)`, y → `rot_x(+90°)`.
/// Up: z → `rot_x(180°)`, x → `rot_y(+90°)`, y → `rot_x(−90°)`.
///
/// # Examples
/// ```
/// use magcal_core::{Axis, simulate::{base_attitude, Pointing}};
/// use nalgebra::Vector3;
/// let a = base_attitude(Axis::X, Pointing::Down);
/// assert!((a * Axis::X.unit() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
/// ```
pub fn base_attitude(axis: Axis, pointing: Pointing) -> Matrix3<f64> {
    let half = PI / 2.0;
    match (axis, pointing) {
        (Axis::Z, Pointing::Down) => Matrix3::identity(),
        (Axis::Z, Pointing::Up) => rot_x(PI),
        (Axis::X, Pointing::Down) => rot_y(-half),
        (Axis::X, Pointing::Up) => rot_y(half),
        (Axis::Y, Pointing::Down) => rot_x(half),
        (Axis::Y, Pointing::Up) => rot_x(-half),
    }
}

/// Everything the simulator needs; see [`SimConfig::paper_protocol`] for
/// the paper's experiment.
///
/// # Examples
/// ```
/// use magcal_core::simulate::{simulate, SimConfig};
/// let mut cfg = SimConfig::noise_free(1);
/// cfg.tumble_samples = 200; // add 2 s of free tumbling
/// let sim = simulate(&cfg)?;
/// assert_eq!(sim.len(), 3 * 720 + 200);
/// # Ok::<(), magcal_core::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SimConfig {
    /// The Earth field.
    pub field: EarthField,
    /// The sensor distortion `C`.
    pub distortion: Distortion,
    /// The hard-iron offset `x0`, same units as the field.
    pub offset: [f64; 3],
    /// The turns, made one after the other in this order.
    pub turns: Vec<TurnSpec>,
    /// Samples of free tumbling (a smooth random rotation, about 30–90°/s)
    /// after the turns, labelled `None`; 0 for none.
    pub tumble_samples: usize,
    /// Standard deviation of the Gaussian noise on each magnetometer
    /// component, same units as the field.
    pub noise_sigma: f64,
    /// Quantisation step (LSB) of the magnetometer, applied after the noise:
    /// `raw = round(raw / lsb) · lsb`. The ADIS16480 LSB is 0.1 mG = 1e-4 G.
    pub quantization: Option<f64>,
    /// Standard deviation of the accelerometer noise, g.
    pub accel_noise: f64,
    /// Standard deviation of the gyroscope noise, rad/s.
    pub gyro_noise: f64,
    /// Sample rate, Hz; sample `i` is taken at `t_i = i / rate_hz`.
    pub rate_hz: f64,
    /// Seed of the random streams.
    pub seed: u64,
    /// Hand wobble during the turns ([`WobbleSpec`]); `None` (the default
    /// of every preset) for none, which leaves every other random draw as
    /// it was.
    #[cfg_attr(feature = "serde", serde(default))]
    pub wobble: Option<WobbleSpec>,
}

impl SimConfig {
    /// The paper's protocol with an ADIS16480-like sensor.
    ///
    /// Field 0.5 G, I = 71°, D = 0° ([`EarthField::default`]); scales
    /// `[1.012, 0.991, 1.004]`; misalignment `[1.5, −2.0, 2.5]°`;
    /// non-orthogonality `[0.008, −0.005, 0.006, 0.010, −0.007, 0.004]`;
    /// offset `[0.120, −0.080, 0.045]` G; turns about z, y, x (in that
    /// order), each pointing down, 720 samples, untilted, unevenness 0.3;
    /// no tumbling; noise 5e-4 G quantised to 1e-4 G; accelerometer noise
    /// 1e-3 g; gyro noise 1e-3 rad/s; 100 Hz.
    ///
    /// # Examples
    /// ```
    /// let cfg = magcal_core::simulate::SimConfig::paper_protocol(7);
    /// assert_eq!(cfg.turns.len(), 3);
    /// assert_eq!(cfg.turns[0].axis, magcal_core::Axis::Z);
    /// ```
    pub fn paper_protocol(seed: u64) -> Self {
        let turn = |axis| TurnSpec {
            axis,
            pointing: Pointing::Down,
            samples: 720,
            tilt_deg: 0.0,
            unevenness: 0.3,
        };
        SimConfig {
            field: EarthField::default(),
            distortion: Distortion::Model {
                scales: [1.012, 0.991, 1.004],
                misalignment_deg: [1.5, -2.0, 2.5],
                non_orthogonality: [0.008, -0.005, 0.006, 0.010, -0.007, 0.004],
            },
            offset: [0.120, -0.080, 0.045],
            turns: vec![turn(Axis::Z), turn(Axis::Y), turn(Axis::X)],
            tumble_samples: 0,
            noise_sigma: 5e-4,
            quantization: Some(1e-4),
            accel_noise: 1e-3,
            gyro_noise: 1e-3,
            rate_hz: 100.0,
            seed,
            wobble: None,
        }
    }

    /// [`SimConfig::paper_protocol`] without any noise or quantisation (the
    /// unevenness of the turns is kept). With the same seed, the motion is
    /// the same as the noisy protocol's.
    ///
    /// # Examples
    /// ```
    /// let cfg = magcal_core::simulate::SimConfig::noise_free(7);
    /// assert_eq!(cfg.noise_sigma, 0.0);
    /// assert_eq!(cfg.quantization, None);
    /// ```
    pub fn noise_free(seed: u64) -> Self {
        SimConfig {
            noise_sigma: 0.0,
            quantization: None,
            accel_noise: 0.0,
            gyro_noise: 0.0,
            ..SimConfig::paper_protocol(seed)
        }
    }

    /// Total number of samples the configuration produces.
    pub fn total_samples(&self) -> usize {
        self.turns.iter().map(|t| t.samples).sum::<usize>() + self.tumble_samples
    }

    /// Checks the configuration and returns the distortion matrix `C`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a non-finite number anywhere, a field
    /// strength ≤ 0, an inclination outside ±90°, a singular (or numerically
    /// singular: reciprocal condition number below 1e-12) `C`, a negative
    /// noise level, a quantisation step ≤ 0, a rate ≤ 0, a turn with fewer
    /// than 2 samples or an unevenness outside `[0, 1)`, and a configuration
    /// with no samples at all.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::simulate::SimConfig;
    /// let mut cfg = SimConfig::paper_protocol(0);
    /// assert!(cfg.validate().is_ok());
    /// cfg.rate_hz = 0.0;
    /// assert!(cfg.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<Matrix3<f64>> {
        let bad = |msg: String| Err(Error::InvalidArgument(msg));
        let f = &self.field;
        if !(f.strength.is_finite() && f.strength > 0.0) {
            return bad(format!(
                "field strength must be finite and > 0, got {}",
                f.strength
            ));
        }
        if !(f.inclination_deg.is_finite() && f.inclination_deg.abs() <= 90.0) {
            return bad(format!(
                "inclination must be within ±90 degrees, got {}",
                f.inclination_deg
            ));
        }
        if !f.declination_deg.is_finite() {
            return bad(format!(
                "declination must be finite, got {}",
                f.declination_deg
            ));
        }
        let c = self.distortion.matrix();
        if c.iter().any(|v| !v.is_finite()) {
            return bad(format!("distortion matrix is not finite: {c:?}"));
        }
        let sv = c.singular_values();
        let (smax, smin) = (sv.max(), sv.min());
        if !(smax > 0.0 && smin > 1e-12 * smax) || c.try_inverse().is_none() {
            return bad(format!(
                "distortion matrix is not invertible (singular values {:?})",
                sv.as_slice()
            ));
        }
        if self.offset.iter().any(|v| !v.is_finite()) {
            return bad(format!("offset must be finite, got {:?}", self.offset));
        }
        for (name, v) in [
            ("noise_sigma", self.noise_sigma),
            ("accel_noise", self.accel_noise),
            ("gyro_noise", self.gyro_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if let Some(lsb) = self.quantization {
            if !(lsb.is_finite() && lsb > 0.0) {
                return bad(format!(
                    "quantization step must be finite and > 0, got {lsb}"
                ));
            }
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return bad(format!(
                "rate_hz must be finite and > 0, got {}",
                self.rate_hz
            ));
        }
        for (i, t) in self.turns.iter().enumerate() {
            if t.samples < 2 {
                return bad(format!(
                    "turn {i} (about {}) has {} samples, at least 2 are needed",
                    t.axis, t.samples
                ));
            }
            if !t.tilt_deg.is_finite() {
                return bad(format!(
                    "turn {i} (about {}): tilt_deg is not finite",
                    t.axis
                ));
            }
            if !(t.unevenness.is_finite() && (0.0..1.0).contains(&t.unevenness)) {
                return bad(format!(
                    "turn {i} (about {}): unevenness must be in [0, 1), got {}",
                    t.axis, t.unevenness
                ));
            }
        }
        if let Some(w) = &self.wobble {
            w.validate()?;
        }
        if self.total_samples() == 0 {
            return bad(
                "the configuration has no turns and no tumbling: nothing to simulate".into(),
            );
        }
        Ok(c)
    }
}

/// The simulated log: one entry per sample in every vector.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Simulation {
    /// Raw magnetometer readings `x` (with noise and quantisation).
    pub mag: Vec<[f64; 3]>,
    /// Accelerometer readings: specific force in the body frame, g (a
    /// resting accelerometer reads 1 g pointing up).
    pub accel: Vec<[f64; 3]>,
    /// Gyroscope readings: body angular rate, rad/s.
    pub gyro: Vec<[f64; 3]>,
    /// Sample times `i / rate_hz`, seconds.
    pub time: Vec<f64>,
    /// Turn labels: `Some(axis)` during a turn, `None` while tumbling.
    pub turns: Vec<Option<Axis>>,
    /// The ground truth.
    pub truth: Truth,
    /// The wobble tilt `(δ_N, δ_E)` of every sample, radians (world frame,
    /// [`WobbleSpec`]); empty without wobble.
    #[cfg_attr(feature = "serde", serde(default))]
    pub wobble_tilt: Vec<[f64; 2]>,
}

impl Simulation {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.mag.len()
    }

    /// Whether there are no samples (never true for a simulated log).
    pub fn is_empty(&self) -> bool {
        self.mag.is_empty()
    }

    /// The gyro mounted in another frame and reporting another unit:
    /// every reading becomes `frame · ω / unit` (`frame` maps the body axes
    /// to the gyro's; `unit` is one gyro unit in rad/s, e.g. π/180 for a
    /// gyro in deg/s).
    ///
    /// # Examples
    /// ```
    /// use magcal_core::simulate::{SimConfig, simulate};
    /// let sim = simulate(&SimConfig::paper_protocol(1)).unwrap();
    /// let deg = sim.clone().with_gyro_frame(&nalgebra::Matrix3::identity(), 1f64.to_radians());
    /// assert!((deg.gyro[5][2] - sim.gyro[5][2].to_degrees()).abs() < 1e-9);
    /// ```
    pub fn with_gyro_frame(mut self, frame: &Matrix3<f64>, unit: f64) -> Self {
        for g in &mut self.gyro {
            let w = frame * Vector3::from(*g) / unit;
            *g = [w.x, w.y, w.z];
        }
        self
    }
}

/// The ground truth of a [`Simulation`].
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Truth {
    /// The distortion `C` (paper eq. 2).
    pub distortion: Matrix3<f64>,
    /// The hard-iron offset `x0`.
    pub offset: Vector3<f64>,
    /// The Earth field.
    pub field: EarthField,
    /// The Earth field's NED vector.
    pub field_ned: Vector3<f64>,
    /// `R_m`, when the distortion was given as [`Distortion::Model`].
    pub misalignment: Option<Matrix3<f64>>,
    /// `Q_m`, when the distortion was given as [`Distortion::Model`].
    pub non_orthogonality: Option<Matrix3<f64>>,
    /// The scale factors, when the distortion was given as
    /// [`Distortion::Model`].
    pub scales: Option<[f64; 3]>,
    /// The true body-frame field `x_c = Rᵀ m_ned` of every sample.
    pub body_field: Vec<[f64; 3]>,
    /// The body-to-NED attitude `R` of every sample.
    pub attitude: Vec<Matrix3<f64>>,
}

impl Truth {
    /// The true correction `T = C⁻¹` (paper eq. 3), so that
    /// `x_c = T (x − x0)`.
    ///
    /// A [`Truth`] from [`simulate`] always has an invertible `C`; for a
    /// hand-built one with a singular `C` every entry is NaN.
    pub fn correction(&self) -> Matrix3<f64> {
        self.distortion
            .try_inverse()
            .unwrap_or_else(|| Matrix3::from_element(f64::NAN))
    }

    /// Heading errors, degrees, of the calibration `(offset, matrix)` over a
    /// level full turn, one per heading `ψ = 0°, 1°, …, 359°`.
    ///
    /// The body (z down, level, attitude `rot_z(ψ)`) sees
    /// `b = rot_z(ψ)ᵀ m_ned`; the sensor reads the noise-free
    /// `raw = C b + x0`; the error is
    /// `wrap(heading(matrix · (raw − offset)) − heading(b))`, in `(−180°, 180°]`.
    pub fn heading_errors_deg(&self, offset: &Vector3<f64>, matrix: &Matrix3<f64>) -> Vec<f64> {
        (0..360)
            .map(|deg| {
                let psi = f64::from(deg).to_radians();
                let b = rot_z(psi).transpose() * self.field_ned;
                let raw = self.distortion * b + self.offset;
                let corrected = matrix * (raw - offset);
                wrap_angle(heading(&corrected) - heading(&b)).to_degrees()
            })
            .collect()
    }

    /// Calibration-induced heading error, degrees rms, over a level full
    /// turn (the metric of algorithm.md §7.1): the rms of
    /// [`Truth::heading_errors_deg`]. Scaling `matrix` does not change it.
    ///
    /// # Examples
    /// ```
    /// use magcal_core::simulate::{simulate, SimConfig};
    /// use nalgebra::Matrix3;
    /// let sim = simulate(&SimConfig::paper_protocol(3))?;
    /// let t = &sim.truth;
    /// // the true calibration is perfect
    /// assert!(t.heading_error_deg(&t.offset, &t.correction()) < 1e-9);
    /// // removing only the offset leaves the misalignment's degrees of error
    /// assert!(t.heading_error_deg(&t.offset, &Matrix3::identity()) > 1.0);
    /// # Ok::<(), magcal_core::Error>(())
    /// ```
    pub fn heading_error_deg(&self, offset: &Vector3<f64>, matrix: &Matrix3<f64>) -> f64 {
        let e = self.heading_errors_deg(offset, matrix);
        (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
    }
}

/// Interval between the random angular-velocity waypoints of the tumbling,
/// seconds.
const TUMBLE_WAYPOINT_S: f64 = 1.0;
/// Range of the tumbling rate at the waypoints, degrees per second.
const TUMBLE_RATE_DEG_S: std::ops::Range<f64> = 30.0..90.0;

/// The motion of the device: attitude, body angular rate and label of every
/// sample.
struct Motion {
    attitude: Vec<Matrix3<f64>>,
    omega: Vec<Vector3<f64>>,
    labels: Vec<Option<Axis>>,
}

impl Motion {
    fn with_capacity(n: usize) -> Self {
        Motion {
            attitude: Vec::with_capacity(n),
            omega: Vec::with_capacity(n),
            labels: Vec::with_capacity(n),
        }
    }

    fn push(&mut self, r: Matrix3<f64>, w: Vector3<f64>, label: Option<Axis>) {
        self.attitude.push(r);
        self.omega.push(w);
        self.labels.push(label);
    }

    /// Appends one turn (see [`TurnSpec`]); three draws from `rng`.
    fn turn(&mut self, turn: &TurnSpec, rate: f64, rng: &mut ChaCha8Rng) {
        let psi0: f64 = rng.random_range(0.0..TAU);
        let phase: f64 = rng.random_range(0.0..TAU);
        let tilt_azimuth: f64 = rng.random_range(0.0..TAU);
        let tilt_axis =
            Unit::new_normalize(Vector3::new(tilt_azimuth.cos(), tilt_azimuth.sin(), 0.0));
        let tilt = Rotation3::from_axis_angle(&tilt_axis, turn.tilt_deg.to_radians()).into_inner();
        let fixed = tilt * base_attitude(turn.axis, turn.pointing);
        let n = turn.samples as f64;
        let u = turn.unevenness;
        for j in 0..turn.samples {
            let s = j as f64 / n;
            let arg = TAU * s + phase;
            let psi = psi0 + TAU * s + u * (arg.sin() - phase.sin());
            // dψ/dt = dψ/ds · ds/dt, ds/dt = rate / n
            let psi_rate = TAU * (1.0 + u * arg.cos()) * rate / n;
            let r = rot_z(psi) * fixed;
            // Ṙ = ψ̇ [e_z]× R  ⇒  ω_body = ψ̇ Rᵀ e_z
            let w = psi_rate * r.row(2).transpose();
            self.push(r, w, Some(turn.axis));
        }
    }

    /// Appends `samples` of free tumbling from the last attitude (identity
    /// if there is none): the body rate is interpolated smoothly (raised
    /// cosine) between random waypoints, one every [`TUMBLE_WAYPOINT_S`],
    /// of random direction and magnitude in [`TUMBLE_RATE_DEG_S`], and
    /// integrated exactly over each sample interval.
    fn tumble(&mut self, samples: usize, rate: f64, rng: &mut ChaCha8Rng) {
        if samples == 0 {
            return;
        }
        let dt = 1.0 / rate;
        let duration = samples as f64 * dt;
        let n_way = (duration / TUMBLE_WAYPOINT_S).ceil() as usize + 2;
        let waypoints: Vec<Vector3<f64>> = (0..n_way)
            .map(|_| {
                let d: [f64; 3] = UnitSphere.sample(rng);
                let mag: f64 = rng.random_range(TUMBLE_RATE_DEG_S);
                Vector3::from(d) * mag.to_radians()
            })
            .collect();
        let mut r = match self.attitude.last() {
            Some(a) => Rotation3::from_matrix_unchecked(*a),
            None => Rotation3::identity(),
        };
        for j in 0..samples {
            let t = j as f64 * dt / TUMBLE_WAYPOINT_S;
            let k = (t.floor() as usize).min(n_way - 2);
            let tau = t - k as f64;
            let alpha = 0.5 * (1.0 - (PI * tau).cos());
            let w = waypoints[k] * (1.0 - alpha) + waypoints[k + 1] * alpha;
            self.push(r.into_inner(), w, None);
            r *= Rotation3::new(w * dt);
            r.renormalize();
        }
    }
}

/// Simulates the protocol described by `cfg`.
///
/// The turns come one after the other, in the order given, labelled with
/// their axis; then `tumble_samples` samples of free tumbling, labelled
/// `None`, starting from the last attitude of the turns (or from level,
/// heading north, without turns).
///
/// Per sample `i` with attitude `R_i` (body to NED):
/// - magnetometer `x_i = C Rᵢᵀ m_ned + x0 + σ n_i`, then quantised;
/// - accelerometer `f_i = Rᵢᵀ [0, 0, −1] + σ_a n'_i` (g, pointing up);
/// - gyroscope: the instantaneous body angular rate at `t_i` plus
///   `σ_g n''_i`. During a turn that is `ψ̇ Rᵢᵀ e_down`, the analytic
///   heading rate about the vertical; while tumbling it is the (smoothly
///   varying) rate that is integrated from `t_i` to `t_i+1`, so that
///   `R_{i+1} = R_i exp([ω_i / rate]×)`. The attitude jumps from one turn to
///   the next (the device is re-oriented between turns); no gyro reading
///   covers that jump.
///
/// # Errors
/// [`Error::InvalidArgument`] when the configuration is refused by
/// [`SimConfig::validate`] (a singular `C`, non-finite numbers, rate ≤ 0,
/// negative noise, a turn with fewer than 2 samples, unevenness outside
/// `[0, 1)`, …).
///
/// # Examples
/// ```
/// use magcal_core::{Axis, simulate::{simulate, SimConfig}};
/// let sim = simulate(&SimConfig::paper_protocol(42))?;
/// assert_eq!(sim.len(), 3 * 720);
/// assert_eq!(sim.turns[0], Some(Axis::Z));
/// assert_eq!(sim.turns[720], Some(Axis::Y));
/// assert_eq!(sim.turns[1440], Some(Axis::X));
/// // the true correction maps the raw data back onto the field sphere
/// let (t, x0) = (sim.truth.correction(), sim.truth.offset);
/// let r = (t * (nalgebra::Vector3::from(sim.mag[0]) - x0)).norm();
/// assert!((r - 0.5).abs() < 5e-3);
/// # Ok::<(), magcal_core::Error>(())
/// ```
pub fn simulate(cfg: &SimConfig) -> Result<Simulation> {
    let c = cfg.validate()?;
    let n_total = cfg.total_samples();
    let rate = cfg.rate_hz;
    let m_ned = cfg.field.ned();
    let x0 = Vector3::from(cfg.offset);

    let mut motion_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    motion_rng.set_stream(0);
    let mut noise = ChaCha8Rng::seed_from_u64(cfg.seed);
    noise.set_stream(1);

    let mut motion = Motion::with_capacity(n_total);
    for turn in &cfg.turns {
        motion.turn(turn, rate, &mut motion_rng);
    }
    motion.tumble(cfg.tumble_samples, rate, &mut motion_rng);
    let Motion {
        mut attitude,
        omega,
        labels,
    } = motion;
    let wobble_tilt = match &cfg.wobble {
        Some(w) => {
            let t = wobble::tilts(w, &labels, cfg.seed);
            for (a, d) in attitude.iter_mut().zip(&t) {
                *a = wobble::rotation(d) * *a;
            }
            t
        }
        None => Vec::new(),
    };

    // Sensors.
    let up = Vector3::new(0.0, 0.0, -1.0);
    let mut normal3 = || -> Vector3<f64> {
        Vector3::new(
            StandardNormal.sample(&mut noise),
            StandardNormal.sample(&mut noise),
            StandardNormal.sample(&mut noise),
        )
    };
    let mut mag = Vec::with_capacity(n_total);
    let mut accel = Vec::with_capacity(n_total);
    let mut gyro = Vec::with_capacity(n_total);
    let mut body_field = Vec::with_capacity(n_total);
    for (r, w) in attitude.iter().zip(&omega) {
        let rt = r.transpose();
        let b = rt * m_ned;
        let mut x = c * b + x0 + cfg.noise_sigma * normal3();
        if let Some(lsb) = cfg.quantization {
            x = x.map(|v| (v / lsb).round() * lsb);
        }
        let f = rt * up + cfg.accel_noise * normal3();
        let g = w + cfg.gyro_noise * normal3();
        mag.push(x.into());
        accel.push(f.into());
        gyro.push(g.into());
        body_field.push(b.into());
    }
    let time = (0..n_total).map(|i| i as f64 / rate).collect();

    let (misalignment, non_orth, scales) = match &cfg.distortion {
        Distortion::Model {
            scales,
            misalignment_deg,
            non_orthogonality: q,
        } => (
            Some(misalignment_rotation(misalignment_deg)),
            Some(non_orthogonality(*q)),
            Some(*scales),
        ),
        Distortion::Matrix(_) => (None, None, None),
    };

    Ok(Simulation {
        mag,
        accel,
        gyro,
        time,
        turns: labels,
        truth: Truth {
            distortion: c,
            offset: x0,
            field: cfg.field,
            field_ned: m_ned,
            misalignment,
            non_orthogonality: non_orth,
            scales,
            body_field,
            attitude,
        },
        wobble_tilt,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOWN: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);

    #[test]
    fn base_attitudes_map_the_held_axis_vertical() {
        for axis in Axis::ALL {
            for (pointing, target) in [(Pointing::Down, DOWN), (Pointing::Up, -DOWN)] {
                let a = base_attitude(axis, pointing);
                assert!(
                    (a * axis.unit() - target).norm() < 1e-15,
                    "{axis} {pointing:?}"
                );
                // a proper rotation
                assert!((a.transpose() * a - Matrix3::identity()).norm() < 1e-15);
                assert!((a.determinant() - 1.0).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn earth_field_ned_components() {
        let f = EarthField {
            strength: 2.0,
            inclination_deg: 30.0,
            declination_deg: 90.0,
        };
        let m = f.ned();
        let c30 = 30f64.to_radians().cos();
        assert!((m - Vector3::new(0.0, 2.0 * c30, 1.0)).norm() < 1e-15);
    }

    #[test]
    fn model_distortion_is_scales_rotation_nonorthogonality() {
        let d = Distortion::Model {
            scales: [1.1, 0.9, 1.0],
            misalignment_deg: [1.0, 2.0, 3.0],
            non_orthogonality: [0.01, 0.02, 0.03, 0.04, 0.05, 0.06],
        };
        let expect = Matrix3::from_diagonal(&Vector3::new(1.1, 0.9, 1.0))
            * rot_z(3f64.to_radians())
            * rot_y(2f64.to_radians())
            * rot_x(1f64.to_radians())
            * Matrix3::new(1.0, 0.01, 0.02, 0.03, 1.0, 0.04, 0.05, 0.06, 1.0);
        assert!((d.matrix() - expect).norm() < 1e-15);
    }

    #[test]
    fn z_turn_heading_is_psi() {
        // With A = I and D = 0, the heading of the body field is ψ itself.
        let sim = simulate(&SimConfig::noise_free(11)).unwrap();
        let t = &sim.truth;
        for i in (0..720).step_by(7) {
            let r = t.attitude[i];
            let psi = r[(1, 0)].atan2(r[(0, 0)]); // heading of body x in NED
            let h = heading(&Vector3::from(t.body_field[i]));
            assert!(wrap_angle(h - psi).abs() < 1e-12, "sample {i}");
        }
    }

    #[test]
    fn held_component_is_signed_vertical_field() {
        let mut cfg = SimConfig::noise_free(5);
        cfg.turns = Axis::ALL
            .iter()
            .flat_map(|&a| {
                [Pointing::Down, Pointing::Up].map(|p| TurnSpec {
                    pointing: p,
                    unevenness: 0.5,
                    ..TurnSpec::new(a, 50)
                })
            })
            .collect();
        let sim = simulate(&cfg).unwrap();
        let fz = cfg.field.ned().z;
        let mut i = 0;
        for turn in &cfg.turns {
            for _ in 0..turn.samples {
                let b = sim.truth.body_field[i];
                let v = b[turn.axis.index()];
                assert!((v - turn.pointing.sign() * fz).abs() < 1e-12);
                i += 1;
            }
        }
    }
}
