//! Sparse weights that skip pruned connections: CSR matrices and a kernel multiplying
//! them with a batch of activations stored feature-major.
//!
//! A zeroed weight in a dense matrix costs as much as any other; here only nonzeros are
//! stored and multiplied. Layout: activations are (features, samples) row-major, so one
//! weight `w[o][c]` scales the contiguous row `x[c][..]` into `y[o][..]`; the kernel keeps
//! a tile of samples of one output in registers while it walks that output's nonzeros.
//! The SIMD width is chosen at run time (AVX-512, AVX2+FMA, or portable code).

use rayon::prelude::*;

/// A matrix in compressed sparse row form (rows = outputs, columns = inputs).
#[derive(Clone, Debug, PartialEq)]
pub struct Csr {
    pub rows: usize,
    pub cols: usize,
    /// Row `r`'s entries are `indptr[r]..indptr[r + 1]`.
    pub indptr: Vec<u32>,
    pub indices: Vec<u32>,
    pub values: Vec<f32>,
}

impl Csr {
    /// The nonzeros of a dense (rows, cols) row-major matrix.
    pub fn from_dense(rows: usize, cols: usize, w: &[f32]) -> Self {
        assert_eq!(w.len(), rows * cols, "Csr::from_dense: w must be (rows, cols)");
        let mut indptr = Vec::with_capacity(rows + 1);
        let (mut indices, mut values) = (Vec::new(), Vec::new());
        indptr.push(0);
        for r in 0..rows {
            for (c, &v) in w[r * cols..(r + 1) * cols].iter().enumerate() {
                if v != 0.0 {
                    indices.push(c as u32);
                    values.push(v);
                }
            }
            indptr.push(indices.len() as u32);
        }
        Self {
            rows,
            cols,
            indptr,
            indices,
            values,
        }
    }

    /// Number of stored nonzeros.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// nnz / (rows * cols).
    pub fn density(&self) -> f64 {
        self.nnz() as f64 / (self.rows * self.cols).max(1) as f64
    }

    /// Back to a dense (rows, cols) matrix.
    pub fn to_dense(&self) -> Vec<f32> {
        let mut w = vec![0.0; self.rows * self.cols];
        for r in 0..self.rows {
            for k in self.indptr[r] as usize..self.indptr[r + 1] as usize {
                w[r * self.cols + self.indices[k] as usize] = self.values[k];
            }
        }
        w
    }
}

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
pub fn spmm(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool) {
    spmm_bias_act(w, x, n, y, accumulate, Epilogue::default())
}

/// y (rows, n) <- epilogue(W x [+ y]): the product with its bias and ReLU applied in
/// registers, so the output is written once.
pub fn spmm_bias_act(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool, ep: Epilogue) {
    assert_eq!(x.len(), w.cols * n, "spmm: x must be (cols, n)");
    assert_eq!(y.len(), w.rows * n, "spmm: y must be (rows, n)");
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), w.rows, "spmm: one bias per output row");
    }
    if n == 0 {
        return;
    }
    if rayon::current_thread_index().is_some() {
        // Already inside a parallel task: the caller splits the work.
        // SAFETY: the whole range of y, written by this thread alone.
        unsafe { dispatch(w, x, n, y.as_mut_ptr(), 0, n, accumulate, ep) };
        return;
    }
    // Split the sample axis: every task writes its own column range of every output row.
    let tasks: Vec<usize> = (0..n).step_by(CHUNK).collect();
    let yp = SendPtr(y.as_mut_ptr());
    tasks.par_iter().for_each(|&s0| {
        let s1 = (s0 + CHUNK).min(n);
        // SAFETY: tasks cover disjoint sample ranges [s0, s1) of each row of y.
        unsafe { dispatch(w, x, n, yp.get(), s0, s1, accumulate, ep) }
    });
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: used only to hand disjoint ranges of one buffer to parallel tasks.
unsafe impl Send for SendPtr {}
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
            return simd::range_avx512(o, s0, s1);
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return simd::range_avx2(o, s0, s1);
        }
    }
    range(o, s0, s1)
}

