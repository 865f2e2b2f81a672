//! Hand wobble for the simulator: a 2-D Ornstein–Uhlenbeck tilt process
//! on every turn ([`WobbleSpec`], [`super::SimConfig::wobble`]).

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{Error, Result};
use crate::geometry::Axis;

/// A time-varying tilt of the device during each turn, as a hand holding
/// it makes: two independent Ornstein–Uhlenbeck processes, the tilt angles
/// about the north and the east axes (world frame), each stationary with
/// rms [`WobbleSpec::rms_deg`] and correlation time
/// [`WobbleSpec::correlation_turns`] × the turn's duration. Each turn
/// starts from a draw of the stationary distribution. The attitude of
/// sample `i` becomes `W_i · R_i` with `W_i` the rotation by
/// `(δ_N, δ_E, 0)`; the magnetometer and the accelerometer see the tilt,
/// the gyro does not (its reading stays the turn's rate). Samples outside
/// the turns are not tilted.
///
/// The tilt about the horizontal axis perpendicular to the horizontal
/// field (east, for declination 0) changes the field's component along the
/// held axis; the one about the field's horizontal direction only shifts
/// the heading.
///
/// # Examples
/// ```
/// use magcal_core::simulate::{SimConfig, WobbleSpec, simulate};
/// let cfg = SimConfig {
///     wobble: Some(WobbleSpec { rms_deg: 1.0, correlation_turns: 0.05 }),
///     ..SimConfig::paper_protocol(1)
/// };
/// let sim = simulate(&cfg).unwrap();
/// assert_eq!(sim.wobble_tilt.len(), sim.len());
/// let rms = (sim.wobble_tilt.iter().map(|t| t[1] * t[1]).sum::<f64>()
///     / sim.len() as f64).sqrt().to_degrees();
/// assert!((rms - 1.0).abs() < 0.3, "{rms}");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct WobbleSpec {
    /// Stationary rms of each of the two tilt angles, degrees (≥ 0).
    pub rms_deg: f64,
    /// Correlation time of the process as a fraction of the turn's
    /// duration (> 0): 0.05 is a quick tremble, 0.2 a slow sway.
    pub correlation_turns: f64,
}

impl WobbleSpec {
    /// Checks the bounds.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.rms_deg.is_finite() && self.rms_deg >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "wobble rms_deg must be finite and >= 0, got {}",
                self.rms_deg
            )));
        }
        if !(self.correlation_turns.is_finite() && self.correlation_turns > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "wobble correlation_turns must be finite and > 0, got {}",
                self.correlation_turns
            )));
        }
        Ok(())
    }
}

/// The tilt `(δ_N, δ_E)` of every sample, radians: the process of
/// [`WobbleSpec`] on every run of samples with the same turn label, zero
/// elsewhere. Its own random stream (stream 2 of `seed`), so that the
/// motion and the noise of a configuration without wobble are unchanged.
pub(super) fn tilts(spec: &WobbleSpec, labels: &[Option<Axis>], seed: u64) -> Vec<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(2);
    let sigma = spec.rms_deg.to_radians();
    let mut out = vec![[0.0; 2]; labels.len()];
    let mut i = 0;
    while i < labels.len() {
        let Some(axis) = labels[i] else {
            i += 1;
            continue;
        };
        let end = (i..labels.len())
            .find(|&j| labels[j] != Some(axis))
            .unwrap_or(labels.len());
        // Correlation time in samples.
        let tau = spec.correlation_turns * (end - i) as f64;
        let a = (-1.0 / tau).exp();
        let b = (1.0 - a * a).sqrt();
        let mut d: [f64; 2] = [0.0; 2];
        for (j, o) in out[i..end].iter_mut().enumerate() {
            for v in d.iter_mut() {
                let n: f64 = StandardNormal.sample(&mut rng);
                *v = if j == 0 {
                    sigma * n
                } else {
                    a * *v + b * sigma * n
                };
            }
            *o = d;
        }
        i = end;
    }
    out
}

/// The rotation `W` of a tilt `(δ_N, δ_E)` (world frame).
pub(super) fn rotation(t: &[f64; 2]) -> Matrix3<f64> {
    Rotation3::new(Vector3::new(t[0], t[1], 0.0)).into_inner()
}
