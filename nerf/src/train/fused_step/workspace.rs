//! One worker's buffers for the fused pass: the activations and gradients of a block of
//! samples ([`Workspace`]) and the gradient sums of a field over the worker's blocks
//! ([`FieldGrads`]).

use crate::field::encoding::encoded_dim;
use crate::field::FieldConfig;

/// One worker's gradient sums of a field: every tensor in layout order, the weights on
/// gamma(x) transposed until [`FieldGrads::finish`].
pub struct FieldGrads {
    pub(super) tensors: Vec<Vec<f32>>,
    /// (tensor index, its gradient transposed: dx x width).
    pub(super) on_x: Vec<(usize, Vec<f32>)>,
    pub(super) width: usize,
}

impl FieldGrads {
    pub(super) fn on_x_mut(&mut self, tensor: usize) -> &mut [f32] {
        let slot = self
            .on_x
            .iter_mut()
            .find(|(t, _)| *t == tensor)
            .expect("a weight on gamma(x)");
        &mut slot.1
    }

    /// The gradients, one per tensor in layout order.
    pub fn finish(mut self) -> Vec<Vec<f32>> {
        let w = self.width;
        for (t, g) in self.on_x {
            let dx = g.len() / w;
            let out = &mut self.tensors[t];
            for c in 0..dx {
                for r in 0..w {
                    out[r * dx + c] += g[c * w + r];
                }
            }
        }
        self.tensors
    }
}

/// One worker's buffers for a block of at most `cap` samples on at most `ray_cap` rays:
/// the activations of the forward pass and the gradients of the backward pass.
pub struct Workspace {
    pub(super) cap: usize,
    pub(super) ray_cap: usize,
    pub(super) n: usize,
    pub(super) rays: usize,
    pub(super) per_ray: usize,
    /// gamma(x), feature-major (dx x n): what `encode_columns` writes in vector registers.
    pub(super) xt: Vec<f32>,
    pub(super) denc: Vec<f32>,
    pub(super) h: Vec<Vec<f32>>,
    pub(super) feat: Vec<f32>,
    pub(super) dterm: Vec<f32>,
    pub(super) v: Vec<f32>,
    /// Density (n) and colour (n x 3) of the last forward pass.
    pub sigma: Vec<f32>,
    pub rgb: Vec<f32>,
    pub(super) g3: Vec<f32>,
    pub(super) gv: Vec<f32>,
    pub(super) gsum: Vec<f32>,
    pub(super) gsig: Vec<f32>,
    pub(super) ga: Vec<f32>,
    pub(super) gb: Vec<f32>,
}

impl Workspace {
    /// Buffers for `cfg` and blocks of up to `cap` samples on up to `ray_cap` rays.
    pub fn new(cfg: &FieldConfig, cap: usize, ray_cap: usize) -> Self {
        let (w, dx, dd) = (cfg.width, encoded_dim(cfg.pos_freqs), encoded_dim(cfg.dir_freqs));
        let w2 = w / 2;
        Self {
            cap,
            ray_cap,
            n: 0,
            rays: 0,
            per_ray: 0,
            xt: vec![0.0; cap * dx],
            denc: vec![0.0; ray_cap * dd],
            h: (0..cfg.depth).map(|_| vec![0.0; cap * w]).collect(),
            feat: vec![0.0; cap * w],
            dterm: vec![0.0; ray_cap * w2],
            v: vec![0.0; cap * w2],
            sigma: vec![0.0; cap],
            rgb: vec![0.0; cap * 3],
            g3: vec![0.0; cap * 3],
            gv: vec![0.0; cap * w2],
            gsum: vec![0.0; ray_cap * w2],
            gsig: vec![0.0; cap],
            ga: vec![0.0; cap * w],
            gb: vec![0.0; cap * w],
        }
    }
}
