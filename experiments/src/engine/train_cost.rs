//! The split of a training step's wall time that `bench-train` reports, and the step's
//! arithmetic.

use nerf::{NerfConfig, StepProfile};
use serde_json::{json, Value};

/// Network floating-point operations of one training step: the dense multiply-adds of both
/// fields over every sample, times 3 for the backward pass, times 2 operations each (the
/// convention the capacity sweep's `train_macs` uses).
pub fn train_flop_per_step(cfg: &NerfConfig) -> f64 {
    let per_sample = cfg.field.macs_per_sample() as f64;
    let samples = (cfg.render.n_coarse + cfg.render.n_coarse + cfg.render.n_fine) as f64;
    2.0 * 3.0 * per_sample * samples * cfg.train.rays_per_step as f64
}

/// Seconds of wall time per stage, summed over profiled steps.
#[derive(Clone, Debug, Default)]
pub struct TrainSplit {
    steps: usize,
    wall: f64,
    products: f64,
    encoding: f64,
    elementwise: f64,
    compositing: f64,
    sampling: f64,
    optimizer: f64,
    /// The gradients' wall time, when the engine gives no finer split (dfdx).
    gradients: f64,
}

impl TrainSplit {
    /// Adds one step of `wall` seconds. The fused engine's stages are its workers' seconds,
    /// turned into wall seconds by dividing by the `threads` that ran them at once.
    pub fn add(&mut self, wall: f64, profile: Option<&StepProfile>, threads: usize) {
        self.steps += 1;
        self.wall += wall;
        let Some(p) = profile else { return };
        self.optimizer += p.optimizer;
        match &p.split {
            Some(s) => {
                let t = threads.max(1) as f64;
                self.products += s.products / t;
                self.encoding += s.encoding / t;
                self.elementwise += s.elementwise / t;
                self.compositing += s.compositing / t;
                self.sampling += s.sampling / t;
            }
            None => self.gradients += p.grads,
        }
    }

    /// The products' share of the wall time (`None` when the engine gives no split).
    pub fn share_of_products(&self) -> Option<f64> {
        (self.products > 0.0).then(|| self.products / self.wall.max(1e-12))
    }

    /// Each stage's share of the wall time, and the rest as "other" (batch drawing, weight
    /// packing, gradient sums, waiting between threads).
    pub fn shares(&self) -> Value {
        let w = self.wall.max(1e-12);
        let known = self.products
            + self.encoding
            + self.elementwise
            + self.compositing
            + self.sampling
            + self.optimizer
            + self.gradients;
        let r = |v: f64| (v / w * 1000.0).round() / 1000.0;
        let mut out = json!({
            "products": r(self.products), "encoding": r(self.encoding),
            "elementwise": r(self.elementwise), "compositing": r(self.compositing),
            "sampling": r(self.sampling), "optimizer": r(self.optimizer),
            "other": r((self.wall - known).max(0.0)), "profiled_steps": self.steps,
        });
        if self.gradients > 0.0 {
            out["gradients_unsplit"] = json!(r(self.gradients));
        }
        out
    }
}

/// The products' best rate on this machine, in GFLOP/s over all threads: every thread
/// multiplies an in-cache block of 512 samples by a `width` x `width` weight
/// ([`nerf::kernels::Kernel::gemm_nn`], the forward shape of a hidden layer) for about
/// `seconds`. The denominator of a step's "share of the product rate".
pub fn product_rate(kernel: nerf::kernels::Kernel, width: usize, seconds: f64) -> f64 {
    use rayon::prelude::*;
    let rows = 512;
    let threads = rayon::current_num_threads().max(1);
    let per_thread: Vec<(u64, f64)> = (0..threads)
        .into_par_iter()
        .map(|t| {
            let a: Vec<f32> = (0..rows * width).map(|i| ((i + t) % 17) as f32 * 0.01).collect();
            let b: Vec<f32> = (0..width * width).map(|i| (i % 13) as f32 * 0.01).collect();
            let mut c = vec![0.0f32; rows * width];
            let start = std::time::Instant::now();
            let mut reps = 0u64;
            while start.elapsed().as_secs_f64() < seconds {
                for _ in 0..8 {
                    kernel.gemm_nn(
                        rows,
                        width,
                        width,
                        &a,
                        width,
                        &b,
                        width,
                        &mut c,
                        width,
                        nerf::kernels::Epilogue::STORE,
                    );
                }
                reps += 8;
            }
            std::hint::black_box(&c);
            (reps, start.elapsed().as_secs_f64())
        })
        .collect();
    let flop = 2.0 * (rows * width * width) as f64;
    per_thread.iter().map(|(r, s)| *r as f64 * flop / s / 1e9).sum()
}
