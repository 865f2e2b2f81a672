//! The hot loop of step 1: the 34 power sums `Σ dxᵃ dyᵇ dzᶜ`
//! (`1 ≤ a+b+c ≤ 4`) of a slice of samples about a reference point, which
//! is all the normal equations of eq. 8 need.
//!
//! Samples arrive interleaved (`[x, y, z]` rows). Each block of
//! [`BLOCK`] samples is transposed into three short arrays that stay in
//! L1, then summed in four passes over them with SIMD lanes running
//! across samples (four `f64` lanes on AVX2+FMA, dispatched at run time
//! by `pulp`, with a portable fallback). Each pass keeps at most 15
//! accumulators live, so nothing spills out of the 16 vector registers:
//!
//! | pass | sums | per 4 samples |
//! |---|---|---|
//! | A | degree 1 and 2 (9) | 3 add, 6 FMA |
//! | B | degree 3 (10) | 6 mul, 10 FMA |
//! | C | degree 4 with `x²` and `xy·{y², yz}` (8) | 6 mul, 8 FMA |
//! | D | the other 7 of degree 4 | 5 mul, 7 FMA |
//!
//! That is 12.75 floating-point instructions per sample against the 34
//! additions (and 27 multiplications) of the naive scalar loop; the block
//! sums are added to the totals once per block, which keeps rounding
//! error growth close to pairwise summation.

use pulp::{Arch, Simd, WithSimd};

/// Samples per block (a multiple of every lane count).
pub(crate) const BLOCK: usize = 256;

/// Power sums of degree 1..=4, in the monomial order of the accumulator.
pub(crate) type Sums = [f64; 34];

/// Adds the power sums of `xs − origin` to `sums` (all lanes, all blocks).
pub(crate) fn accumulate(xs: &[[f64; 3]], origin: [f64; 3], sums: &mut Sums) {
    Arch::new().dispatch(Kernel { xs, origin, sums });
}

struct Kernel<'a> {
    xs: &'a [[f64; 3]],
    origin: [f64; 3],
    sums: &'a mut Sums,
}

impl WithSimd for Kernel<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let o = self.origin;
        let mut bx = [0.0f64; BLOCK];
        let mut by = [0.0f64; BLOCK];
        let mut bz = [0.0f64; BLOCK];
        for block in self.xs.chunks(BLOCK) {
            for (i, p) in block.iter().enumerate() {
                bx[i] = p[0] - o[0];
                by[i] = p[1] - o[1];
                bz[i] = p[2] - o[2];
            }
            // Pad to whole lanes with the origin itself: its monomials of
            // degree ≥ 1 are all zero.
            let used = block.len().div_ceil(S::F64_LANES) * S::F64_LANES;
            for i in block.len()..used {
                bx[i] = 0.0;
                by[i] = 0.0;
                bz[i] = 0.0;
            }
            let (x, _) = S::as_simd_f64s(&bx[..used]);
            let (y, _) = S::as_simd_f64s(&by[..used]);
            let (z, _) = S::as_simd_f64s(&bz[..used]);
            let mut out = [0.0f64; 34];
            pass_a(s, x, y, z, &mut out[0..9]);
            pass_b(s, x, y, z, &mut out[9..19]);
            pass_c(s, x, y, z, &mut out[19..27]);
            pass_d(s, x, y, z, &mut out[27..34]);
            for (t, v) in self.sums.iter_mut().zip(out) {
                *t += v;
            }
        }
    }
}

/// Reduces `N` vector accumulators into `out`.
#[inline(always)]
fn reduce<S: Simd, const N: usize>(s: S, acc: [S::f64s; N], out: &mut [f64]) {
    for (o, a) in out.iter_mut().zip(acc) {
        *o = s.reduce_sum_f64s(a);
    }
}

/// `x, y, z, x², xy, xz, y², yz, z²`.
#[inline(always)]
fn pass_a<S: Simd>(s: S, x: &[S::f64s], y: &[S::f64s], z: &[S::f64s], out: &mut [f64]) {
    let mut a = [s.splat_f64s(0.0); 9];
    for ((&x, &y), &z) in x.iter().zip(y).zip(z) {
        a[0] = s.add_f64s(a[0], x);
        a[1] = s.add_f64s(a[1], y);
        a[2] = s.add_f64s(a[2], z);
        a[3] = s.mul_add_e_f64s(x, x, a[3]);
        a[4] = s.mul_add_e_f64s(x, y, a[4]);
        a[5] = s.mul_add_e_f64s(x, z, a[5]);
        a[6] = s.mul_add_e_f64s(y, y, a[6]);
        a[7] = s.mul_add_e_f64s(y, z, a[7]);
        a[8] = s.mul_add_e_f64s(z, z, a[8]);
    }
    reduce(s, a, out);
}

