//! One field's forward and backward pass on a block of samples, row-major (samples x
//! features), every product on a [`Kernel`].
//!
//! The field is the one [`crate::field::layers::FieldLayers`] describes and dfdx runs (its slots are
//! read off the description, which is checked to be this chain): `depth` ReLU layers on
//! gamma(x) with gamma(x) re-injected at the skip layer, a density head (ReLU) and a linear
//! feature layer on the last, a view layer (ReLU) on [feature, gamma(d)], an rgb head
//! (sigmoid). Two things are computed once per ray instead of once per sample, with the same
//! result: the view layer's term on gamma(d) (the direction is the same along a ray), and its
//! weight gradient (the sum over a ray's samples of their gradients, times gamma(d)).

use super::clock::{Clock, Stage};
use super::elementwise::{col_sums, relu_gate, relu_mask_sum, sigmoid_grad};
use super::precision::round_bf16;
use super::slots::Slots;
use super::workspace::{FieldGrads, Workspace};
use super::Precision;
use crate::field::encoding::{encode_columns, encode_into, encoded_dim};
use crate::field::transpose::transpose;
use crate::field::{Field, FieldConfig};
use crate::kernels::{Epilogue, Kernel, PackedB};

/// A weight tensor (by slot) as a product's B operand: as stored (out x in, for the input
/// gradients) or transposed (in x out, for the forward pass).
#[derive(Clone, Copy)]
enum B {
    W(usize),
    T(usize),
}

/// A field's weights prepared for one step: each weight (out x in) as itself, for the input
/// gradients, and transposed (in x out), for the forward pass. Under [`Precision::Bf16`]
/// every product operand, these weights included, is rounded to bf16: by the step on an fp32
/// kernel, by the kernel itself on a bf16 one. Biases stay fp32.
pub struct Packed {
    cfg: FieldConfig,
    slots: Slots,
    /// Per tensor: the weight (or bias) as the products read it.
    w: Vec<Vec<f32>>,
    /// Per weight tensor: its transpose (empty for biases).
    wt: Vec<Vec<f32>>,
    /// The tensors' shapes (layout order), for the gradient accumulators.
    shapes: Vec<usize>,
    /// Per tensor: `w` and `wt` packed once for the step's products where the kernel packs
    /// its B operand (the bf16 one: `Kernel::pack_b`), else `None` (and for biases).
    packed_w: Vec<Option<PackedB>>,
    packed_wt: Vec<Option<PackedB>>,
    /// Whether the step rounds product operands to bf16 itself: bf16 precision on an fp32
    /// kernel (a bf16 kernel rounds as it packs).
    rounds: bool,
    kernel: Kernel,
}

impl Packed {
    /// Prepares `field`'s weights.
    ///
    /// # Panics
    /// If `kernel` rounds to bf16 and `precision` is fp32.
    pub fn new(field: &Field, precision: Precision, kernel: Kernel) -> Self {
        assert!(
            precision == Precision::Bf16 || !kernel.rounds_to_bf16(),
            "kernel {} computes bf16 products: it needs precision bf16",
            kernel.name()
        );
        let rounds = precision == Precision::Bf16 && !kernel.rounds_to_bf16();
        let mut w = Vec::with_capacity(field.params.params.len());
        let mut wt = Vec::with_capacity(field.params.params.len());
        let (mut packed_w, mut packed_wt) = (Vec::new(), Vec::new());
        for p in &field.params.params {
            let mut v = p.data.clone();
            if p.shape.len() == 2 {
                if rounds {
                    round_bf16(&mut v);
                }
                let (rows, cols) = (p.shape[0], p.shape[1]);
                let t = transpose(&v, rows, cols);
                packed_w.push(kernel.pack_b(rows, cols, &v, cols));
                packed_wt.push(kernel.pack_b(cols, rows, &t, rows));
                wt.push(t);
            } else {
                packed_w.push(None);
                packed_wt.push(None);
                wt.push(Vec::new());
            }
            w.push(v);
        }
        Self {
            cfg: field.config,
            slots: Slots::of(field),
            w,
            wt,
            packed_w,
            packed_wt,
            shapes: field.params.params.iter().map(|p| p.data.len()).collect(),
            rounds,
            kernel,
        }
    }

