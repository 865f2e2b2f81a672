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
//! noise of the same variance would. The weighting therefore inflates the
//! wobble's variance to `g_k σ_w,k²`, `g_k` the spectral density of a
//! first-order autoregressive process with the lag-1 autocorrelation
//! `ρ_k` of the turn's wobble at [`WOBBLE_HARMONIC`] cycles per turn over
//! its variance (at least 1, at most `n_k / 3`; [`TurnWobble::long_run_factor`]),
//! `ρ_k` measured from the same held-component residuals.
//!
//! One hand makes the three turns, and every significant turn is
//! weighted by the largest `σ_w,k √g_k` of them ([`Wobble::pooled`]).
//! Per-turn weights rest on a few independent stretches of sway per turn
//! (a slow sway has about five): a turn weighted up by that chance pulls
//! the alignment with its own sway. `full` weights its turns alike too.
//!
//! Otherwise the fit is repeated with the wobble in the model
//! (iteratively reweighted: the weights are held for one
//! Levenberg–Marquardt run and re-estimated after it, until `σ_w` changes
//! by less than 1 %, at most [`MAX_REWEIGHTS`] runs):
//!
//! - **every sample has its own tilt** `δ_i` along the meridian, a
//!   nuisance like its heading, with the penalty `λ_k δ_i²`,
//!   `λ_k = σ² / (g_k σ_w,k²)`: the augmented cost
//!   `Σ |x_i − x0 − C b(ψ_i, I_k + δ_i)|² + λ_k δ_i²`, minimised over
//!   `(ψ_i, δ_i)` per sample. To first order this is the whitening of the
//!   held direction by `σ / √(σ² + g_k σ_w,k² |m_i|²)`; unlike the
//!   whitening it keeps the sample on the sphere (a tilt moves the field
//!   along the curved meridian: the residual of a 2° tilt against the
//!   turn's circle has a part `δ²/2` along the sphere normal, which the
//!   whitening counted as noise);
//! - **every turn has its own inclination** `I_k = I + ΔI_k`, the shifts
//!   `ΔI_k` with a zero mean weighted by their information: a slow sway
//!   tilts each turn on average, which the turn cannot tell from a
//!   different inclination (`full`'s plane fits do not tie the turns'
//!   heights either). With the shared inclination the turns' average
//!   tilts pulled the axis scales.
//!
//! The nuisances are projected out of the normal equations (variable
//! projection with the nuisance directions orthonormalised per sample,
//! the turns' shifts by a Schur complement per turn), so the normal matrix
//! is again the Schur complement and `σ̂² (Σ J̃ᵀ J̃)⁻¹` the covariance.

use nalgebra::{Matrix3, Vector3, Vector4};

use super::{
    Heading, Mat13, MleOptions, MleResult, NormalAccumulator, Problem, Sample, SampleTerms, Vec13,
    gt, refine_problem, unpack,
};
use crate::error::Result;
use crate::geometry::Axis;

/// Reweighted Levenberg–Marquardt runs at most.
pub const MAX_REWEIGHTS: usize = 6;

