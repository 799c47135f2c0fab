//! Hierarchical rendering of ray batches: coarse field at coarse depths, importance
//! sampling, fine field at coarse + fine depths, compositing. Also the training step's
//! gradient, pushed through dfdx as a vector-Jacobian product.

use dfdx::prelude::*;
use rand::Rng;

use crate::field::encoding::{encode_into, encoded_dim};
use crate::field::reference_layer::Node;
use crate::field::{forward, to_tensors, DfTensor, FieldConfig, Weights};
use crate::model::{Model, RenderConfig};
use crate::render::composite::{composite, composite_backward};
use crate::render::sampling::{coarse_depths, fine_depths};

/// A batch of rays. origins, dirs: (n, 3); dirs need not be unit length.
#[derive(Clone, Debug, Default)]
pub struct Rays {
    pub origins: Vec<f32>,
    pub dirs: Vec<f32>,
}

impl Rays {
    /// Number of rays.
    pub fn len(&self) -> usize {
        self.origins.len() / 3
    }
    /// True when there is no ray.
    pub fn is_empty(&self) -> bool {
        self.origins.is_empty()
    }
    /// |d| per ray, (n).
    pub fn dir_norms(&self) -> Vec<f32> {
        self.dirs
            .chunks_exact(3)
            .map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
            .collect()
    }
}

/// The samples of a ray batch at depths `z` (n_rays, n): positions (n_rays * n, 3) and the
/// unit view direction of each ray (n_rays, 3).
pub fn sample_points(rays: &Rays, z: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    use rayon::prelude::*;
    let n_rays = rays.len();
    let (mut pts, mut vd) = (vec![0.0; n_rays * n * 3], vec![0.0; n_rays * 3]);
    pts.par_chunks_mut(3 * n.max(1))
        .zip(vd.par_chunks_mut(3))
        .enumerate()
        .with_min_len(RAY_GROUP)
        .for_each(|(r, (p, v))| {
            let (o, d) = (&rays.origins[3 * r..3 * r + 3], &rays.dirs[3 * r..3 * r + 3]);
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            for (q, &t) in p.chunks_exact_mut(3).zip(&z[r * n..(r + 1) * n]) {
                for k in 0..3 {
                    q[k] = o[k] + d[k] * t;
                }
            }
            for k in 0..3 {
                v[k] = d[k] / norm;
            }
        });
    (pts, vd)
}

/// Rays per parallel task of the per-ray stages (sample positions, importance sampling,
/// compositing); each ray's result depends on that ray alone, so the split changes nothing.
const RAY_GROUP: usize = 256;

/// Encoded network inputs of samples: x (n_rays * per_ray, 63) from positions `pts`, and
/// d (n_rays * per_ray, 27) from the rays' unit view directions `view` (n_rays, 3).
pub fn encode_points(cfg: &FieldConfig, pts: &[f32], view: &[f32], per_ray: usize) -> (Vec<f32>, Vec<f32>) {
    let (dx, dd) = (encoded_dim(cfg.pos_freqs), encoded_dim(cfg.dir_freqs));
    let n = pts.len() / 3;
    let mut x = vec![0.0; n * dx];
    encode_chunks(pts, cfg.pos_freqs, &mut x);
    // The view direction is the same at every sample of a ray: encode it once per ray.
    let per_ray_enc = crate::field::encoding::encode(view, cfg.dir_freqs);
    let mut v = Vec::with_capacity(n * dd);
    for e in per_ray_enc.chunks_exact(dd) {
        for _ in 0..per_ray {
            v.extend_from_slice(e);
        }
    }
    (x, v)
}

/// Encoded network inputs for every sample: x (n_rays * n, 63), d (n_rays * n, 27).
pub fn encode_samples(cfg: &FieldConfig, rays: &Rays, z: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    let (pts, vd) = sample_points(rays, z, n);
    encode_points(cfg, &pts, &vd, n)
}

fn encode_chunks(pts: &[f32], freqs: usize, out: &mut [f32]) {
    use rayon::prelude::*;
    let d = encoded_dim(freqs);
    const ROWS: usize = 2048;
    pts.par_chunks(3 * ROWS)
        .zip(out.par_chunks_mut(d * ROWS))
        .for_each(|(p, o)| encode_into(p, freqs, o));
}

/// The colours of a ray batch from both networks. coarse, fine: (n_rays, 3).
#[derive(Clone, Debug, Default)]
pub struct Rendered {
    pub coarse: Vec<f32>,
    pub fine: Vec<f32>,
}

