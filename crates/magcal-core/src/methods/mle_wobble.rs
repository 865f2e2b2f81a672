//! Hand wobble in the three-turn model (algorithm.md §7, methods.md
//! "Turn-only ML with wobble").
//!
//! A turn held by hand is not about a fixed axis: the held axis wobbles.
//! A constant tilt of a turn is not observable from the turn itself, but
//! the time-varying part is. To first order a tilt `δ` of the device about
//! the horizontal axis perpendicular to the horizontal field moves the
//! (unit-field) body field along the meridian, `∂b/∂I`, by `δ`; the tilt
//! about the field's horizontal direction only shifts the heading, which
//! the nuisance heading `ψ_i` absorbs. So the residual of sample `i` of
//! turn `k` has the covariance
//!
//! ```text
//! Cov(r_i) = σ² I₃ + σ_w,k² m_i m_iᵀ,       m_i = C ∂b/∂I (ψ_i)
//! ```
//!
//! with the sensor noise `σ` and a per-turn wobble `σ_w,k` (radians of
//! tilt). Both are estimated from the residuals of a fit: the component
//! along `n_i ∝ j_i × m_i` (the normal of the field sphere) is noise
//! alone and gives `σ²`; the component along `m̂_i` (the held-component
//! direction) has the variance `σ² + σ_w,k² |m_i|²` about its fit by
//! `a + b cos ψ + c sin ψ` over the turn (what a constant tilt of the turn
//! and a shift of its height leave is not wobble).
//! A turn's wobble counts only when its variance ratio exceeds
//! `1 + 4 √(2 / n_k)` (four standard deviations of the ratio of a noise
//! variance estimate over `n_k` samples); otherwise `σ_w,k = 0`. When no
//! turn has significant wobble the unweighted estimate is returned
//! unchanged (bit for bit), so clean turns stay at the Cramér–Rao bound.
//!
//! A hand's sway is not white: it is correlated from sample to sample over
//! a good part of a turn, and such samples do not average out as white
//! noise of the same variance would. The weighting therefore uses the
//! wobble's long-run variance, `g_k σ_w,k²` with `g_k = (1 + ρ_k)/(1 − ρ_k)`
//! for the lag-1 autocorrelation `ρ_k` of the turn's wobble (that of a
//! first-order autoregressive process; at most `n_k / 3` and at most
//! [`MAX_LONG_RUN_FACTOR`]), measured from the same held-component
//! residuals.
//!
//! Otherwise the fit is repeated with every residual whitened,
//! `r̃_i = P_i r_i`, `P_i = I − (1 − f_i) m̂_i m̂_iᵀ`,
//! `f_i = σ / √(σ² + g_k σ_w,k² |m_i|²)` (iteratively reweighted: `m̂_i`, `f_i`
//! are held for one Levenberg–Marquardt run and re-estimated after it,
//! until `σ_w` changes by less than 1 %, at most [`MAX_REWEIGHTS`] runs).
//! The headings are projected out under the same weights (the nearest point
//! of the ellipse in the whitened metric), so the normal matrix is again
//! the Schur complement and `σ̂² (Σ J̃ᵀ J̃)⁻¹` the covariance.

use nalgebra::Vector3;

use super::{
    Heading, Mat13, MleOptions, MleResult, NormalAccumulator, Problem, SampleTerms, Vec13, gt,
    refine_problem, unpack,
};
use crate::error::Result;
use crate::geometry::Axis;

/// Reweighted Levenberg–Marquardt runs at most.
pub const MAX_REWEIGHTS: usize = 6;

/// The largest factor by which a turn's correlated wobble inflates its
/// variance in the weighting ([`TurnWobble::long_run_factor`]). Measured
/// on the simulator's Ornstein–Uhlenbeck tilt (docs/accuracy.md, "Hand
/// wobble"; seeds 100–199 to choose, 200–299 to check): the factors
/// measured there are 30–95, and using them in full helps a small wobble
/// (0.5° rms) a little but makes a large one (2° rms, where the
/// first-order wobble model is least exact) clearly worse than `full`
/// (1.5–1.6 ×). Of the caps 1, 3, 5, 6, 7, 8, 10, 15, 50 and 1000, 5 and
/// 6 have the smallest worst ratio of the mean heading error to `full`'s
/// over the six cases (1.08–1.09 × on both seed sets; 15, the cap chosen
/// earlier from 4 seeds, 1.20 and 1.35 ×).
pub const MAX_LONG_RUN_FACTOR: f64 = 6.0;

