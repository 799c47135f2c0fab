//! A fast inference path for trained, possibly pruned fields: every layer dense or sparse
//! (CSR, skipping pruned weights) by its measured break-even density, activations
//! feature-major, samples processed in cache-sized blocks in parallel.
//!
//! It implements `nerf`'s [`FieldEval`], so the same renderer draws images with it; a test
//! pins its images to the training-time (dfdx) forward pass.

use nerf::fused::Act;
use nerf::renderer::FieldEval;
use nerf::{Field, FieldConfig};
use prune::{spmm, Csr};
use rayon::prelude::*;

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

/// One weight matrix (out, in), stored dense or sparse.
#[derive(Clone, Debug, PartialEq)]
pub enum Weight {
    Dense { out: usize, cols: usize, w: Vec<f32> },
    Sparse(Csr),
}

impl Weight {
    /// Stores `w` (out, cols) sparse when its density is at most `max_sparse_density`.
    pub fn choose(out: usize, cols: usize, w: &[f32], max_sparse_density: f64) -> Self {
        let csr = Csr::from_dense(out, cols, w);
        if csr.density() <= max_sparse_density {
            Self::Sparse(csr)
        } else {
            Self::Dense {
                out,
                cols,
                w: w.to_vec(),
            }
        }
    }
    /// Multiply-adds per sample actually performed.
    pub fn macs(&self) -> usize {
        match self {
            Self::Dense { out, cols, .. } => out * cols,
            Self::Sparse(c) => c.nnz(),
        }
    }
    fn cols(&self) -> usize {
        match self {
            Self::Dense { cols, .. } => *cols,
            Self::Sparse(c) => c.cols,
        }
    }
    /// y (out, n) [+]= W x (cols, n).
    fn apply(&self, x: &[f32], n: usize, y: &mut [f32], accumulate: bool) {
        match self {
            Self::Dense { out, cols, w } => {
                nerf::matmul::matmul(*out, n, *cols, y, n, accumulate, w, (*cols, 1), x, (n, 1))
            }
            Self::Sparse(c) => spmm(c, x, n, y, accumulate),
        }
    }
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
}

/// Finds a tensor by name: (shape, row-major values).
type Lookup<'a> = dyn Fn(&str) -> (&'a [usize], &'a [f32]) + 'a;

/// Samples per block: small enough that a block's activations stay in cache.
const BLOCK: usize = 2048;

impl Engine {
    /// Builds the engine of a field; each weight matrix is stored sparse when its density is
    /// at most `max_sparse_density` (0 keeps everything dense).
    pub fn from_field(field: &Field, max_sparse_density: f64) -> Self {
        let get = |name: &str| -> (&[usize], &[f32]) {
            let t = field.params.get(name).unwrap_or_else(|| panic!("field has no {name}"));
            (&t.shape, &t.data)
        };
        Self::from_tensors(field.config, &get, max_sparse_density)
    }

    /// The engine of a field with its dead neurons removed (`structured::compact`): smaller
    /// dense (or sparse) layers that compute the same field. A field without dead neurons
    /// gives the same engine as [`Engine::from_field`].
    pub fn compacted(field: &Field, max_sparse_density: f64) -> Self {
        let tensors = crate::structured::compact(field).expect("a field's own structure fits it");
        let tensors = &tensors;
        let get = |name: &str| -> (&[usize], &[f32]) {
            let t = tensors
                .iter()
                .find(|t| t.name == name)
                .unwrap_or_else(|| panic!("no {name}"));
            (&t.shape, &t.data)
        };
        Self::from_tensors(field.config, &get, max_sparse_density)
    }

