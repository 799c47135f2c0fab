//! Sparse weights that skip pruned connections: CSR matrices and a kernel multiplying
//! them with a batch of activations stored feature-major.
//!
//! A zeroed weight in a dense matrix costs as much as any other; here only nonzeros are
//! stored and multiplied. Layout: activations are (features, samples) row-major, so one
//! weight `w[o][c]` scales the contiguous row `x[c][..]` into `y[o][..]`; the kernel keeps
//! a tile of samples of one output in registers while it walks that output's nonzeros, over
//! a copy of the tile's activations packed contiguous (the same sums in the same order).
//! The SIMD width is chosen at run time (AVX-512, AVX2+FMA, or portable code).

use rayon::prelude::*;

mod csr;
mod pairs;
pub use csr::{Csr, CsrError};
pub use pairs::{bf16_bits, CsrPairs};

/// Samples per register tile of the portable kernel.
const TILE: usize = 64;
/// Samples per parallel task (a multiple of every tile, fixed so results do not depend on
/// scheduling).
const CHUNK: usize = 1024;

/// What a product does to each output after its sum: add the output's bias, then clamp at
/// zero. The same bits as adding and clamping in a separate pass.
#[derive(Clone, Copy, Debug, Default)]
pub struct Epilogue<'a> {
    /// One per output row.
    pub bias: Option<&'a [f32]>,
    pub relu: bool,
}

/// y (rows, n) [+]= W x, with W sparse and x (cols, n); both feature-major, row-major.
///
/// # Panics
/// As [`spmm_bias_act`].
pub fn spmm(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool) {
    spmm_bias_act(w, x, n, y, accumulate, Epilogue::default())
}

/// y (rows, n) <- epilogue(W x [+ y]): the product with its bias and ReLU applied in
/// registers, so the output is written once.
///
/// # Panics
/// If x is not (cols, n), y is not (rows, n), or a bias does not have one value per row.
pub fn spmm_bias_act(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool, ep: Epilogue) {
    // Checked products: a wrapped cols * n equal to x.len() would let the kernel read past x.
    assert_eq!(Some(x.len()), w.cols().checked_mul(n), "spmm: x must be (cols, n)");
    assert_eq!(Some(y.len()), w.rows().checked_mul(n), "spmm: y must be (rows, n)");
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), w.rows(), "spmm: one bias per output row");
    }
    // SAFETY: x is (cols, n) and y (rows, n) (asserted above), w is a valid Csr (its
    // constructors), and each call writes only its own columns [s0, s1) of y.
    split(n, y, |y, s0, s1| unsafe {
        dispatch(w, x, n, y, s0, s1, accumulate, ep)
    });
}

/// Whether this CPU runs the bf16 sparse kernel ([`spmm_pairs_bias_act`]): AVX512-BF16.
pub fn bf16_supported() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        bf16::supported()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// y (rows, n) <- epilogue(W x [+ y]) on the bf16 kernel: W's weights as stored (bf16), x's
/// values rounded to bf16 as they are packed, every product exact and the sums in fp32; the
/// same values as the dense bf16 kernel on W's dense form.
///
/// # Panics
/// If this CPU has no AVX512-BF16 ([`bf16_supported`]), x is not (cols, n), y is not
/// (rows, n), or a bias does not have one value per row.
pub fn spmm_pairs_bias_act(w: &CsrPairs, x: &[f32], n: usize, y: &mut [f32], accumulate: bool, ep: Epilogue) {
    assert!(bf16_supported(), "spmm_pairs_bias_act: this CPU has no AVX512-BF16");
    assert_eq!(Some(x.len()), w.cols().checked_mul(n), "spmm: x must be (cols, n)");
    assert_eq!(Some(y.len()), w.rows().checked_mul(n), "spmm: y must be (rows, n)");
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), w.rows(), "spmm: one bias per output row");
    }
    #[cfg(target_arch = "x86_64")]
    split(n, y, |y, s0, s1| {
        let o = bf16::Operands {
            w,
            x: x.as_ptr(),
            n,
            y,
            accumulate,
            ep,
        };
        // SAFETY: the CPU has AVX512-BF16 (asserted above), x is (cols, n) and y (rows, n)
        // (asserted), w is a valid CsrPairs (its constructor), and each call writes only its
        // own columns [s0, s1) of y.
        unsafe { bf16::range(o, s0, s1) }
    });
}

