//! Outlier screening that cannot delete coverage (issue 12, item 1).
//!
//! The old pre-screen rejected samples by their distance from the
//! coordinate-wise median. On a recording that covers one hemisphere well
//! and the other only briefly (a copter lying inverted for a while) the
//! median sits in the well-covered half, and the brief part — the only
//! samples of the other hemisphere — lies "far from the bulk" and was
//! thrown away, leaving an ellipsoid fitted to half a sphere.
//!
//! Screening now rejects by the residual of a fit that is itself robust:
//!
//! 1. **Robust fit.** The ellipsoid of eq. 6–8 (the sphere when the data do
//!    not define an ellipsoid) by iteratively reweighted least squares on
//!    the field-magnitude residual `r_i = |T (x_i − x0)| − 1`: it starts
//!    from the plain least-squares fit of *all* samples, then
//!    [`HUBER_ROUNDS`] rounds of Huber weights (`c = 1.345 σ`) and up to
//!    [`TUKEY_ROUNDS`] rounds of Tukey's biweight (`c = 4.685 σ`), with
//!    `σ = 1.4826 · MAD` of the residuals re-estimated every round. A sample
//!    the ellipsoid explains keeps its weight wherever it lies on it; only
//!    a sample off the ellipsoid loses it.
//! 2. **Flagging.** Samples whose residual under the robust fit exceeds
//!    [`OUTLIER_THRESHOLD`] (5) robust standard deviations are flagged.
//! 3. **Isolated or coherent.** Flagged samples are grouped in index order
//!    (gaps of at most [`GROUP_GAP`] unflagged samples closed). A run of at
//!    least [`MIN_GROUP`] flagged samples whose median sample-to-sample
//!    step is at most [`SMOOTH_FACTOR`] times the recording's is a
//!    *coherent group* (a period of the recording, not a burst of
//!    spikes); everything else is *isolated* and rejected, as spikes
//!    always were.
//! 4. **Joint test of a coherent group.** The plain fit of the unflagged
//!    samples together with the group: if it explains the group at noise
//!    level (group rms residual ≤ [`GROUP_NOISE_FACTOR`] · σ) without
//!    spoiling the rest (their robust σ grows by at most
//!    [`BULK_GROWTH`]), the group is **kept**. Otherwise the group is
//!    given its own offset with the shared `T`: if that explains it at
//!    noise level and the offset differs from the main one by more than
//!    [`SECOND_ENVIRONMENT_SIGMA`] of its Cramér–Rao σ (Mahalanobis
//!    distance), it is a **second magnetic environment** (motors on, a
//!    vehicle nearby) — left out and named in a warning; else it is
//!    **rejected** as a group.
//!
//! The pipeline's later fit–reject rounds against the method's own fit
//! ([`crate::methods::robust::residual_outliers`]) reject isolated samples
//! only ([`restore_coherent`]): a coherent group has had its joint test.
//!
//! What was rejected, and where (index and time ranges), is in
//! [`ScreeningReport`] (`screening` in the JSON). Rejecting more than
//! [`WARN_FRACTION`] of the samples is a loud warning: at 5 σ, Gaussian
//! noise rejects 6·10⁻⁷ of the samples, and the spikes of a bus or a
//! sensor that misbehaves are isolated and rare (the simulator's 2 % is a
//! harsh case); 5 % or more means the fit disagrees with a systematic part
//! of the recording (another environment, saturation, a wrong model),
//! which a user must look at rather than trust.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::error::{Error, Result};
use crate::fit::ellipsoid::{Solver, design_row, recover};
use crate::stats::median;

pub use crate::stats::OUTLIER_THRESHOLD;