/// The frequency, in cycles per turn, at which the weighting takes the
/// spectral density of a turn's correlated wobble ([`TurnWobble::long_run_factor`]):
/// `g = (1 − ρ²) / (1 − 2ρ cos ω + ρ²)` at `ω = 2π · 1 / n` radians per
/// sample. A turn's alignment is the first harmonic of its held
/// component (a rotation of the turn's axis moves it by `cos ψ` and
/// `sin ψ`), so what a sway costs the alignment is its spectral density
/// at one cycle per turn. Chosen on the simulator's Ornstein–Uhlenbeck
/// tilt with the turns pooled ([`Wobble::pooled`]; docs/accuracy.md,
/// "Hand wobble"): the worst ratio of the mean heading error to `full`'s
/// over the six cases on seeds 100–199 is 1.003 at 1 and at 2 cycles per
/// turn, 1.014 at 5; the long-run factor `(1 + ρ)/(1 − ρ)` (frequency 0)
/// with the turns' rms pooled: 1.018. Per turn, without pooling, 5 cycles
/// had been the best (1.032).
pub const WOBBLE_HARMONIC: f64 = 1.0;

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
    /// The factor by which the weighting inflates `σ_w²` for the
    /// correlation: the wobble's spectral density at [`WOBBLE_HARMONIC`]
    /// cycles per turn over its variance, between 1 and `samples / 3` (1
    /// when not significant).
    pub long_run_factor: f64,
    /// The turn's inclination less the common one, degrees, in the fit
    /// weighted by the wobble ([`super::MleResult::turn_inclination_shift`]):
    /// the turn's average tilt about the horizontal axis perpendicular to
    /// the field, which a slow sway makes (0 when not weighted).
    pub inclination_shift_deg: f64,
    /// The wobble the weighting assumes for the turn, degrees of tilt:
    /// the largest `σ_w √g` ([`TurnWobble::long_run_factor`]) of the
    /// significant turns ([`Wobble::pooled`]); 0 when not significant (the
    /// turn's samples get no tilt).
    #[cfg_attr(feature = "serde", serde(default))]
    pub weighting_deg: f64,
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
    /// Whether two or more significant turns share one weight, the largest
    /// of their `σ_w,k √g_k` (every significant turn is weighted by it).
    #[cfg_attr(feature = "serde", serde(default))]
    pub pooled: bool,
}

/// The wobble prior of one sample: in the weighted fit the sample has its
/// own tilt `δ` along the meridian, a nuisance like its heading, with the
/// penalty `λ δ²`, `λ = σ² / (g_k σ_w,k²)` (the tilt's variance in units
/// of the noise); stored as `√λ`, infinite for a turn without significant
/// wobble (no tilt: `δ = 0`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Weight {
    root_lambda: f64,
}

impl Weight {
    fn tilts(&self) -> bool {
        self.root_lambda.is_finite()
    }
}

/// One sample's part of the weighted fit at its nuisances `(ψ, δ)`: the
/// terms at the inclination `I_k + δ`, the augmented residual
/// `R = (x − x0 − C b, √λ δ)`, and an orthonormal basis `q` of the
/// nuisance directions `∂R/∂ψ ∝ (j, 0)` and `∂R/∂δ ∝ (m, −√λ)` (the second
/// zero without a tilt).
struct Tilted {
    t: SampleTerms,
    r: Vector4<f64>,
    q: [Vector4<f64>; 2],
}

fn lift(v: &Vector3<f64>, last: f64) -> Vector4<f64> {
    Vector4::new(v.x, v.y, v.z, last)
}

fn xyz(v: &Vector4<f64>) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

impl Tilted {
    fn new(
        c: &Matrix3<f64>,
        x0: &Vector3<f64>,
        inclination: f64,
        s: &Sample,
        h: &Heading,
        w: &Weight,
    ) -> Self {
        let (si, ci) = (inclination + h.delta).sin_cos();
        let t = SampleTerms::new(c, si, ci, s, h);
        let q0 = lift(&t.jh, 0.0);
        let q1 = if w.tilts() {
            let n = lift(&t.m, -w.root_lambda);
            let n = n - q0 * q0.dot(&n);
            let nn = n.norm();
            if nn > 0.0 && nn.is_finite() {
                n / nn
            } else {
                Vector4::zeros()
            }
        } else {
            Vector4::zeros()
        };
        let tilt = if w.tilts() {
            w.root_lambda * h.delta
        } else {
            0.0
        };
        let r = lift(&(s.x - t.cb - x0), tilt);
        Tilted { t, r, q: [q0, q1] }
    }

    /// `v` with the nuisance directions projected out.
    fn project(&self, v: &Vector4<f64>) -> Vector4<f64> {
        let [a, b] = &self.q;
        let v = v - a * a.dot(v);
        v - b * b.dot(&v)
    }

