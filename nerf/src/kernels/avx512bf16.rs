//! The products with bf16 operands on AVX512-BF16: `vdpbf16ps` multiplies pairs of bf16
//! values and adds both products into an fp32 lane, twice the multiply-adds of an fp32 FMA
//! per instruction. Tiles of 12 rows x 32 columns of C in 24 zmm registers, as the fp32
//! AVX-512 kernel's.
//!
//! Both operands are rounded to bf16 (`vcvtneps2bf16`: to nearest, ties to even, as
//! [`crate::train::fused_step::round_bf16`], but a subnormal to zero) while they are packed into pairs
//! along k: A once per product, B one 32-column panel at a time; an odd k gets a zero partner. A product of two bf16
//! values is exact in fp32, so the result differs from the fp32 kernels' on the same rounded
//! operands only in the order and rounding of the sums (each instruction adds a pair's two
//! products before its lane). The instruction treats subnormal operands as zero and flushes
//! subnormal results. The sums run along k in a fixed order: the products are deterministic.

use super::avx512::{self, mask};
use super::Args;
use std::arch::x86_64::*;

/// Rows of C per tile.
const MR: usize = 12;
/// Columns of C per tile.
const NR: usize = 32;

thread_local! {
    /// Each thread's packed A and panel of B (bf16 pairs), reused from call to call.
    static BUFFERS: std::cell::Cell<(Vec<u32>, Vec<u32>)> =
        const { std::cell::Cell::new((Vec::new(), Vec::new())) };
}

/// A packed: A(i, pair p) at `pairs[i * rs + p * cs]`.
struct PackedA<'a> {
    pairs: &'a [u32],
    rs: usize,
    cs: usize,
}

/// Runs `args`' product with its operands rounded to bf16.
///
/// # Safety
/// The CPU must have AVX-512F and AVX512-BF16, and `args` must have been checked by an entry
/// point of [`super::Kernel`] (every element it addresses lies in its slice).
pub(super) unsafe fn gemm(args: &Args) {
    let (mut apack, mut panel) = BUFFERS.take();
    // SAFETY: the caller's contract.
    unsafe { gemm_buffers(args, &mut apack, &mut panel) };
    BUFFERS.set((apack, panel));
}

/// [`gemm`] with its buffers (resized here).
///
/// # Safety
/// As [`gemm`].
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn gemm_buffers(args: &Args, apack: &mut Vec<u32>, panel: &mut Vec<u32>) {
    let kp = args.k.div_ceil(2);
    // SAFETY: the caller's contract.
    let a = unsafe { pack_a(args, kp, apack) };
    if args.b_panels.is_null() {
        panel.clear();
        panel.resize(kp * NR, 0);
    }
    for j0 in (0..args.n).step_by(NR) {
        let cols = (args.n - j0).min(NR);
        let m0 = mask(cols);
        let m1 = mask(cols.saturating_sub(16));
        let panel: &[u32] = if args.b_panels.is_null() {
            // SAFETY: columns j0..j0 + cols of B's k rows exist (the caller's contract), and
            // the panel holds kp x NR values.
            unsafe { pack_b(args, j0, m0, m1, panel) };
            panel
        } else {
            // SAFETY: prepacked panels hold kp x NR values per 32 columns of n (the caller's
            // contract: a `PackedB` of this k and n), this panel's from (j0 / NR) kp NR.
            unsafe { std::slice::from_raw_parts(args.b_panels.add(j0 / NR * kp * NR), kp * NR) }
        };
        let mut i0 = 0;
        while i0 < args.m {
            let rows = (args.m - i0).min(MR);
            // A panel of at most 16 columns (a field's density or colour head) computes
            // only its first half: the second's lanes are all masked off.
            let wide = m1 != 0;
            // SAFETY: rows x cols of C from (i0, j0) lie inside C's m x n (the caller's
            // contract); the packed A holds rows i0..i0 + rows of kp pairs, the panel kp rows
            // of NR pairs.
            unsafe {
                match rows {
                    12 => tile::<12>(args, &a, panel, i0, j0, m0, m1, wide),
                    11 => tile::<11>(args, &a, panel, i0, j0, m0, m1, wide),
                    10 => tile::<10>(args, &a, panel, i0, j0, m0, m1, wide),
                    9 => tile::<9>(args, &a, panel, i0, j0, m0, m1, wide),
                    8 => tile::<8>(args, &a, panel, i0, j0, m0, m1, wide),
                    7 => tile::<7>(args, &a, panel, i0, j0, m0, m1, wide),
                    6 => tile::<6>(args, &a, panel, i0, j0, m0, m1, wide),
                    5 => tile::<5>(args, &a, panel, i0, j0, m0, m1, wide),
                    4 => tile::<4>(args, &a, panel, i0, j0, m0, m1, wide),
                    3 => tile::<3>(args, &a, panel, i0, j0, m0, m1, wide),
                    2 => tile::<2>(args, &a, panel, i0, j0, m0, m1, wide),
                    _ => tile::<1>(args, &a, panel, i0, j0, m0, m1, wide),
                }
            }
            i0 += rows;
        }
    }
}