/// Huber rounds of the robust fit.
pub const HUBER_ROUNDS: usize = 5;
/// Tukey biweight rounds of the robust fit at most (it stops earlier once
/// the weights settle).
pub const TUKEY_ROUNDS: usize = 10;
/// Huber's tuning constant (95 % efficiency at the normal).
pub const HUBER_C: f64 = 1.345;
/// Tukey's tuning constant (95 % efficiency at the normal).
pub const TUKEY_C: f64 = 4.685;
/// Floor of the robust σ of the relative residual (noise-free data).
pub const SIGMA_FLOOR: f64 = 1e-9;
/// Fewest flagged samples that form a coherent group.
pub const MIN_GROUP: usize = 10;
/// Unflagged samples at most between two flagged runs of one group.
pub const GROUP_GAP: usize = 20;
/// A coherent group's median step is at most this many times the
/// recording's median step.
pub const SMOOTH_FACTOR: f64 = 3.0;
/// A group is explained "at noise level" when its rms residual is at most
/// this many robust σ.
pub const GROUP_NOISE_FACTOR: f64 = 3.0;
/// The joint fit may raise the robust σ of the other samples by at most
/// this factor.
pub const BULK_GROWTH: f64 = 1.5;
/// A group's own offset must differ by more than this many Cramér–Rao σ
/// (Mahalanobis distance) to be a second environment.
pub const SECOND_ENVIRONMENT_SIGMA: f64 = 5.0;
/// Rejecting more than this fraction of the samples is a loud warning.
pub const WARN_FRACTION: f64 = 0.05;
/// Ranges listed at most in the report (the rest are counted).
pub const MAX_RANGES: usize = 100;

/// A run of consecutive rejected samples.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ScreenedRange {
    /// First sample index (0-based, in the input's order).
    pub first: usize,
    /// Last sample index (inclusive).
    pub last: usize,
    /// Time stamp of the first sample, seconds (when the input has time).
    pub t_first: Option<f64>,
    /// Time stamp of the last sample.
    pub t_last: Option<f64>,
    /// `"spike"` (isolated), `"group"` (a coherent group the joint test
    /// refused), `"second_environment"`, or `"method"` (isolated, by the
    /// method's own residual).
    pub kind: String,
}

/// The joint test of one coherent group of flagged samples.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GroupReport {
    /// First sample index of the group.
    pub first: usize,
    /// Last sample index (inclusive).
    pub last: usize,
    /// Time stamp of the first sample, seconds.
    pub t_first: Option<f64>,
    /// Time stamp of the last sample.
    pub t_last: Option<f64>,
    /// Flagged samples in it.
    pub samples: usize,
    /// `"kept"`, `"second_environment"` or `"rejected"`.
    pub decision: String,
    /// The group's rms residual under the joint fit, in robust σ (`None`
    /// when the joint fit failed).
    pub joint_rms_sigma: Option<f64>,
    /// Its rms residual with its own offset (shared `T`), in robust σ.
    pub own_offset_rms_sigma: Option<f64>,
    /// Its own offset minus the main offset, input units.
    pub offset_shift: Option<[f64; 3]>,
    /// That shift in Cramér–Rao σ (Mahalanobis distance).
    pub offset_shift_sigma: Option<f64>,
}

/// What the screening did (`screening` in the JSON).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ScreeningReport {
    /// `false` with `robust = false` (`--no-robust`): nothing rejected.
    pub enabled: bool,
    /// The robust fit's model: `"ellipsoid"` or `"sphere"` (when the
    /// samples do not define an ellipsoid).
    pub fit: String,
    /// Robust σ of the relative field-magnitude residual under the robust
    /// fit (`None` without screening).
    pub noise_sigma: Option<f64>,
    /// Rejection threshold, robust σ.
    pub threshold_sigma: f64,
    /// Samples rejected in all (screening and the method's rounds).
    pub rejected: usize,
    /// `rejected` / samples.
    pub fraction: f64,
    /// Fraction above which the rejection is a loud warning.
    pub warn_fraction: f64,
    /// `fraction > warn_fraction`.
    pub loud: bool,
    /// Isolated samples rejected (spikes).
    pub isolated: usize,
    /// Samples of coherent groups kept by their joint test.
    pub kept_in_groups: usize,
    /// Samples left out as a second magnetic environment.
    pub second_environment: usize,
    /// Where the rejected samples are (at most [`MAX_RANGES`]).
    pub ranges: Vec<ScreenedRange>,
    /// Ranges not listed.
    pub ranges_omitted: usize,
    /// Every coherent group and its joint test.
    pub groups: Vec<GroupReport>,
}

