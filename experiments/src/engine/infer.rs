//! A fast inference path for trained, possibly pruned fields: every layer dense or sparse
//! (CSR, skipping pruned weights) by a density rule or by a measurement on this CPU, activations
//! feature-major, samples processed in cache-sized blocks in parallel.
//!
//! It implements `nerf`'s [`FieldEval`], so the same renderer draws images with it; a test
//! pins its images to the training-time (dfdx) forward pass.

use nerf::field::layers::Input;
use nerf::field::reference_layer::Act;
use nerf::field::transpose::transpose;
use nerf::kernels::Kernel;
use nerf::render::renderer::FieldEval;
use nerf::{EvalResult, Field, FieldConfig, Model, RenderConfig, Scene};
use rayon::prelude::*;

use super::calibrate::{self, Storage};
use super::weight::Weight;

/// Where a layer's input comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// gamma(position), (63, n).
    X,
    /// gamma(direction), (27, n).
    D,
    /// The output of an earlier op.
    Op(usize),
}

/// One layer: `act(sum_k W_k in_k + b)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Op {
    pub out: usize,
    pub inputs: Vec<(Source, Weight)>,
    pub bias: Vec<f32>,
    pub act: Act,
}

/// A field ready for fast inference.
#[derive(Clone, Debug, PartialEq)]
pub struct Engine {
    pub config: FieldConfig,
    pub ops: Vec<Op>,
    /// Ops whose outputs are sigma (1, n) and rgb (3, n).
    pub sigma: usize,
    pub rgb: usize,
    /// What the dense layers run on: this CPU's fastest fp32 kernel ([`Kernel::detect`])
    /// unless [`Engine::with_kernel`] picks another.
    pub kernel: Kernel,
}

/// Layers at most this dense are evaluated with the sparse kernel. The register-tiled
/// kernel breaks even at 60% sparsity for 64-wide layers and 70% for 256-wide ones, and is
/// 1.48x / 1.10x faster than dense at 70% (docs/results-bench-2026-12-15b/kernels.csv), so
/// layers pruned to 70% and more go sparse; either way the image matches the dense forward
/// to 1e-4.
pub const EVAL_SPARSE_BELOW: f64 = 0.3;

/// [`nerf::evaluate`] through the engine: each field compacted (dead neurons removed), its
/// layers sparse at most [`EVAL_SPARSE_BELOW`] dense. The same scores as the training-time
/// forward pass (to 1e-4 per pixel), in about half the time.
pub fn evaluate(
    model: &Model,
    rc: &RenderConfig,
    scene: &Scene,
    max_views: Option<usize>,
    progress: bool,
) -> (EvalResult, Vec<Vec<f32>>) {
    let (coarse, fine) = (
        Engine::compacted(&model.coarse, EVAL_SPARSE_BELOW),
        Engine::compacted(&model.fine, EVAL_SPARSE_BELOW),
    );
    nerf::eval::evaluate_with(&coarse, &fine, rc, scene, max_views, progress)
}

/// Finds a tensor by name: (shape, row-major values).
type Lookup<'a> = dyn Fn(&str) -> (&'a [usize], &'a [f32]) + 'a;

/// Samples per block: small enough that a block's activations stay in cache (a 64-wide
/// layer's output is 64 KB), large enough for the register-blocked products.
pub const BLOCK: usize = 256;

impl Engine {
    /// Builds the engine of a field on this CPU's fastest fp32 kernel; each weight matrix is
    /// stored sparse by `storage`: a density bound (an `f64`; 0 keeps everything dense) or
    /// [`Storage::Measured`].
    pub fn from_field(field: &Field, storage: impl Into<Storage>) -> Self {
        Self::from_field_on(field, storage, Kernel::detect())
    }

    /// [`Engine::from_field`] on `kernel`, each matrix's storage chosen for it (on the bf16
    /// kernel, sparse layers are pairs of bf16 weights on the bf16 sparse kernel).
    ///
    /// # Panics
    /// If this CPU does not have `kernel`.
    pub fn from_field_on(field: &Field, storage: impl Into<Storage>, kernel: Kernel) -> Self {
        let get = |name: &str| -> (&[usize], &[f32]) {
            let t = field.params.get(name).unwrap_or_else(|| panic!("field has no {name}"));
            (&t.shape, &t.data)
        };
        Self::from_tensors(field.config, &get, storage.into(), kernel)
    }

    /// The engine of a field with its dead neurons removed (`structured::compact`): smaller
    /// dense (or sparse) layers that compute the same field. A field without dead neurons
    /// gives the same engine as [`Engine::from_field`].
    pub fn compacted(field: &Field, storage: impl Into<Storage>) -> Self {
        Self::compacted_on(field, storage, Kernel::detect())
    }

