//! The products on AVX-512F: tiles of 12 rows x 32 columns of C in 24 zmm registers, A's
//! elements broadcast. B is copied 32 columns at a time into a contiguous, zero-padded panel
//! (one per thread, reused), so the tiles read it sequentially however long B's rows are (a
//! 256-wide layer's rows are 1 KiB apart, which the strided reads of an unpacked B pay for in
//! cache and TLB misses). Columns past C's edge are masked off in C's loads and stores.

use super::Args;
use std::arch::x86_64::*;

/// Rows of C per tile.
const MR: usize = 12;
/// Columns of C per tile.
const NR: usize = 32;

thread_local! {
    /// Each thread's panel of B, reused from call to call.
    static PANEL: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Runs `args`' product.
///
/// # Safety
/// The CPU must have AVX-512F, and `args` must have been checked by an entry point of
/// [`super::Kernel`] (every element it addresses lies in its slice).
pub(super) unsafe fn gemm(args: &Args) {
    let mut panel = PANEL.take();
    panel.resize(args.k * NR, 0.0);
    // SAFETY: the caller's contract, and `panel` holds k x NR values.
    unsafe { gemm_panels(args, &mut panel) };
    PANEL.set(panel);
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
        // SAFETY: B's rows 0..k hold columns j0..j0 + cols (checked by the entry point); the
        // masked loads read only those, the second half's address is wrapping (it may be past
        // B when its mask is empty), and the stores fill the panel's k x NR values.
        unsafe {
            for p in 0..args.k {
                let src = args.b.wrapping_add(p * args.ldb + j0);
                let dst = panel.as_mut_ptr().add(p * NR);
                _mm512_storeu_ps(dst, _mm512_maskz_loadu_ps(m0, src));
                _mm512_storeu_ps(dst.add(16), _mm512_maskz_loadu_ps(m1, src.wrapping_add(16)));
            }
        }
        let packed = Args {
            b: panel.as_ptr(),
            ldb: NR,
            ..*args
        };
        let mut i0 = 0;
        while i0 < args.m {
            let rows = (args.m - i0).min(MR);
            // SAFETY: rows x cols of C from (i0, j0) lie inside C's m x n (the caller's
            // contract), and the panel holds k full rows of NR values.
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
fn mask(cols: usize) -> __mmask16 {
    if cols >= 16 {
        0xFFFF
    } else {
        ((1u32 << cols) - 1) as __mmask16
    }
}

/// C[i0..i0+R, j0..j0+32] over all of k, lanes outside (m0, m1) masked in C and the bias;
/// `args.b` is the packed panel of columns j0.. (k rows of NR values, `ldb` = NR).
///
/// # Safety
/// As [`gemm`]; rows i0..i0+R exist in C, and (m0, m1) cover only columns below n.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn tile<const R: usize>(args: &Args, i0: usize, j0: usize, m0: __mmask16, m1: __mmask16) {
    let ldc = args.ldc;
    // SAFETY: of this block's pointer arithmetic and accesses: (i0, j0) is inside C, A's rows
    // i0..i0+R exist, the panel has k rows of NR values; the second half of a row of C or of
    // the bias (`+ 16`) is computed with wrapping_add because it may lie past the slice when
    // its mask is empty, in which case the masked load or store touches no memory.
    unsafe {
        let c = args.c.add(i0 * ldc + j0);
        let mut acc = [[_mm512_setzero_ps(); 2]; R];
        if args.accumulate {
            for (r, row) in acc.iter_mut().enumerate() {
                let cp = c.add(r * ldc);
                row[0] = _mm512_maskz_loadu_ps(m0, cp);
                row[1] = _mm512_maskz_loadu_ps(m1, cp.wrapping_add(16));
            }
        }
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