    /// C (m x n) = [C +] A B [...] with B a weight tensor, as stored or transposed (k x n at
    /// row stride n): on its once-packed form where the kernel has one.
    #[allow(clippy::too_many_arguments)]
    fn nn(&self, m: usize, n: usize, k: usize, a: &[f32], lda: usize, b: B, c: &mut [f32], ldc: usize, epi: Epilogue) {
        match self.b(b) {
            (_, Some(p)) => self.kernel.gemm_nn_packed(m, n, k, a, lda, p, c, ldc, epi),
            (v, None) => self.kernel.gemm_nn(m, n, k, a, lda, v, n, c, ldc, epi),
        }
    }

    /// C (m x n) = [C +] A^T B [...] with B a weight tensor, as [`Packed::nn`].
    #[allow(clippy::too_many_arguments)]
    fn tn(&self, m: usize, n: usize, k: usize, a: &[f32], lda: usize, b: B, c: &mut [f32], ldc: usize, epi: Epilogue) {
        match self.b(b) {
            (_, Some(p)) => self.kernel.gemm_tn_packed(m, n, k, a, lda, p, c, ldc, epi),
            (v, None) => self.kernel.gemm_tn(m, n, k, a, lda, v, n, c, ldc, epi),
        }
    }

    /// A weight tensor as a product's B, and its once-packed form if any.
    fn b(&self, b: B) -> (&[f32], Option<&PackedB>) {
        match b {
            B::W(t) => (&self.w[t], self.packed_w[t].as_ref()),
            B::T(t) => (&self.wt[t], self.packed_wt[t].as_ref()),
        }
    }

    /// (width, view width, encoded position width, encoded direction width).
    fn widths(&self) -> (usize, usize, usize, usize) {
        let w = self.cfg.width;
        (
            w,
            w / 2,
            encoded_dim(self.cfg.pos_freqs),
            encoded_dim(self.cfg.dir_freqs),
        )
    }

    /// The field's shape.
    pub fn config(&self) -> &FieldConfig {
        &self.cfg
    }

    /// Zeroed gradients, one per tensor in layout order.
    pub fn zero_grads(&self) -> FieldGrads {
        let w = self.cfg.width;
        let dx = encoded_dim(self.cfg.pos_freqs);
        let on_x = self.slots.trunk.iter().enumerate().flat_map(|(i, &(wm, wx, _))| {
            let main = (i == 0).then_some(wm);
            main.into_iter().chain(wx)
        });
        FieldGrads {
            tensors: self.shapes.iter().map(|&n| vec![0.0; n]).collect(),
            on_x: on_x.map(|t| (t, vec![0.0; dx * w])).collect(),
            width: w,
        }
    }

    /// Rounds product operands to bf16 under bf16 precision, unless the kernel does.
    fn round(&self, v: &mut [f32]) {
        if self.rounds {
            round_bf16(v);
        }
    }

