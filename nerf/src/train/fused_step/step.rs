//! The fused training step over a batch of rays: each worker takes a fixed range of rays
//! and runs the whole step on blocks of them.

use rand::Rng;
use rayon::prelude::*;

use super::clock::{Clock, Stage, StepSplit};
use super::field::Packed;
use super::workspace::Workspace;
use super::Precision;
use crate::kernels::Kernel;
use crate::model::{Model, RenderConfig};
use crate::render::composite::{composite, composite_backward};
use crate::render::renderer::{Rays, StepGrads};
use crate::render::sampling::{coarse_depths_from, fine_depths_from};

/// How the fused step runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FusedOptions {
    pub kernel: Kernel,
    pub precision: Precision,
    /// Samples per block of the fine pass (a block holds whole rays; at least one ray).
    pub block_samples: usize,
    /// Time the step's stages ([`StepSplit`]); off, no clock is read.
    pub profile: bool,
}

impl Default for FusedOptions {
    /// The fastest kernel this CPU has, fp32, blocks of about 512 fine samples, no profile.
    fn default() -> Self {
        Self {
            kernel: Kernel::detect(),
            precision: Precision::Fp32,
            block_samples: 512,
            profile: false,
        }
    }
}

/// What one worker returns: its gradients and its rays' colours.
struct Part {
    coarse: Vec<Vec<f32>>,
    fine: Vec<Vec<f32>>,
    col_c: Vec<f32>,
    col_f: Vec<f32>,
    split: StepSplit,
}