/// The portable kernel over samples [s0, s1): a tile of samples of one output row in an
/// array the compiler keeps in registers, while it walks that row's nonzeros.
unsafe fn range(o: Operands, s0: usize, s1: usize) {
    let (w, n) = (o.w, o.n);
    let mut s = s0;
    while s < s1 {
        let len = TILE.min(s1 - s);
        for r in 0..w.rows {
            let mut tile = [0.0f32; TILE];
            let out = std::slice::from_raw_parts_mut(o.y.add(r * n + s), len);
            if o.accumulate {
                tile[..len].copy_from_slice(out);
            }
            for k in w.indptr[r] as usize..w.indptr[r + 1] as usize {
                let v = *w.values.get_unchecked(k);
                let c = *w.indices.get_unchecked(k) as usize;
                let xr = std::slice::from_raw_parts(o.x.add(c * n + s), len);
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
/// multiply-add per register; single registers, then the portable kernel, for the tail.
#[cfg(target_arch = "x86_64")]
mod simd {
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
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $range(o: Operands, s0: usize, s1: usize) {
                let mut s = s0;
                while s + $lanes * R <= s1 {
                    $rows::<R>(o, s);
                    s += $lanes * R;
                }
                while s + $lanes <= s1 {
                    $rows::<1>(o, s);
                    s += $lanes;
                }
                if s < s1 {
                    range(o, s, s1);
                }
            }

            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn $rows<const T: usize>(o: Operands, s: usize) {
                let (w, n) = (o.w, o.n);
                let zero = $zero();
                for r in 0..w.rows {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_dense_product() {
        let (rows, cols, n) = (13, 29, 1500);
        // Every third weight zero.
        let w: Vec<f32> = (0..rows * cols)
            .map(|i| {
                if i % 3 == 0 {
                    0.0
                } else {
                    ((i * 31 % 17) as f32 + 1.0) / 8.0
                }
            })
            .collect();
        let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 23) as f32 - 11.0) / 11.0).collect();
        let csr = Csr::from_dense(rows, cols, &w);
        assert_eq!(csr.to_dense(), w);
        // nnz: 2/3 of 377 rounded: 377 - ceil(377/3) = 377 - 126 = 251.
        assert_eq!(csr.nnz(), 251);
        let mut y = vec![1.0; rows * n];
        spmm(&csr, &x, n, &mut y, true);
        for r in 0..rows {
            for s in 0..n {
                let want: f32 = 1.0 + (0..cols).map(|c| w[r * cols + c] * x[c * n + s]).sum::<f32>();
                assert!(
                    (y[r * n + s] - want).abs() < 1e-4,
                    "({r},{s}) {} vs {want}",
                    y[r * n + s]
                );
            }
        }
    }

    /// A (rows, cols) matrix of varied values with every `zero_every`-th entry pruned.
    fn pruned_matrix(rows: usize, cols: usize, zero_every: usize) -> Vec<f32> {
        (0..rows * cols)
            .map(|i| {
                if i % zero_every == 1 {
                    0.0
                } else {
                    ((i * 13 % 11) as f32 - 5.0) / 4.0
                }
            })
            .collect()
    }

    /// Every tail length of the vector kernels (full tiles, single registers, portable
    /// remainders), with and without accumulation: the fused epilogue gives the
    /// same values as the sum followed by a separate bias and ReLU pass, and both match
    /// the dense product.
    #[test]
    fn fused_epilogue_matches_separate_pass_at_every_tail() {
        let (rows, cols) = (7, 19);
        let w = pruned_matrix(rows, cols, 4);
        let csr = Csr::from_dense(rows, cols, &w);
        let bias: Vec<f32> = (0..rows).map(|r| r as f32 * 0.25 - 0.75).collect();
        for n in [1, 7, 8, 15, 16, 17, 63, 64, 65, 127, 128, 129, 200, 256, 1031] {
            let x: Vec<f32> = (0..cols * n).map(|i| ((i * 5 % 19) as f32 - 9.0) / 9.0).collect();
            for accumulate in [false, true] {
                let y0: Vec<f32> = (0..rows * n).map(|i| (i % 3) as f32 - 1.0).collect();
                let mut sep = y0.clone();
                spmm(&csr, &x, n, &mut sep, accumulate);
                for (r, row) in sep.chunks_exact_mut(n).enumerate() {
                    row.iter_mut().for_each(|v| *v = (*v + bias[r]).max(0.0));
                }
                let mut fused = y0.clone();
                let ep = Epilogue {
                    bias: Some(&bias),
                    relu: true,
                };
                spmm_bias_act(&csr, &x, n, &mut fused, accumulate, ep);
                assert_eq!(fused, sep, "n = {n}, accumulate = {accumulate}");
                for r in 0..rows {
                    for s in 0..n {
                        let base = if accumulate { y0[r * n + s] } else { 0.0 };
                        let sum: f32 = (0..cols).map(|c| w[r * cols + c] * x[c * n + s]).sum();
                        let want = (base + sum + bias[r]).max(0.0);
                        assert!((fused[r * n + s] - want).abs() < 1e-4, "n {n} ({r},{s})");
                    }
                }
            }
        }
    }

    /// Each instruction set's kernel this CPU has (not only the one `spmm` dispatches to)
    /// gives the portable kernel's values to 1e-5 at every tail length.
    #[test]
    fn every_available_kernel_matches_the_portable_one() {
        type Kernel = unsafe fn(Operands, usize, usize);
        let (rows, cols) = (5, 23);
        let w = pruned_matrix(rows, cols, 3);
        let csr = Csr::from_dense(rows, cols, &w);
        let bias: Vec<f32> = (0..rows).map(|r| 0.3 - r as f32 * 0.2).collect();
        for n in [3, 8, 16, 70, 128, 129, 300] {
            let x: Vec<f32> = (0..cols * n).map(|i| ((i * 11 % 17) as f32 - 8.0) / 8.0).collect();
            let run = |kernel: Kernel| {
                let mut y: Vec<f32> = (0..rows * n).map(|i| (i % 5) as f32 * 0.1).collect();
                let ep = Epilogue {
                    bias: Some(&bias),
                    relu: true,
                };
                let o = Operands {
                    w: &csr,
                    x: x.as_ptr(),
                    n,
                    y: y.as_mut_ptr(),
                    accumulate: true,
                    ep,
                };
                // SAFETY: x and y are (cols, n) and (rows, n); the caller checked the CPU.
                unsafe { kernel(o, 0, n) };
                y
            };
            let want = run(range);
            #[cfg(target_arch = "x86_64")]
            {
                let mut kernels: Vec<(&str, Kernel)> = Vec::new();
                if std::arch::is_x86_feature_detected!("avx512f") {
                    kernels.push(("avx512", simd::range_avx512));
                }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    kernels.push(("avx2", simd::range_avx2));
                }
                for (name, k) in kernels {
                    let got = run(k);
                    for (g, w) in got.iter().zip(&want) {
                        assert!((g - w).abs() < 1e-5, "{name}, n {n}: {g} vs {w}");
                    }
                }
            }
        }
    }
}
