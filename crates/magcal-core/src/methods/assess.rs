//! The quality report and the uncertainty of any calibration.
//!
//! Quality figures are computed from the data and the final `(x0, T)`.
//! Uncertainty comes from the method's own covariance where it has one
//! (`mle`: the Fisher information of the model, algorithm.md §7) and
//! otherwise from a **parametric bootstrap of the method itself**: the
//! fitted model is taken as truth, every sample is replaced by its
//! noise-free model value plus fresh Gaussian noise of the estimated size,
//! the method is run again, and the spread of the re-estimates (and of
//! their heading error against the model) is reported. This captures the
//! method's own inefficiency — the paper's range form, for instance, is
//! far from the statistical limit — which a Fisher bound would hide.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::coverage::coverage_of;
use crate::error::Result;
use crate::geometry::{Axis, heading, rot_z, wrap_angle};
use crate::quality::{Covariance, Quality, TurnQuality, Uncertainty};
use crate::stats::{median, robust_sigma};

/// Headings of the level turn used by the heading-error metric.
pub const LEVEL_TURN_HEADINGS: usize = 360;

/// Rms heading error, degrees, of `(offset, matrix)` against a model
/// `x = c · b + x0` over a level full turn in a unit field of inclination
/// `inclination` (radians): the project's heading-error metric with the
/// model as the truth.
///
/// # Examples
/// ```
/// use magcal_core::methods::assess::model_heading_error_deg;
/// use nalgebra::{Matrix3, Vector3};
/// let c = Matrix3::new(1.1, 0.02, 0.0, 0.0, 0.9, 0.01, 0.0, 0.0, 1.0);
/// let x0 = Vector3::new(0.1, 0.2, 0.3);
/// let exact = c.try_inverse().unwrap();
/// assert!(model_heading_error_deg(&c, &x0, 1.2, &x0, &exact) < 1e-12);
/// assert!(model_heading_error_deg(&c, &x0, 1.2, &x0, &Matrix3::identity()) > 0.5);
/// ```
pub fn model_heading_error_deg(
    c: &Matrix3<f64>,
    x0: &Vector3<f64>,
    inclination: f64,
    offset: &Vector3<f64>,
    matrix: &Matrix3<f64>,
) -> f64 {
    let ned = Vector3::new(inclination.cos(), 0.0, inclination.sin());
    let mut ss = 0.0;
    for j in 0..LEVEL_TURN_HEADINGS {
        let psi = (j as f64).to_radians() * 360.0 / LEVEL_TURN_HEADINGS as f64;
        let b = rot_z(psi).transpose() * ned;
        let raw = c * b + x0;
        let e = wrap_angle(heading(&(matrix * (raw - offset))) - heading(&b));
        ss += e * e;
    }
    (ss / LEVEL_TURN_HEADINGS as f64).sqrt().to_degrees()
}

/// Robust noise estimate per component, input units, from the sphere
/// residual of a unit-field correction (`σ_raw ≈ σ_radial · R`, R the
/// geometric-mean radius of the ellipsoid).
pub fn noise_sigma(mag: &[[f64; 3]], offset: &Vector3<f64>, t_unit: &Matrix3<f64>) -> f64 {
    let r: Vec<f64> = mag
        .iter()
        .map(|x| (t_unit * (Vector3::from(*x) - offset)).norm() - 1.0)
        .collect();
    robust_sigma(&r) * t_unit.determinant().abs().powf(-1.0 / 3.0)
}

/// Inputs of [`quality`].
pub struct QualityInput<'a> {
    /// All samples.
    pub mag: &'a [[f64; 3]],
    /// Turn labels, if any (given or detected).
    pub labels: Option<&'a [Option<Axis>]>,
    /// Accelerometer, if any.
    pub accel: Option<&'a [[f64; 3]]>,
    /// Offset.
    pub offset: Vector3<f64>,
    /// Correction scaled to the unit field.
    pub t_unit: Matrix3<f64>,
    /// Output scale (`T = scale · t_unit`).
    pub scale: f64,
    /// The method's inclination estimate, radians.
    pub inclination: Option<f64>,
    /// Samples rejected as outliers.
    pub rejected: usize,
    /// Condition number of the final fit.
    pub condition_number: f64,
}

