//! One weight matrix of the inference engine in the form it is multiplied in: dense on one
//! of `nerf`'s kernels, CSR on the fp32 sparse kernel, or CSR of bf16 weight pairs on the
//! bf16 sparse kernel.

use nerf::kernels::{Epilogue as KernelEpilogue, Kernel};
use prune::{spmm, spmm_bias_act, spmm_pairs_bias_act, Csr, CsrPairs, Epilogue};

/// How one weight matrix is stored and multiplied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// Dense, on the engine's kernel.
    Dense,
    /// CSR, on the fp32 CSR kernel.
    Csr,
    /// CSR of bf16 weight pairs, on the bf16 sparse kernel.
    Pairs,
}

impl Form {
    /// The sparse form that goes with `kernel`: bf16 pairs with the bf16 kernel (pruning and
    /// bf16 together), fp32 CSR with the others.
    pub fn sparse_for(kernel: Kernel) -> Self {
        if kernel.rounds_to_bf16() {
            Self::Pairs
        } else {
            Self::Csr
        }
    }

    /// The forms an engine on `kernel` may choose among: dense and CSR, and with the bf16
    /// kernel the bf16 pairs too (fp32 CSR stays a candidate there: where it is faster it is
    /// also the more exact).
    pub fn candidates(kernel: Kernel) -> Vec<Self> {
        let mut forms = vec![Self::Dense, Self::Csr];
        if kernel.rounds_to_bf16() && prune::bf16_supported() {
            forms.push(Self::Pairs);
        }
        forms
    }
}

/// One weight matrix (out, in), stored dense or sparse.
#[derive(Clone, Debug, PartialEq)]
pub enum Weight {
    Dense {
        out: usize,
        cols: usize,
        w: Vec<f32>,
    },
    /// CSR, multiplied in fp32.
    Sparse(Csr),
    /// CSR of bf16 weight pairs, multiplied on the bf16 sparse kernel (AVX512-BF16).
    Pairs(CsrPairs),
}

impl Weight {
    /// `w` (out, cols), whose CSR is `csr`, stored in `form`.
    pub fn of_form(form: Form, out: usize, cols: usize, w: &[f32], csr: Csr) -> Self {
        match form {
            Form::Dense => Self::Dense {
                out,
                cols,
                w: w.to_vec(),
            },
            Form::Csr => Self::Sparse(csr),
            Form::Pairs => Self::Pairs(CsrPairs::from_csr(&csr)),
        }
    }

    /// Multiply-adds per sample actually performed (two per stored pair of bf16 weights).
    pub fn macs(&self) -> usize {
        match self {
            Self::Dense { out, cols, .. } => out * cols,
            Self::Sparse(c) => c.nnz(),
            Self::Pairs(p) => 2 * p.stored_pairs(),
        }
    }
    /// Columns (inputs).
    pub fn cols(&self) -> usize {
        match self {
            Self::Dense { cols, .. } => *cols,
            Self::Sparse(c) => c.cols(),
            Self::Pairs(p) => p.cols(),
        }
    }
    /// y (out, n) [+]= W x (cols, n), both feature-major; with `tail` = (bias, relu), then
    /// `bias[row]` added and, if `relu`, max(0, .), in registers. Dense weights run on
    /// `kernel` (one of the training step's, on one thread: the engine runs blocks of samples
    /// in parallel); CSR ones on the fp32 CSR kernel whatever `kernel` is, pairs on the bf16
    /// sparse kernel.
    pub fn apply(
        &self,
        kernel: Kernel,
        x: &[f32],
        n: usize,
        y: &mut [f32],
        accumulate: bool,
        tail: Option<(&[f32], bool)>,
    ) {
        match self {
            Self::Dense { out, cols, w } => {
                let epi = KernelEpilogue {
                    accumulate,
                    bias: None,
                    row_bias: tail.map(|t| t.0),
                    relu: tail.is_some_and(|t| t.1),
                };
                kernel.gemm_nn(*out, n, *cols, w, *cols, x, n, y, n, epi)
            }
            Self::Sparse(c) => match tail {
                Some((bias, relu)) => {
                    let ep = Epilogue { bias: Some(bias), relu };
                    spmm_bias_act(c, x, n, y, accumulate, ep)
                }
                None => spmm(c, x, n, y, accumulate),
            },
            Self::Pairs(p) => {
                let ep = tail.map_or(Epilogue::default(), |(bias, relu)| Epilogue { bias: Some(bias), relu });
                spmm_pairs_bias_act(p, x, n, y, accumulate, ep)
            }
        }
    }
}
