//! The products on AVX2 + FMA: tiles of 6 rows x 16 columns of C in 12 ymm registers, B's
//! rows read in place (two 8-lane loads per term), A's elements broadcast. Columns past C's
//! edge are masked off in every load and store.
//!
//! A product at most 8 columns wide (a field of width 4 or 8, a density or colour head) runs
//! on narrow tiles of 12 rows x 8 columns instead: the wide tile would spend half or more of
//! its multiply-adds and a second masked load per term on columns that do not exist. Both
//! tiles sum along k in the same order, so the choice never changes a result.

use super::Args;
use std::arch::x86_64::*;

/// Rows of C per tile.
const MR: usize = 6;
/// Columns of C per tile.
const NR: usize = 16;
/// Rows of C per narrow tile (products at most [`NR_NARROW`] columns wide).
const MR_NARROW: usize = 12;
/// Columns of C per narrow tile.
const NR_NARROW: usize = 8;

/// Runs `args`' product.
///
/// # Safety
/// The CPU must have AVX2 and FMA, and `args` must have been checked by an entry point of
/// [`super::Kernel`] (every element it addresses lies in its slice).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm(args: &Args) {
    // SAFETY: the caller's contract, and the narrow tiles only where C has at most
    // NR_NARROW columns.
    unsafe {
        if args.n <= NR_NARROW {
            gemm_narrow(args)
        } else {
            gemm_wide(args)
        }
    }
}

/// [`gemm`] on the 6 x 16 tiles, for C of any width.
///
/// # Safety
/// As [`gemm`].
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_wide(args: &Args) {
    for j0 in (0..args.n).step_by(NR) {
        let cols = (args.n - j0).min(NR);
        let m0 = mask(cols);
        let m1 = mask(cols.saturating_sub(8));
        let mut i0 = 0;
        while i0 < args.m {
            let rows = (args.m - i0).min(MR);
            // SAFETY: rows x cols of C from (i0, j0) lie inside C's m x n (the caller's
            // contract), so every unmasked access of the tile is in bounds; FULL is passed
            // only when cols == NR, i.e. j0 + 16 <= n, so the plain loads of B's columns
            // j0..j0+16 (B has n columns) are in bounds too.
            unsafe {
                match (rows, cols == NR) {
                    (6, true) => tile::<6, true>(args, i0, j0, m0, m1),
                    (6, false) => tile::<6, false>(args, i0, j0, m0, m1),
                    (5, _) => tile::<5, false>(args, i0, j0, m0, m1),
                    (4, _) => tile::<4, false>(args, i0, j0, m0, m1),
                    (3, _) => tile::<3, false>(args, i0, j0, m0, m1),
                    (2, _) => tile::<2, false>(args, i0, j0, m0, m1),
                    _ => tile::<1, false>(args, i0, j0, m0, m1),
                }
            }
            i0 += rows;
        }
    }
}

/// [`gemm`] for C at most [`NR_NARROW`] columns wide: 12-row tiles down C, the rows left
/// over in tiles of 8, 4, 2 and 1.
///
/// # Safety
/// As [`gemm`], and `args.n <= NR_NARROW`.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_narrow(args: &Args) {
    let full = args.n == NR_NARROW;
    let m0 = mask(args.n);
    let mut i0 = 0;
    while i0 < args.m {
        let left = args.m - i0;
        // SAFETY: rows i0..i0+R of C exist (R <= left), its n <= 8 columns from 0 are covered
        // by m0, and FULL is passed only when n == 8, so the plain loads of B's and C's columns
        // 0..8 are in bounds.
        let rows = unsafe {
            match (left, full) {
                (MR_NARROW.., true) => narrow::<MR_NARROW, true>(args, i0, m0),
                (MR_NARROW.., false) => narrow::<MR_NARROW, false>(args, i0, m0),
                (8.., true) => narrow::<8, true>(args, i0, m0),
                (8.., false) => narrow::<8, false>(args, i0, m0),
                (4.., _) => narrow::<4, false>(args, i0, m0),
                (2.., _) => narrow::<2, false>(args, i0, m0),
                _ => narrow::<1, false>(args, i0, m0),
            }
        };
        i0 += rows;
    }
}

