//! A fused dense layer on dfdx's tape: `y = act(h W_h^T + sum_k c_k W_k^T + b)` in one
//! forward op and one backward op.
//!
//! Why: built from dfdx 0.13's generic ops, each layer is a matmul, a broadcast, an add and
//! an activation, each allocating a full (n, width) buffer and each with a strided generic
//! backward; profiling a training step showed those elementwise kernels and page faults
//! taking more time than the matrix products. Here the products go straight to this crate's
//! kernels ([`crate::kernels`], as the fused step's), bias and activation are fused, and the inputs that need no
//! gradient (the encodings `c_k`) get none, which saves one product per such input.
//!
//! Layout: activations (n, features) row-major; weights (out, in) row-major as PyTorch.

use dfdx::prelude::*;
use dfdx::tensor::Gradients;
use rayon::prelude::*;
use std::rc::Rc;

use crate::field::transpose::transpose;
use crate::kernels::{Epilogue, Kernel};

/// The activation after the affine map (the field description's).
pub use crate::field::layers::Activation as Act;

/// Rows per parallel chunk of the elementwise passes (fixed, so results do not depend on
/// how rayon schedules them).
const ROWS: usize = 512;

/// A read-only view of a dfdx tensor's data, which dfdx 0.13 does not expose without a copy.
///
/// Built from the `Vec` handed to `tensor_from_vec` (which keeps that allocation), it holds a
/// clone of the tensor so the allocation lives as long as the view; dfdx never writes to a
/// tensor whose storage is shared (it copies on write), so the view stays valid and constant.
#[derive(Clone)]
pub struct Buf {
    _keep: Rc<dyn std::any::Any>,
    ptr: *const f32,
    len: usize,
}