    /// The projected direction of a change of the turn's inclination
    /// (`∂R/∂ΔI_k ∝ (m, 0)`).
    fn turn_direction(&self) -> Vector4<f64> {
        self.project(&lift(&self.t.m, 0.0))
    }
}

impl NormalAccumulator {
    /// [`NormalAccumulator::add`] for a sample with its own tilt: the
    /// globals' Jacobian of `R` is `(G, 0)`, so with the nuisances
    /// projected out `JᵀJ = GᵀG − Σ_q (Gᵀq₃)(Gᵀq₃)ᵀ` over the basis `q`
    /// (`q₃` its first three components) and `Jᵀ R̃ = Gᵀ (R̃)₃`.
    fn add_tilted(&mut self, p: &Tilted) {
        let (b, m) = (&p.t.b, &p.t.m);
        self.add_plain_sums(b, m);
        for q in &p.q {
            let g = gt(&xyz(q), b, m);
            for (i, row) in self.qq.iter_mut().enumerate() {
                for (j, acc) in row.iter_mut().enumerate().skip(i) {
                    *acc += g[i] * g[j];
                }
            }
        }
        self.sub_gradient(&xyz(&p.project(&p.r)), b, m);
    }
}

/// Per turn, the sums that eliminate its free inclination from the normal
/// equations: with `w_i` the projected direction of a change of the turn's
/// inclination ([`Tilted::turn_direction`]), `v = Σ Gᵀ (w_i)₃`,
/// `s = Σ |w_i|²` and `c = Σ w_i · R̃_i`.
#[derive(Clone, Copy)]
struct TurnSums {
    v: [f64; super::N_GLOBALS],
    s: f64,
    c: f64,
}

impl TurnSums {
    const ZERO: TurnSums = TurnSums {
        v: [0.0; super::N_GLOBALS],
        s: 0.0,
        c: 0.0,
    };

    fn add(&mut self, p: &Tilted) {
        let w = p.turn_direction();
        for (acc, q) in self.v.iter_mut().zip(gt(&xyz(&w), &p.t.b, &p.t.m)) {
            *acc += q;
        }
        self.s += w.norm_squared();
        self.c += w.dot(&p.project(&p.r));
    }

    fn plus(mut self, o: &TurnSums) -> TurnSums {
        for (a, b) in self.v.iter_mut().zip(&o.v) {
            *a += b;
        }
        self.s += o.s;
        self.c += o.c;
        self
    }

    fn usable(&self) -> bool {
        self.s > 0.0 && self.s.is_finite()
    }

    /// `±(v vᵀ / s, v c / s)` into the normal matrix and the gradient
    /// `g = −Jᵀ R̃`: `sign = −1` projects the direction out, `+1` puts it
    /// back.
    fn apply(&self, sign: f64, a: &mut Mat13, g: &mut Vec13) {
        if !self.usable() {
            return;
        }
        for i in 0..super::N_GLOBALS {
            for j in 0..super::N_GLOBALS {
                a[(i, j)] += sign * self.v[i] * self.v[j] / self.s;
            }
            g[i] -= sign * self.v[i] * self.c / self.s;
        }
    }
}

/// Alternations of the turns' inclinations and the nuisances in a cost
/// evaluation at most, and the change (radians) at which they stop (the
/// cost is stationary in them too, as in [`TILT_STEP_TOLERANCE`]).
const MAX_SHIFT_ITERATIONS: usize = 50;
const SHIFT_TOLERANCE: f64 = 1e-10;

/// Gauss–Newton iterations of a sample's `(ψ, δ)` at most, and the step
/// (radians) at which they stop: the cost is stationary in the nuisances,
/// so an error `ε` in them changes it by about `ε²` of the field's square
/// (1e-20 here), far below the minimiser's relative tolerance.
const TILT_MAX_ITERATIONS: usize = 40;
const TILT_STEP_TOLERANCE: f64 = 1e-10;