    /// [`Engine::compacted`] on `kernel`, as [`Engine::from_field_on`].
    ///
    /// # Panics
    /// If this CPU does not have `kernel`.
    pub fn compacted_on(field: &Field, storage: impl Into<Storage>, kernel: Kernel) -> Self {
        let tensors = crate::bridge::structured::compact(field).expect("a field's own structure fits it");
        let tensors = &tensors;
        let get = |name: &str| -> (&[usize], &[f32]) {
            let t = tensors
                .iter()
                .find(|t| t.name == name)
                .unwrap_or_else(|| panic!("no {name}"));
            (&t.shape, &t.data)
        };
        Self::from_tensors(field.config, &get, storage.into(), kernel)
    }

    /// Builds the engine from tensors named as in `FieldConfig::layout`, of any widths that
    /// chain (each layer's width is its bias's length).
    fn from_tensors<'a>(cfg: FieldConfig, get: &Lookup<'a>, storage: Storage, kernel: Kernel) -> Self {
        assert!(
            kernel.supported(),
            "kernel {} is not supported by this CPU",
            kernel.name()
        );
        let w = |name: &str| {
            let (shape, data) = get(name);
            calibrate::choose(shape[0], shape[1], data, storage, kernel, BLOCK)
        };
        let b = |name: &str| get(name).1.to_vec();
        let op = |inputs: Vec<(Source, Weight)>, bias: Vec<f32>, act: Act| Op {
            out: bias.len(),
            inputs,
            bias,
            act,
        };
        let layers = cfg.layers();
        let ops = layers
            .layers
            .iter()
            .map(|l| {
                let inputs = l
                    .blocks
                    .iter()
                    .map(|blk| {
                        let source = match blk.input {
                            Input::Position => Source::X,
                            Input::Direction => Source::D,
                            Input::Layer(j) => Source::Op(j),
                        };
                        (source, w(&blk.weight))
                    })
                    .collect();
                op(inputs, b(&l.bias), l.act)
            })
            .collect();
        Self {
            config: cfg,
            sigma: layers.sigma,
            rgb: layers.rgb,
            ops,
            kernel,
        }
    }

    /// The same engine with its dense layers on `kernel`: an fp32 one, or the bf16 kernel
    /// ([`Kernel::available_bf16`]), which rounds weights and activations to bf16 in its
    /// products (fp32 sums, biases and activations). Its sparse layers stay as they were
    /// built; [`Engine::from_field_on`] chooses them for a kernel.
    ///
    /// # Panics
    /// If this CPU does not have `kernel`.
    pub fn with_kernel(self, kernel: Kernel) -> Self {
        assert!(
            kernel.supported(),
            "kernel {} is not supported by this CPU",
            kernel.name()
        );
        Self { kernel, ..self }
    }

    /// Multiply-adds per sample actually performed.
    pub fn macs_per_sample(&self) -> usize {
        self.ops
            .iter()
            .flat_map(|o| o.inputs.iter())
            .map(|(_, w)| w.macs())
            .sum()
    }

    /// How many weight matrices are stored sparse (CSR or pairs), of how many.
    pub fn sparse_layers(&self) -> (usize, usize) {
        let all: Vec<&Weight> = self.ops.iter().flat_map(|o| o.inputs.iter().map(|(_, w)| w)).collect();
        (
            all.iter().filter(|w| !matches!(w, Weight::Dense { .. })).count(),
            all.len(),
        )
    }

    /// The forms of its weight matrices, counted: "3 dense + 6 CSR + 1 pairs" (forms it has
    /// none of left out).
    pub fn forms(&self) -> String {
        let all: Vec<&Weight> = self.ops.iter().flat_map(|o| o.inputs.iter().map(|(_, w)| w)).collect();
        let count = |f: fn(&Weight) -> bool| all.iter().filter(|w| f(w)).count();
        let counts = [
            (count(|w| matches!(w, Weight::Dense { .. })), "dense"),
            (count(|w| matches!(w, Weight::Sparse(_))), "CSR"),
            (count(|w| matches!(w, Weight::Pairs(_))), "pairs"),
        ];
        let parts: Vec<String> = counts
            .iter()
            .filter(|(n, _)| *n > 0)
            .map(|(n, name)| format!("{n} {name}"))
            .collect();
        parts.join(" + ")
    }

    /// Runs one block of `n` samples into `outs` (one buffer per op, reused across blocks:
    /// every product overwrites its output, so nothing is zeroed). x: (dx, n), d: (dd, n)
    /// feature-major; afterwards `outs[self.sigma]` holds sigma (1, n), `outs[self.rgb]` rgb
    /// (3, n).
    fn run_block(&self, x: &[f32], d: &[f32], n: usize, outs: &mut Vec<Vec<f32>>) {
        outs.resize_with(self.ops.len(), Vec::new);
        for (i, op) in self.ops.iter().enumerate() {
            let (done, rest) = outs.split_at_mut(i);
            let y = &mut rest[0];
            y.resize(op.out * n, 0.0);
            if op.inputs.is_empty() {
                // Nothing feeds it (every input removed): the layer is its bias.
                y.fill(0.0);
            }
            let last = op.inputs.len().saturating_sub(1);
            let mut fused = false;
            for (k, (src, w)) in op.inputs.iter().enumerate() {
                let input: &[f32] = match src {
                    Source::X => x,
                    Source::D => d,
                    Source::Op(j) => &done[*j][..w.cols() * n],
                };
                debug_assert_eq!(input.len(), w.cols() * n);
                // The last product adds the bias and applies ReLU in registers (a sigmoid
                // gets a pass of its own).
                let tail = (k == last && matches!(op.act, Act::Relu | Act::Identity))
                    .then(|| (&op.bias[..], op.act == Act::Relu));
                w.apply(self.kernel, input, n, y, k > 0, tail);
                fused |= tail.is_some();
            }
            if !fused {
                bias_act(y, n, &op.bias, op.act);
            }
        }
    }

    /// Copies a finished block's sigma and rgb (feature-major) into row-major outputs.
    fn write_block(&self, outs: &[Vec<f32>], n: usize, sigma: &mut [f32], rgb: &mut [f32]) {
        sigma.copy_from_slice(&outs[self.sigma][..n]);
        let c = &outs[self.rgb];
        for (j, px) in rgb.chunks_exact_mut(3).enumerate() {
            for (k, v) in px.iter_mut().enumerate() {
                *v = c[k * n + j];
            }
        }
    }
}

