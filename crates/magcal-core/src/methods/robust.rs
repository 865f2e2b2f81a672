//! Robust fitting shared by every method: a few percent of spikes must not
//! move the result.
//!
//! The pipeline's stages, all with documented thresholds:
//!
//! 1. **Screening** ([`crate::methods::screening`]): rejection by the
//!    residual of a robust (IRLS) ellipsoid fit, isolated samples only
//!    unless a coherent group fails its joint test. (The old pre-screen,
//!    [`prescreen`] — distance from the coordinate-wise median — is kept
//!    for callers but no longer used by the pipeline: on a recording that
//!    covers one hemisphere briefly it deletes exactly those samples.)
//! 2. **Plane pre-pass**: for labelled turns, the samples off each turn's
//!    least-squares plane in the ellipsoid's sphere space
//!    ([`plane_outliers`]), repeated until stable — so that spikes cannot
//!    spoil a method's own start (the paper's range form, for one, is
//!    ruined by a single sample off its turn's plane).
//! 3. **Residual rejection** ([`residual_outliers`]) after each fit: the
//!    sphere residual `|T (x − x0)| − 1` of every sample and, for labelled
//!    turn samples, the deviation of the vertical component from its
//!    turn's median; a sample beyond [`OUTLIER_THRESHOLD`] robust standard
//!    deviations of either is rejected and the method runs again on the
//!    rest, until the set of rejected samples stops changing (at most
//!    [`MAX_ROUNDS`] rounds).
//!
//! Rejected samples are only left out of the fit; the input is never
//! modified, and the count is reported.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::Axis;
use crate::stats::{median, robust_sigma};

/// Gross-spike threshold of the pre-screen, robust standard deviations.
pub const PRESCREEN_THRESHOLD: f64 = 8.0;

/// Residual rejection threshold, robust standard deviations (the one
/// threshold of [`crate::stats`]).
pub use crate::stats::OUTLIER_THRESHOLD;

/// Fit–reject rounds at most.
pub const MAX_ROUNDS: usize = 5;

/// Which samples survive the gross-spike pre-screen.
///
/// # Examples
/// ```
/// use magcal_core::methods::robust::prescreen;
/// let mut pts: Vec<[f64; 3]> = (0..200).map(|i| {
///     let t = i as f64 * 0.1;
///     [t.cos(), t.sin(), (i % 7) as f64 * 0.1]
/// }).collect();
/// pts[50] = [40.0, -3.0, 9.0];
/// let keep = prescreen(&pts);
/// assert!(!keep[50]);
/// assert_eq!(keep.iter().filter(|k| **k).count(), 199);
/// ```
pub fn prescreen(mag: &[[f64; 3]]) -> Vec<bool> {
    if mag.len() < 10 {
        return vec![true; mag.len()];
    }
    let comp = |k: usize| median(&mag.iter().map(|x| x[k]).collect::<Vec<_>>());
    let centre = Vector3::new(comp(0), comp(1), comp(2));
    let dist: Vec<f64> = mag
        .iter()
        .map(|x| (Vector3::from(*x) - centre).norm())
        .collect();
    let m = median(&dist);
    let s = robust_sigma(&dist).max(1e-12 * m.abs().max(1e-300));
    dist.iter()
        .map(|d| (d - m).abs() <= PRESCREEN_THRESHOLD * s)
        .collect()
}

/// The samples to keep after a fit `(offset, t_unit)` with
/// `|t_unit (x − x0)| ≈ 1`, given the current `keep` set (robust scales are
/// computed over the kept samples only).
pub fn residual_outliers(
    mag: &[[f64; 3]],
    labels: Option<&[Option<Axis>]>,
    offset: &Vector3<f64>,
    t_unit: &Matrix3<f64>,
    keep: &[bool],
) -> Vec<bool> {
    let v: Vec<Vector3<f64>> = mag
        .iter()
        .map(|x| t_unit * (Vector3::from(*x) - offset))
        .collect();
    let sphere: Vec<f64> = v.iter().map(|y| y.norm() - 1.0).collect();
    let kept = |vals: &[f64], idx: &[usize]| -> Vec<f64> {
        idx.iter().filter(|&&i| keep[i]).map(|&i| vals[i]).collect()
    };
    let all: Vec<usize> = (0..mag.len()).collect();
    let ks = kept(&sphere, &all);
    let (ms, ss) = (median(&ks), robust_sigma(&ks).max(1e-12));
    let mut out: Vec<bool> = sphere
        .iter()
        .map(|r| (r - ms).abs() <= OUTLIER_THRESHOLD * ss)
        .collect();
    if let Some(labels) = labels {
        for axis in Axis::ALL {
            let idx: Vec<usize> = (0..mag.len())
                .filter(|&i| labels[i] == Some(axis))
                .collect();
            if idx.len() < 10 {
                continue;
            }
            let vert: Vec<f64> = (0..mag.len())
                .map(|i| v[i][axis.index()] / v[i].norm().max(1e-300))
                .collect();
            let kv = kept(&vert, &idx);
            if kv.len() < 10 {
                continue;
            }
            let (mv, sv) = (median(&kv), robust_sigma(&kv).max(1e-12));
            for &i in &idx {
                if (vert[i] - mv).abs() > OUTLIER_THRESHOLD * sv {
                    out[i] = false;
                }
            }
        }
    }
    out
}

/// Marks as outliers (in `out`) the labelled samples farther from their
/// turn's least-squares plane in the sphere space `u (x − x0)` than
/// [`OUTLIER_THRESHOLD`] robust standard deviations; the planes are fitted
/// to the samples currently kept.
pub fn plane_outliers(
    mag: &[[f64; 3]],
    labels: &[Option<Axis>],
    offset: &Vector3<f64>,
    u: &Matrix3<f64>,
    keep: &[bool],
    out: &mut [bool],
) {
    for axis in Axis::ALL {
        let idx: Vec<usize> = (0..mag.len())
            .filter(|&i| labels[i] == Some(axis))
            .collect();
        let ys: Vec<Vector3<f64>> = idx
            .iter()
            .map(|&i| u * (Vector3::from(mag[i]) - offset))
            .collect();
        let kept: Vec<Vector3<f64>> = idx
            .iter()
            .zip(&ys)
            .filter(|(i, _)| keep[**i])
            .map(|(_, y)| *y)
            .collect();
        if kept.len() < 10 {
            continue;
        }
        let (normal, d) = crate::methods::full::turn_plane(&kept);
        let res: Vec<f64> = ys.iter().map(|y| normal.dot(y) - d).collect();
        let kres: Vec<f64> = idx
            .iter()
            .zip(&res)
            .filter(|(i, _)| keep[**i])
            .map(|(_, r)| *r)
            .collect();
        let (m, s) = (median(&kres), robust_sigma(&kres).max(1e-12));
        for (&i, r) in idx.iter().zip(&res) {
            if (r - m).abs() > OUTLIER_THRESHOLD * s {
                out[i] = false;
            }
        }
    }
}
