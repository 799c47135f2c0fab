//! The products on AVX-512F: tiles of 12 rows x 32 columns of C in 24 zmm registers, A's
//! elements broadcast. B is copied 32 columns at a time into a contiguous, zero-padded panel
//! (one per thread, reused), so the tiles read it sequentially however long B's rows are (a
//! 256-wide layer's rows are 1 KiB apart, which the strided reads of an unpacked B pay for in
//! cache and TLB misses). Columns past C's edge are masked off in C's loads and stores.
//!
//! Narrow products would waste most of a 32-column tile: at most 16 columns (a field of width
//! 16, or a wide product's last panel) run on tiles of 24 rows x 16 columns, one zmm per
//! row, reading B in place; at most 8 (widths 4 and 8, the density and colour heads) on the
//! AVX2 kernel's 12 x 8 tiles. Every tile sums along k in the same order, so which one runs
//! never changes a bit of the result.

use super::Args;
use std::arch::x86_64::*;

/// Rows of C per tile.
const MR: usize = 12;
/// Columns of C per tile.
const NR: usize = 32;
/// Rows of C per half-width tile (at most [`NR_HALF`] columns).
const MR_HALF: usize = 24;
/// Columns of C per half-width tile: one zmm register.
const NR_HALF: usize = 16;
/// The widest product the AVX2 kernel's narrow tiles take.
const NR_NARROW: usize = 8;

thread_local! {
    /// Each thread's panel of B, reused from call to call.
    static PANEL: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Runs `args`' product.
///
/// # Safety
/// The CPU must have AVX-512F, AVX2 and FMA, and `args` must have been checked by an entry
/// point of [`super::Kernel`] (every element it addresses lies in its slice).
pub(super) unsafe fn gemm(args: &Args) {
    // Whole 32-column panels on the wide tiles; a last panel of at most 16 columns on the
    // narrower ones.
    let rest = match args.n % NR {
        r @ 1..=NR_HALF => r,
        _ => 0,
    };
    let wide = args.n - rest;
    if wide > 0 {
        // SAFETY: the caller's contract; columns 0..wide are a part of C's.
        unsafe { gemm_wide(&Args { n: wide, ..*args }) };
    }
    if rest == 0 {
        return;
    }
    // C's, B's and the bias's columns wide..n, as a product of their own: every element the
    // sub-product addresses is one `args` addresses (the offsets stay inside each row).
    let tail = Args {
        n: rest,
        b: args.b.wrapping_add(wide),
        c: args.c.wrapping_add(wide),
        bias: if args.bias.is_null() {
            args.bias
        } else {
            args.bias.wrapping_add(wide)
        },
        ..*args
    };
    // SAFETY: as above, with the CPU's AVX2 and FMA (the caller's contract) for the narrow
    // tiles, which get at most 8 columns, and at most 16 for the half-width ones.
    unsafe {
        if rest <= NR_NARROW {
            super::avx2::gemm_narrow(&tail)
        } else {
            gemm_half(&tail)
        }
    }
}

/// [`gemm`] on the 12 x 32 tiles, for C of any width.
///
/// # Safety
/// As [`gemm`].
pub(super) unsafe fn gemm_wide(args: &Args) {
    let mut panel = PANEL.take();
    panel.resize(args.k * NR, 0.0);
    // SAFETY: the caller's contract, and `panel` holds k x NR values.
    unsafe { gemm_panels(args, &mut panel) };
    PANEL.set(panel);
}

/// [`gemm`] for C at most [`NR_HALF`] columns wide: 24-row tiles down C, the rows left over
/// in tiles of 16, 8, 4, 2 and 1.
///
/// # Safety
/// As [`gemm`], and `args.n <= NR_HALF`.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gemm_half(args: &Args) {
    let full = args.n == NR_HALF;
    let m0 = mask(args.n);
    let mut i0 = 0;
    while i0 < args.m {
        let left = args.m - i0;
        // SAFETY: rows i0..i0+R of C exist (R <= left), its n <= 16 columns from 0 are covered
        // by m0, and FULL is passed only when n == 16, so the plain loads of B's columns 0..16
        // are in bounds.
        let rows = unsafe {
            match (left, full) {
                (MR_HALF.., true) => half::<MR_HALF, true>(args, i0, m0),
                (MR_HALF.., false) => half::<MR_HALF, false>(args, i0, m0),
                (16.., true) => half::<16, true>(args, i0, m0),
                (16.., false) => half::<16, false>(args, i0, m0),
                (8.., _) => half::<8, false>(args, i0, m0),
                (4.., _) => half::<4, false>(args, i0, m0),
                (2.., _) => half::<2, false>(args, i0, m0),
                _ => half::<1, false>(args, i0, m0),
            }
        };
        i0 += rows;
    }
}

