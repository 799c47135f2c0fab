//! The x86 sparse kernels (see the parent module's docs of `simd`).

use super::{range, Operands};
use std::arch::x86_64::*;
use std::cell::Cell;

/// Registers of samples per full tile, at most.
const R: usize = 8;

/// Bytes of a packed tile the kernels aim to keep within: well inside a 32-48 KiB L1 data
/// cache, so that every load of the product's inner loop hits it. At the AVX-512 rate of two
/// fused multiply-adds a cycle, each reading a 64-byte register of activations, an L2 cannot
/// keep up (measured on a Zen 5: a 256-wide layer's 128-sample tile, 128 KiB, ran at a quarter
/// of the dense kernel's rate).
pub(super) const PACKED_BYTES: usize = 32 << 10;

/// Registers per tile (8, 4, 2 or 1) for `cols` input rows of `row_bytes` bytes per register
/// of samples: the most whose packed tile fits [`PACKED_BYTES`].
pub(super) fn regs_for(cols: usize, row_bytes: usize) -> usize {
    let fit = PACKED_BYTES / (cols * row_bytes).max(1);
    [8, 4, 2].into_iter().find(|&r| r <= fit).unwrap_or(1)
}

/// [`R`] registers per tile whatever the shape: the AVX2 kernel's, whose half-width
/// multiply-adds an L2 keeps fed (measured on a Zen 2, `docs/bench-packed-2026-12-22/`).
fn all_regs(_cols: usize, _row_bytes: usize) -> usize {
    R
}

thread_local! {
    /// A worker's packed tile of activations, reused from call to call (a fresh buffer of a
    /// few hundred KB per call would cost an allocation, for large ones a map and unmap).
    static PACKED: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
}

/// Nonzeros per input column from which a tile's activations are packed: the copy reads
/// each column once, the product once per nonzero. Measured side by side (AVX2, 256-sample
/// blocks), packing is 1.2-1.9x faster from 4 nonzeros per column up and 0.96x at 3.2 (a
/// 64-wide layer at 95%).
const PACK_REUSE: usize = 4;

/// Whether packing a tile's activations pays for `w` ([`PACK_REUSE`]).
fn w_reuses_columns(w: &super::Csr) -> bool {
    w.nnz() >= PACK_REUSE * w.cols()
}

/// Where one tile's operands lie: its activations `x` (row `c` at `x + c * xs`) and its
/// outputs `y` (row `r` at `y + r * ys`).
#[derive(Clone, Copy)]
struct Tile {
    x: *const f32,
    xs: usize,
    y: *mut f32,
    ys: usize,
}

impl Tile {
    /// The tile of `o`'s x and y from sample `s`, in place (rows strided by `o.n`). Only the
    /// kernels dereference it, under their callers' contract that `s` lies in [0, n).
    fn in_place(o: &Operands, s: usize) -> Self {
        Self {
            x: o.x.wrapping_add(s),
            xs: o.n,
            y: o.y.wrapping_add(s),
            ys: o.n,
        }
    }
}