    /// Forward pass on `ws.n` samples of `rays` rays (`per_ray` each): positions `pts`
    /// (n x 3) and each ray's unit view direction `view` (rays x 3). Leaves every activation
    /// the backward pass needs in `ws`, and density and colour in `ws.sigma`, `ws.rgb`.
    pub fn forward(&self, ws: &mut Workspace, pts: &[f32], view: &[f32], per_ray: usize, clock: &mut Clock) {
        let (w, w2, dx, dd) = self.widths();
        let rays = view.len() / 3;
        let n = rays * per_ray;
        assert_eq!(pts.len(), 3 * n, "forward: one position per sample");
        assert!(
            n <= ws.cap && rays <= ws.ray_cap,
            "forward: block larger than its workspace"
        );
        ws.n = n;
        ws.rays = rays;
        ws.per_ray = per_ray;
        let x = &mut ws.xt[..dx * n];
        encode_columns(pts, self.cfg.pos_freqs, x);
        let denc = &mut ws.denc[..rays * dd];
        encode_into(view, self.cfg.dir_freqs, denc);
        self.round(x);
        self.round(denc);
        clock.lap(Stage::Encoding);
        for (i, &(wm, wx, b)) in self.slots.trunk.iter().enumerate() {
            let relu = Epilogue {
                accumulate: false,
                bias: Some(&self.w[b]),
                row_bias: None,
                relu: true,
            };
            let (before, rest) = ws.h.split_at_mut(i);
            let out = &mut rest[0][..n * w];
            let xt = &ws.xt[..dx * n];
            if i == 0 {
                self.tn(n, w, dx, xt, n, B::T(wm), out, w, relu);
            } else {
                let input = &before[i - 1][..n * w];
                if let Some(wx) = wx {
                    let first = Epilogue { relu: false, ..relu };
                    self.tn(n, w, dx, xt, n, B::T(wx), out, w, first);
                    let then = Epilogue {
                        accumulate: true,
                        bias: None,
                        row_bias: None,
                        relu: true,
                    };
                    self.nn(n, w, w, input, w, B::T(wm), out, w, then);
                } else {
                    self.nn(n, w, w, input, w, B::T(wm), out, w, relu);
                }
            }
            clock.lap(Stage::Products);
            self.round(out);
            clock.lap(Stage::Elementwise);
        }
        let last = &ws.h[self.cfg.depth - 1][..n * w];
        let (sw, sb) = self.slots.sigma;
        let sig = Epilogue {
            accumulate: false,
            bias: Some(&self.w[sb]),
            row_bias: None,
            relu: true,
        };
        self.nn(n, 1, w, last, w, B::T(sw), &mut ws.sigma[..n], 1, sig);
        let (fw, fb) = self.slots.feature;
        let feat = Epilogue {
            accumulate: false,
            bias: Some(&self.w[fb]),
            row_bias: None,
            relu: false,
        };
        self.nn(n, w, w, last, w, B::T(fw), &mut ws.feat[..n * w], w, feat);
        // The view layer's term on gamma(d), once per ray, carries its bias.
        let dterm = &mut ws.dterm[..rays * w2];
        let per_ray_bias = Epilogue {
            accumulate: false,
            bias: Some(&self.w[self.slots.view_b]),
            row_bias: None,
            relu: false,
        };
        self.nn(
            rays,
            w2,
            dd,
            &ws.denc,
            dd,
            B::T(self.slots.view_d),
            dterm,
            w2,
            per_ray_bias,
        );
        clock.lap(Stage::Products);
        self.round(&mut ws.feat[..n * w]);
        clock.lap(Stage::Elementwise);
        for r in 0..rays {
            let rows = r * per_ray..(r + 1) * per_ray;
            let epi = Epilogue {
                accumulate: false,
                bias: Some(&ws.dterm[r * w2..(r + 1) * w2]),
                row_bias: None,
                relu: true,
            };
            let out = &mut ws.v[rows.start * w2..rows.end * w2];
            let feat = &ws.feat[rows.start * w..rows.end * w];
            self.nn(per_ray, w2, w, feat, w, B::T(self.slots.view_h), out, w2, epi);
        }
        let (rw, rb) = self.slots.rgb;
        let rgb = Epilogue {
            accumulate: false,
            bias: Some(&self.w[rb]),
            row_bias: None,
            relu: false,
        };
        self.round(&mut ws.v[..n * w2]);
        self.nn(n, 3, w2, &ws.v, w2, B::T(rw), &mut ws.rgb[..3 * n], 3, rgb);
        clock.lap(Stage::Products);
        for c in &mut ws.rgb[..3 * n] {
            *c = 1.0 / (1.0 + (-*c).exp());
        }
        clock.lap(Stage::Elementwise);
    }