/// The wobble of one turn.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TurnWobble {
    /// The turn's held axis.
    pub axis: Axis,
    /// Samples in the turn.
    pub samples: usize,
    /// The wobble `σ_w`, degrees of tilt (0 when not significant).
    pub sigma_w_deg: f64,
    /// Variance of the held-component residual about its turn mean over
    /// the noise variance `σ²` (1 without wobble).
    pub variance_ratio: f64,
    /// Whether the ratio exceeded `1 + 4 √(2 / samples)`.
    pub significant: bool,
    /// Lag-1 autocorrelation of the wobble from sample to sample (0 when
    /// not significant).
    pub correlation: f64,
    /// Its long-run variance over its variance, `(1 + ρ)/(1 − ρ)` capped
    /// at `samples / 3`: the factor by which the weighting inflates `σ_w²`
    /// (1 when not significant).
    pub long_run_factor: f64,
}

/// The wobble estimate of a three-turn fit.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Wobble {
    /// Sensor noise `σ` per component from the sphere-normal residuals,
    /// raw units.
    pub noise_sigma: f64,
    /// One entry per turn, in the order x, y, z (turns present only).
    pub turns: Vec<TurnWobble>,
    /// Whether the estimate was weighted by the wobble (false when no turn
    /// had significant wobble, or the first weighted fit did not converge;
    /// when a later reweighting does not converge, the last weighted fit
    /// that did is the estimate).
    pub weighted: bool,
    /// Reweighted runs made (0 when not weighted).
    pub reweights: usize,
}

/// The whitening of one sample: `P = I − (1 − f) d dᵀ`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Weight {
    d: Vector3<f64>,
    f: f64,
}

impl Weight {
    #[inline(always)]
    fn apply(&self, v: &Vector3<f64>) -> Vector3<f64> {
        v - self.d * ((1.0 - self.f) * self.d.dot(v))
    }
}

impl NormalAccumulator {
    /// [`NormalAccumulator::add`] for a whitened residual `P r`:
    /// `J = (I − ĵ' ĵ'ᵀ) P G` with `ĵ'` the unit vector along `P j`, so
    /// `JᵀJ = GᵀG − (1 − f²) (Gᵀd)(Gᵀd)ᵀ − (GᵀPĵ')(GᵀPĵ')ᵀ` and
    /// `Jᵀ P r = Gᵀ P (P r − ĵ' (ĵ' · P r))`.
    fn add_weighted(&mut self, t: &SampleTerms, w: &Weight, r: &Vector3<f64>) {
        let (b, m) = (&t.b, &t.m);
        self.add_plain_sums(b, m);
        let pj = w.apply(&t.jh);
        let n = pj.norm();
        let jp = if n > 0.0 && n.is_finite() {
            pj / n
        } else {
            Vector3::zeros()
        };
        let qd = gt(&w.d, b, m);
        let qu = gt(&w.apply(&jp), b, m);
        let wd = 1.0 - w.f * w.f;
        for (i, row) in self.qq.iter_mut().enumerate() {
            for (j, acc) in row.iter_mut().enumerate().skip(i) {
                *acc += wd * qd[i] * qd[j] + qu[i] * qu[j];
            }
        }
        let pr = w.apply(r);
        let pr = w.apply(&(pr - jp * jp.dot(&pr)));
        self.sub_gradient(&pr, b, m);
    }
}

/// The nearest point of the ellipse in the whitened metric `|P(y − C b)|`:
/// [`super::solve_heading`] with every vector multiplied by `P`.
fn solve_heading_weighted(y: &Vector3<f64>, e: &super::Ellipse, w: &Weight, mut psi: f64) -> f64 {
    let v = y - e.a;
    for _ in 0..super::INNER_MAX_ITERATIONS {
        let (s, c) = psi.sin_cos();
        let m = e.p * c + e.q * s;
        let r = w.apply(&(v - m));
        let j = w.apply(&(e.p * s - e.q * c));
        let jj = j.norm_squared();
        if !(jj > 0.0) || !jj.is_finite() {
            break;
        }
        let d2 = (jj + r.dot(&w.apply(&m))).max(0.5 * jj);
        let step = (-r.dot(&j) / d2).clamp(-0.5, 0.5);
        psi += step;
        if !(step.abs() > super::INNER_STEP_TOLERANCE) {
            break;
        }
    }
    psi
}

impl Problem {
    /// [`Problem::cost`] with the whitening of [`Problem::weights`].
    pub(super) fn cost_weighted(&self, p: &Vec13, psi: &mut [Heading]) -> f64 {
        let (c, x0, inclination) = unpack(p);
        let Some(t) = c.try_inverse() else {
            return f64::INFINITY;
        };
        let (si, ci) = inclination.sin_cos();
        let mut cost = 0.0;
        for ((s, w), out) in self.samples.iter().zip(&self.weights).zip(psi.iter_mut()) {
            let e = &s.ellipse(&c, si, ci);
            let y = s.x - x0;
            let z = t * y;
            let start = (ci * z.dot(&s.v)).atan2(ci * z.dot(&s.u));
            let h = Heading::new(solve_heading_weighted(&y, e, w, start));
            *out = h;
            cost += w
                .apply(&(y - e.a - e.p * h.cos - e.q * h.sin))
                .norm_squared();
        }
        if cost.is_finite() {
            cost
        } else {
            f64::INFINITY
        }
    }