/// Anything that evaluates a field on encoded samples: dfdx's forward here, other
/// inference paths (sparse, compacted) elsewhere.
pub trait FieldEval {
    /// The field's shape (its encodings fix the input widths).
    fn config(&self) -> &FieldConfig;
    /// x: (n, 63), d: (n, 27) row-major -> (sigma (n), rgb (n, 3)).
    fn eval(&self, x: Vec<f32>, d: Vec<f32>) -> (Vec<f32>, Vec<f32>);
    /// The field at raw samples: positions `pts` (n_rays * per_ray, 3), each ray's unit view
    /// direction `view` (n_rays, 3) -> (sigma (n), rgb (n, 3)). The default encodes (as
    /// training does) and calls [`FieldEval::eval`]; an engine may encode block by block
    /// instead, and must return the same values.
    fn eval_points(&self, pts: &[f32], view: &[f32], per_ray: usize) -> (Vec<f32>, Vec<f32>) {
        let (x, d) = encode_points(self.config(), pts, view, per_ray);
        self.eval(x, d)
    }
}

/// A field's parameters uploaded to dfdx, evaluated by the training-time forward pass.
pub struct DfField {
    dev: Cpu,
    config: FieldConfig,
    tensors: Vec<DfTensor>,
}

impl DfField {
    /// Uploads `field`'s parameters.
    pub fn new(dev: &Cpu, field: &crate::field::Field) -> Self {
        Self {
            dev: dev.clone(),
            config: field.config,
            tensors: to_tensors(dev, field),
        }
    }
}

impl FieldEval for DfField {
    fn config(&self) -> &FieldConfig {
        &self.config
    }
    fn eval(&self, x: Vec<f32>, d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
        crate::field::eval(&self.dev, &self.config, &self.tensors, x, d)
    }
}

/// Renders rays without gradients, with evenly spaced coarse depths and deterministic
/// importance sampling (evaluation mode).
pub fn render_eval(
    coarse: &dyn FieldEval,
    fine: &dyn FieldEval,
    rc: &RenderConfig,
    rays: &Rays,
    near: f32,
    far: f32,
) -> Rendered {
    let n = rays.len();
    let norms = rays.dir_norms();
    let (nc, nf) = (rc.n_coarse, rc.n_coarse + rc.n_fine);
    let z = coarse_depths::<rand::rngs::ThreadRng>(n, nc, near, far, None);
    let (coarse_rgb, w) = shade(coarse, rays, &z, nc, &norms);
    // Deterministic (no random draws), so groups of rays can be sampled in parallel.
    let z2: Vec<f32> = {
        use rayon::prelude::*;
        z.par_chunks(nc * RAY_GROUP)
            .zip(w.par_chunks(nc * RAY_GROUP))
            .flat_map_iter(|(zg, wg)| fine_depths::<rand::rngs::ThreadRng>(zg, wg, nc, rc.n_fine, None))
            .collect()
    };
    let (fine_rgb, _) = shade(fine, rays, &z2, nf, &norms);
    Rendered {
        coarse: coarse_rgb,
        fine: fine_rgb,
    }
}

/// One field at depths `z` (n_rays, n), composited: (colours (n_rays, 3), weights (n_rays, n)).
fn shade(field: &dyn FieldEval, rays: &Rays, z: &[f32], n: usize, norms: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (pts, view) = sample_points(rays, z, n);
    let (sigma, rgb) = field.eval_points(&pts, &view, n);
    use rayon::prelude::*;
    let mut color = vec![0.0; 3 * rays.len()];
    let mut w = vec![0.0; rays.len() * n];
    color
        .par_chunks_mut(3 * RAY_GROUP)
        .zip(w.par_chunks_mut(n * RAY_GROUP))
        .enumerate()
        .for_each(|(g, (col, wg))| {
            let (r0, r1) = (g * RAY_GROUP, g * RAY_GROUP + col.len() / 3);
            let (s, c) = (&sigma[r0 * n..r1 * n], &rgb[3 * r0 * n..3 * r1 * n]);
            composite(s, c, &z[r0 * n..r1 * n], &norms[r0..r1], n, col, wg);
        });
    (color, w)
}

/// Renders any number of rays in chunks of `rc.chunk` with the given evaluators.
pub fn render_rays_with(
    coarse: &dyn FieldEval,
    fine: &dyn FieldEval,
    rc: &RenderConfig,
    rays: &Rays,
    near: f32,
    far: f32,
) -> Rendered {
    let mut out = Rendered::default();
    let chunk = rc.chunk.max(1);
    for start in (0..rays.len()).step_by(chunk) {
        let end = (start + chunk).min(rays.len());
        let part = Rays {
            origins: rays.origins[3 * start..3 * end].to_vec(),
            dirs: rays.dirs[3 * start..3 * end].to_vec(),
        };
        let r = render_eval(coarse, fine, rc, &part, near, far);
        out.coarse.extend(r.coarse);
        out.fine.extend(r.fine);
    }
    out
}

/// Renders rays with the model's training-time (dfdx) forward pass.
pub fn render_rays(dev: &Cpu, model: &Model, rc: &RenderConfig, rays: &Rays, near: f32, far: f32) -> Rendered {
    render_rays_with(
        &DfField::new(dev, &model.coarse),
        &DfField::new(dev, &model.fine),
        rc,
        rays,
        near,
        far,
    )
}