/// The inclination of a sample of turn `k` (`k ≥ 3`: a free vertical, the
/// common inclination).
fn turn_inclination(inclination: f64, shift: &[f64; 3], k: usize) -> f64 {
    inclination + shift.get(k).copied().unwrap_or(0.0)
}

/// A sample's nuisances: `min over (ψ, δ) of |y − C b(ψ, I + δ)|² + λ δ²`
/// by Gauss–Newton from `start` (steps capped at 0.5 rad in ψ and 0.2 in
/// δ); without a tilt the nearest point of the ellipse from `start.psi`.
fn solve_tilted(
    y: &Vector3<f64>,
    c: &Matrix3<f64>,
    s: &Sample,
    inclination: f64,
    w: &Weight,
    start: &Heading,
) -> Heading {
    if !w.tilts() {
        let (si, ci) = inclination.sin_cos();
        return Heading::new(super::solve_heading(y, &s.ellipse(c, si, ci), start.psi));
    }
    let (ce, cu, cv) = (c * s.e, c * s.u, c * s.v);
    let l2 = w.root_lambda * w.root_lambda;
    let (mut psi, mut delta) = (start.psi, start.delta);
    for _ in 0..TILT_MAX_ITERATIONS {
        let (sp, cp) = psi.sin_cos();
        let (si, ci) = (inclination + delta).sin_cos();
        let h = cu * cp + cv * sp;
        let r = y - ce * si - h * ci;
        let j = (cv * cp - cu * sp) * ci;
        let m = ce * ci - h * si;
        let (a11, a12, a22) = (j.norm_squared(), j.dot(&m), m.norm_squared() + l2);
        let (b1, b2) = (j.dot(&r), m.dot(&r) - l2 * delta);
        let det = a11 * a22 - a12 * a12;
        if !(det > 0.0) || !det.is_finite() {
            break;
        }
        let dpsi = ((a22 * b1 - a12 * b2) / det).clamp(-0.5, 0.5);
        let ddelta = ((a11 * b2 - a12 * b1) / det).clamp(-0.2, 0.2);
        psi += dpsi;
        delta += ddelta;
        if !(dpsi.abs().max(ddelta.abs()) > TILT_STEP_TOLERANCE) {
            break;
        }
    }
    Heading::tilted(psi, delta)
}