/// Every 32-column panel of `args`' B packed as bf16 pairs along k, one after another (panel
/// `q` at `q * kp * NR`), as [`gemm`] packs them one at a time: what a B used by many products
/// is packed into once.
///
/// # Safety
/// As [`gemm`] for B (its k rows of n columns at stride ldb lie in its slice).
#[target_feature(enable = "avx512f,avx512bf16")]
pub(super) unsafe fn pack_panels(args: &Args) -> Vec<u32> {
    let kp = args.k.div_ceil(2);
    let mut out = vec![0u32; args.n.div_ceil(NR) * kp * NR];
    for (q, panel) in out.chunks_exact_mut(kp * NR).enumerate() {
        let j0 = q * NR;
        let cols = (args.n - j0).min(NR);
        // SAFETY: columns j0..j0 + cols of B's k rows exist (the caller's contract); the
        // panel holds kp x NR values.
        unsafe { pack_b(args, j0, mask(cols), mask(cols.saturating_sub(16)), panel) };
    }
    out
}

/// Each lane's fp32 value rounded to bf16 (`vcvtneps2bf16`: nearest, ties to even, a NaN
/// quiet, a subnormal zero), in the lane's low 16 bits, the high 16 zero.
#[target_feature(enable = "avx512f,avx512bf16")]
#[inline]
fn bf16_low(x: __m512) -> __m512i {
    // SAFETY: reinterprets 16 bf16 values as 16 u16 lanes (same size, no invalid patterns).
    let halves: __m256i = unsafe { std::mem::transmute(_mm512_cvtneps_pbh(x)) };
    _mm512_cvtepu16_epi32(halves)
}

/// Sixteen pairs from two rows along k: lane j holds `even[j]` (as bf16) in its low half and
/// `odd[j]` in its high half, for the lanes in `lanes`; zero elsewhere, and zero high halves
/// where there is no odd row (k odd).
///
/// # Safety
/// The lanes in `lanes` of `even`, and of `odd` when given, lie in their slices (a lane
/// outside `lanes` is never touched, so the pointers may be past their slices when it is
/// empty).
#[target_feature(enable = "avx512f,avx512bf16")]
#[inline]
unsafe fn load_pairs(lanes: __mmask16, even: *const f32, odd: Option<*const f32>) -> __m512i {
    // SAFETY: the caller's contract; masked loads touch only the lanes in `lanes`.
    let (x0, x1) = unsafe {
        (
            _mm512_maskz_loadu_ps(lanes, even),
            odd.map_or(_mm512_setzero_ps(), |o| _mm512_maskz_loadu_ps(lanes, o)),
        )
    };
    _mm512_or_si512(bf16_low(x0), _mm512_slli_epi32::<16>(bf16_low(x1)))
}

/// Makes `buf` hold at least `len` values, keeping what it holds: the packing writes every
/// slot of the first `len` before any is read (rows and pairs padded to whole vectors, their
/// pad written as zeros), so a reused buffer need not be cleared first (a memset of the whole
/// packed A per product: 3.7% of the samples of a 4x64 bf16 training step's profile).
fn grow(buf: &mut Vec<u32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0);
    }
}

/// Packs A into bf16 pairs along k in `buf`: row-major rows of pairs when A's rows are
/// contiguous (`gemm_nn`), pair-major when its columns are (`gemm_tn`). Pairs past k are zero.
///
/// # Panics
/// If neither of A's strides is 1 (no entry point builds such an A).
///
/// # Safety
/// As [`gemm`].
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn pack_a<'a>(args: &Args, kp: usize, buf: &'a mut Vec<u32>) -> PackedA<'a> {
    let (m, k) = (args.m, args.k);
    if args.a_cs == 1 {
        // Row i's pairs p at i * rs + p, rows padded to a multiple of 8 pairs (16 values).
        let rs = kp.next_multiple_of(8);
        grow(buf, m * rs);
        for i in 0..m {
            let row = args.a.wrapping_add(i * args.a_rs);
            for p0 in (0..kp).step_by(8) {
                let lanes = mask(k - 2 * p0);
                // SAFETY: row i's values 2 p0.. below k exist (the caller's contract: A(i, c)
                // for c < k is in A's slice at row + c) and the load reads only those; the 8
                // pairs stored lie inside the row's rs slots (p0 + 8 <= rs); the transmute
                // reinterprets 16 bf16 values as 256 bits of integer lanes.
                // The 16 values' bf16 in order are their 8 pairs.
                unsafe {
                    let x = _mm512_maskz_loadu_ps(lanes, row.wrapping_add(2 * p0));
                    let packed: __m256i = std::mem::transmute(_mm512_cvtneps_pbh(x));
                    _mm256_storeu_si256(buf.as_mut_ptr().add(i * rs + p0).cast(), packed);
                }
            }
        }
        PackedA {
            pairs: &buf[..m * rs],
            rs,
            cs: 1,
        }
    } else if args.a_rs == 1 {
        // Pair p's rows i at p * cs + i, padded to a multiple of 16 rows.
        let cs = m.next_multiple_of(16);
        grow(buf, kp * cs);
        for p in 0..kp {
            let even = args.a.wrapping_add(2 * p * args.a_cs);
            let has_odd = 2 * p + 1 < k;
            let odd = args.a.wrapping_add((2 * p + 1) * args.a_cs);
            for i0 in (0..m).step_by(16) {
                let lanes = mask(m - i0);
                // SAFETY: A(i, c) for i < m, c < k is in A's slice at a + i + c * a_cs (the
                // caller's contract, a_rs == 1); the loads read rows i0.. below m of columns
                // 2p and (if it exists) 2p + 1; the 16 pairs stored lie inside pair p's cs
                // slots (i0 + 16 <= cs).
                unsafe {
                    let odd = has_odd.then(|| odd.wrapping_add(i0));
                    let v = load_pairs(lanes, even.wrapping_add(i0), odd);
                    _mm512_storeu_si512(buf.as_mut_ptr().add(p * cs + i0).cast(), v);
                }
            }
        }
        PackedA {
            pairs: &buf[..kp * cs],
            rs: 1,
            cs,
        }
    } else {
        // The entry points give A a unit stride one way or the other.
        panic!("kernel: A has no unit stride ({}, {})", args.a_rs, args.a_cs)
    }
}