/// Runs `f(y, s0, s1)` over the sample ranges of a product with n samples: the whole of
/// [0, n) on this thread inside a parallel task (the caller splits the work), else chunks of
/// [`CHUNK`] samples in parallel, each writing its own columns of every row of y.
fn split(n: usize, y: &mut [f32], f: impl Fn(*mut f32, usize, usize) + Sync) {
    if n == 0 {
        return;
    }
    if rayon::current_thread_index().is_some() {
        return f(y.as_mut_ptr(), 0, n);
    }
    let tasks: Vec<usize> = (0..n).step_by(CHUNK).collect();
    let yp = SendPtr(y.as_mut_ptr());
    // `for_each` returns after every task: y outlives them.
    tasks.par_iter().for_each(|&s0| f(yp.get(), s0, (s0 + CHUNK).min(n)));
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: used only to hand disjoint ranges of one buffer to parallel tasks (spmm_bias_act).
unsafe impl Send for SendPtr {}
// SAFETY: as for Send: the tasks sharing it write disjoint ranges and read none.
unsafe impl Sync for SendPtr {}
impl SendPtr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// One call's operands: W, x (cols, n) and y (rows, n), and what to do after the sum.
#[derive(Clone, Copy)]
struct Operands<'a> {
    w: &'a Csr,
    x: *const f32,
    n: usize,
    y: *mut f32,
    accumulate: bool,
    ep: Epilogue<'a>,
}

/// Runs the fastest kernel this CPU has over samples [s0, s1).
///
/// # Safety
/// x is (w.cols, n); y points to (w.rows, n) values that no one else reads or writes in
/// columns [s0, s1) during the call; s0 <= s1 <= n; a bias has w.rows values.
#[allow(clippy::too_many_arguments)]
unsafe fn dispatch(w: &Csr, x: &[f32], n: usize, y: *mut f32, s0: usize, s1: usize, acc: bool, ep: Epilogue) {
    let o = Operands {
        w,
        x: x.as_ptr(),
        n,
        y,
        accumulate: acc,
        ep,
    };
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the caller's contract, and the CPU has AVX-512F, the one feature
            // `range_avx512` is compiled for.
            return unsafe { simd::range_avx512(o, s0, s1) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the caller's contract, and the CPU has AVX2 and FMA, the features
            // `range_avx2` is compiled for.
            return unsafe { simd::range_avx2(o, s0, s1) };
        }
    }
    // SAFETY: the caller's contract.
    unsafe { range(o, s0, s1) }
}

/// The portable kernel over samples [s0, s1): a tile of samples of one output row in an
/// array the compiler keeps in registers, while it walks that row's nonzeros.
///
/// # Safety
/// As [`dispatch`], for `o`'s operands.
unsafe fn range(o: Operands, s0: usize, s1: usize) {
    let (w, n) = (o.w, o.n);
    let mut s = s0;
    while s < s1 {
        let len = TILE.min(s1 - s);
        for r in 0..w.rows() {
            let mut tile = [0.0f32; TILE];
            // SAFETY: r < rows and s + len <= s1 <= n, so y[r * n + s..][..len] lies in y's
            // (rows, n) values, in the columns this call alone touches.
            let out = unsafe { std::slice::from_raw_parts_mut(o.y.add(r * n + s), len) };
            if o.accumulate {
                tile[..len].copy_from_slice(out);
            }
            for k in w.indptr()[r] as usize..w.indptr()[r + 1] as usize {
                // SAFETY: a valid Csr's offsets are at most nnz = values.len() = indices.len(),
                // and its column indices are below cols, so x[c * n + s..][..len] lies in x.
                let (v, xr) = unsafe {
                    let v = *w.values().get_unchecked(k);
                    let c = *w.indices().get_unchecked(k) as usize;
                    (v, std::slice::from_raw_parts(o.x.add(c * n + s), len))
                };
                for j in 0..len {
                    tile[j] += v * xr[j];
                }
            }
            let b = o.ep.bias.map_or(0.0, |b| b[r]);
            for (t, v) in out.iter_mut().zip(&tile) {
                let z = if o.ep.bias.is_some() { v + b } else { *v };
                *t = if o.ep.relu { z.max(0.0) } else { z };
            }
        }
        s += len;
    }
}

/// The x86 kernels: explicit vector accumulators, one row's tile of samples in registers
/// (128 samples in 8 zmm, or 64 in 8 ymm), each nonzero one broadcast and a fused
/// multiply-add per register, the tile's activations packed contiguous first so that they
/// stay in cache while the rows are walked; single registers, then the portable kernel,
/// for the tail.
/// Every load and store is a full, unmasked vector inside [s0, s1).
#[cfg(target_arch = "x86_64")]
mod simd;

/// The bf16 kernel on AVX512-BF16: [`CsrPairs`] weights, activations packed as bf16 pairs.
#[cfg(target_arch = "x86_64")]
mod bf16;

#[cfg(test)]
mod tests;