impl Problem {
    /// [`Problem::cost`] with every sample's own tilt ([`Weight`]): the
    /// augmented cost `Σ |x − x0 − C b(ψ_i, I_k + δ_i)|² + λ_i δ_i²`,
    /// minimised over the nuisances.
    ///
    /// Each turn's inclination `I + ΔI_k` is a nuisance parameter too, its
    /// shifts `ΔI_k` constrained to a zero mean weighted by their
    /// information `s_k` ([`TurnSums`]; the common part is `I`): variable-projection steps of the shifts alternate
    /// with the samples' nuisances until the shifts change by less than
    /// [`SHIFT_TOLERANCE`]; the shifts found are kept in
    /// [`Problem::shift`] for the normal equations at `p`.
    pub(super) fn cost_weighted(&self, p: &Vec13, psi: &mut [Heading]) -> f64 {
        let (c, x0, inclination) = unpack(p);
        let Some(t) = c.try_inverse() else {
            return f64::INFINITY;
        };
        let mut shift = [0.0; 3];
        let ci = inclination.cos();
        // The first pass (no shift yet) from the unweighted start and no
        // tilt, each later one from the previous pass (the same sequence
        // for the same `p`: the cost stays a function of `p`).
        for ((s, w), out) in self.samples.iter().zip(&self.weights).zip(psi.iter_mut()) {
            let start = Heading::new(s.start_heading(&t, &x0, ci));
            *out = solve_tilted(&(s.x - x0), &c, s, inclination, w, &start);
        }
        let solve = |shift: &[f64; 3], psi: &mut [Heading]| {
            for ((s, w), out) in self.samples.iter().zip(&self.weights).zip(psi.iter_mut()) {
                let inc = turn_inclination(inclination, shift, s.k);
                *out = solve_tilted(&(s.x - x0), &c, s, inc, w, out);
            }
        };
        for _ in 0..MAX_SHIFT_ITERATIONS {
            let mut turns = [TurnSums::ZERO; 3];
            for ((s, w), h) in self.samples.iter().zip(&self.weights).zip(psi.iter()) {
                if s.k < 3 {
                    let inc = turn_inclination(inclination, &shift, s.k);
                    turns[s.k].add(&Tilted::new(&c, &x0, inc, s, h, w));
                }
            }
            let mut next = shift;
            let (mut moment, mut total) = (0.0, 0.0);
            for (k, t) in turns.iter().enumerate() {
                if t.usable() {
                    next[k] += t.c / t.s;
                    moment += t.s * next[k];
                    total += t.s;
                }
            }
            if !(total > 0.0) {
                break;
            }
            let mut change: f64 = 0.0;
            for (k, t) in turns.iter().enumerate() {
                if t.usable() {
                    next[k] -= moment / total;
                }
                change = change.max((next[k] - shift[k]).abs());
            }
            if !change.is_finite() {
                return f64::INFINITY;
            }
            shift = next;
            solve(&shift, psi);
            if !(change > SHIFT_TOLERANCE) {
                break;
            }
        }
        self.shift.set(shift);
        let mut cost = 0.0;
        for ((s, w), h) in self.samples.iter().zip(&self.weights).zip(psi.iter()) {
            let inc = turn_inclination(inclination, &shift, s.k);
            cost += Tilted::new(&c, &x0, inc, s, h, w).r.norm_squared();
        }
        if cost.is_finite() {
            cost
        } else {
            f64::INFINITY
        }
    }