impl Engine {
    /// Widths of the position and direction encodings.
    fn input_dims(&self) -> (usize, usize) {
        (
            nerf::field::encoding::encoded_dim(self.config.pos_freqs),
            nerf::field::encoding::encoded_dim(self.config.dir_freqs),
        )
    }

    /// Runs `n` samples in blocks of [`BLOCK`], in parallel: `inputs(scratch, first, len)`
    /// fills a block's feature-major `x` and `d`. Returns (sigma (n), rgb (n, 3)).
    fn run_blocks(&self, n: usize, inputs: impl Fn(&mut Scratch, usize, usize) + Sync) -> (Vec<f32>, Vec<f32>) {
        let (mut sigma, mut rgb) = (vec![0.0; n], vec![0.0; 3 * n]);
        sigma
            .par_chunks_mut(BLOCK)
            .zip(rgb.par_chunks_mut(3 * BLOCK))
            .enumerate()
            .for_each_init(Scratch::default, |s, (b, (so, co))| {
                let m = so.len();
                inputs(s, b * BLOCK, m);
                let (x, d, outs) = (&s.x, &s.d, &mut s.outs);
                self.run_block(x, d, m, outs);
                self.write_block(outs, m, so, co);
            });
        (sigma, rgb)
    }
}

/// y (rows, n) <- act(y + bias\[row\]): the pass after a product that could not carry its
/// bias and activation itself (a sparse one, or a sigmoid head).
pub fn bias_act(y: &mut [f32], n: usize, bias: &[f32], act: Act) {
    for (row, b) in y.chunks_exact_mut(n).zip(bias) {
        match act {
            Act::Identity => row.iter_mut().for_each(|v| *v += b),
            Act::Relu => row.iter_mut().for_each(|v| *v = (*v + b).max(0.0)),
            Act::Sigmoid => row.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-(*v + b)).exp())),
        }
    }
}

/// One worker's buffers, reused from block to block.
#[derive(Default)]
struct Scratch {
    x: Vec<f32>,
    d: Vec<f32>,
    outs: Vec<Vec<f32>>,
}

impl FieldEval for Engine {
    fn config(&self) -> &FieldConfig {
        &self.config
    }

    fn eval(&self, x: Vec<f32>, d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
        let (dx, dd) = self.input_dims();
        self.run_blocks(x.len() / dx, |s, s0, m| {
            s.x = transpose(&x[s0 * dx..(s0 + m) * dx], m, dx);
            s.d = transpose(&d[s0 * dd..(s0 + m) * dd], m, dd);
        })
    }

    /// Encodes each block of samples straight into its feature-major input (no (n, 63)
    /// array, no transposes): the same values as encoding first, as a test checks.
    fn eval_points(&self, pts: &[f32], view: &[f32], per_ray: usize) -> (Vec<f32>, Vec<f32>) {
        let (dx, dd) = self.input_dims();
        let views = nerf::field::encoding::encode(view, self.config.dir_freqs);
        self.run_blocks(pts.len() / 3, |s, s0, m| {
            s.x.resize(dx * m, 0.0);
            nerf::field::encoding::encode_columns(&pts[3 * s0..3 * (s0 + m)], self.config.pos_freqs, &mut s.x);
            s.d.resize(dd * m, 0.0);
            for j in 0..m {
                let e = &views[(s0 + j) / per_ray * dd..][..dd];
                for (f, v) in e.iter().enumerate() {
                    s.d[f * m + j] = *v;
                }
            }
        })
    }
}