impl ScreeningReport {
    /// The report of a run without screening (`robust = false`).
    pub fn disabled() -> Self {
        ScreeningReport {
            enabled: false,
            fit: "none".into(),
            noise_sigma: None,
            threshold_sigma: OUTLIER_THRESHOLD,
            rejected: 0,
            fraction: 0.0,
            warn_fraction: WARN_FRACTION,
            loud: false,
            isolated: 0,
            kept_in_groups: 0,
            second_environment: 0,
            ranges: Vec::new(),
            ranges_omitted: 0,
            groups: Vec::new(),
        }
    }
}

/// The outcome of [`screen`]: which samples to keep, and why the others
/// went.
#[derive(Debug, Clone)]
pub struct Screening {
    /// Samples kept for the fit.
    pub keep: Vec<bool>,
    /// Samples rejected and why (`None`: kept): `"spike"`, `"group"` or
    /// `"second_environment"`.
    pub reason: Vec<Option<&'static str>>,
    /// Samples that belong to a coherent group kept by its joint test.
    pub protected: Vec<bool>,
    /// The report (ranges filled in by [`Screening::finish`]).
    pub report: ScreeningReport,
}

/// A plain or weighted algebraic fit: `(x0, T)` with `|T (x − x0)| ≈ 1`.
type Fit = (Vector3<f64>, Matrix3<f64>);

/// The weighted least-squares fit of eq. 7 (all nine unknowns, or the
/// sphere's four) to the samples with `w > 0`.
fn weighted_fit(mag: &[[f64; 3]], w: &[f64], sphere: bool) -> Result<Fit> {
    let sw: f64 = w.iter().sum();
    if !(sw > 0.0) {
        return Err(Error::DataCondition("no sample has weight".into()));
    }
    let mut centre = Vector3::zeros();
    for (x, wi) in mag.iter().zip(w) {
        centre += Vector3::from(*x) * *wi;
    }
    centre /= sw;
    let mut var = 0.0;
    for (x, wi) in mag.iter().zip(w) {
        var += wi * (Vector3::from(*x) - centre).norm_squared();
    }
    let scale = (var / sw).sqrt();
    if !(scale > 0.0) {
        return Err(Error::DataCondition("the samples are all the same".into()));
    }
    let cols: &[usize] = if sphere {
        &[5, 6, 7, 8]
    } else {
        &[0, 1, 2, 3, 4, 5, 6, 7, 8]
    };
    let k = cols.len();
    let mut normal = SMatrix::<f64, 9, 9>::zeros();
    let mut rhs = SVector::<f64, 9>::zeros();
    for (x, wi) in mag.iter().zip(w) {
        if *wi <= 0.0 {
            continue;
        }
        let v = (Vector3::from(*x) - centre) / scale;
        let (row, t) = design_row([v.x, v.y, v.z]);
        for (a, &ca) in cols.iter().enumerate() {
            let ra = row[ca] * wi;
            rhs[a] += ra * t;
            for (b, &cb) in cols.iter().enumerate().skip(a) {
                normal[(a, b)] += ra * row[cb];
            }
        }
    }
    for a in 0..k {
        for b in 0..a {
            normal[(a, b)] = normal[(b, a)];
        }
    }
    let sub = normal.view((0, 0), (k, k)).into_owned();
    let chol = sub.cholesky().ok_or(Error::RankDeficient { rcond: 0.0 })?;
    let sol = chol.solve(&rhs.rows(0, k).into_owned());
    let mut e = [0.0; 9];
    for (a, &c) in cols.iter().enumerate() {
        e[c] = sol[a];
    }
    let fit = recover(
        e,
        centre,
        scale,
        mag.len(),
        1.0,
        0.0,
        Solver::NormalEquations,
    )?;
    let t = if sphere {
        Matrix3::identity() * (fit.s.trace() / 3.0).sqrt()
    } else {
        crate::linalg::cholesky_upper(&fit.s)?
    };
    Ok((fit.offset, t))
}