/// The quality figures of a calibration.
pub fn quality(q: &QualityInput<'_>) -> Quality {
    let v: Vec<Vector3<f64>> = q
        .mag
        .iter()
        .map(|x| q.t_unit * (Vector3::from(*x) - q.offset))
        .collect();
    let norms: Vec<f64> = v.iter().map(|y| y.norm()).collect();
    let mean = norms.iter().sum::<f64>() / norms.len().max(1) as f64;
    let residual_rms = (norms.iter().map(|n| (n / mean - 1.0).powi(2)).sum::<f64>()
        / norms.len().max(1) as f64)
        .sqrt();
    let mut turns = Vec::new();
    if let Some(labels) = q.labels {
        for axis in Axis::ALL {
            let idx: Vec<usize> = (0..q.mag.len())
                .filter(|&i| labels[i] == Some(axis))
                .collect();
            if idx.is_empty() {
                continue;
            }
            let k = axis.index();
            let vert: Vec<f64> = idx
                .iter()
                .map(|&i| v[i][k] / norms[i].max(1e-300))
                .collect();
            let m = vert.iter().sum::<f64>() / vert.len() as f64;
            let j = vert.iter().map(|x| (x - m).powi(2)).sum::<f64>() / vert.len() as f64;
            // None when no sample of the turn has a usable accelerometer
            // reading (all zero or not finite).
            let tilt_deg = q.accel.and_then(|a| {
                let t: Vec<f64> = idx
                    .iter()
                    .map(|&i| {
                        let d = -Vector3::from(a[i]).normalize();
                        d[k].abs().clamp(-1.0, 1.0).acos().to_degrees()
                    })
                    .filter(|v| v.is_finite())
                    .collect();
                (!t.is_empty()).then(|| t.iter().sum::<f64>() / t.len() as f64)
            });
            turns.push(TurnQuality {
                axis,
                samples: idx.len(),
                j,
                inclination_deg: Some(m.clamp(-1.0, 1.0).asin().to_degrees()),
                tilt_deg,
            });
        }
    }
    let per_turn: Vec<f64> = turns.iter().filter_map(|t| t.inclination_deg).collect();
    let inclination_spread_deg = (per_turn.len() >= 2).then(|| {
        per_turn.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - per_turn.iter().copied().fold(f64::INFINITY, f64::min)
    });
    // From the accelerometer where one has usable readings (not all zero
    // or non-finite), else from the turns.
    let from_accel = q.accel.and_then(|a| {
        let dots: Vec<f64> = v
            .iter()
            .zip(a)
            .map(|(y, s)| y.dot(&(-Vector3::from(*s).normalize())) / y.norm())
            .filter(|v| v.is_finite())
            .collect();
        (!dots.is_empty()).then(|| median(&dots).clamp(-1.0, 1.0).asin().to_degrees())
    });
    let inclination_deg = q
        .inclination
        .map(f64::to_degrees)
        .or(from_accel)
        .or_else(|| {
            (!per_turn.is_empty()).then(|| per_turn.iter().sum::<f64>() / per_turn.len() as f64)
        });
    Quality {
        residual_rms,
        field_strength: mean * q.scale,
        inclination_deg,
        inclination_spread_deg,
        turns,
        coverage: coverage_of(q.mag, &q.offset, &q.t_unit),
        rejected_outliers: q.rejected,
        samples_used: q.mag.len() - q.rejected,
        condition_number: q.condition_number,
        detected_turns: Vec::new(),
    }
}

/// Noise-free model values of the samples under `(x0, t_unit)`: each
/// corrected sample is projected onto the unit sphere and, inside a
/// labelled turn, onto that turn's circle (vertical component fixed at
/// the turn's median).
pub(crate) fn model_points(
    mag: &[[f64; 3]],
    labels: Option<&[Option<Axis>]>,
    offset: &Vector3<f64>,
    t_unit: &Matrix3<f64>,
) -> Vec<Vector3<f64>> {
    let mut b: Vec<Vector3<f64>> = mag
        .iter()
        .map(|x| (t_unit * (Vector3::from(*x) - offset)).normalize())
        .collect();
    if let Some(labels) = labels {
        for axis in Axis::ALL {
            let k = axis.index();
            let idx: Vec<usize> = (0..b.len()).filter(|&i| labels[i] == Some(axis)).collect();
            if idx.is_empty() {
                continue;
            }
            let vk = median(&idx.iter().map(|&i| b[i][k]).collect::<Vec<_>>()).clamp(-1.0, 1.0);
            let h = (1.0 - vk * vk).sqrt();
            for i in idx {
                let mut p = b[i];
                p[k] = 0.0;
                let n = p.norm();
                if n > 0.0 {
                    p *= h / n;
                }
                p[k] = vk;
                b[i] = p;
            }
        }
    }
    b
}