/// One instruction set's kernel: `$range` over samples [s0, s1) in full tiles of the
/// registers `$regs` gives for the shape (`$tiles`), each tile's activations first copied into one contiguous block where `w`
/// reads each column often enough (rows of a block strided by its sample count share a
/// few cache sets: a 256-sample block's 64-sample tile uses a quarter of L1, the packed
/// tile all of it), then single registers,
/// then the portable kernel; `$rows` does every output row of one tile of `T * $lanes`
/// samples.
macro_rules! kernel {
    ($range:ident, $tiles:ident, $rows:ident, $group:ident, $regs:ident, $feature:literal, $lanes:literal, $zero:ident, $set1:ident,
     $load:ident, $store:ident, $fmadd:ident, $add:ident, $max:ident) => {
        /// # Safety
        /// As [`super::dispatch`], and the CPU has every feature in `$feature`.
        #[target_feature(enable = $feature)]
        pub(super) unsafe fn $range(o: Operands, s0: usize, s1: usize) {
            match $regs(o.w.cols(), 4 * $lanes) {
                // SAFETY: the caller's contract.
                8 => unsafe { $tiles::<8, 1>(o, s0, s1) },
                // SAFETY: the caller's contract.
                4 => unsafe { $tiles::<4, 2>(o, s0, s1) },
                // SAFETY: the caller's contract.
                2 => unsafe { $tiles::<2, 4>(o, s0, s1) },
                // SAFETY: the caller's contract.
                _ => unsafe { $tiles::<1, 8>(o, s0, s1) },
            }
        }

        /// `$range` on tiles of `T` registers, `G` rows at a time.
        ///
        /// # Safety
        /// As `$range`.
        #[target_feature(enable = $feature)]
        unsafe fn $tiles<const T: usize, const G: usize>(o: Operands, s0: usize, s1: usize) {
            let (cols, n, t) = (o.w.cols(), o.n, $lanes * T);
            let mut s = s0;
            if s + t <= s1 && w_reuses_columns(o.w) {
                let mut packed = PACKED.take();
                packed.clear();
                packed.resize(cols * t, 0.0);
                while s + t <= s1 {
                    for c in 0..cols {
                        // SAFETY: c < cols and s + t <= s1 <= n, so x[c * n + s..][..t] lies in
                        // x's (cols, n) values; packed holds cols * t values.
                        unsafe { std::ptr::copy_nonoverlapping(o.x.add(c * n + s), packed.as_mut_ptr().add(c * t), t) };
                    }
                    let tile = Tile {
                        x: packed.as_ptr(),
                        xs: t,
                        ..Tile::in_place(&o, s)
                    };
                    // SAFETY: the packed tile is (cols, t); y's rows from s hold t samples in
                    // [s0, s1), this call's columns (the caller's contract).
                    unsafe { $rows::<T, G>(o, tile) };
                    s += t;
                }
                PACKED.set(packed);
            }
            while s + t <= s1 {
                // SAFETY: x and y from sample s, strided by n, hold t samples of every row in
                // [s0, s1) (s + t <= s1 <= n); the caller's contract.
                unsafe { $rows::<T, G>(o, Tile::in_place(&o, s)) };
                s += t;
            }
            while s + $lanes <= s1 {
                // SAFETY: x and y from sample s, strided by n, hold lanes samples of every row
                // in [s0, s1) (s + lanes <= s1 <= n); the caller's contract.
                unsafe { $rows::<1, G>(o, Tile::in_place(&o, s)) };
                s += $lanes;
            }
            if s < s1 {
                // SAFETY: the caller's contract, for [s, s1).
                unsafe { range(o, s, s1) };
            }
        }

        /// Every output row of one tile, `G` rows at a time: the nonzeros the rows of a group
        /// have in common count walked in step (G x T independent sums, enough to hide the
        /// multiply-add's latency when T is small), then each row's rest; each row's sum keeps
        /// its order, so `G` never changes a bit.
        ///
        /// # Safety
        /// `tile.x` holds `o.w.cols` rows and `tile.y` `o.w.rows` rows of `T * lanes`
        /// samples at their strides, y's written by no one else during the call; a bias has
        /// one value per row; the CPU has every feature in `$feature`.
        #[target_feature(enable = $feature)]
        #[inline]
        unsafe fn $rows<const T: usize, const G: usize>(o: Operands, tile: Tile) {
            let w = o.w;
            let rows = w.rows();
            let mut r = 0;
            while r + G <= rows {
                // SAFETY: rows r..r + G exist (loop condition); the caller's contract.
                unsafe { $group::<T, G>(o, tile, r) };
                r += G;
            }
            while r < rows {
                // SAFETY: row r exists (loop condition); the caller's contract.
                unsafe { $group::<T, 1>(o, tile, r) };
                r += 1;
            }
        }

        /// Rows r..r + G of one tile.
        ///
        /// # Safety
        /// As `$rows`, and r + G <= rows.
        #[target_feature(enable = $feature)]
        #[inline]
        unsafe fn $group<const T: usize, const G: usize>(o: Operands, tile: Tile, r: usize) {
            let w = o.w;
            let zero = $zero();
            // SAFETY: rows r..r + G exist (the caller's contract), so y's row r + g holds
            // T * lanes samples at tile.y + (r + g) * tile.ys; a valid Csr's offsets of those
            // rows are at most nnz and its indices below cols, so x's row c holds T * lanes
            // samples at tile.x + c * tile.xs; a bias has one value per row.
            unsafe {
                let mut a = [[zero; T]; G];
                let mut lo = [0usize; G];
                let mut hi = [0usize; G];
                for g in 0..G {
                    let yp = tile.y.add((r + g) * tile.ys);
                    if o.accumulate {
                        for (j, a) in a[g].iter_mut().enumerate() {
                            *a = $load(yp.add($lanes * j));
                        }
                    }
                    lo[g] = *w.indptr().get_unchecked(r + g) as usize;
                    hi[g] = *w.indptr().get_unchecked(r + g + 1) as usize;
                }
                let common = (0..G).map(|g| hi[g] - lo[g]).min().unwrap_or(0);
                for i in 0..common {
                    for g in 0..G {
                        let k = lo[g] + i;
                        let v = $set1(*w.values().get_unchecked(k));
                        let xp = tile.x.add(*w.indices().get_unchecked(k) as usize * tile.xs);
                        for (j, a) in a[g].iter_mut().enumerate() {
                            *a = $fmadd(v, $load(xp.add($lanes * j)), *a);
                        }
                    }
                }
                for g in 0..G {
                    for k in lo[g] + common..hi[g] {
                        let v = $set1(*w.values().get_unchecked(k));
                        let xp = tile.x.add(*w.indices().get_unchecked(k) as usize * tile.xs);
                        for (j, a) in a[g].iter_mut().enumerate() {
                            *a = $fmadd(v, $load(xp.add($lanes * j)), *a);
                        }
                    }
                    if let Some(b) = o.ep.bias {
                        let b = $set1(*b.get_unchecked(r + g));
                        a[g].iter_mut().for_each(|a| *a = $add(*a, b));
                    }
                    if o.ep.relu {
                        a[g].iter_mut().for_each(|a| *a = $max(*a, zero));
                    }
                    let yp = tile.y.add((r + g) * tile.ys);
                    for (j, a) in a[g].iter().enumerate() {
                        $store(yp.add($lanes * j), *a);
                    }
                }
            }
        }
    };
}

kernel!(
    range_avx512,
    tiles_avx512,
    rows_avx512,
    group_avx512,
    regs_for,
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
    tiles_avx2,
    rows_avx2,
    group_avx2,
    all_regs,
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