/// Relative field-magnitude residuals `|T (x − x0)| − 1`.
fn residuals(mag: &[[f64; 3]], fit: &Fit) -> Vec<f64> {
    mag.iter()
        .map(|x| (fit.1 * (Vector3::from(*x) - fit.0)).norm() - 1.0)
        .collect()
}

/// Robust σ of the residuals of the samples with `mask` (all when `None`),
/// floored at [`SIGMA_FLOOR`].
fn sigma_of(r: &[f64], mask: Option<&[bool]>) -> f64 {
    let v: Vec<f64> = match mask {
        Some(m) => r
            .iter()
            .zip(m)
            .filter(|(_, k)| **k)
            .map(|(x, _)| *x)
            .collect(),
        None => r.to_vec(),
    };
    if v.is_empty() {
        return SIGMA_FLOOR;
    }
    // About zero, not the median: the fit defines the zero.
    let abs: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    (crate::stats::MAD_TO_SIGMA * median(&abs)).max(SIGMA_FLOOR)
}

/// The robust fit of step 1 (see the [module docs](self)): `(fit, σ,
/// sphere?)`.
///
/// # Errors
/// When neither the ellipsoid nor the sphere can be fitted to the samples.
pub fn robust_fit(mag: &[[f64; 3]]) -> Result<(Fit, f64, bool)> {
    let ones = vec![1.0; mag.len()];
    let (mut fit, sphere) = match weighted_fit(mag, &ones, false) {
        Ok(f) => (f, false),
        Err(_) => (weighted_fit(mag, &ones, true)?, true),
    };
    let mut w = ones;
    for round in 0..HUBER_ROUNDS + TUKEY_ROUNDS {
        let r = residuals(mag, &fit);
        let sigma = sigma_of(&r, None);
        let huber = round < HUBER_ROUNDS;
        let new_w: Vec<f64> = r
            .iter()
            .map(|ri| {
                let a = ri.abs();
                if huber {
                    let c = HUBER_C * sigma;
                    if a <= c { 1.0 } else { c / a }
                } else {
                    let c = TUKEY_C * sigma;
                    if a >= c {
                        0.0
                    } else {
                        let q = 1.0 - (a / c) * (a / c);
                        q * q
                    }
                }
            })
            .collect();
        let settled = !huber && new_w.iter().zip(&w).all(|(a, b)| (a - b).abs() <= 1e-6);
        w = new_w;
        // A reweighted fit that fails (weights too concentrated) keeps the
        // last good one.
        match weighted_fit(mag, &w, sphere) {
            Ok(f) => fit = f,
            Err(_) => break,
        }
        if settled {
            break;
        }
    }
    let sigma = sigma_of(&residuals(mag, &fit), None);
    Ok((fit, sigma, sphere))
}

/// Median sample-to-sample step `|x_{i+1} − x_i|` over `first..=last`.
fn median_step(mag: &[[f64; 3]], first: usize, last: usize) -> f64 {
    let steps: Vec<f64> = (first..last)
        .map(|i| (Vector3::from(mag[i + 1]) - Vector3::from(mag[i])).norm())
        .collect();
    if steps.is_empty() {
        0.0
    } else {
        median(&steps)
    }
}