/// A method re-run on bootstrap data: samples (and labels) in, unit-field
/// `(offset, t_unit)` out.
pub type Refit<'a> = dyn Fn(&[[f64; 3]]) -> Result<(Vector3<f64>, Matrix3<f64>)> + 'a;

/// Parametric-bootstrap uncertainty of a method (see the module docs).
///
/// `inclination` (radians) sets the level-turn field of the heading metric;
/// `None` means heading is not observable with this method (ellipsoid-only
/// models), and no heading prediction is made. `scale` converts the unit
/// field matrix to the output units.
#[allow(clippy::too_many_arguments)]
pub fn bootstrap(
    mag: &[[f64; 3]],
    labels: Option<&[Option<Axis>]>,
    offset: &Vector3<f64>,
    t_unit: &Matrix3<f64>,
    scale: f64,
    inclination: Option<f64>,
    runs: usize,
    refit: &Refit<'_>,
) -> Option<Uncertainty> {
    let c = t_unit.try_inverse()?;
    // The noise of the general model (the unconstrained ellipsoid), not of
    // the method's: a method whose constraint misfits the data (tilted
    // turns for `paper`) would otherwise simulate its misfit as noise and
    // over-predict many times over (issue 11).
    let sigma = super::heading_error::ellipsoid_sigma(mag)
        .unwrap_or_else(|| noise_sigma(mag, offset, t_unit));
    let model = model_points(mag, labels, offset, t_unit);
    let clean: Vec<Vector3<f64>> = model.iter().map(|b| c * b + offset).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0x6d61_6763_616c);
    let mut offsets = Vec::new();
    let mut mats = Vec::new();
    let mut ms = Vec::new();
    for _ in 0..runs {
        if crate::interrupt::requested() {
            return None;
        }
        let noisy: Vec<[f64; 3]> = clean
            .iter()
            .map(|p| {
                let n: [f64; 3] = [0; 3].map(|_| StandardNormal.sample(&mut rng));
                [p.x + sigma * n[0], p.y + sigma * n[1], p.z + sigma * n[2]]
            })
            .collect();
        let Ok((o, t)) = refit(&noisy) else {
            continue;
        };
        // Compare matrices at the same overall scale as t_unit.
        let t = t * (t_unit.determinant().abs() / t.determinant().abs()).cbrt();
        if let Some(inc) = inclination {
            ms.push(model_heading_error_deg(&c, offset, inc, &o, &t).powi(2));
        }
        offsets.push(o);
        mats.push(t);
    }
    if offsets.len() < 2 {
        return None;
    }
    let n = offsets.len() as f64;
    let std3 = |f: &dyn Fn(usize) -> f64| {
        let m = (0..offsets.len()).map(f).sum::<f64>() / n;
        ((0..offsets.len()).map(|i| (f(i) - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    let offset_std = [0, 1, 2].map(|k| std3(&|i| offsets[i][k]));
    let matrix_std = [0, 1, 2].map(|r| [0, 1, 2].map(|cc| std3(&|i| mats[i][(r, cc)]) * scale));
    let predicted = (!ms.is_empty()).then(|| (ms.iter().sum::<f64>() / ms.len() as f64).sqrt());
    // The full covariance of (offset, scale · T) over the runs.
    let params: Vec<[f64; 12]> = offsets
        .iter()
        .zip(&mats)
        .map(|(o, t)| {
            std::array::from_fn(|k| {
                if k < 3 {
                    o[k]
                } else {
                    t[((k - 3) / 3, (k - 3) % 3)] * scale
                }
            })
        })
        .collect();
    let mean: [f64; 12] = std::array::from_fn(|k| params.iter().map(|p| p[k]).sum::<f64>() / n);
    let cov = |i: usize, j: usize| {
        params
            .iter()
            .map(|p| (p[i] - mean[i]) * (p[j] - mean[j]))
            .sum::<f64>()
            / (n - 1.0)
    };
    Some(Uncertainty {
        noise_sigma: sigma,
        offset_std,
        matrix_std,
        inclination_std_deg: None,
        predicted_heading_error_deg: predicted,
        basis: "bootstrap".to_string(),
        bootstrap_runs: Some(offsets.len()),
        covariance: Some(Covariance::offset_matrix(&cov)),
    })
}