    /// [`Problem::normal_equations`] with the whitening.
    pub(super) fn normal_equations_weighted(&self, p: &Vec13, psi: &[Heading]) -> (Mat13, Vec13) {
        let (c, x0, inclination) = unpack(p);
        let (si, ci) = inclination.sin_cos();
        let mut acc = NormalAccumulator::new();
        for ((s, h), w) in self.samples.iter().zip(psi).zip(&self.weights) {
            let t = SampleTerms::new(&c, si, ci, s, h);
            let r = s.x - t.cb - x0;
            acc.add_weighted(&t, w, &r);
        }
        acc.finish()
    }
}

/// One sample's residual parts at an estimate.
struct Part {
    /// Turn index.
    k: usize,
    /// The heading ψ.
    psi: f64,
    /// Held-component residual `m̂ · r`.
    held: f64,
    /// `|m|²`.
    mm: f64,
    /// Sphere-normal residual `n̂ · r`.
    normal: f64,
    /// `m̂`.
    d: Vector3<f64>,
}

/// The residual parts of every sample at the estimate `res`.
fn decompose(problem: &Problem, res: &MleResult) -> Vec<Part> {
    let (si, ci) = res.inclination.sin_cos();
    problem
        .samples
        .iter()
        .zip(&res.headings)
        .map(|(s, &h)| {
            let t = SampleTerms::new(&res.c, si, ci, s, &Heading::new(h));
            let r = s.x - t.cb - res.offset;
            let mm = t.m.norm_squared();
            let d = if mm > 0.0 {
                t.m / mm.sqrt()
            } else {
                Vector3::zeros()
            };
            let n = t.jh.cross(&d);
            let n = if n.norm() > 0.0 {
                n.normalize()
            } else {
                Vector3::zeros()
            };
            Part {
                k: s.k,
                psi: h,
                held: d.dot(&r),
                mm,
                normal: n.dot(&r),
                d,
            }
        })
        .collect()
}

/// The variance of a turn's held-component residual about its fit by
/// `a + b cos ψ + c sin ψ` (`n − 3` degrees of freedom): what a constant
/// tilt of the turn (a first harmonic in ψ) and a shift of its height
/// would leave is not wobble; and the lag-1 autocovariance of that
/// residual in sample order.
fn harmonic_residual_variance(turn: &[&Part]) -> (f64, f64) {
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut aty = Vector3::<f64>::zeros();
    for p in turn {
        let row = Vector3::new(1.0, p.psi.cos(), p.psi.sin());
        ata += row * row.transpose();
        aty += row * p.held;
    }
    let Some(coef) = ata.try_inverse().map(|inv| inv * aty) else {
        return (f64::NAN, f64::NAN);
    };
    let e: Vec<f64> = turn
        .iter()
        .map(|p| p.held - coef.dot(&Vector3::new(1.0, p.psi.cos(), p.psi.sin())))
        .collect();
    let ss: f64 = e.iter().map(|v| v * v).sum();
    let lag1: f64 = e.windows(2).map(|w| w[0] * w[1]).sum();
    (
        ss / (turn.len() - 3) as f64,
        lag1 / (turn.len() - 1).max(1) as f64,
    )
}

