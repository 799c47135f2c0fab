//! The kernel benchmark (`bench --kernels-only`, `kernels.csv`): one layer's dense and CSR
//! products timed side by side at a sparsity, read against the roofline, and the break-even
//! density behind the per-layer dense/sparse choice.

use std::time::Instant;

use nerf::kernels::Kernel;
use prune::Csr;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::engine::timing::Timing;
use crate::engine::weight::Weight;

/// One row of `kernels.csv`: a (width x width) layer at a sparsity, on `samples` samples.
#[derive(Clone, Debug, Serialize)]
pub struct KernelRow {
    pub width: usize,
    pub sparsity: f64,
    pub samples: usize,
    pub dense_ms: f64,
    pub sparse_ms: f64,
    pub speedup: f64,
    /// The speedup nonzero multiply-adds allow: 1 / (1 - sparsity).
    pub bound: f64,
    /// Weights kept.
    pub nnz: usize,
    /// The dense kernel's rate (GFLOP/s, two per multiply-add of the whole matrix).
    pub dense_gflops: f64,
    /// The sparse kernel's useful rate (GFLOP/s over the kept weights' multiply-adds).
    pub sparse_gflops: f64,
    /// The dense product on the bf16 kernel, ms (NaN where the CPU has none).
    pub dense_bf16_ms: f64,
    /// The bf16 sparse kernel (CSR of bf16 weight pairs), ms (NaN where the CPU has none).
    pub sparse_bf16_ms: f64,
    /// dense_bf16_ms / sparse_bf16_ms: what pruning buys in bf16.
    pub speedup_bf16: f64,
    /// dense_ms / sparse_bf16_ms: pruning and bf16 together against the dense fp32 product.
    pub speedup_bf16_vs_fp32: f64,
    /// Stored weight pairs of the bf16 sparse kernel (each one `vdpbf16ps` per register of
    /// samples; nnz / pairs nonzeros per instruction).
    pub pairs: usize,
}

