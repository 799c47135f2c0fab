//! Which storage a layer runs fastest in, measured on this CPU: a weight matrix is timed on
//! one block of samples both dense and sparse, and the faster is kept. Cached per kernel and
//! shape for the life of the process, so an engine built twice chooses once.
//!
//! Measured choices can differ from run to run near the break-even; both storages give the
//! same image to 1e-4, so they serve rendering and benchmarks. Scored evaluation keeps a
//! fixed density rule ([`super::infer::EVAL_SPARSE_BELOW`]) so that its numbers repeat.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use nerf::kernels::{Epilogue, Kernel};
use prune::{spmm_bias_act, Csr};

/// How an engine stores each weight matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Storage {
    /// Sparse when its density is at most this (0: every matrix dense).
    Below(f64),
    /// Sparse where the sparse kernel was faster on this CPU ([`sparse_pays`]).
    Measured,
}

impl From<f64> for Storage {
    fn from(max_sparse_density: f64) -> Self {
        Self::Below(max_sparse_density)
    }
}

/// Interleaved timings of each storage; the fastest of each is compared (the others met
/// interference).
const REPS: usize = 7;

/// (kernel, rows, cols, nonzeros, samples per block) -> sparse was faster.
type Cache = Mutex<HashMap<(&'static str, usize, usize, usize, usize), bool>>;

fn cache() -> &'static Cache {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// Whether `csr` (whose dense form is `dense`, rows x cols) multiplies one block of `block`
/// samples (the engine's [`super::infer::BLOCK`]) faster through the CSR kernel than through
/// `kernel`'s dense product, both with a bias and ReLU as the engine runs them. Measured once
/// per (kernel, shape, nonzeros, block) and cached.
pub fn sparse_pays(kernel: Kernel, csr: &Csr, dense: &[f32], block: usize) -> bool {
    let key = (kernel.name(), csr.rows(), csr.cols(), csr.nnz(), block);
    if let Some(&hit) = cache().lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
        return hit;
    }
    let pays = measure(kernel, csr, dense, block);
    cache().lock().unwrap_or_else(|e| e.into_inner()).insert(key, pays);
    pays
}

fn measure(kernel: Kernel, csr: &Csr, dense: &[f32], block: usize) -> bool {
    let (rows, cols, n) = (csr.rows(), csr.cols(), block);
    // Any values do: the time of either product does not depend on them.
    let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 6.0).collect();
    let bias = vec![0.1f32; rows];
    let mut y = vec![0.0f32; rows * n];
    let epi = Epilogue {
        accumulate: false,
        bias: None,
        row_bias: Some(&bias),
        relu: true,
    };
    let ep = prune::Epilogue {
        bias: Some(&bias),
        relu: true,
    };
    let dense_run = |y: &mut [f32]| kernel.gemm_nn(rows, n, cols, dense, cols, &x, n, y, n, epi);
    let sparse_run = |y: &mut [f32]| spmm_bias_act(csr, &x, n, y, false, ep);
    // One warm-up of each (code and operands into cache).
    dense_run(&mut y);
    sparse_run(&mut y);
    let (mut d, mut s) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..REPS {
        let t = Instant::now();
        dense_run(&mut y);
        d = d.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        sparse_run(&mut y);
        s = s.min(t.elapsed().as_secs_f64());
    }
    s < d
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two extremes cannot be mistaken on any CPU: an empty matrix skips every product,
    /// and a full one stored sparse pays an index per weight for nothing. The answer is
    /// cached (a second call does not measure again: same key, same answer).
    #[test]
    fn an_empty_matrix_goes_sparse_and_a_full_one_dense() {
        let k = Kernel::detect();
        let (rows, cols) = (128, 128);
        let full: Vec<f32> = (0..rows * cols).map(|i| (i % 7) as f32 + 1.0).collect();
        assert!(!sparse_pays(k, &Csr::from_dense(rows, cols, &full), &full, 256));
        let mut empty = vec![0.0f32; rows * cols];
        empty[0] = 1.0;
        assert!(sparse_pays(k, &Csr::from_dense(rows, cols, &empty), &empty, 256));
        let key = (k.name(), rows, cols, 1, 256);
        assert_eq!(cache().lock().unwrap().get(&key), Some(&true));
    }
}