/// How much a turn's wobble counts against its held component, from the
/// lag-1 autocorrelation `ρ` of the wobble (the held residual's lag-1
/// autocovariance over its wobble variance; the sensor noise is white):
/// the long-run variance of a first-order autoregressive process over its
/// variance, `(1 + ρ) / (1 − ρ)`, at most `n / 3` (a turn of `n` samples
/// has at least three independent wobble samples left after its harmonic
/// fit) and at most [`MAX_LONG_RUN_FACTOR`]. A slow sway is a tilt that changes a few times per turn: its
/// samples do not average out as white noise would, and weighting them as
/// if they did makes the held components pull the shape of the fit.
/// Returns `(ρ, factor)`.
fn long_run_factor(lag1: f64, wobble_var: f64, n: usize) -> (f64, f64) {
    let rho = if wobble_var > 0.0 {
        (lag1 / wobble_var).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let cap = (n as f64 / 3.0).clamp(1.0, MAX_LONG_RUN_FACTOR);
    let factor = if rho < 1.0 {
        ((1.0 + rho) / (1.0 - rho)).min(cap)
    } else {
        cap
    };
    (
        if rho.is_finite() { rho } else { 0.0 },
        if factor.is_finite() { factor } else { 1.0 },
    )
}

/// The wobble estimate at `res` (not weighted), and per turn in
/// turn-index order the wobble the weighting uses: `σ_w` (radians) times
/// the square root of its [`long_run_factor`].
fn estimate(problem: &Problem, res: &MleResult) -> (Wobble, [f64; 3]) {
    let parts = decompose(problem, res);
    let n = parts.len() as f64;
    let normal: f64 = parts.iter().map(|p| p.normal * p.normal).sum();
    let sigma2 = normal / (n - 0.5 * super::N_GLOBALS as f64).max(1.0);
    let mut turns = Vec::new();
    let mut sw = [0.0; 3];
    let mut lr = [1.0; 3];
    for axis in Axis::ALL {
        let k = axis.index();
        let turn: Vec<&Part> = parts.iter().filter(|p| p.k == k).collect();
        let nk = turn.len();
        if nk < 4 {
            continue;
        }
        let (var, lag1) = harmonic_residual_variance(&turn);
        let mm = turn.iter().map(|p| p.mm).sum::<f64>() / nk as f64;
        let ratio = if sigma2 > 0.0 {
            var / sigma2
        } else {
            f64::INFINITY
        };
        let significant = ratio > 1.0 + 4.0 * (2.0 / nk as f64).sqrt() && mm > 0.0;
        let s = if significant {
            ((var - sigma2).max(0.0) / mm).sqrt()
        } else {
            0.0
        };
        let (correlation, factor) = if significant {
            long_run_factor(lag1, var - sigma2, nk)
        } else {
            (0.0, 1.0)
        };
        sw[k] = s;
        lr[k] = factor;
        turns.push(TurnWobble {
            axis,
            samples: nk,
            sigma_w_deg: s.to_degrees(),
            variance_ratio: ratio,
            significant,
            correlation,
            long_run_factor: factor,
        });
    }
    let w = Wobble {
        noise_sigma: sigma2.sqrt(),
        turns,
        weighted: false,
        reweights: 0,
    };
    (w, [0, 1, 2].map(|k| sw[k] * lr[k].sqrt()))
}

/// The whitening of every sample at `res` for the noise `σ` and the
/// per-turn wobble `sw`.
fn weights(problem: &Problem, res: &MleResult, sigma: f64, sw: &[f64; 3]) -> Vec<Weight> {
    decompose(problem, res)
        .into_iter()
        .map(|Part { k, mm, d, .. }| {
            let s = sw.get(k).copied().unwrap_or(0.0);
            let f = sigma / (sigma * sigma + s * s * mm).sqrt();
            Weight {
                d,
                f: if f.is_finite() { f } else { 1.0 },
            }
        })
        .collect()
}

/// Estimates the wobble at the unweighted estimate `first` and, when a
/// turn has significant wobble, refits with the turns weighted by it
/// (module documentation). A first weighted fit that fails keeps `first`; a
/// later one that fails keeps the last weighted fit that converged.
///
/// # Errors
/// None of its own (the unweighted estimate is already made); kept a
/// `Result` for the refinement's signature.
pub(super) fn refine_wobble(
    mut problem: Problem,
    first: MleResult,
    opts: &MleOptions,
) -> Result<MleResult> {
    let (mut report, mut sw) = estimate(&problem, &first);
    if !report.turns.iter().any(|t| t.significant) || !(report.noise_sigma > 0.0) {
        let mut r = first;
        r.wobble = Some(report);
        return Ok(r);
    }
    let mut current = first.clone();
    let mut reweights = 0;
    for _ in 0..MAX_REWEIGHTS {
        problem.weights = weights(&problem, &current, report.noise_sigma, &sw);
        let Ok(next) = refine_problem(&problem, &current.offset, &current.correction, opts) else {
            if reweights > 0 {
                // A later reweighting did not converge: the last weighted
                // fit that did stands.
                break;
            }
            let mut r = first;
            r.wobble = Some(report);
            return Ok(r);
        };
        reweights += 1;
        let (new_report, new_sw) = estimate(&problem, &next);
        let change = (0..3)
            .map(|k| (new_sw[k] - sw[k]).abs() / sw[k].max(new_sw[k]).max(f64::MIN_POSITIVE))
            .fold(0.0, f64::max);
        current = next;
        // Keep the noise of the first estimate's sphere normal if the new
        // one is degenerate.
        report = new_report;
        sw = new_sw;
        if change < 0.01 || !report.turns.iter().any(|t| t.significant) {
            break;
        }
    }
    report.weighted = true;
    report.reweights = reweights;
    current.wobble = Some(report);
    Ok(current)
}
