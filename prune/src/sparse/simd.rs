//! The x86 sparse kernels (see the parent module's docs of `simd`).

use super::{range, Operands};
use std::arch::x86_64::*;

/// Registers of samples per full tile.
const R: usize = 8;

/// One instruction set's kernel: `$range` over samples [s0, s1) in full tiles of R
/// registers, then single registers, then the portable kernel; `$rows` does every
/// output row over the `T * $lanes` samples from `s`.
macro_rules! kernel {
    ($range:ident, $rows:ident, $feature:literal, $lanes:literal, $zero:ident, $set1:ident,
     $load:ident, $store:ident, $fmadd:ident, $add:ident, $max:ident) => {
        /// # Safety
        /// As [`super::dispatch`], and the CPU has every feature in `$feature`.
        #[target_feature(enable = $feature)]
        pub(super) unsafe fn $range(o: Operands, s0: usize, s1: usize) {
            let mut s = s0;
            while s + $lanes * R <= s1 {
                // SAFETY: samples s..s + lanes * R lie in [s0, s1); the caller's contract.
                unsafe { $rows::<R>(o, s) };
                s += $lanes * R;
            }
            while s + $lanes <= s1 {
                // SAFETY: as above, for lanes samples.
                unsafe { $rows::<1>(o, s) };
                s += $lanes;
            }
            if s < s1 {
                // SAFETY: the caller's contract, for [s, s1).
                unsafe { range(o, s, s1) };
            }
        }

        /// # Safety
        /// As [`super::dispatch`] for samples [s, s + T * lanes), and the CPU has every
        /// feature in `$feature`.
        #[target_feature(enable = $feature)]
        #[inline]
        unsafe fn $rows<const T: usize>(o: Operands, s: usize) {
            let (w, n) = (o.w, o.n);
            let zero = $zero();
            for r in 0..w.rows {
                // SAFETY: r < rows, so y[r * n + s..][..T * lanes] lies in y (s + T * lanes
                // <= n) in the columns this call alone touches; a valid Csr's offsets of
                // row r are at most nnz, its indices below cols, so x[c * n + s..][..T *
                // lanes] lies in x; a bias has one value per row.
                unsafe {
                    let yp = o.y.add(r * n + s);
                    let mut a = [zero; T];
                    if o.accumulate {
                        for (j, a) in a.iter_mut().enumerate() {
                            *a = $load(yp.add($lanes * j));
                        }
                    }
                    let (lo, hi) = (
                        *w.indptr.get_unchecked(r) as usize,
                        *w.indptr.get_unchecked(r + 1) as usize,
                    );
                    for k in lo..hi {
                        let v = $set1(*w.values.get_unchecked(k));
                        let xp = o.x.add(*w.indices.get_unchecked(k) as usize * n + s);
                        for (j, a) in a.iter_mut().enumerate() {
                            *a = $fmadd(v, $load(xp.add($lanes * j)), *a);
                        }
                    }
                    if let Some(b) = o.ep.bias {
                        let b = $set1(*b.get_unchecked(r));
                        a.iter_mut().for_each(|a| *a = $add(*a, b));
                    }
                    if o.ep.relu {
                        a.iter_mut().for_each(|a| *a = $max(*a, zero));
                    }
                    for (j, a) in a.iter().enumerate() {
                        $store(yp.add($lanes * j), *a);
                    }
                }
            }
        }
    };
}

kernel!(
    range_avx512,
    rows_avx512,
    "avx512f",
    16,
    _mm512_setzero_ps,
    _mm512_set1_ps,
    _mm512_loadu_ps,
    _mm512_storeu_ps,
    _mm512_fmadd_ps,
    _mm512_add_ps,
    _mm512_max_ps
);
kernel!(
    range_avx2,
    rows_avx2,
    "avx2,fma",
    8,
    _mm256_setzero_ps,
    _mm256_set1_ps,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_fmadd_ps,
    _mm256_add_ps,
    _mm256_max_ps
);