/// Forward and backward of one training batch, fused: the same loss, gradients and random
/// draws as [`crate::render::renderer::train_grads`] (to rounding), block by block. Also returns the
/// split of the workers' time when `opts.profile` is set.
#[allow(clippy::too_many_arguments)]
pub fn train_grads_fused<R: Rng>(
    model: &Model,
    rc: &RenderConfig,
    rays: &Rays,
    target: &[f32],
    near: f32,
    far: f32,
    rng: &mut R,
    opts: &FusedOptions,
) -> (StepGrads, StepSplit) {
    let n = rays.len();
    let (nc, nx) = (rc.n_coarse, rc.n_fine);
    let nf = nc + nx;
    assert_eq!(target.len(), 3 * n, "train_grads_fused: one target colour per ray");
    assert!(nc >= 2, "train_grads_fused: at least 2 coarse samples per ray");
    let mut clock = Clock::new(opts.profile);
    // The draws of the dfdx path, in its order: every coarse jitter, then every fine draw.
    let uc: Vec<f32> = (0..n * nc).map(|_| rng.gen::<f32>()).collect();
    let ux: Vec<f32> = (0..n * nx).map(|_| rng.gen::<f32>()).collect();
    let norms = rays.dir_norms();
    // The two fields' weights are prepared side by side: on one thread this serial part of
    // the step left the other idle (1.75% of an 8x256 bf16 step's samples).
    let (pc, pf) = rayon::join(
        || Packed::new(&model.coarse, opts.precision, opts.kernel),
        || Packed::new(&model.fine, opts.precision, opts.kernel),
    );
    clock.lap_other();
    let workers = rayon::current_num_threads().clamp(1, n.max(1));
    let per_block = (opts.block_samples / nf).max(1);
    let m = (3 * n) as f32;
    let parts: Vec<Part> = (0..workers)
        .into_par_iter()
        .map(|t| {
            let (r0, r1) = (t * n / workers, (t + 1) * n / workers);
            let mut clock = Clock::new(opts.profile);
            let mut wc = Workspace::new(pc.config(), per_block * nc, per_block);
            let mut wf = Workspace::new(pf.config(), per_block * nf, per_block);
            let (mut gc, mut gf) = (pc.zero_grads(), pf.zero_grads());
            let (mut col_c, mut col_f) = (vec![0.0; 3 * (r1 - r0)], vec![0.0; 3 * (r1 - r0)]);
            let mut b0 = r0;
            while b0 < r1 {
                let b1 = (b0 + per_block).min(r1);
                let k = b1 - b0;
                let (o, d) = (&rays.origins[3 * b0..3 * b1], &rays.dirs[3 * b0..3 * b1]);
                let (nrm, tgt) = (&norms[b0..b1], &target[3 * b0..3 * b1]);
                let view = unit(d, nrm);
                let z = coarse_depths_from(k, nc, near, far, Some(&uc[b0 * nc..b1 * nc]));
                let pts = positions(o, d, &z, nc);
                clock.lap(Stage::Sampling);
                pc.forward(&mut wc, &pts, &view, nc, &mut clock);
                let (col, w) = shade_and_grad(&wc, &z, nrm, nc, tgt, m, &mut clock);
                pc.backward(&mut wc, &col.1, &col.2, &mut gc, &mut clock);
                col_c[3 * (b0 - r0)..3 * (b1 - r0)].copy_from_slice(&col.0);
                let z2 = fine_depths_from(&z, &w, nc, nx, Some(&ux[b0 * nx..b1 * nx]));
                let pts = positions(o, d, &z2, nf);
                clock.lap(Stage::Sampling);
                pf.forward(&mut wf, &pts, &view, nf, &mut clock);
                let (col, _) = shade_and_grad(&wf, &z2, nrm, nf, tgt, m, &mut clock);
                pf.backward(&mut wf, &col.1, &col.2, &mut gf, &mut clock);
                col_f[3 * (b0 - r0)..3 * (b1 - r0)].copy_from_slice(&col.0);
                b0 = b1;
            }
            clock.lap_other();
            Part {
                coarse: gc.finish(),
                fine: gf.finish(),
                col_c,
                col_f,
                split: clock.split,
            }
        })
        .collect();
    clock.restart();
    let (mut coarse, mut fine) = (pc.zero_grads().finish(), pf.zero_grads().finish());
    let (mut col_c, mut col_f) = (Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
    for p in &parts {
        for (acc, g) in coarse.iter_mut().zip(&p.coarse).chain(fine.iter_mut().zip(&p.fine)) {
            acc.iter_mut().zip(g).for_each(|(a, v)| *a += v);
        }
        col_c.extend_from_slice(&p.col_c);
        col_f.extend_from_slice(&p.col_f);
    }
    let mse_c = crate::metrics::mse(&col_c, target);
    let mse_f = crate::metrics::mse(&col_f, target);
    clock.lap_other();
    let mut split = clock.split;
    parts.iter().for_each(|p| split.add(&p.split));
    (
        StepGrads {
            loss: mse_c + mse_f,
            psnr_fine: -10.0 * mse_f.log10(),
            coarse,
            fine,
        },
        split,
    )
}

/// Composites a block's rays from the field's outputs in `ws` and differentiates the MSE
/// (over the whole batch, `m` values) through the compositing. Returns ((colours (k x 3),
/// dL/dsigma (n), dL/drgb (n x 3)), weights (k x per_ray)).
#[allow(clippy::type_complexity)]
fn shade_and_grad(
    ws: &Workspace,
    z: &[f32],
    norms: &[f32],
    per_ray: usize,
    target: &[f32],
    m: f32,
    clock: &mut Clock,
) -> ((Vec<f32>, Vec<f32>, Vec<f32>), Vec<f32>) {
    let k = norms.len();
    let n = k * per_ray;
    let (sigma, rgb) = (&ws.sigma[..n], &ws.rgb[..3 * n]);
    let mut col = vec![0.0; 3 * k];
    let mut w = vec![0.0; n];
    composite(sigma, rgb, z, norms, per_ray, &mut col, &mut w);
    let grad: Vec<f32> = col.iter().zip(target).map(|(c, t)| 2.0 * (c - t) / m).collect();
    let (mut gs, mut gr) = (vec![0.0; n], vec![0.0; 3 * n]);
    composite_backward(sigma, rgb, z, norms, per_ray, &grad, &mut gs, &mut gr);
    clock.lap(Stage::Compositing);
    ((col, gs, gr), w)
}

/// Unit view directions (k x 3) of directions `d` with norms `norms`.
fn unit(d: &[f32], norms: &[f32]) -> Vec<f32> {
    d.chunks_exact(3)
        .zip(norms)
        .flat_map(|(d, &nr)| [d[0] / nr, d[1] / nr, d[2] / nr])
        .collect()
}

/// Sample positions o + t d at depths `z` (k x per_ray): (k * per_ray x 3).
fn positions(o: &[f32], d: &[f32], z: &[f32], per_ray: usize) -> Vec<f32> {
    let mut p = Vec::with_capacity(3 * z.len());
    for (r, zr) in z.chunks_exact(per_ray).enumerate() {
        let (o, d) = (&o[3 * r..3 * r + 3], &d[3 * r..3 * r + 3]);
        for &t in zr {
            p.extend_from_slice(&[o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t]);
        }
    }
    p
}
