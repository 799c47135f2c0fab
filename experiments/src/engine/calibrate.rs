//! Which storage a layer runs fastest in, measured on this CPU: a weight matrix is timed on
//! one block of samples in every form the engine's kernel allows (dense, CSR, and with the
//! bf16 kernel CSR of bf16 pairs), and the fastest is kept. Cached per kernel and
//! shape for the life of the process, so an engine built twice chooses once.
//!
//! Measured choices can differ from run to run near the break-even; the fp32 forms give the
//! same image to 1e-4 (on the bf16 kernel, dense and pairs give the same values, fp32 CSR the
//! fp32 ones), so they serve rendering and benchmarks. Scored evaluation keeps a
//! fixed density rule (the inference engine's `EVAL_SPARSE_BELOW`) so that its numbers repeat.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use nerf::kernels::Kernel;
use prune::Csr;

pub use super::weight::Form;
use super::weight::Weight;

/// How an engine stores each weight matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Storage {
    /// Sparse when its density is at most this (0: every matrix dense).
    Below(f64),
    /// In the form that was fastest on this CPU ([`fastest`]).
    Measured,
}

impl From<f64> for Storage {
    fn from(max_sparse_density: f64) -> Self {
        Self::Below(max_sparse_density)
    }
}

/// Stores `w` (out, cols) in the form `storage` gives: sparse when its density is at most
/// a bound (CSR of bf16 pairs on the bf16 kernel, fp32 CSR on the others), or the form
/// that multiplies it fastest on this CPU in blocks of `block` samples ([`fastest`]).
pub fn choose(out: usize, cols: usize, w: &[f32], storage: Storage, kernel: Kernel, block: usize) -> Weight {
    let csr = Csr::from_dense(out, cols, w);
    let form = match storage {
        Storage::Below(max_density) if csr.density() <= max_density => Form::sparse_for(kernel),
        Storage::Below(_) => Form::Dense,
        Storage::Measured => fastest(kernel, &csr, w, block),
    };
    Weight::of_form(form, out, cols, w, csr)
}

/// Interleaved timings of each form; the fastest of each is compared (the others met
/// interference).
const REPS: usize = 7;

/// (kernel, rows, cols, nonzeros, samples per block) -> the fastest form.
type Cache = Mutex<HashMap<(&'static str, usize, usize, usize, usize), Form>>;

fn cache() -> &'static Cache {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The form of `csr` (whose dense form is `dense`, rows x cols) that multiplies one block of
/// `block` samples (the engine's block) fastest among
/// [`Form::candidates`] of `kernel`, each with a bias and ReLU as the engine runs it.
/// Measured once per (kernel, shape, nonzeros, block) and cached.
pub fn fastest(kernel: Kernel, csr: &Csr, dense: &[f32], block: usize) -> Form {
    let key = (kernel.name(), csr.rows(), csr.cols(), csr.nnz(), block);
    if let Some(&hit) = cache().lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
        return hit;
    }
    let form = measure(kernel, csr, dense, block);
    cache().lock().unwrap_or_else(|e| e.into_inner()).insert(key, form);
    form
}

fn measure(kernel: Kernel, csr: &Csr, dense: &[f32], block: usize) -> Form {
    let (rows, cols, n) = (csr.rows(), csr.cols(), block);
    // Any values do: the time of a product does not depend on them.
    let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 6.0).collect();
    let bias = vec![0.1f32; rows];
    let mut y = vec![0.0f32; rows * n];
    let forms = Form::candidates(kernel);
    let weights: Vec<Weight> = forms
        .iter()
        .map(|&f| Weight::of_form(f, rows, cols, dense, csr.clone()))
        .collect();
    let run = |w: &Weight, y: &mut [f32]| w.apply(kernel, &x, n, y, false, Some((&bias, true)));
    // One warm-up of each (code and operands into cache).
    weights.iter().for_each(|w| run(w, &mut y));
    let mut best = vec![f64::INFINITY; forms.len()];
    for _ in 0..REPS {
        for (w, b) in weights.iter().zip(best.iter_mut()) {
            let t = Instant::now();
            run(w, &mut y);
            *b = b.min(t.elapsed().as_secs_f64());
        }
    }
    let i = (0..forms.len())
        .min_by(|&a, &b| best[a].total_cmp(&best[b]))
        .expect("two forms at least");
    forms[i]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two extremes cannot be mistaken on any CPU: an empty matrix skips every product,
    /// and a full one stored sparse pays an index per weight for nothing. The answer is
    /// cached (a second call does not measure again: same key, same answer).
    #[test]
    fn an_empty_matrix_goes_sparse_and_a_full_one_dense() {
        let mut kernels = vec![Kernel::detect()];
        kernels.extend(Some(Kernel::detect_bf16()).filter(|k| k.rounds_to_bf16()));
        for k in kernels {
            let (rows, cols) = (128, 128);
            let full: Vec<f32> = (0..rows * cols).map(|i| (i % 7) as f32 + 1.0).collect();
            assert_eq!(fastest(k, &Csr::from_dense(rows, cols, &full), &full, 256), Form::Dense);
            let mut empty = vec![0.0f32; rows * cols];
            empty[0] = 1.0;
            let sparse = fastest(k, &Csr::from_dense(rows, cols, &empty), &empty, 256);
            assert_ne!(sparse, Form::Dense, "{}", k.name());
            let key = (k.name(), rows, cols, 1, 256);
            assert_eq!(cache().lock().unwrap().get(&key), Some(&sparse));
        }
    }
}