    /// Builds the engine from tensors named as in `FieldConfig::layout`, of any widths that
    /// chain (each layer's width is its bias's length).
    fn from_tensors<'a>(cfg: FieldConfig, get: &Lookup<'a>, max_sparse_density: f64) -> Self {
        let w = |name: &str| {
            let (shape, data) = get(name);
            Weight::choose(shape[0], shape[1], data, max_sparse_density)
        };
        let b = |name: &str| get(name).1.to_vec();
        let op = |inputs: Vec<(Source, Weight)>, bias: Vec<f32>, act: Act| Op {
            out: bias.len(),
            inputs,
            bias,
            act,
        };
        let mut ops = Vec::new();
        for i in 0..cfg.depth {
            let inputs = if i == 0 {
                vec![(Source::X, w("pts.0.weight"))]
            } else if Some(i) == cfg.skip {
                vec![
                    (Source::Op(i - 1), w(&format!("pts.{i}.h.weight"))),
                    (Source::X, w(&format!("pts.{i}.x.weight"))),
                ]
            } else {
                vec![(Source::Op(i - 1), w(&format!("pts.{i}.weight")))]
            };
            ops.push(op(inputs, b(&format!("pts.{i}.bias")), Act::Relu));
        }
        let trunk = Source::Op(cfg.depth - 1);
        ops.push(op(vec![(trunk, w("sigma.weight"))], b("sigma.bias"), Act::Relu));
        ops.push(op(vec![(trunk, w("feature.weight"))], b("feature.bias"), Act::Identity));
        let feat = Source::Op(cfg.depth + 1);
        ops.push(op(
            vec![(feat, w("view.h.weight")), (Source::D, w("view.d.weight"))],
            b("view.bias"),
            Act::Relu,
        ));
        ops.push(op(
            vec![(Source::Op(cfg.depth + 2), w("rgb.weight"))],
            b("rgb.bias"),
            Act::Sigmoid,
        ));
        Self {
            config: cfg,
            sigma: cfg.depth,
            rgb: cfg.depth + 3,
            ops,
        }
    }

    /// Multiply-adds per sample actually performed.
    pub fn macs_per_sample(&self) -> usize {
        self.ops
            .iter()
            .flat_map(|o| o.inputs.iter())
            .map(|(_, w)| w.macs())
            .sum()
    }

    /// How many weight matrices are stored sparse, of how many.
    pub fn sparse_layers(&self) -> (usize, usize) {
        let all: Vec<&Weight> = self.ops.iter().flat_map(|o| o.inputs.iter().map(|(_, w)| w)).collect();
        (all.iter().filter(|w| matches!(w, Weight::Sparse(_))).count(), all.len())
    }

    /// Runs one block. x: (dx, n), d: (dd, n) feature-major. Returns (sigma (n), rgb (3, n)).
    fn run_block(&self, x: &[f32], d: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let mut outs: Vec<Vec<f32>> = Vec::with_capacity(self.ops.len());
        for op in &self.ops {
            let mut y = vec![0.0f32; op.out * n];
            for (k, (src, w)) in op.inputs.iter().enumerate() {
                let input: &[f32] = match src {
                    Source::X => x,
                    Source::D => d,
                    Source::Op(j) => &outs[*j],
                };
                debug_assert_eq!(input.len(), w.cols() * n);
                w.apply(input, n, &mut y, k > 0);
            }
            for (row, b) in y.chunks_exact_mut(n).zip(&op.bias) {
                match op.act {
                    Act::Identity => row.iter_mut().for_each(|v| *v += b),
                    Act::Relu => row.iter_mut().for_each(|v| *v = (*v + b).max(0.0)),
                    Act::Sigmoid => row.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-(*v + b)).exp())),
                }
            }
            outs.push(y);
        }
        let rgb = std::mem::take(&mut outs[self.rgb]);
        (std::mem::take(&mut outs[self.sigma]), rgb)
    }
}

fn transpose(a: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0f32; a.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = a[r * cols + c];
        }
    }
    t
}

impl FieldEval for Engine {
    fn config(&self) -> &FieldConfig {
        &self.config
    }

    fn eval(&self, x: Vec<f32>, d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
        let (dx, dd) = (
            nerf::encoding::encoded_dim(self.config.pos_freqs),
            nerf::encoding::encoded_dim(self.config.dir_freqs),
        );
        let n = x.len() / dx;
        let blocks: Vec<(Vec<f32>, Vec<f32>)> = (0..n.div_ceil(BLOCK))
            .into_par_iter()
            .map(|b| {
                let (s0, s1) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
                let m = s1 - s0;
                let xb = transpose(&x[s0 * dx..s1 * dx], m, dx);
                let db = transpose(&d[s0 * dd..s1 * dd], m, dd);
                let (s, c) = self.run_block(&xb, &db, m);
                (s, transpose(&c, 3, m))
            })
            .collect();
        let mut sigma = Vec::with_capacity(n);
        let mut rgb = Vec::with_capacity(3 * n);
        for (s, c) in blocks {
            sigma.extend(s);
            rgb.extend(c);
        }
        (sigma, rgb)
    }
}