/// C[i0..i0+R, 0..n] over all of k in one zmm register per row, lanes outside `m0` masked;
/// with `FULL` all 16 columns exist and B is read with plain loads. Returns R.
///
/// # Safety
/// As [`gemm_half`]; rows i0..i0+R exist in C, and `m0` covers only columns below n; with
/// `FULL`, n == 16.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn half<const R: usize, const FULL: bool>(args: &Args, i0: usize, m0: __mmask16) -> usize {
    let ldc = args.ldc;
    // SAFETY: (i0, 0) is inside C and A's rows i0..i0+R exist; every masked access touches
    // only columns below n, and with FULL a row's 16 columns lie inside B (B has n == 16
    // columns in each of its k rows); a row bias, when not null, holds m > i0 + R - 1 values.
    unsafe {
        let c = args.c.add(i0 * ldc);
        let mut acc = [_mm512_setzero_ps(); R];
        if args.accumulate {
            for (r, row) in acc.iter_mut().enumerate() {
                *row = _mm512_maskz_loadu_ps(m0, c.add(r * ldc));
            }
        }
        let a = args.a.wrapping_add(i0 * args.a_rs);
        let mut bp = args.b;
        for p in 0..args.k {
            let b0 = if FULL {
                _mm512_loadu_ps(bp)
            } else {
                _mm512_maskz_loadu_ps(m0, bp)
            };
            let ap = a.wrapping_add(p * args.a_cs);
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(r * args.a_rs));
                *row = _mm512_fmadd_ps(av, b0, *row);
            }
            bp = bp.wrapping_add(args.ldb);
        }
        if !args.bias.is_null() {
            let v0 = _mm512_maskz_loadu_ps(m0, args.bias);
            for row in acc.iter_mut() {
                *row = _mm512_add_ps(*row, v0);
            }
        }
        if !args.row_bias.is_null() {
            for (r, row) in acc.iter_mut().enumerate() {
                *row = _mm512_add_ps(*row, _mm512_set1_ps(*args.row_bias.add(i0 + r)));
            }
        }
        if args.relu {
            let zero = _mm512_setzero_ps();
            for row in acc.iter_mut() {
                *row = _mm512_max_ps(*row, zero);
            }
        }
        for (r, row) in acc.iter().enumerate() {
            _mm512_mask_storeu_ps(c.add(r * ldc), m0, *row);
        }
    }
    R
}

/// [`gemm`] with its panel buffer (at least k x NR values).
///
/// # Safety
/// As [`gemm`].
#[target_feature(enable = "avx512f")]
unsafe fn gemm_panels(args: &Args, panel: &mut [f32]) {
    for j0 in (0..args.n).step_by(NR) {
        let cols = (args.n - j0).min(NR);
        let m0 = mask(cols);
        let m1 = mask(cols.saturating_sub(16));
        // A panel that only one tile reads (C has at most MR rows) is read in place when
        // all its 32 columns exist: packing it would copy every value for one use.
        let packed = if args.m <= MR && cols == NR {
            Args {
                b: args.b.wrapping_add(j0),
                ..*args
            }
        } else {
            // SAFETY: B's rows 0..k hold columns j0..j0 + cols (checked by the entry point);
            // the masked loads read only those, the second half's address is wrapping (it may
            // be past B when its mask is empty), and the stores fill the panel's k x NR values.
            unsafe {
                for p in 0..args.k {
                    let src = args.b.wrapping_add(p * args.ldb + j0);
                    let dst = panel.as_mut_ptr().add(p * NR);
                    _mm512_storeu_ps(dst, _mm512_maskz_loadu_ps(m0, src));
                    _mm512_storeu_ps(dst.add(16), _mm512_maskz_loadu_ps(m1, src.wrapping_add(16)));
                }
            }
            Args {
                b: panel.as_ptr(),
                ldb: NR,
                ..*args
            }
        };
        let mut i0 = 0;
        while i0 < args.m {
            let rows = (args.m - i0).min(MR);
            // SAFETY: rows x cols of C from (i0, j0) lie inside C's m x n (the caller's
            // contract), and the panel holds k full rows of NR values: packed, or B's own
            // columns j0..j0 + 32 of each of its k rows (all exist when cols == NR).
            unsafe {
                match rows {
                    12 => tile::<12>(&packed, i0, j0, m0, m1),
                    11 => tile::<11>(&packed, i0, j0, m0, m1),
                    10 => tile::<10>(&packed, i0, j0, m0, m1),
                    9 => tile::<9>(&packed, i0, j0, m0, m1),
                    8 => tile::<8>(&packed, i0, j0, m0, m1),
                    7 => tile::<7>(&packed, i0, j0, m0, m1),
                    6 => tile::<6>(&packed, i0, j0, m0, m1),
                    5 => tile::<5>(&packed, i0, j0, m0, m1),
                    4 => tile::<4>(&packed, i0, j0, m0, m1),
                    3 => tile::<3>(&packed, i0, j0, m0, m1),
                    2 => tile::<2>(&packed, i0, j0, m0, m1),
                    _ => tile::<1>(&packed, i0, j0, m0, m1),
                }
            }
            i0 += rows;
        }
    }
}