/// Runs of `flag` in index order (gaps of at most [`GROUP_GAP`] closed):
/// `(first, last, flagged count)`.
fn runs(flag: &[bool]) -> Vec<(usize, usize, usize)> {
    let mut out: Vec<(usize, usize, usize)> = Vec::new();
    for (i, f) in flag.iter().enumerate() {
        if !f {
            continue;
        }
        match out.last_mut() {
            Some(r) if i - r.1 <= GROUP_GAP + 1 => {
                r.1 = i;
                r.2 += 1;
            }
            _ => out.push((i, i, 1)),
        }
    }
    out
}

/// The coherent runs of `flag` ([`MIN_GROUP`] flagged samples or more,
/// smooth: median step at most [`SMOOTH_FACTOR`] times `global_step`).
fn coherent_runs(mag: &[[f64; 3]], flag: &[bool], global_step: f64) -> Vec<(usize, usize, usize)> {
    runs(flag)
        .into_iter()
        .filter(|&(a, b, n)| {
            n >= MIN_GROUP && median_step(mag, a, b) <= SMOOTH_FACTOR * global_step
        })
        .collect()
}

/// The recording's median step, floored so that repeated rows do not make
/// it zero.
fn global_step(mag: &[[f64; 3]], fit: &Fit, sigma: f64) -> f64 {
    let s = median_step(mag, 0, mag.len().saturating_sub(1));
    // σ in input units: the relative σ times the field's radius.
    let radius = 1.0 / (fit.1.determinant().abs().cbrt()).max(1e-300);
    s.max(sigma * radius)
}

/// A group's own offset `c` with the shared `T` (Gauss–Newton from `x0`):
/// `(c, rms residual, Mahalanobis distance of c − x0 at noise σ)`.
fn own_offset(xs: &[[f64; 3]], fit: &Fit, sigma: f64) -> Option<(Vector3<f64>, f64, f64)> {
    let t = fit.1;
    let mut c = fit.0;
    let mut jtj = Matrix3::zeros();
    for _ in 0..20 {
        jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for x in xs {
            let y = t * (Vector3::from(*x) - c);
            let b = y.norm();
            if b <= 0.0 {
                continue;
            }
            let row = -(t.transpose() * (y / b));
            jtj += row * row.transpose();
            jtr += row * (b - 1.0);
        }
        let step = jtj.try_inverse()? * jtr;
        c -= step;
        if step.norm() <= 1e-12 * (1.0 + c.norm()) {
            break;
        }
    }
    let r: Vec<f64> = xs
        .iter()
        .map(|x| (t * (Vector3::from(*x) - c)).norm() - 1.0)
        .collect();
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    let d = c - fit.0;
    let m = (d.dot(&(jtj * d))).max(0.0).sqrt() / sigma;
    Some((c, rms, m))
}