/// C[i0..i0+R, 0..n] over all of k in one ymm register per row, lanes outside `m0` masked;
/// with `FULL` all 8 columns exist and B is read with plain loads. Returns R.
///
/// # Safety
/// As [`gemm_narrow`]; rows i0..i0+R exist in C, and `m0` covers only columns below n; with
/// `FULL`, n == 8.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn narrow<const R: usize, const FULL: bool>(args: &Args, i0: usize, m0: __m256i) -> usize {
    let ldc = args.ldc;
    // SAFETY: (i0, 0) is inside C and A's rows i0..i0+R exist; every masked access touches
    // only columns below n, and with FULL a row's 8 columns lie inside B (B has n == 8
    // columns in each of its k rows); a row bias, when not null, holds m > i0 + R - 1 values.
    unsafe {
        let c = args.c.add(i0 * ldc);
        let mut acc = [_mm256_setzero_ps(); R];
        if args.accumulate {
            for (r, row) in acc.iter_mut().enumerate() {
                *row = _mm256_maskload_ps(c.add(r * ldc), m0);
            }
        }
        let a = args.a.wrapping_add(i0 * args.a_rs);
        let mut bp = args.b;
        for p in 0..args.k {
            let b0 = if FULL {
                _mm256_loadu_ps(bp)
            } else {
                _mm256_maskload_ps(bp, m0)
            };
            let ap = a.wrapping_add(p * args.a_cs);
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*ap.add(r * args.a_rs));
                *row = _mm256_fmadd_ps(av, b0, *row);
            }
            bp = bp.wrapping_add(args.ldb);
        }
        if !args.bias.is_null() {
            let v0 = _mm256_maskload_ps(args.bias, m0);
            for row in acc.iter_mut() {
                *row = _mm256_add_ps(*row, v0);
            }
        }
        if !args.row_bias.is_null() {
            for (r, row) in acc.iter_mut().enumerate() {
                *row = _mm256_add_ps(*row, _mm256_set1_ps(*args.row_bias.add(i0 + r)));
            }
        }
        if args.relu {
            let zero = _mm256_setzero_ps();
            for row in acc.iter_mut() {
                *row = _mm256_max_ps(*row, zero);
            }
        }
        for (r, row) in acc.iter().enumerate() {
            _mm256_maskstore_ps(c.add(r * ldc), m0, *row);
        }
    }
    R
}

/// Lanes below `cols` (at most 8) set, as AVX2's masked loads and stores take them.
#[target_feature(enable = "avx2,fma")]
fn mask(cols: usize) -> __m256i {
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    _mm256_cmpgt_epi32(_mm256_set1_epi32(cols.min(8) as i32), lanes)
}

/// C[i0..i0+R, j0..j0+16] over all of k, lanes outside (m0, m1) masked; with `FULL` all 16
/// columns exist and B and C are read with plain loads (a masked load is two micro-ops on
/// Zen 3, and B is loaded twice per term).
///
/// # Safety
/// As [`gemm`]; rows i0..i0+R exist in C, and (m0, m1) cover only columns below n; with
/// `FULL`, columns j0..j0+16 exist in B, C and the bias.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn tile<const R: usize, const FULL: bool>(args: &Args, i0: usize, j0: usize, m0: __m256i, m1: __m256i) {
    let ldc = args.ldc;
    // SAFETY: of this block's pointer arithmetic and accesses: (i0, j0) is inside C, A's rows
    // i0..i0+R and B's columns j0.. exist; the second half of a row (`+ 8`) is computed with
    // wrapping_add because it may lie past the slice when its mask is empty, in which case the
    // masked load or store touches no memory; with FULL both halves of B's row lie inside it
    // (the caller's guarantee), so the plain loads read only B's elements; a row bias, when
    // not null, holds m > i0 + R - 1 values.
    unsafe {
        let c = args.c.add(i0 * ldc + j0);
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        if args.accumulate {
            for (r, row) in acc.iter_mut().enumerate() {
                let cp = c.add(r * ldc);
                row[0] = _mm256_maskload_ps(cp, m0);
                row[1] = _mm256_maskload_ps(cp.wrapping_add(8), m1);
            }
        }
        let a = args.a.wrapping_add(i0 * args.a_rs);
        let mut bp = args.b.wrapping_add(j0);
        for p in 0..args.k {
            let (b0, b1) = if FULL {
                (_mm256_loadu_ps(bp), _mm256_loadu_ps(bp.wrapping_add(8)))
            } else {
                (_mm256_maskload_ps(bp, m0), _mm256_maskload_ps(bp.wrapping_add(8), m1))
            };
            let ap = a.wrapping_add(p * args.a_cs);
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*ap.add(r * args.a_rs));
                row[0] = _mm256_fmadd_ps(av, b0, row[0]);
                row[1] = _mm256_fmadd_ps(av, b1, row[1]);
            }
            bp = bp.wrapping_add(args.ldb);
        }
        if !args.bias.is_null() {
            let bias = args.bias.add(j0);
            let (v0, v1) = (
                _mm256_maskload_ps(bias, m0),
                _mm256_maskload_ps(bias.wrapping_add(8), m1),
            );
            for row in acc.iter_mut() {
                row[0] = _mm256_add_ps(row[0], v0);
                row[1] = _mm256_add_ps(row[1], v1);
            }
        }
        if !args.row_bias.is_null() {
            for (r, row) in acc.iter_mut().enumerate() {
                let v = _mm256_set1_ps(*args.row_bias.add(i0 + r));
                row[0] = _mm256_add_ps(row[0], v);
                row[1] = _mm256_add_ps(row[1], v);
            }
        }
        if args.relu {
            let zero = _mm256_setzero_ps();
            for row in acc.iter_mut() {
                row[0] = _mm256_max_ps(row[0], zero);
                row[1] = _mm256_max_ps(row[1], zero);
            }
        }
        for (r, row) in acc.iter().enumerate() {
            let cp = c.add(r * ldc);
            _mm256_maskstore_ps(cp, m0, row[0]);
            _mm256_maskstore_ps(cp.wrapping_add(8), m1, row[1]);
        }
    }
}