    /// Backward pass of the block [`Packed::forward`] left in `ws`: from dL/dsigma `gs` (n)
    /// and dL/drgb `gr` (n x 3), adds every tensor's gradient into `grads` (layout order).
    pub fn backward(&self, ws: &mut Workspace, gs: &[f32], gr: &[f32], acc: &mut FieldGrads, clock: &mut Clock) {
        let grads = &mut acc.tensors;
        let k = self.kernel;
        let (w, w2, dx, dd) = self.widths();
        let (n, rays, per_ray) = (ws.n, ws.rays, ws.per_ray);
        assert!(gs.len() == n && gr.len() == 3 * n, "backward: one gradient per sample");
        // rgb head: sigmoid' = rgb (1 - rgb).
        let g3 = &mut ws.g3[..3 * n];
        sigmoid_grad(g3, gr, &ws.rgb[..3 * n]);
        let (rw, rb) = self.slots.rgb;
        col_sums(g3, &mut grads[rb]);
        self.round(g3);
        clock.lap(Stage::Elementwise);
        let add = Epilogue::ACCUMULATE;
        k.gemm_tn(3, w2, n, g3, 3, &ws.v, w2, &mut grads[rw], w2, add);
        let gv = &mut ws.gv[..n * w2];
        self.nn(n, w2, 3, g3, 3, B::W(rw), gv, w2, Epilogue::STORE);
        clock.lap(Stage::Products);
        // View layer (ReLU); its gamma(d) term's gradient is per ray.
        let gsum = &mut ws.gsum[..rays * w2];
        gsum.fill(0.0);
        for (r, s) in gsum.chunks_exact_mut(w2).enumerate() {
            let rows = r * per_ray * w2..(r + 1) * per_ray * w2;
            relu_mask_sum(&mut gv[rows.clone()], &ws.v[rows], s);
        }
        col_sums(gsum, &mut grads[self.slots.view_b]);
        self.round(gv);
        self.round(gsum);
        clock.lap(Stage::Elementwise);
        k.gemm_tn(
            w2,
            dd,
            rays,
            gsum,
            w2,
            &ws.denc,
            dd,
            &mut grads[self.slots.view_d],
            dd,
            add,
        );
        k.gemm_tn(w2, w, n, gv, w2, &ws.feat, w, &mut grads[self.slots.view_h], w, add);
        let gf = &mut ws.ga[..n * w];
        self.nn(n, w, w2, gv, w2, B::W(self.slots.view_h), gf, w, Epilogue::STORE);
        clock.lap(Stage::Products);
        // Feature layer (identity) and density head (ReLU), both on the last trunk layer.
        let (fw, fb) = self.slots.feature;
        col_sums(gf, &mut grads[fb]);
        self.round(gf);
        let gsig = &mut ws.gsig[..n];
        relu_gate(gsig, gs, &ws.sigma[..n]);
        let (sw, sb) = self.slots.sigma;
        grads[sb][0] += gsig.iter().sum::<f32>();
        self.round(gsig);
        clock.lap(Stage::Elementwise);
        let last = &ws.h[self.cfg.depth - 1][..n * w];
        k.gemm_tn(w, w, n, gf, w, last, w, &mut grads[fw], w, add);
        k.gemm_tn(1, w, n, gsig, 1, last, w, &mut grads[sw], w, add);
        let mut dh = std::mem::take(&mut ws.gb);
        self.nn(n, w, w, gf, w, B::W(fw), &mut dh[..n * w], w, Epilogue::STORE);
        self.nn(n, w, 1, gsig, 1, B::W(sw), &mut dh[..n * w], w, Epilogue::ACCUMULATE);
        clock.lap(Stage::Products);
        // The trunk, last layer first; `dh` holds dL/dh_i, `spare` receives dL/dh_(i-1).
        let mut spare = std::mem::take(&mut ws.ga);
        for (i, &(wm, wx, b)) in self.slots.trunk.iter().enumerate().rev() {
            let g = &mut dh[..n * w];
            relu_mask_sum(g, &ws.h[i][..n * w], &mut acc.tensors[b]);
            self.round(g);
            clock.lap(Stage::Elementwise);
            // A weight on gamma(x) gets its gradient transposed, (dx x w) += x^T g, from the
            // feature-major encoding (FieldGrads::finish turns it back).
            let xt = &ws.xt[..dx * n];
            if i == 0 {
                k.gemm_nn(dx, w, n, xt, n, g, w, acc.on_x_mut(wm), w, add);
            } else {
                k.gemm_tn(w, w, n, g, w, &ws.h[i - 1], w, &mut acc.tensors[wm], w, add);
                if let Some(wx) = wx {
                    k.gemm_nn(dx, w, n, xt, n, g, w, acc.on_x_mut(wx), w, add);
                }
                self.nn(n, w, w, g, w, B::W(wm), &mut spare[..n * w], w, Epilogue::STORE);
                std::mem::swap(&mut dh, &mut spare);
            }
            clock.lap(Stage::Products);
        }
        ws.ga = spare;
        ws.gb = dh;
    }
}
