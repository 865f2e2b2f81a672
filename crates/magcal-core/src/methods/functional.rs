//! The functional J of paper eq. 11 over three labelled turns.
//!
//! During the turn about body axis k (held vertical) the k-th component of
//! the true body-frame field is constant, so after a correct calibration
//! `v = M · y` that component does not vary:
//!
//! ```text
//! J(M) = spread(v_z | turn z) + spread(v_y | turn y) + spread(v_x | turn x)
//! ```
//!
//! with `spread` the squared range `(max − min)²` as printed
//! ([`FunctionalForm::Range`]) or the variance, a smooth alternative that is
//! steadier under noise ([`FunctionalForm::Variance`]). Only row k of `M`
//! enters the turn-k term, so one evaluation costs three multiply-adds per
//! sample.

use nalgebra::{Matrix3, Vector3};
use pulp::{Arch, Simd, WithSimd};

use crate::error::{Error, Result};
use crate::geometry::Axis;

/// Samples a turn must have at least.
pub const MIN_TURN_SAMPLES: usize = 12;

/// Largest heading gap a turn may leave and still count as a full
/// revolution, degrees.
pub const MAX_TURN_GAP_DEG: f64 = 60.0;

/// Which spread measure J uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum FunctionalForm {
    /// `(max − min)²` of the vertical component, as printed (eq. 11).
    #[default]
    Range,
    /// Variance of the vertical component: smooth, steadier under noise.
    Variance,
}

impl FunctionalForm {
    /// `"range"` or `"variance"`.
    pub fn as_str(self) -> &'static str {
        match self {
            FunctionalForm::Range => "range",
            FunctionalForm::Variance => "variance",
        }
    }

    /// Parses `"range"` or `"variance"`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for anything else.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "range" => Ok(FunctionalForm::Range),
            "variance" => Ok(FunctionalForm::Variance),
            other => Err(Error::InvalidArgument(format!(
                "unknown functional form '{other}': use 'range' or 'variance'"
            ))),
        }
    }
}

/// The samples of the three turns, already moved into the space the
/// functional works in (`y = P · (x − x0)` for some prior transform `P`).
#[derive(Debug, Clone, PartialEq)]
pub struct TurnSamples {
    turns: [Vec<Vector3<f64>>; 3],
}

impl TurnSamples {
    /// Groups the samples by turn label and maps each labelled one to
    /// `pre · (x − offset)`; unlabelled samples are skipped.
    ///
    /// # Errors
    /// [`Error::LabelCount`] if `labels` and `samples` differ in length,
    /// [`Error::MissingTurn`] / [`Error::TurnTooShort`] if a turn is absent
    /// or has fewer than [`MIN_TURN_SAMPLES`] samples,
    /// [`Error::IncompleteTurn`] if a turn's headings (about its axis, in
    /// the transformed space) leave a gap above [`MAX_TURN_GAP_DEG`].
    pub fn new(
        samples: &[[f64; 3]],
        labels: &[Option<Axis>],
        offset: &Vector3<f64>,
        pre: &Matrix3<f64>,
    ) -> Result<Self> {
        if labels.len() != samples.len() {
            return Err(Error::LabelCount {
                got: labels.len(),
                samples: samples.len(),
            });
        }
        let mut turns: [Vec<Vector3<f64>>; 3] = Default::default();
        for (x, label) in samples.iter().zip(labels) {
            if let Some(axis) = label {
                turns[axis.index()].push(pre * (Vector3::from(*x) - offset));
            }
        }
        let out = TurnSamples { turns };
        for axis in Axis::ALL {
            let got = out.turn(axis).len();
            if got == 0 {
                return Err(Error::MissingTurn { axis });
            }
            if got < MIN_TURN_SAMPLES {
                return Err(Error::TurnTooShort {
                    axis,
                    got,
                    need: MIN_TURN_SAMPLES,
                });
            }
            let gap = out.largest_gap_deg(axis);
            // A complete turn about another sensor axis (swapped or
            // negated axes, a sensor mounted turned) is not an incomplete
            // turn: judge it in its own plane, and leave the axes to the
            // alignment and the sign checks (crate::conventions).
            if gap > MAX_TURN_GAP_DEG {
                let own = own_plane_gap_deg(out.turn(axis));
                if own > MAX_TURN_GAP_DEG {
                    return Err(Error::IncompleteTurn {
                        axis,
                        gap_deg: gap.min(own),
                    });
                }
            }
        }
        Ok(out)
    }

