//! The bf16 sparse kernel on AVX512-BF16: [`CsrPairs`] weights against activations rounded
//! to bf16 pairs, `vdpbf16ps` into fp32 sums.
//!
//! For each tile of up to [`R`] x 16 samples (fewer where the tile would not fit in L1:
//! [`super::simd::regs_for`]), the activations of every pair of input rows
//! (2p, 2p + 1) are rounded and interleaved into one contiguous block (lane j of pair p's
//! register holds both rows' sample j), so each stored weight pair is one broadcast and one
//! `vdpbf16ps` per register of samples. The weights are `a` and the activations `b`, pairs
//! in ascending order, the sums started from y (accumulating) or zero, then the bias added
//! and ReLU applied: the order of the dense bf16 kernel on the same matrix, which sums its
//! all-zero pairs too (adding exact zeros), so both give the same values.

use super::{CsrPairs, Epilogue};
use std::arch::x86_64::*;
use std::cell::Cell;

/// Registers of 16 samples per full tile, at most.
const R: usize = 8;

thread_local! {
    /// A worker's packed tile of activation pairs, reused from call to call.
    static PACKED: Cell<Vec<u32>> = const { Cell::new(Vec::new()) };
}

/// One call's operands: W, x (cols, n) and y (rows, n), and what to do after the sum.
#[derive(Clone, Copy)]
pub(super) struct Operands<'a> {
    pub w: &'a CsrPairs,
    pub x: *const f32,
    pub n: usize,
    pub y: *mut f32,
    pub accumulate: bool,
    pub ep: Epilogue<'a>,
}

/// Whether this CPU runs [`range`]: AVX-512F, AVX-512BW (which Rust's `avx512bf16` implies)
/// and AVX512-BF16.
pub(super) fn supported() -> bool {
    is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx512bw")
        && is_x86_feature_detected!("avx512bf16")
}

/// Lanes `0..len` of 16.
fn mask(len: usize) -> __mmask16 {
    if len >= 16 {
        0xFFFF
    } else {
        ((1u32 << len) - 1) as __mmask16
    }
}

/// The product over samples [s0, s1), a tile at a time.
///
/// # Safety
/// The CPU has AVX-512F, AVX-512BW and AVX512-BF16 ([`supported`]); x is (w.cols, n); y points
/// to (w.rows, n) values that no one else reads or writes in columns [s0, s1) during the
/// call; s0 <= s1 <= n; a bias has w.rows values.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
pub(super) unsafe fn range(o: Operands, s0: usize, s1: usize) {
    let regs = super::simd::regs_for(o.w.cols().div_ceil(2), 64);
    let (stride, groups) = (16 * regs, R / regs);
    let mut packed = PACKED.take();
    packed.clear();
    packed.resize(o.w.cols().div_ceil(2) * stride, 0);
    let mut s = s0;
    while s < s1 {
        let len = stride.min(s1 - s);
        /// `rows::<T, G>` for the tile's registers T (1 to 8) and the group size G.
        macro_rules! rows_of {
            ($g:literal) => {
                match len.div_ceil(16) {
                    8 => rows::<8, $g>(&o, &packed, stride, s, len),
                    7 => rows::<7, $g>(&o, &packed, stride, s, len),
                    6 => rows::<6, $g>(&o, &packed, stride, s, len),
                    5 => rows::<5, $g>(&o, &packed, stride, s, len),
                    4 => rows::<4, $g>(&o, &packed, stride, s, len),
                    3 => rows::<3, $g>(&o, &packed, stride, s, len),
                    2 => rows::<2, $g>(&o, &packed, stride, s, len),
                    _ => rows::<1, $g>(&o, &packed, stride, s, len),
                }
            };
        }
        // SAFETY: samples s..s + len lie in [s0, s1) (the caller's contract for x and y), and
        // packed holds pairs x stride values, len <= stride.
        unsafe {
            pack(&o, s, len, stride, &mut packed);
            match groups {
                1 => rows_of!(1),
                2 => rows_of!(2),
                4 => rows_of!(4),
                _ => rows_of!(8),
            }
        }
        s += len;
    }
    PACKED.set(packed);
}