/// The ten monomials of degree 3.
#[inline(always)]
fn pass_b<S: Simd>(s: S, x: &[S::f64s], y: &[S::f64s], z: &[S::f64s], out: &mut [f64]) {
    let mut a = [s.splat_f64s(0.0); 10];
    for ((&x, &y), &z) in x.iter().zip(y).zip(z) {
        let xx = s.mul_f64s(x, x);
        let xy = s.mul_f64s(x, y);
        let xz = s.mul_f64s(x, z);
        let yy = s.mul_f64s(y, y);
        let yz = s.mul_f64s(y, z);
        let zz = s.mul_f64s(z, z);
        a[0] = s.mul_add_e_f64s(xx, x, a[0]);
        a[1] = s.mul_add_e_f64s(xx, y, a[1]);
        a[2] = s.mul_add_e_f64s(xx, z, a[2]);
        a[3] = s.mul_add_e_f64s(xy, y, a[3]);
        a[4] = s.mul_add_e_f64s(xy, z, a[4]);
        a[5] = s.mul_add_e_f64s(xz, z, a[5]);
        a[6] = s.mul_add_e_f64s(yy, y, a[6]);
        a[7] = s.mul_add_e_f64s(yy, z, a[7]);
        a[8] = s.mul_add_e_f64s(yz, z, a[8]);
        a[9] = s.mul_add_e_f64s(zz, z, a[9]);
    }
    reduce(s, a, out);
}

/// `x⁴, x³y, x³z, x²y², x²yz, x²z², xy³, xy²z`.
#[inline(always)]
fn pass_c<S: Simd>(s: S, x: &[S::f64s], y: &[S::f64s], z: &[S::f64s], out: &mut [f64]) {
    let mut a = [s.splat_f64s(0.0); 8];
    for ((&x, &y), &z) in x.iter().zip(y).zip(z) {
        let xx = s.mul_f64s(x, x);
        let xy = s.mul_f64s(x, y);
        let xz = s.mul_f64s(x, z);
        let yy = s.mul_f64s(y, y);
        let yz = s.mul_f64s(y, z);
        let zz = s.mul_f64s(z, z);
        a[0] = s.mul_add_e_f64s(xx, xx, a[0]);
        a[1] = s.mul_add_e_f64s(xx, xy, a[1]);
        a[2] = s.mul_add_e_f64s(xx, xz, a[2]);
        a[3] = s.mul_add_e_f64s(xx, yy, a[3]);
        a[4] = s.mul_add_e_f64s(xx, yz, a[4]);
        a[5] = s.mul_add_e_f64s(xx, zz, a[5]);
        a[6] = s.mul_add_e_f64s(xy, yy, a[6]);
        a[7] = s.mul_add_e_f64s(xy, yz, a[7]);
    }
    reduce(s, a, out);
}

/// `xyz², xz³, y⁴, y³z, y²z², yz³, z⁴`.
#[inline(always)]
fn pass_d<S: Simd>(s: S, x: &[S::f64s], y: &[S::f64s], z: &[S::f64s], out: &mut [f64]) {
    let mut a = [s.splat_f64s(0.0); 7];
    for ((&x, &y), &z) in x.iter().zip(y).zip(z) {
        let xy = s.mul_f64s(x, y);
        let xz = s.mul_f64s(x, z);
        let yy = s.mul_f64s(y, y);
        let yz = s.mul_f64s(y, z);
        let zz = s.mul_f64s(z, z);
        a[0] = s.mul_add_e_f64s(xy, zz, a[0]);
        a[1] = s.mul_add_e_f64s(xz, zz, a[1]);
        a[2] = s.mul_add_e_f64s(yy, yy, a[2]);
        a[3] = s.mul_add_e_f64s(yy, yz, a[3]);
        a[4] = s.mul_add_e_f64s(yy, zz, a[4]);
        a[5] = s.mul_add_e_f64s(yz, zz, a[5]);
        a[6] = s.mul_add_e_f64s(zz, zz, a[6]);
    }
    reduce(s, a, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The naive scalar sums, in the same order.
    fn naive(xs: &[[f64; 3]], o: [f64; 3]) -> Sums {
        let mut out = [0.0; 34];
        for p in xs {
            let mono = crate::fit::ellipsoid::monomials(p[0] - o[0], p[1] - o[1], p[2] - o[2]);
            for (t, v) in out.iter_mut().zip(mono) {
                *t += v;
            }
        }
        out
    }

    #[test]
    fn matches_the_naive_sums_for_every_length_and_tail() {
        for n in [0usize, 1, 3, 4, 5, 7, 8, 9, 511, 512, 513, 1030] {
            let xs: Vec<[f64; 3]> = (0..n)
                .map(|i| {
                    let t = i as f64 * 0.37;
                    [0.3 + t.sin(), -0.2 + 0.8 * t.cos(), 0.1 + (1.7 * t).sin()]
                })
                .collect();
            let o = [0.25, -0.1, 0.05];
            let mut got = [0.0; 34];
            accumulate(&xs, o, &mut got);
            let want = naive(&xs, o);
            for (k, (g, w)) in got.iter().zip(want).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-12 * (1.0 + w.abs()),
                    "n = {n}, sum {k}: {g} vs {w}"
                );
            }
        }
    }
}