/// Times the dense and the sparse kernel, in fp32 and where the CPU has bf16 dot products in
/// bf16, on one random layer (weights pruned by magnitude, exactly round(s * n) of them) as
/// the engine runs it ([`Weight::apply`]): the samples in
/// blocks of [`crate::engine::infer::BLOCK`], blocks in parallel, each product on one thread
/// over its worker's reused block buffers, with its bias and ReLU. One warm-up of each, then `reps` interleaved timings of each; the
/// medians are kept.
pub fn kernel_row(width: usize, sparsity: f64, samples: usize, reps: usize) -> KernelRow {
    use rayon::prelude::*;
    let block = crate::engine::infer::BLOCK;
    let mut rng = ChaCha8Rng::seed_from_u64(width as u64);
    let mut w: Vec<f32> = (0..width * width).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let k = prune::prune_count(sparsity, w.len()).expect("sparsity in [0, 1]");
    for i in prune::smallest(&w, k) {
        w[i] = 0.0;
    }
    let bias: Vec<f32> = (0..width).map(|_| rng.gen_range(-0.1..0.1)).collect();
    let blocks = samples.div_ceil(block);
    // One worker's block input (width, block) and output, feature-major, reused from block
    // to block as the engine's workers reuse theirs: there a layer's input is the previous
    // layer's output, just written, so it is read from cache, not from memory.
    let workers = rayon::current_num_threads().clamp(1, blocks);
    let mut bufs: Vec<(Vec<f32>, Vec<f32>)> = (0..workers)
        .map(|_| {
            let x = (0..width * block).map(|_| rng.gen_range(-1.0..1.0)).collect();
            (x, vec![0.0f32; width * block])
        })
        .collect();
    let csr = Csr::from_dense(width, width, &w);
    let pairs = prune::CsrPairs::from_csr(&csr);
    let bf16 = crate::engine::timing::bf16_kernel();
    let fp32 = Kernel::detect();
    // (weight, kernel) of each timed product: dense and CSR in fp32, and where the CPU has
    // bf16 dot products the dense bf16 product and the bf16 sparse kernel.
    let dense = |w: Vec<f32>| Weight::Dense {
        out: width,
        cols: width,
        w,
    };
    let mut timed = vec![(dense(w.clone()), fp32), (Weight::Sparse(csr), fp32)];
    if let Some(k) = bf16 {
        timed.push((dense(w), k));
        timed.push((Weight::Pairs(pairs.clone()), k));
    }
    // Worker i runs blocks i, i + workers, ...: every block once.
    let run = |(weight, kernel): &(Weight, Kernel), bufs: &mut Vec<(Vec<f32>, Vec<f32>)>| {
        bufs.par_iter_mut().enumerate().for_each(|(i, (x, y))| {
            for _ in (i..blocks).step_by(workers) {
                weight.apply(*kernel, x, block, y, false, Some((&bias, true)));
            }
        })
    };
    timed.iter().for_each(|t| run(t, &mut bufs));
    let mut secs = vec![Vec::new(); timed.len()];
    for _ in 0..reps {
        for (t, s) in timed.iter().zip(secs.iter_mut()) {
            let t0 = Instant::now();
            run(t, &mut bufs);
            s.push(t0.elapsed().as_secs_f64());
        }
    }
    let ms: Vec<f64> = secs.into_iter().map(|s| Timing::of(s).median_ms).collect();
    let (d, s) = (ms[0], ms[1]);
    let (db, sb) = (
        ms.get(2).copied().unwrap_or(f64::NAN),
        ms.get(3).copied().unwrap_or(f64::NAN),
    );
    let n = blocks * block;
    let nnz = width * width - k;
    KernelRow {
        width,
        sparsity,
        samples: n,
        dense_ms: d,
        sparse_ms: s,
        speedup: d / s,
        bound: 1.0 / (1.0 - sparsity).max(1e-9),
        nnz,
        dense_gflops: super::roofline::Work::dense(width, width, n, block).flop / (d * 1e6),
        sparse_gflops: super::roofline::Work::sparse(width, nnz, n, block).flop / (s * 1e6),
        dense_bf16_ms: db,
        sparse_bf16_ms: sb,
        speedup_bf16: db / sb,
        speedup_bf16_vs_fp32: d / sb,
        pairs: pairs.stored_pairs(),
    }
}

/// The break-even as a density: the largest density d such that the sparse kernel was at
/// least as fast as the dense one at every measured sparsity >= 1 - d (so one lucky
/// measurement cannot switch a layer to sparse); 0 when it never was. Rows of one width.
pub fn break_even_density(rows: &[KernelRow]) -> f64 {
    let mut r: Vec<&KernelRow> = rows.iter().filter(|r| r.sparsity > 0.0).collect();
    r.sort_by(|a, b| b.sparsity.total_cmp(&a.sparsity));
    let mut density = 0.0;
    for row in r {
        if row.speedup < 1.0 {
            break;
        }
        density = 1.0 - row.sparsity;
    }
    density
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(s: f64, speedup: f64) -> KernelRow {
        KernelRow {
            width: 64,
            sparsity: s,
            samples: 1,
            dense_ms: speedup,
            sparse_ms: 1.0,
            speedup,
            bound: 1.0,
            nnz: 1,
            dense_gflops: 1.0,
            sparse_gflops: 1.0,
            dense_bf16_ms: f64::NAN,
            sparse_bf16_ms: f64::NAN,
            speedup_bf16: f64::NAN,
            speedup_bf16_vs_fp32: f64::NAN,
            pairs: 1,
        }
    }

    #[test]
    fn break_even_needs_every_higher_sparsity_to_win() {
        // Wins at 95, 90 and 80%, loses at 70%: sparse at density <= 0.2.
        let r = [
            row(0.0, 3.0),
            row(0.7, 0.9),
            row(0.8, 1.1),
            row(0.9, 1.5),
            row(0.95, 2.0),
            row(0.5, 1.2),
        ];
        assert!((break_even_density(&r) - 0.2).abs() < 1e-12);
        // Never wins at 95%: never sparse, whatever a noisy lower level says.
        assert_eq!(break_even_density(&[row(0.95, 0.8), row(0.5, 1.3)]), 0.0);
    }
}