/// Screens `mag` (see the [module docs](self)); `time` only names the
/// ranges.
///
/// # Errors
/// When not even the sphere can be fitted to the samples.
pub fn screen(mag: &[[f64; 3]], time: Option<&[f64]>) -> Result<Screening> {
    let n = mag.len();
    let (fit, sigma, sphere) = robust_fit(mag)?;
    let r = residuals(mag, &fit);
    let flag: Vec<bool> = r
        .iter()
        .map(|v| v.abs() > OUTLIER_THRESHOLD * sigma)
        .collect();
    let step = global_step(mag, &fit, sigma);
    let mut keep: Vec<bool> = flag.iter().map(|f| !f).collect();
    let mut reason: Vec<Option<&'static str>> = flag.iter().map(|f| f.then_some("spike")).collect();
    let mut protected = vec![false; n];
    let mut groups = Vec::new();
    let at = |i: usize| time.and_then(|t| t.get(i).copied());
    for (a, b, count) in coherent_runs(mag, &flag, step) {
        let idx: Vec<usize> = (a..=b).filter(|&i| flag[i]).collect();
        let gx: Vec<[f64; 3]> = idx.iter().map(|&i| mag[i]).collect();
        // Joint fit: the unflagged samples and the group.
        let w: Vec<f64> = (0..n)
            .map(|i| {
                if !flag[i] || (a..=b).contains(&i) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let joint = weighted_fit(mag, &w, sphere).ok();
        let (joint_rms, bulk_ok) = match &joint {
            Some(j) => {
                let rj = residuals(mag, j);
                let grms =
                    (idx.iter().map(|&i| rj[i] * rj[i]).sum::<f64>() / idx.len() as f64).sqrt();
                let unflagged: Vec<bool> = flag.iter().map(|f| !f).collect();
                let s_bulk = sigma_of(&rj, Some(&unflagged));
                (grms / sigma, s_bulk <= BULK_GROWTH * sigma)
            }
            None => (f64::INFINITY, false),
        };
        let mut g = GroupReport {
            first: a,
            last: b,
            t_first: at(a),
            t_last: at(b),
            samples: count,
            decision: "rejected".into(),
            joint_rms_sigma: joint_rms.is_finite().then_some(joint_rms),
            own_offset_rms_sigma: None,
            offset_shift: None,
            offset_shift_sigma: None,
        };
        if joint_rms <= GROUP_NOISE_FACTOR && bulk_ok {
            g.decision = "kept".into();
            for &i in &idx {
                keep[i] = true;
                reason[i] = None;
                protected[i] = true;
            }
        } else {
            let own = own_offset(&gx, &fit, sigma);
            let mut why = "group";
            if let Some((c, rms, m)) = own {
                let d = c - fit.0;
                g.own_offset_rms_sigma = Some(rms / sigma);
                g.offset_shift = Some([d.x, d.y, d.z]);
                g.offset_shift_sigma = Some(m);
                if rms / sigma <= GROUP_NOISE_FACTOR && m > SECOND_ENVIRONMENT_SIGMA {
                    g.decision = "second_environment".into();
                    why = "second_environment";
                }
            }
            for &i in &idx {
                reason[i] = Some(why);
            }
        }
        groups.push(g);
    }
    let kept_in_groups = protected.iter().filter(|p| **p).count();
    let second_environment = reason
        .iter()
        .filter(|r| **r == Some("second_environment"))
        .count();
    let report = ScreeningReport {
        enabled: true,
        fit: if sphere { "sphere" } else { "ellipsoid" }.into(),
        noise_sigma: Some(sigma),
        threshold_sigma: OUTLIER_THRESHOLD,
        rejected: 0,
        fraction: 0.0,
        warn_fraction: WARN_FRACTION,
        loud: false,
        isolated: reason.iter().filter(|r| **r == Some("spike")).count(),
        kept_in_groups,
        second_environment,
        ranges: Vec::new(),
        ranges_omitted: 0,
        groups,
    };
    Ok(Screening {
        keep,
        reason,
        protected,
        report,
    })
}

/// Undoes, in `proposed`, the rejection of samples that `keep` kept and
/// that form a coherent run of new rejections, or that the screening
/// protected: the method's own fit–reject rounds reject isolated samples
/// only (see the [module docs](self)).
pub fn restore_coherent(
    mag: &[[f64; 3]],
    keep: &[bool],
    protected: &[bool],
    proposed: &mut [bool],
) {
    let newly: Vec<bool> = keep
        .iter()
        .zip(proposed.iter())
        .map(|(k, p)| *k && !*p)
        .collect();
    let step = median_step(mag, 0, mag.len().saturating_sub(1)).max(f64::MIN_POSITIVE);
    for (a, b, _) in coherent_runs(mag, &newly, step) {
        for (p, n) in proposed[a..=b].iter_mut().zip(&newly[a..=b]) {
            if *n {
                *p = true;
            }
        }
    }
    for (i, p) in protected.iter().enumerate() {
        if *p && keep[i] {
            proposed[i] = true;
        }
    }
}

impl Screening {
    /// Fills in the report for the final `keep` set (after the method's
    /// rounds): counts, fraction, ranges.
    pub fn finish(&self, keep: &[bool], time: Option<&[f64]>) -> ScreeningReport {
        let n = keep.len();
        let rejected = keep.iter().filter(|k| !**k).count();
        let mut report = self.report.clone();
        report.rejected = rejected;
        report.fraction = if n > 0 {
            rejected as f64 / n as f64
        } else {
            0.0
        };
        report.loud = report.fraction > WARN_FRACTION;
        let at = |i: usize| time.and_then(|t| t.get(i).copied());
        let mut ranges: Vec<ScreenedRange> = Vec::new();
        for (i, k) in keep.iter().enumerate() {
            if *k {
                continue;
            }
            let kind = self.reason[i].unwrap_or("method");
            match ranges.last_mut() {
                Some(r) if r.last + 1 == i && r.kind == kind => {
                    r.last = i;
                    r.t_last = at(i);
                }
                _ => ranges.push(ScreenedRange {
                    first: i,
                    last: i,
                    t_first: at(i),
                    t_last: at(i),
                    kind: kind.into(),
                }),
            }
        }
        report.isolated = (0..n)
            .filter(|&i| !keep[i] && matches!(self.reason[i], Some("spike") | None))
            .count();
        if ranges.len() > MAX_RANGES {
            report.ranges_omitted = ranges.len() - MAX_RANGES;
            ranges.truncate(MAX_RANGES);
        }
        report.ranges = ranges;
        report
    }
}

/// Refuses a recording in which the sensor did not move: the samples'
/// spread (the largest principal standard deviation) is below
/// [`STILL_SPREAD_RATIO`] of their distance from the origin *and* below
/// [`STILL_NOISE_RATIO`] times the noise seen in the second differences
/// (`σ ≈ mean |Δ²x| / (0.798 √6)` per axis: smooth motion hardly
/// contributes to it). A moved sensor spans a good part of the field's
/// sphere, hundreds of noise σ; a still one spans its noise and drift.
///
/// # Errors
/// [`Error::DataCondition`] naming the spread and the noise.
pub fn check_motion(mag: &[[f64; 3]]) -> Result<()> {
    let n = mag.len();
    if n < 3 {
        return Ok(());
    }
    let nf = n as f64;
    let mean = mag.iter().map(|x| Vector3::from(*x)).sum::<Vector3<f64>>() / nf;
    let mut cov = Matrix3::zeros();
    for x in mag {
        let d = Vector3::from(*x) - mean;
        cov += d * d.transpose();
    }
    cov /= nf;
    let spread = nalgebra::SymmetricEigen::new(cov)
        .eigenvalues
        .max()
        .max(0.0)
        .sqrt();
    let med = Vector3::new(
        median(&mag.iter().map(|x| x[0]).collect::<Vec<_>>()),
        median(&mag.iter().map(|x| x[1]).collect::<Vec<_>>()),
        median(&mag.iter().map(|x| x[2]).collect::<Vec<_>>()),
    );
    let second: f64 = mag
        .windows(3)
        .map(|w| {
            let d = Vector3::from(w[2]) - Vector3::from(w[1]) * 2.0 + Vector3::from(w[0]);
            d.x.abs().max(d.y.abs()).max(d.z.abs())
        })
        .sum();

    let noise = second / (n - 2) as f64 / (0.798 * 6f64.sqrt());
    if spread < STILL_SPREAD_RATIO * med.norm() && spread < STILL_NOISE_RATIO * noise {
        return Err(Error::DataCondition(format!(
            "the samples cover too few directions: they spread over {spread:.3e} (input units) about a reading of {:.3e}, only {:.1} times the noise ({noise:.2e}) — the sensor did not move; record while turning the device through many directions",
            med.norm(),
            spread / noise.max(f64::MIN_POSITIVE)
        )));
    }
    Ok(())
}

/// A still recording spreads over less than this fraction of its distance
/// from the origin ([`check_motion`]).
pub const STILL_SPREAD_RATIO: f64 = 0.05;
/// … and over less than this many noise σ ([`check_motion`]).
pub const STILL_NOISE_RATIO: f64 = 30.0;