/// Loss and gradients of one training batch.
#[derive(Clone, Debug)]
pub struct StepGrads {
    /// coarse MSE + fine MSE.
    pub loss: f32,
    /// PSNR of the fine colours on the batch.
    pub psnr_fine: f32,
    /// One gradient per parameter tensor of each field, in layout order.
    pub coarse: Vec<Vec<f32>>,
    pub fine: Vec<Vec<f32>>,
}

type Traced = Node<OwnedTape<f32, Cpu>>;

fn traced_field(dev: &Cpu, cfg: &FieldConfig, tensors: &[DfTensor], x: Vec<f32>, d: Vec<f32>) -> (Traced, Traced) {
    let n = x.len() / encoded_dim(cfg.pos_freqs);
    let xt = Node::new(dev, x, (n, encoded_dim(cfg.pos_freqs)));
    let dt = Node::new(dev, d, (n, encoded_dim(cfg.dir_freqs)));
    let out = forward(cfg, Weights::<OwnedTape<f32, Cpu>>::new(tensors), &xt, &dt);
    (out.sigma, out.rgb)
}

/// Forward and backward of one training batch: loss = MSE(coarse) + MSE(fine).
///
/// The fields run in dfdx with a tape; compositing and its exact backward are pure Rust
/// ([`composite_backward`]); dL/d(sigma, rgb) re-enters dfdx as the weights of the scalar
/// `sum(sigma * g_sigma) + sum(rgb * g_rgb)`, whose backward is the vector-Jacobian product.
/// target: (n_rays, 3).
#[allow(clippy::too_many_arguments)]
pub fn train_grads<R: Rng>(
    dev: &Cpu,
    model: &Model,
    rc: &RenderConfig,
    rays: &Rays,
    target: &[f32],
    near: f32,
    far: f32,
    rng: &mut R,
) -> StepGrads {
    let n = rays.len();
    let norms = rays.dir_norms();
    let (nc, nf) = (rc.n_coarse, rc.n_coarse + rc.n_fine);
    let (tc, tf) = (to_tensors(dev, &model.coarse), to_tensors(dev, &model.fine));

    let z = coarse_depths(n, nc, near, far, Some(&mut *rng));
    let (x, d) = encode_samples(&model.coarse.config, rays, &z, nc);
    let (sig_c, rgb_c) = traced_field(dev, &model.coarse.config, &tc, x, d);
    let (s_c, c_c) = (sig_c.buf.as_slice(), rgb_c.buf.as_slice());
    let mut col_c = vec![0.0; 3 * n];
    let mut w_c = vec![0.0; n * nc];
    composite(s_c, c_c, &z, &norms, nc, &mut col_c, &mut w_c);

    let z2 = fine_depths(&z, &w_c, nc, rc.n_fine, Some(&mut *rng));
    let (x, d) = encode_samples(&model.fine.config, rays, &z2, nf);
    let (sig_f, rgb_f) = traced_field(dev, &model.fine.config, &tf, x, d);
    let (s_f, c_f) = (sig_f.buf.as_slice(), rgb_f.buf.as_slice());
    let mut col_f = vec![0.0; 3 * n];
    let mut w_f = vec![0.0; n * nf];
    composite(s_f, c_f, &z2, &norms, nf, &mut col_f, &mut w_f);

    let m = (3 * n) as f32;
    let grad_of = |col: &[f32]| -> Vec<f32> { col.iter().zip(target).map(|(c, t)| 2.0 * (c - t) / m).collect() };
    let mse_c = crate::metrics::mse(&col_c, target);
    let mse_f = crate::metrics::mse(&col_f, target);

    let vjp = |s: &[f32], c: &[f32], zz: &[f32], k: usize, col: &[f32]| {
        let (mut gs, mut gr) = (vec![0.0; n * k], vec![0.0; n * k * 3]);
        composite_backward(s, c, zz, &norms, k, &grad_of(col), &mut gs, &mut gr);
        (dev.tensor_from_vec(gs, (n * k, 1)), dev.tensor_from_vec(gr, (n * k, 3)))
    };
    let (gs_c, gr_c) = vjp(s_c, c_c, &z, nc, &col_c);
    let (gs_f, gr_f) = vjp(s_f, c_f, &z2, nf, &col_f);
    let scalar = (sig_c.t * gs_c).sum::<(), _>()
        + (rgb_c.t * gr_c).sum::<(), _>()
        + (sig_f.t * gs_f).sum::<(), _>()
        + (rgb_f.t * gr_f).sum::<(), _>();
    let grads = scalar.backward();
    let collect = |ts: &[DfTensor]| -> Vec<Vec<f32>> {
        ts.iter()
            .map(|t| match t {
                DfTensor::W(w) => grads.get(&w.t).as_vec(),
                DfTensor::B(b) => grads.get(&b.t).as_vec(),
            })
            .collect()
    };
    StepGrads {
        loss: mse_c + mse_f,
        psnr_fine: -10.0 * mse_f.log10(),
        coarse: collect(&tc),
        fine: collect(&tf),
    }
}