/// Packs samples s..s + len of every pair of x's rows as bf16 pairs: pair p's sample j at
/// `packed[p * stride + j]`, row 2p in the low half, 2p + 1 in the high half (zero past the
/// last row, and zero lanes past len up to a multiple of 16).
///
/// # Safety
/// As [`range`], for samples s..s + len of x, len <= stride, stride a multiple of 16; packed
/// holds pairs x stride values.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn pack(o: &Operands, s: usize, len: usize, stride: usize, packed: &mut [u32]) {
    let (cols, n) = (o.w.cols(), o.n);
    // Lane 2i takes element i (the even row's), lane 2i + 1 element 16 + i (the odd row's).
    let interleave = _mm512_set_epi16(
        31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1,
        16, 0,
    );
    for p in 0..cols.div_ceil(2) {
        let even = o.x.wrapping_add(2 * p * n + s);
        let odd = (2 * p + 1 < cols).then(|| o.x.wrapping_add((2 * p + 1) * n + s));
        for j in 0..len.div_ceil(16) {
            let lanes = mask(len - 16 * j);
            // SAFETY: rows 2p and (when below cols) 2p + 1 of x hold samples s..s + len (the
            // caller's contract); masked loads touch only lanes below len; pair p's stride
            // slots hold the 16 stored at 16 j < stride. The transmute reinterprets 32 bf16 values as
            // 512 bits of integer lanes.
            unsafe {
                let x0 = _mm512_maskz_loadu_ps(lanes, even.add(16 * j));
                let x1 = odd.map_or(_mm512_setzero_ps(), |o| _mm512_maskz_loadu_ps(lanes, o.add(16 * j)));
                let both: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(x1, x0));
                let v = _mm512_permutexvar_epi16(interleave, both);
                _mm512_storeu_si512(packed.as_mut_ptr().add(p * stride + 16 * j).cast(), v);
            }
        }
    }
}

/// Every output row of samples s..s + len, in `T` = len.div_ceil(16) registers, `G` rows at a
/// time: the pairs the rows of a group have in common count walked in step (G x T
/// independent sums, to hide the instruction's latency when T is small), then each row's
/// rest; each row's sum keeps its order, so `G` never changes a bit.
///
/// # Safety
/// As [`range`], for samples s..s + len; `packed` holds the tile's pairs at `stride`
/// ([`pack`]), 16 T <= stride.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
unsafe fn rows<const T: usize, const G: usize>(o: &Operands, packed: &[u32], stride: usize, s: usize, len: usize) {
    let rows = o.w.rows();
    let mut r = 0;
    while r + G <= rows {
        // SAFETY: rows r..r + G exist (loop condition); the caller's contract.
        unsafe { group::<T, G>(o, packed, stride, s, len, r) };
        r += G;
    }
    while r < rows {
        // SAFETY: row r exists (loop condition); the caller's contract.
        unsafe { group::<T, 1>(o, packed, stride, s, len, r) };
        r += 1;
    }
}

/// Rows r..r + G of samples s..s + len.
///
/// # Safety
/// As [`rows`], and r + G <= rows.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
unsafe fn group<const T: usize, const G: usize>(
    o: &Operands,
    packed: &[u32],
    stride: usize,
    s: usize,
    len: usize,
    r: usize,
) {
    let w = o.w;
    let zero = _mm512_setzero_ps();
    let last = mask(len - 16 * (T - 1));
    let lanes = |j: usize| if j + 1 == T { last } else { 0xFFFF };
    // SAFETY: rows r..r + G exist (the caller's contract), so y's row r + g holds samples
    // s..s + len, and the masks keep every load and store below len; a valid CsrPairs's
    // offsets of those rows are at most its pair count and its pair indices below
    // cols.div_ceil(2), so pair p's T registers lie in packed; a bias has one value per row.
    // The transmutes reinterpret 512 bits of integer lanes as 32 bf16 values.
    unsafe {
        let mut a = [[zero; T]; G];
        let mut lo = [0usize; G];
        let mut hi = [0usize; G];
        for g in 0..G {
            let yp = o.y.add((r + g) * o.n + s);
            if o.accumulate {
                for (j, a) in a[g].iter_mut().enumerate() {
                    *a = _mm512_maskz_loadu_ps(lanes(j), yp.add(16 * j));
                }
            }
            lo[g] = *w.indptr().get_unchecked(r + g) as usize;
            hi[g] = *w.indptr().get_unchecked(r + g + 1) as usize;
        }
        let step = |a: &mut [__m512; T], k: usize| {
            let v: __m512bh = std::mem::transmute(_mm512_set1_epi32(*w.values().get_unchecked(k) as i32));
            let xp = packed.as_ptr().add(*w.pairs().get_unchecked(k) as usize * stride);
            for (j, a) in a.iter_mut().enumerate() {
                let b: __m512bh = std::mem::transmute(_mm512_loadu_si512(xp.add(16 * j).cast()));
                *a = _mm512_dpbf16_ps(*a, v, b);
            }
        };
        let common = (0..G).map(|g| hi[g] - lo[g]).min().unwrap_or(0);
        for i in 0..common {
            for g in 0..G {
                step(&mut a[g], lo[g] + i);
            }
        }
        for g in 0..G {
            for k in lo[g] + common..hi[g] {
                step(&mut a[g], k);
            }
            if let Some(b) = o.ep.bias {
                let b = _mm512_set1_ps(*b.get_unchecked(r + g));
                a[g].iter_mut().for_each(|a| *a = _mm512_add_ps(*a, b));
            }
            if o.ep.relu {
                a[g].iter_mut().for_each(|a| *a = _mm512_max_ps(*a, zero));
            }
            let yp = o.y.add((r + g) * o.n + s);
            for (j, a) in a[g].iter().enumerate() {
                _mm512_mask_storeu_ps(yp.add(16 * j), lanes(j), *a);
            }
        }
    }
}