    /// The samples of one turn.
    pub fn turn(&self, axis: Axis) -> &[Vector3<f64>] {
        &self.turns[axis.index()]
    }

    /// Total labelled samples.
    pub fn len(&self) -> usize {
        self.turns.iter().map(Vec::len).sum()
    }

    /// `true` if there are no labelled samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Largest gap, degrees, between the headings of a turn's samples
    /// about the turn's own axis (360 for fewer than two samples).
    pub fn largest_gap_deg(&self, axis: Axis) -> f64 {
        let k = axis.index();
        let (a, b) = ((k + 1) % 3, (k + 2) % 3);
        let angles: Vec<f64> = self.turn(axis).iter().map(|y| y[b].atan2(y[a])).collect();
        if angles.len() < 2 {
            return 360.0;
        }
        largest_circular_gap(&angles).to_degrees()
    }
}

/// Largest gap, degrees, between the angles of `points` about the normal
/// of their own best-fit plane (360 for fewer than three points).
fn own_plane_gap_deg(points: &[Vector3<f64>]) -> f64 {
    if points.len() < 3 {
        return 360.0;
    }
    let c = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut scatter = Matrix3::zeros();
    for p in points {
        let d = p - c;
        scatter += d * d.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(scatter);
    let k = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(k).into_owned();
    let u = n
        .cross(&if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        })
        .normalize();
    let v = n.cross(&u);
    let angles: Vec<f64> = points
        .iter()
        .map(|p| {
            let d = p - c;
            d.dot(&v).atan2(d.dot(&u))
        })
        .collect();
    largest_circular_gap(&angles).to_degrees()
}

/// The largest gap between angles (radians, in `[−π, π]`, at least two)
/// around the circle, wrap-around included, in O(n) without sorting (the
/// maximum-gap bucket argument: with n buckets of width range/(n−1) the
/// largest gap is never inside one bucket, so only bucket extremes matter).
/// The value is exactly that of sorting and scanning.
fn largest_circular_gap(angles: &[f64]) -> f64 {
    let n = angles.len();
    let lo = angles.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = angles.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let wrap = lo + std::f64::consts::TAU - hi;
    if !(hi > lo) {
        return wrap;
    }
    let width = (hi - lo) / (n - 1) as f64;
    let mut bmin = vec![f64::INFINITY; n];
    let mut bmax = vec![f64::NEG_INFINITY; n];
    for &t in angles {
        let k = (((t - lo) / width) as usize).min(n - 1);
        bmin[k] = bmin[k].min(t);
        bmax[k] = bmax[k].max(t);
    }
    let mut gap = wrap;
    let mut prev = bmax[0];
    for k in 1..n {
        if bmin[k].is_finite() {
            gap = gap.max(bmin[k] - prev);
            prev = bmax[k];
        }
    }
    gap
}

/// `r·p` summed as `(rx px + ry py) + rz pz`, the order the SIMD pass of
/// [`FunctionalEvaluator`] uses, so that both give the same bits.
#[inline(always)]
fn dot3(r: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    r.x * p.x + r.y * p.y + r.z * p.z
}

/// One full pass of the range form: `out[i] = r·p_i` and the extremes.
struct Project<'a> {
    soa: &'a [Vec<f64>; 3],
    r: Vector3<f64>,
    out: &'a mut [f64],
}