/// The first `cols` (at most 16) lanes.
pub(super) fn mask(cols: usize) -> __mmask16 {
    if cols >= 16 {
        0xFFFF
    } else {
        ((1u32 << cols) - 1) as __mmask16
    }
}

/// C[i0..i0+R, j0..j0+32] over all of k, lanes outside (m0, m1) masked in C and the bias;
/// `args.b` is the panel of columns j0.. (k rows of NR values, `ldb` apart: packed, or B's
/// own rows).
///
/// # Safety
/// As [`gemm`]; rows i0..i0+R exist in C, and (m0, m1) cover only columns below n.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn tile<const R: usize>(args: &Args, i0: usize, j0: usize, m0: __mmask16, m1: __mmask16) {
    // SAFETY: rows i0..i0+R of C and of A exist, (m0, m1) cover only columns below n (the
    // caller's guarantee, which `start` and `finish` need), and the panel has k rows of NR
    // values, read in full.
    unsafe {
        let mut acc = start::<R>(args, i0, j0, m0, m1);
        let a = args.a.wrapping_add(i0 * args.a_rs);
        let mut bp = args.b;
        for p in 0..args.k {
            let b0 = _mm512_loadu_ps(bp);
            let b1 = _mm512_loadu_ps(bp.add(16));
            let ap = a.wrapping_add(p * args.a_cs);
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(r * args.a_rs));
                row[0] = _mm512_fmadd_ps(av, b0, row[0]);
                row[1] = _mm512_fmadd_ps(av, b1, row[1]);
            }
            bp = bp.wrapping_add(args.ldb);
        }
        finish(args, acc, i0, j0, m0, m1);
    }
}

/// A tile's starting sums: C[i0..i0+R, j0..j0+32]'s values (lanes outside (m0, m1) zero)
/// when the product accumulates onto C, zeros otherwise.
///
/// # Safety
/// As [`gemm`]; rows i0..i0+R exist in C, and (m0, m1) cover only columns below n.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn start<const R: usize>(
    args: &Args,
    i0: usize,
    j0: usize,
    m0: __mmask16,
    m1: __mmask16,
) -> [[__m512; 2]; R] {
    let mut acc = [[_mm512_setzero_ps(); 2]; R];
    if args.accumulate {
        // SAFETY: (i0, j0) is inside C and its rows i0..i0+R exist (the caller's guarantee);
        // the second half (`+ 16`) is computed with wrapping_add because it may lie past C
        // when its mask is empty, and then the masked load touches nothing.
        unsafe {
            let c = args.c.add(i0 * args.ldc + j0);
            for (r, row) in acc.iter_mut().enumerate() {
                let cp = c.add(r * args.ldc);
                row[0] = _mm512_maskz_loadu_ps(m0, cp);
                row[1] = _mm512_maskz_loadu_ps(m1, cp.wrapping_add(16));
            }
        }
    }
    acc
}

/// A tile's epilogue: adds the bias and the row bias, applies ReLU and stores the sums `acc` into
/// C[i0..i0+R, j0..j0+32], lanes outside (m0, m1) untouched.
///
/// # Safety
/// As [`start`].
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn finish<const R: usize>(
    args: &Args,
    mut acc: [[__m512; 2]; R],
    i0: usize,
    j0: usize,
    m0: __mmask16,
    m1: __mmask16,
) {
    // SAFETY: as `start`'s, for C and for the bias's columns j0.. (n values when not null);
    // a row bias, when not null, holds m values, and rows i0..i0+R are below m.
    unsafe {
        let (c, ldc) = (args.c.add(i0 * args.ldc + j0), args.ldc);
        if !args.bias.is_null() {
            let bias = args.bias.add(j0);
            let (v0, v1) = (
                _mm512_maskz_loadu_ps(m0, bias),
                _mm512_maskz_loadu_ps(m1, bias.wrapping_add(16)),
            );
            for row in acc.iter_mut() {
                row[0] = _mm512_add_ps(row[0], v0);
                row[1] = _mm512_add_ps(row[1], v1);
            }
        }
        if !args.row_bias.is_null() {
            for (r, row) in acc.iter_mut().enumerate() {
                let v = _mm512_set1_ps(*args.row_bias.add(i0 + r));
                row[0] = _mm512_add_ps(row[0], v);
                row[1] = _mm512_add_ps(row[1], v);
            }
        }
        if args.relu {
            let zero = _mm512_setzero_ps();
            for row in acc.iter_mut() {
                row[0] = _mm512_max_ps(row[0], zero);
                row[1] = _mm512_max_ps(row[1], zero);
            }
        }
        for (r, row) in acc.iter().enumerate() {
            let cp = c.add(r * ldc);
            _mm512_mask_storeu_ps(cp, m0, row[0]);
            _mm512_mask_storeu_ps(cp.wrapping_add(16), m1, row[1]);
        }
    }
}