/// Packs B's columns j0.. (lanes (m0, m1) of 32) into `panel` as bf16 pairs along k: pair p
/// of column j at p * NR + j, zero outside the lanes and past k.
///
/// # Safety
/// As [`gemm`]; (m0, m1) cover only B's columns below n from j0; `panel` holds kp x NR values.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn pack_b(args: &Args, j0: usize, m0: __mmask16, m1: __mmask16, panel: &mut [u32]) {
    let k = args.k;
    for p in 0..k.div_ceil(2) {
        let even = args.b.wrapping_add(2 * p * args.ldb + j0);
        let has_odd = 2 * p + 1 < k;
        let odd = args.b.wrapping_add((2 * p + 1) * args.ldb + j0);
        // SAFETY: B's rows 2p and 2p + 1 (when below k) hold the masked columns (the caller's
        // contract); the second half's address is wrapping (it may be past B when its mask is
        // empty, and then the load touches nothing); the stores fill pair p's NR slots.
        unsafe {
            for (h, lanes) in [(0, m0), (16, m1)] {
                let odd = has_odd.then(|| odd.wrapping_add(h));
                let v = load_pairs(lanes, even.wrapping_add(h), odd);
                _mm512_storeu_si512(panel.as_mut_ptr().add(p * NR + h).cast(), v);
            }
        }
    }
}

/// C[i0..i0+R, j0..j0+32] over all of k's pairs, lanes outside (m0, m1) masked in C and the
/// bias; unless `wide`, only the first 16 columns are computed (m1 must then be empty). Each
/// lane's sums are the same either way. (`wide` is a run-time flag, not a second
/// instantiation: with two callers of each `finish` the compiler stops inlining it, and the
/// step runs slower.)
///
/// # Safety
/// As [`gemm`]; rows i0..i0+R exist in C and in the packed A (kp pairs each), the panel holds
/// kp rows of NR pairs, and (m0, m1) cover only columns below n.
#[target_feature(enable = "avx512f,avx512bf16")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const R: usize>(
    args: &Args,
    a: &PackedA,
    panel: &[u32],
    i0: usize,
    j0: usize,
    m0: __mmask16,
    m1: __mmask16,
    wide: bool,
) {
    let kp = args.k.div_ceil(2);
    // SAFETY: the packed A holds pair p of rows i0..i0+R at (i0 + r) rs + p cs, and the panel
    // pair p's NR values at p NR (both within their slices: the caller's guarantee); rows
    // i0..i0+R of C exist and (m0, m1) cover only columns below n, as `start` and `finish`
    // need. The transmutes reinterpret 64 bytes of integer lanes as 32 bf16 values, a type of
    // the same size with no invalid bit patterns.
    unsafe {
        let mut acc = avx512::start::<R>(args, i0, j0, m0, m1);
        // (Wrapping: with k == 0 the packed A is empty and nothing is read through it.)
        let ap = a.pairs.as_ptr().wrapping_add(i0 * a.rs);
        let mut bp = panel.as_ptr();
        for p in 0..kp {
            let b0: __m512bh = std::mem::transmute(_mm512_loadu_si512(bp.cast()));
            let app = ap.wrapping_add(p * a.cs);
            if wide {
                let b1: __m512bh = std::mem::transmute(_mm512_loadu_si512(bp.add(16).cast()));
                for (r, row) in acc.iter_mut().enumerate() {
                    let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(*app.add(r * a.rs) as i32));
                    row[0] = _mm512_dpbf16_ps(row[0], av, b0);
                    row[1] = _mm512_dpbf16_ps(row[1], av, b1);
                }
            } else {
                for (r, row) in acc.iter_mut().enumerate() {
                    let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(*app.add(r * a.rs) as i32));
                    row[0] = _mm512_dpbf16_ps(row[0], av, b0);
                }
            }
            bp = bp.add(NR);
        }
        avx512::finish(args, acc, i0, j0, m0, m1);
    }
}