impl Buf {
    /// The data.
    pub fn as_slice(&self) -> &[f32] {
        // SAFETY: ptr/len describe the live, never-mutated allocation owned by `_keep`.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}

/// A tensor and a view of its data.
pub struct Node<T = NoneTape, S: Shape = (usize, usize)> {
    pub t: Tensor<S, f32, Cpu, T>,
    pub buf: Buf,
}

impl<S: Shape> Node<NoneTape, S> {
    /// Moves `v` into a new tensor of shape `shape` without copying.
    pub fn new(dev: &Cpu, v: Vec<f32>, shape: S) -> Self {
        let (ptr, len) = (v.as_ptr(), v.len());
        let t = dev.tensor_from_vec(v, shape);
        let buf = Buf {
            _keep: Rc::new(t.clone()),
            ptr,
            len,
        };
        Self { t, buf }
    }

    /// The same tensor with a fresh tape of type `T`.
    pub fn retaped<T: Tape<f32, Cpu>>(&self) -> Node<T, S> {
        Node {
            t: self.t.retaped::<T>(),
            buf: self.buf.clone(),
        }
    }
}

impl<T: Tape<f32, Cpu>, S: Shape> Node<T, S> {
    /// The same tensor and data with an empty tape, for a second consumer.
    pub fn with_empty_tape(&self) -> Self {
        Node {
            t: self.t.with_empty_tape(),
            buf: self.buf.clone(),
        }
    }
}

/// Rows of C per parallel task of the products below (fixed, so results do not depend on
/// the thread count).
const C_ROWS: usize = 16;

/// The reference's kernel: this CPU's fastest fp32 one, whatever `CFP_KERNEL` forces on the
/// fused step and the engine, so that every kernel is compared against the same reference.
pub fn reference_kernel() -> Kernel {
    static PICK: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
    *PICK.get_or_init(|| Kernel::available()[0])
}

/// C (m x n) [+]= A B, or A^T B with `a_transposed` (A stored (k x m)), with A (m x k) and
/// B (k x n) row-major and contiguous, on [`reference_kernel`]: C's rows in parallel tasks of
/// [`ROWS`] (of [`C_ROWS`] for A^T B, whose C has as many rows as a layer has outputs).
#[allow(clippy::too_many_arguments)]
fn product(a_transposed: bool, m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32], accumulate: bool) {
    if m == 0 || n == 0 {
        return;
    }
    let kernel = reference_kernel();
    let epi = Epilogue {
        accumulate,
        ..Epilogue::STORE
    };
    let rows = if a_transposed { C_ROWS } else { ROWS };
    c[..m * n].par_chunks_mut(rows * n).enumerate().for_each(|(i, c)| {
        let (r0, mc) = (i * rows, c.len() / n);
        if a_transposed {
            kernel.gemm_tn(mc, n, k, &a[r0..], m, b, n, c, n, epi)
        } else {
            kernel.gemm_nn(mc, n, k, &a[r0 * k..], k, b, n, c, n, epi)
        }
    });
}

/// Forward kernel: y (n, out) = act(sum_k x_k W_k^T + b). inputs: (x_k (n, in_k), W_k (out, in_k)).
pub fn dense_forward(n: usize, out: usize, inputs: &[(&[f32], &[f32])], bias: &[f32], act: Act) -> Vec<f32> {
    let mut y = vec![0.0f32; n * out];
    for (k, (x, w)) in inputs.iter().enumerate() {
        let d_in = w.len() / out;
        // y += x W^T.
        product(false, n, out, d_in, x, &transpose(w, out, d_in), &mut y, k > 0);
    }
    y.par_chunks_mut(ROWS * out).for_each(|rows| {
        // One loop per activation, so each vectorises.
        let rows = rows.chunks_exact_mut(out);
        match act {
            Act::Identity => rows.for_each(|r| r.iter_mut().zip(bias).for_each(|(v, b)| *v += b)),
            Act::Relu => rows.for_each(|r| r.iter_mut().zip(bias).for_each(|(v, b)| *v = (*v + b).max(0.0))),
            Act::Sigmoid => rows.for_each(|r| {
                r.iter_mut()
                    .zip(bias)
                    .for_each(|(v, b)| *v = 1.0 / (1.0 + (-(*v + b)).exp()))
            }),
        }
    });
    y
}

/// The fused layer. `h`: the traced input (gets a gradient) or `None`; `consts`: inputs
/// without gradient; `ws`: one weight per input, `h`'s first, each (out, in_k); `b`: (out).
/// Returns (n, out).
pub fn dense<T: Tape<f32, Cpu>>(
    h: Option<Node<T>>,
    consts: &[&Node],
    ws: Vec<Node<T>>,
    b: Node<T, (usize,)>,
    act: Act,
) -> Node<T> {
    let out = b.t.shape().0;
    let mut tape = T::default();
    let mut untape = |n: Node<T>| {
        let (t, tp) = n.t.split_tape();
        tape = std::mem::take(&mut tape).merge(tp);
        Node { t, buf: n.buf }
    };
    let h: Option<Node> = h.map(&mut untape);
    let ws: Vec<Node> = ws.into_iter().map(&mut untape).collect();
    let (bt, btape) = b.t.split_tape();
    let mut tape = tape.merge(btape);
    let inputs: Vec<Buf> = h
        .iter()
        .map(|n| n.buf.clone())
        .chain(consts.iter().map(|c| c.buf.clone()))
        .collect();
    assert_eq!(inputs.len(), ws.len(), "dense: one weight per input");
    let n = inputs[0].len / ws[0].t.shape().1;
    let pairs: Vec<(&[f32], &[f32])> = inputs
        .iter()
        .zip(&ws)
        .map(|(x, w)| (x.as_slice(), w.buf.as_slice()))
        .collect();
    let y = dense_forward(n, out, &pairs, b.buf.as_slice(), act);
    let y = Node::new(bt.device(), y, (n, out));
    if T::OWNS_TAPE {
        let y_keep = y.buf.clone();
        let (y_ghost, b_ghost) = (y.t.ghost(), bt.ghost());
        let w_ghosts: Vec<_> = ws.iter().map(|w| w.t.ghost()).collect();
        let h_ghost = h.as_ref().map(|h| h.t.ghost());
        tape.add_backward_op(move |grads: &mut Gradients<f32, Cpu>| {
            let mut g = std::mem::take(&mut **grads.get_or_alloc_mut(&y_ghost)?);
            let yv = y_keep.as_slice();
            // dpre = dy * act'(y), in place; per-chunk bias sums combined in a fixed order.
            let partial: Vec<Vec<f32>> = g
                .par_chunks_mut(ROWS * out)
                .zip(yv.par_chunks(ROWS * out))
                .map(|(gr, yr)| {
                    let mut db = vec![0.0f32; out];
                    for (gg, yy) in gr.chunks_exact_mut(out).zip(yr.chunks_exact(out)) {
                        match act {
                            Act::Identity => {}
                            Act::Relu => gg
                                .iter_mut()
                                .zip(yy)
                                .for_each(|(g, y)| *g = if *y > 0.0 { *g } else { 0.0 }),
                            Act::Sigmoid => gg.iter_mut().zip(yy).for_each(|(g, y)| *g *= y * (1.0 - y)),
                        }
                        db.iter_mut().zip(gg.iter()).for_each(|(d, g)| *d += g);
                    }
                    db
                })
                .collect();
            {
                let gb = grads.get_or_alloc_mut(&b_ghost)?;
                for p in &partial {
                    for (a, v) in gb.iter_mut().zip(p) {
                        *a += v;
                    }
                }
            }
            for ((x, w), wg) in inputs.iter().zip(&ws).zip(&w_ghosts) {
                let d_in = w.t.shape().1;
                let gw = grads.get_or_alloc_mut(wg)?;
                // dW (out, in) += dpre^T (out, n) x (n, in).
                product(true, out, d_in, n, &g, x.as_slice(), gw, true);
            }
            if let Some(hg) = &h_ghost {
                let d_in = ws[0].t.shape().1;
                let gh = grads.get_or_alloc_mut(hg)?;
                // dh (n, in) += dpre (n, out) W_h (out, in).
                product(false, n, d_in, out, &g, ws[0].buf.as_slice(), gh, true);
            }
            **grads.get_or_alloc_mut(&y_ghost)? = g;
            Ok(())
        });
    }
    Node {
        t: y.t.put_tape(tape),
        buf: y.buf,
    }
}