impl WithSimd for Project<'_> {
    type Output = (f64, f64);

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> (f64, f64) {
        let [x, y, z] = self.soa;
        let (xh, xt) = S::as_simd_f64s(x);
        let (yh, yt) = S::as_simd_f64s(y);
        let (zh, zt) = S::as_simd_f64s(z);
        let (oh, ot) = S::as_mut_simd_f64s(self.out);
        let (rx, ry, rz) = (
            s.splat_f64s(self.r.x),
            s.splat_f64s(self.r.y),
            s.splat_f64s(self.r.z),
        );
        let mut lo = s.splat_f64s(f64::INFINITY);
        let mut hi = s.splat_f64s(f64::NEG_INFINITY);
        for (((o, &x), &y), &z) in oh.iter_mut().zip(xh).zip(yh).zip(zh) {
            let v = s.add_f64s(
                s.add_f64s(s.mul_f64s(rx, x), s.mul_f64s(ry, y)),
                s.mul_f64s(rz, z),
            );
            *o = v;
            lo = s.min_f64s(lo, v);
            hi = s.max_f64s(hi, v);
        }
        let (mut lo, mut hi) = (s.reduce_min_f64s(lo), s.reduce_max_f64s(hi));
        for (((o, &x), &y), &z) in ot.iter_mut().zip(xt).zip(yt).zip(zt) {
            let v = dot3(&self.r, &Vector3::new(x, y, z));
            *o = v;
            lo = lo.min(v);
            hi = hi.max(v);
        }
        (lo, hi)
    }
}

/// The groups of `lanes` consecutive values (the last one may be shorter)
/// that have a value `≥ th_hi` or `≤ th_lo`.
struct Band<'a> {
    values: &'a [f64],
    th_hi: f64,
    th_lo: f64,
    out: &'a mut Vec<u32>,
}

impl WithSimd for Band<'_> {
    /// (groups found, lanes per group)
    type Output = (usize, usize);

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> (usize, usize) {
        let lanes = S::F64_LANES;
        self.out.clear();
        let (head, tail) = S::as_simd_f64s(self.values);
        let (hi, lo) = (s.splat_f64s(self.th_hi), s.splat_f64s(self.th_lo));
        for (g, &v) in head.iter().enumerate() {
            let m = s.or_m64s(
                s.greater_than_or_equal_f64s(v, hi),
                s.less_than_or_equal_f64s(v, lo),
            );
            if s.first_true_m64s(m) < lanes {
                self.out.push(g as u32);
            }
        }
        if tail.iter().any(|&v| v >= self.th_hi || v <= self.th_lo) {
            self.out.push(head.len() as u32);
        }
        (self.out.len(), lanes)
    }
}

fn spread(row: &Vector3<f64>, pts: &[Vector3<f64>], form: FunctionalForm) -> f64 {
    match form {
        FunctionalForm::Range => {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for p in pts {
                let v = dot3(row, p);
                lo = lo.min(v);
                hi = hi.max(v);
            }
            let r = hi - lo;
            r * r
        }
        FunctionalForm::Variance => {
            let n = pts.len() as f64;
            let mean = pts.iter().map(|p| row.dot(p)).sum::<f64>() / n;
            pts.iter().map(|p| (row.dot(p) - mean).powi(2)).sum::<f64>() / n
        }
    }
}

/// The three terms of J (eq. 11) for `v = m · y`, indexed by turn axis
/// (x, y, z).
pub fn functional_per_turn(
    m: &Matrix3<f64>,
    turns: &TurnSamples,
    form: FunctionalForm,
) -> [f64; 3] {
    Axis::ALL.map(|axis| {
        let row = m.row(axis.index()).transpose();
        spread(&row, turns.turn(axis), form)
    })
}

