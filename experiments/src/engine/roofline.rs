//! A roofline of this machine for the kernel benchmark: the rate the dense kernel reaches
//! (the product rate every kernel row is read against) and the memory bandwidth of a
//! stream-like copy, both measured on the run's threads; and, for one layer's product, the
//! work and traffic that put a bound on its time.

use std::time::Instant;

use rayon::prelude::*;

/// What bounds this machine's kernels, measured in this run.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Roofline {
    /// The dense kernel's best product rate among the benchmark's rows (GFLOP/s, two per
    /// multiply-add): the compute roof.
    pub gflops: f64,
    /// Bytes per second of a copy of [`COPY_BYTES`] (read and write counted), best of
    /// [`COPY_REPS`], in GB/s: the memory roof.
    pub gbs: f64,
}

/// The buffer a bandwidth measurement copies: far past the caches.
pub const COPY_BYTES: usize = 256 << 20;
/// Timed copies; the fastest is kept (the others met interference).
pub const COPY_REPS: usize = 5;

/// The copy bandwidth (GB/s) on the current rayon pool: each thread copies its share of a
/// [`COPY_BYTES`] buffer, read and written bytes counted.
pub fn copy_bandwidth() -> f64 {
    let n = COPY_BYTES / 4;
    let src: Vec<f32> = (0..n).map(|i| i as f32).collect();
    let mut dst = vec![0.0f32; n];
    let chunk = n.div_ceil(rayon::current_num_threads().max(1));
    let mut best = f64::INFINITY;
    for _ in 0..=COPY_REPS {
        let t = Instant::now();
        dst.par_chunks_mut(chunk)
            .zip(src.par_chunks(chunk))
            .for_each(|(d, s)| d.copy_from_slice(s));
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&dst);
    2.0 * COPY_BYTES as f64 / best / 1e9
}

/// One layer's product (`out` x `cols` weights with `nnz` kept, on `samples` samples in
/// blocks of `block`, fp32): its floating-point operations and the bytes it must move at
/// least from memory. The engine's activations are its workers' reused block buffers (a
/// layer's input is the previous layer's output, in cache), so what may come from memory
/// is the weights, read once per block (CSR adds a 4-byte index per weight and the row
/// pointers).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Work {
    pub flop: f64,
    pub bytes: f64,
}

impl Work {
    /// The dense product.
    pub fn dense(out: usize, cols: usize, samples: usize, block: usize) -> Self {
        Self {
            flop: 2.0 * (out * cols * samples) as f64,
            bytes: (4 * out * cols * samples.div_ceil(block.max(1))) as f64,
        }
    }

    /// The CSR product over its `nnz` weights.
    pub fn sparse(out: usize, nnz: usize, samples: usize, block: usize) -> Self {
        Self {
            flop: 2.0 * (nnz * samples) as f64,
            bytes: ((8 * nnz + 4 * (out + 1)) * samples.div_ceil(block.max(1))) as f64,
        }
    }

    /// The least time the roofline allows (seconds): compute or traffic, whichever is slower.
    pub fn bound_s(&self, roof: &Roofline) -> f64 {
        (self.flop / (roof.gflops * 1e9)).max(self.bytes / (roof.gbs * 1e9))
    }

    /// Which roof bounds it: "compute" or "memory".
    pub fn limit(&self, roof: &Roofline) -> &'static str {
        if self.flop / (roof.gflops * 1e9) >= self.bytes / (roof.gbs * 1e9) {
            "compute"
        } else {
            "memory"
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_is_the_slower_roof_and_sparse_work_scales_with_the_kept_weights() {
        let roof = Roofline {
            gflops: 100.0,
            gbs: 10.0,
        };
        let d = Work::dense(256, 256, 4096, 256);
        assert_eq!(d.flop, 2.0 * 256.0 * 256.0 * 4096.0);
        // 537 MFLOP at 100 GFLOP/s: 5.4 ms; the weights 16 times, 4.2 MB at 10 GB/s:
        // 0.42 ms: compute bound.
        assert_eq!(d.bytes, 4.0 * 65536.0 * 16.0);
        assert!((d.bound_s(&roof) - d.flop / 100e9).abs() < 1e-12);
        assert_eq!(d.limit(&roof), "compute");
        let s = Work::sparse(256, 256 * 256 / 10, 4096, 256);
        assert!((s.flop / d.flop - 0.1).abs() < 1e-3);
        // A tenth of the work, and a fifth of the bytes (value and index per weight).
        assert!((s.bytes / d.bytes - 0.2).abs() < 1e-2);
        // Blocks of one sample read the weights for every sample: memory binds.
        assert_eq!(Work::sparse(256, 6554, 4096, 1).limit(&roof), "memory");
    }
}
