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

/// Samples per register tile.
const TILE: usize = 64;
/// Samples per parallel task (a multiple of TILE, fixed so results do not depend on
/// scheduling).
const CHUNK: usize = 1024;

/// y (rows, n) [+]= W x, with W sparse and x (cols, n); both feature-major, row-major.
pub fn spmm(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool) {
    assert_eq!(x.len(), w.cols * n, "spmm: x must be (cols, n)");
    assert_eq!(y.len(), w.rows * n, "spmm: y must be (rows, n)");
    if n == 0 {
        return;
    }
    if rayon::current_thread_index().is_some() {
        // Already inside a parallel task: the caller splits the work.
        // SAFETY: the whole range of y, written by this thread alone.
        unsafe { dispatch(w, x, n, y.as_mut_ptr(), 0, n, accumulate) };
        return;
    }
    // Split the sample axis: every task writes its own column range of every output row.
    let tasks: Vec<usize> = (0..n).step_by(CHUNK).collect();
    let yp = SendPtr(y.as_mut_ptr());
    tasks.par_iter().for_each(|&s0| {
        let s1 = (s0 + CHUNK).min(n);
        // SAFETY: tasks cover disjoint sample ranges [s0, s1) of each row of y.
        unsafe { dispatch(w, x, n, yp.get(), s0, s1, accumulate) }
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

unsafe fn dispatch(w: &Csr, x: &[f32], n: usize, y: *mut f32, s0: usize, s1: usize, acc: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return range_avx512(w, x, n, y, s0, s1, acc);
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return range_avx2(w, x, n, y, s0, s1, acc);
        }
    }
    range(w, x, n, y, s0, s1, acc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn range_avx512(w: &Csr, x: &[f32], n: usize, y: *mut f32, s0: usize, s1: usize, acc: bool) {
    range(w, x, n, y, s0, s1, acc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn range_avx2(w: &Csr, x: &[f32], n: usize, y: *mut f32, s0: usize, s1: usize, acc: bool) {
    range(w, x, n, y, s0, s1, acc)
}

/// The kernel over samples [s0, s1); inlined into each target-feature wrapper so the
/// fixed-size tile loops vectorise at that width.
#[inline(always)]
unsafe fn range(w: &Csr, x: &[f32], n: usize, y: *mut f32, s0: usize, s1: usize, accumulate: bool) {
    let mut s = s0;
    while s < s1 {
        let len = TILE.min(s1 - s);
        for r in 0..w.rows {
            let mut tile = [0.0f32; TILE];
            let out = std::slice::from_raw_parts_mut(y.add(r * n + s), len);
            if accumulate {
                tile[..len].copy_from_slice(out);
            }
            for k in w.indptr[r] as usize..w.indptr[r + 1] as usize {
                let v = *w.values.get_unchecked(k);
                let c = *w.indices.get_unchecked(k) as usize;
                let xr = x.get_unchecked(c * n + s..c * n + s + len);
                if len == TILE {
                    for j in 0..TILE {
                        tile[j] += v * xr[j];
                    }
                } else {
                    for j in 0..len {
                        tile[j] += v * xr[j];
                    }
                }
            }
            out.copy_from_slice(&tile[..len]);
        }
        s += len;
    }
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
}