/// J (eq. 11) for `v = m · y`: the sum of [`functional_per_turn`].
///
/// # Examples
/// ```
/// use magcal_core::Axis;
/// use magcal_core::methods::functional::{FunctionalForm, TurnSamples, functional};
/// use nalgebra::{Matrix3, Vector3};
/// // Three ideal turns on the unit sphere: the vertical component is 0.9.
/// let mut samples = Vec::new();
/// let mut labels = Vec::new();
/// for axis in Axis::ALL {
///     let k = axis.index();
///     for i in 0..36 {
///         let t = i as f64 * 10f64.to_radians();
///         let mut v = [0.0; 3];
///         v[k] = 0.9;
///         v[(k + 1) % 3] = 0.4359 * t.cos();
///         v[(k + 2) % 3] = 0.4359 * t.sin();
///         samples.push(v);
///         labels.push(Some(axis));
///     }
/// }
/// let turns = TurnSamples::new(&samples, &labels, &Vector3::zeros(), &Matrix3::identity()).unwrap();
/// assert!(functional(&Matrix3::identity(), &turns, FunctionalForm::Range) < 1e-24);
/// let tilted = magcal_core::geometry::rot_x(0.01);
/// assert!(functional(&tilted, &turns, FunctionalForm::Range) > 1e-5);
/// ```
pub fn functional(m: &Matrix3<f64>, turns: &TurnSamples, form: FunctionalForm) -> f64 {
    functional_per_turn(m, turns, form).iter().sum()
}

/// Relative radius of the neighbourhood in which [`FunctionalEvaluator`]
/// reuses its candidate extremes: a row within `RHO_REL · |row|` of the
/// anchor row is evaluated on the candidates only. It covers the
/// finite-difference steps of the discrete Newton minimiser (about 1e-4
/// relative, cross terms twice that) with a little room to spare.
pub const RHO_REL: f64 = 3e-4;

/// J (eq. 11) evaluated again and again at nearby matrices, as the discrete
/// Newton minimiser does (a finite-difference gradient and Hessian are
/// dozens of evaluations within a hair of each other), **exactly** — the
/// value is bit for bit that of [`functional`] — but in far fewer
/// operations than a pass over every sample:
///
/// - [`FunctionalForm::Variance`]: `var(r·y) = rᵀ C r` with the turn's
///   covariance `C`, formed once: O(1) per evaluation.
/// - [`FunctionalForm::Range`]: the extremes of `r·y` over a turn can only
///   move by `|r − a|·max|y|` when the row moves from an anchor `a` to `r`.
///   After a full pass at `a`, only the samples within `2ρ·max|y|` of the
///   maximum (and of the minimum) can still be extreme for any row within
///   `ρ` of `a`, so rows that close are evaluated on those candidates
///   alone; a row farther away gets a full pass and becomes the new
///   anchor.
///
/// For the variance form the value agrees with [`functional`] to rounding
/// (about 1e-10 relative) instead of bit for bit: it is the same
/// quantity, summed in another order.
#[derive(Debug, Clone)]
pub struct FunctionalEvaluator<'a> {
    turns: &'a TurnSamples,
    form: FunctionalForm,
    cache: [TurnCache; 3],
    /// Full passes over a turn so far.
    pub full_passes: usize,
    /// Evaluations of a turn answered from its candidates.
    pub candidate_hits: usize,
}

#[derive(Debug, Clone, Default)]
struct TurnCache {
    /// max |y| over the turn.
    radius: f64,
    /// Covariance (population) of the turn, for the variance.
    cov: Matrix3<f64>,
    /// The row of the last full pass, and the radius around it in which
    /// the candidates hold.
    anchor: Option<(Vector3<f64>, f64)>,
    /// Candidates for the maximum, `(value at the anchor, sample)`,
    /// descending.
    hi: Vec<(f64, Vector3<f64>)>,
    /// Candidates for the minimum, ascending.
    lo: Vec<(f64, Vector3<f64>)>,
    /// Scratch: the values of the last full pass.
    values: Vec<f64>,
    /// The turn's samples as x, y and z columns, for the SIMD pass.
    soa: [Vec<f64>; 3],
    /// Scratch: the vector groups with a candidate.
    groups: Vec<u32>,
}