    /// [`Problem::normal_equations`] with every sample's own tilt
    /// ([`NormalAccumulator::add_tilted`]).
    ///
    /// The turns' inclination shifts (at the values of the last cost
    /// evaluation) are eliminated too: the
    /// projected Jacobian loses the directions `W_k` of each turn's
    /// inclination but keeps their sum, the column of `I`, so
    /// `JᵀJ − Σ_k v_k v_kᵀ / s_k + v vᵀ / s` with `v = Σ v_k`, `s = Σ s_k`
    /// ([`TurnSums`]; the constrained shifts span the part of the `W_k`
    /// orthogonal to their sum).
    pub(super) fn normal_equations_weighted(&self, p: &Vec13, psi: &[Heading]) -> (Mat13, Vec13) {
        let (c, x0, inclination) = unpack(p);
        let shift = self.shift.get();
        let mut acc = NormalAccumulator::new();
        let mut turns = [TurnSums::ZERO; 3];
        for ((s, h), w) in self.samples.iter().zip(psi).zip(&self.weights) {
            let inc = turn_inclination(inclination, &shift, s.k);
            let part = Tilted::new(&c, &x0, inc, s, h, w);
            acc.add_tilted(&part);
            if s.k < 3 {
                turns[s.k].add(&part);
            }
        }
        let (mut a, mut g) = acc.finish();
        for t in &turns {
            t.apply(-1.0, &mut a, &mut g);
        }
        let all = turns
            .iter()
            .filter(|t| t.usable())
            .fold(TurnSums::ZERO, |sum, t| sum.plus(t));
        all.apply(1.0, &mut a, &mut g);
        (a, g)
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
}

/// The residual parts of every sample at the estimate `res`.
fn decompose(problem: &Problem, res: &MleResult) -> Vec<Part> {
    problem
        .samples
        .iter()
        .zip(&res.headings)
        .map(|(s, &h)| {
            let (si, ci) =
                turn_inclination(res.inclination, &res.turn_inclination_shift, s.k).sin_cos();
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
/// the spectral density of a first-order autoregressive process at
/// [`WOBBLE_HARMONIC`] cycles per turn over its variance,
/// `(1 − ρ²) / (1 − 2ρ cos ω + ρ²)`, at least 1 and at most `n / 3` (a turn
/// of `n` samples has at least three independent wobble samples left
/// after its harmonic fit). A slow sway is a tilt that changes a few
/// times per turn: its samples do not average out as white noise would,
/// and weighting them as if they did makes the held components pull the
/// shape of the fit. Returns `(ρ, factor)`.
fn long_run_factor(lag1: f64, wobble_var: f64, n: usize) -> (f64, f64) {
    let rho = if wobble_var > 0.0 {
        (lag1 / wobble_var).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let omega = std::f64::consts::TAU * WOBBLE_HARMONIC / n.max(1) as f64;
    let factor = ((1.0 - rho * rho) / (1.0 - 2.0 * rho * omega.cos() + rho * rho))
        .clamp(1.0, (n as f64 / 3.0).max(1.0));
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
            inclination_shift_deg: res.turn_inclination_shift[k].to_degrees(),
            weighting_deg: 0.0,
        });
    }
    let eff = pooled_wobble(&[0, 1, 2].map(|k| sw[k] * lr[k].sqrt()));
    let pooled = eff.iter().filter(|e| **e > 0.0).count() >= 2;
    for t in &mut turns {
        t.weighting_deg = eff[t.axis.index()].to_degrees();
    }
    let w = Wobble {
        noise_sigma: sigma2.sqrt(),
        turns,
        weighted: false,
        reweights: 0,
        pooled,
    };
    (w, eff)
}

/// The weighting's wobble of every turn (radians, `σ_w √g`; 0 for a turn
/// without significant wobble): the largest of them for every significant
/// turn (module documentation). Measured on the simulator's sway
/// (docs/accuracy.md, "Hand wobble"): with per-turn weights `mle` was
/// 4–7 % behind `full` on seeds 100–199; with their rms for every turn up
/// to 1.8 %; with the largest at most 0.3 %. Pooling only the turns whose
/// `σ_w²` agreed within 3 standard deviations (each turn with
/// `n (1 − ρ²)/(1 + ρ²)` effective degrees of freedom) left about 5 % of
/// the slow-sway fits per turn and a 1° slow sway 1.7 % behind `full` on
/// 200 seeds: the estimated `ρ` is low (the fit absorbs the lowest
/// harmonics), so the test was too strict.
fn pooled_wobble(eff: &[f64; 3]) -> [f64; 3] {
    let largest = eff.iter().copied().fold(0.0, f64::max);
    eff.map(|e| if e > 0.0 { largest } else { 0.0 })
}

/// The tilt prior of every sample for the noise `σ` and the per-turn
/// wobble `sw` (radians, including the long-run factor): `√λ = σ / sw`.
fn weights(problem: &Problem, sigma: f64, sw: &[f64; 3]) -> Vec<Weight> {
    problem
        .samples
        .iter()
        .map(|s| {
            let w = sw.get(s.k).copied().unwrap_or(0.0);
            let root_lambda = if w > 0.0 { sigma / w } else { f64::INFINITY };
            Weight {
                root_lambda: if root_lambda.is_nan() {
                    f64::INFINITY
                } else {
                    root_lambda
                },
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
        problem.weights = weights(&problem, report.noise_sigma, &sw);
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

#[cfg(test)]
mod tests {
    use super::pooled_wobble;

    /// Every significant turn gets the largest wobble; a turn without
    /// significant wobble keeps none (its samples get no tilt).
    #[test]
    fn every_significant_turn_is_weighted_by_the_largest_wobble() {
        assert_eq!(pooled_wobble(&[0.01, 0.03, 0.02]), [0.03; 3]);
        assert_eq!(pooled_wobble(&[0.01, 0.0, 0.02]), [0.02, 0.0, 0.02]);
        assert_eq!(pooled_wobble(&[0.0; 3]), [0.0; 3]);
    }
}