impl<'a> FunctionalEvaluator<'a> {
    /// An evaluator over `turns` with the spread measure `form`.
    pub fn new(turns: &'a TurnSamples, form: FunctionalForm) -> Self {
        let cache = Axis::ALL.map(|axis| {
            let pts = turns.turn(axis);
            let n = pts.len().max(1) as f64;
            let mean = pts.iter().sum::<Vector3<f64>>() / n;
            let cov = pts
                .iter()
                .map(|p| (p - mean) * (p - mean).transpose())
                .sum::<Matrix3<f64>>()
                / n;
            let radius = pts.iter().map(|p| p.norm()).fold(0.0, f64::max);
            TurnCache {
                radius,
                cov,
                soa: [0, 1, 2].map(|k| pts.iter().map(|p| p[k]).collect()),
                ..TurnCache::default()
            }
        });
        FunctionalEvaluator {
            turns,
            form,
            cache,
            full_passes: 0,
            candidate_hits: 0,
        }
    }

    /// The three terms of J at `m` (as [`functional_per_turn`]).
    pub fn per_turn(&mut self, m: &Matrix3<f64>) -> [f64; 3] {
        Axis::ALL.map(|axis| {
            let row = m.row(axis.index()).transpose();
            self.spread(axis, &row)
        })
    }

    /// J at `m` (as [`functional`]).
    pub fn value(&mut self, m: &Matrix3<f64>) -> f64 {
        self.per_turn(m).iter().sum()
    }

    fn spread(&mut self, axis: Axis, row: &Vector3<f64>) -> f64 {
        let c = &mut self.cache[axis.index()];
        if self.form == FunctionalForm::Variance {
            return (row.transpose() * c.cov * row)[0].max(0.0);
        }
        if let Some((a, rho)) = c.anchor {
            let d = (row - a).norm();
            if d <= rho {
                self.candidate_hits += 1;
                // Candidates are sorted by their value at the anchor; a
                // candidate's value can exceed its anchor value by at most
                // d·max|y|, so the scan stops once that cannot beat the best.
                let margin = slack(d, c.radius, row);
                let mut hi = f64::NEG_INFINITY;
                for (h, p) in &c.hi {
                    if h + margin < hi {
                        break;
                    }
                    hi = hi.max(dot3(row, p));
                }
                let mut lo = f64::INFINITY;
                for (h, p) in &c.lo {
                    if h - margin > lo {
                        break;
                    }
                    lo = lo.min(dot3(row, p));
                }
                let r = hi - lo;
                return r * r;
            }
        }
        // A full pass, which also re-anchors the candidates at `row`.
        self.full_passes += 1;
        let pts = self.turns.turn(axis);
        c.values.resize(pts.len(), 0.0);
        let (lo, hi) = Arch::new().dispatch(Project {
            soa: &c.soa,
            r: *row,
            out: &mut c.values,
        });
        let rho = RHO_REL * row.norm();
        let band = 2.0 * slack(rho, c.radius, row);
        c.hi.clear();
        c.lo.clear();
        if band.is_finite() && hi.is_finite() && lo.is_finite() {
            let (th_hi, th_lo) = (hi - band, lo + band);
            // Few samples are in either band: find them a vector at a
            // time, then look closer only where there is one.
            let (_, lanes) = Arch::new().dispatch(Band {
                values: &c.values,
                th_hi,
                th_lo,
                out: &mut c.groups,
            });
            for &g in &c.groups {
                let start = g as usize * lanes;
                let end = (start + lanes).min(pts.len());
                for (v, p) in c.values[start..end].iter().zip(&pts[start..end]) {
                    if *v >= th_hi {
                        c.hi.push((*v, *p));
                    }
                    if *v <= th_lo {
                        c.lo.push((*v, *p));
                    }
                }
            }
            c.hi.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
            c.lo.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            c.anchor = Some((*row, rho));
        } else {
            c.anchor = None;
        }
        let r = hi - lo;
        r * r
    }
}

/// How far `r·y` can move from its anchor value for a row `d` away from
/// the anchor, over samples with `|y| ≤ radius`: `d·radius`, plus a margin
/// for the rounding of the two dot products.
fn slack(d: f64, radius: f64, row: &Vector3<f64>) -> f64 {
    d * radius * (1.0 + 1e-12) + 1e-13 * row.norm() * radius
}

#[cfg(test)]
mod evaluator_tests {
    use super::*;

    fn noisy_turns(seed: u64, n: usize) -> TurnSamples {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut noise = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e-3
        };
        let mut samples = Vec::new();
        let mut labels = Vec::new();
        for axis in Axis::ALL {
            let k = axis.index();
            for i in 0..n {
                let t = i as f64 * std::f64::consts::TAU / n as f64;
                let mut v = [0.0; 3];
                v[k] = 0.9 + noise() + 0.03 * t.cos();
                v[(k + 1) % 3] = 0.44 * t.cos() + noise();
                v[(k + 2) % 3] = 0.44 * t.sin() + noise();
                samples.push(v);
                labels.push(Some(axis));
            }
        }
        TurnSamples::new(&samples, &labels, &Vector3::zeros(), &Matrix3::identity()).unwrap()
    }

    #[test]
    fn range_is_bit_for_bit_the_full_functional_near_and_far() {
        let turns = noisy_turns(3, 2000);
        let mut ev = FunctionalEvaluator::new(&turns, FunctionalForm::Range);
        let mut state = 77u64;
        let mut u = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let base = crate::geometry::rot_x(0.02) * crate::geometry::rot_y(-0.01);
        for i in 0..400 {
            // Mostly tiny perturbations (finite differences), now and then
            // a jump (a Newton step), some right at the anchor's edge.
            let size = match i % 10 {
                0 => 3e-2,
                1 => 1.05 * RHO_REL,
                2 => 0.95 * RHO_REL,
                _ => 0.1 * RHO_REL,
            };
            let d = Matrix3::from_fn(|_, _| size * u());
            let m = base + d;
            assert_eq!(
                ev.value(&m).to_bits(),
                functional(&m, &turns, FunctionalForm::Range).to_bits(),
                "evaluation {i}"
            );
        }
        assert!(
            ev.candidate_hits > 3 * ev.full_passes,
            "{} hits, {} full passes",
            ev.candidate_hits,
            ev.full_passes
        );
    }

    #[test]
    fn bucketed_gap_is_the_sorted_gap() {
        let mut state = 99u64;
        for n in [2usize, 3, 10, 500] {
            for _ in 0..20 {
                let angles: Vec<f64> = (0..n)
                    .map(|_| {
                        state ^= state << 13;
                        state ^= state >> 7;
                        state ^= state << 17;
                        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3.0
                    })
                    .collect();
                let mut sorted = angles.clone();
                sorted.sort_by(f64::total_cmp);
                let mut want = sorted[0] + std::f64::consts::TAU - sorted[n - 1];
                for w in sorted.windows(2) {
                    want = want.max(w[1] - w[0]);
                }
                assert_eq!(largest_circular_gap(&angles), want);
            }
        }
        assert_eq!(largest_circular_gap(&[0.5, 0.5]), std::f64::consts::TAU);
    }

    #[test]
    fn variance_matches_the_full_functional() {
        let turns = noisy_turns(5, 1500);
        let mut ev = FunctionalEvaluator::new(&turns, FunctionalForm::Variance);
        for k in 0..20 {
            let m = crate::geometry::rot_z(0.001 * k as f64) * crate::geometry::rot_x(0.05);
            let a = ev.value(&m);
            let b = functional(&m, &turns, FunctionalForm::Variance);
            assert!((a - b).abs() <= 1e-10 * b, "{a} vs {b}");
        }
    }
}
