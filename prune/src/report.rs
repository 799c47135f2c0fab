//! Sparsity and cost reports over a set of tensors.
//!
//! Counts come from the values themselves (`!= 0.0`), not from a mask, so a report
//! describes the model as it would be exported. For a weight matrix `(out, in)`
//! applied to one input vector, each nonzero weight is one multiply-add, so nonzero
//! MACs per evaluated sample equal the nonzero count; the caller gives, per tensor, how
//! many times it is evaluated (e.g. samples per ray, or 0 for a bias, which only adds).

use serde::{Deserialize, Serialize};

use crate::tensor::TensorRef;

/// One tensor's line in a [`Report`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TensorReport {
    /// Tensor name.
    pub name: String,
    /// Number of elements.
    pub params: u64,
    /// Number of elements `!= 0.0` (NaN counts as nonzero).
    pub nonzero: u64,
    /// `1 - nonzero / params` (0 for an empty tensor).
    pub sparsity: f64,
    /// Times the tensor is applied per evaluation, as given by the caller.
    pub evaluations: u64,
    /// `params * evaluations`: multiply-adds of the dense tensor.
    pub dense_macs: u64,
    /// `nonzero * evaluations`: multiply-adds a sparse kernel would do.
    pub nonzero_macs: u64,
}

/// Per-tensor lines and their totals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// One line per tensor, in the order passed in.
    pub tensors: Vec<TensorReport>,
    /// Sum of `params`.
    pub params: u64,
    /// Sum of `nonzero`.
    pub nonzero: u64,
    /// `1 - nonzero / params` over all tensors (0 when there are none).
    pub sparsity: f64,
    /// Sum of `dense_macs`.
    pub dense_macs: u64,
    /// Sum of `nonzero_macs`.
    pub nonzero_macs: u64,
}

fn sparsity(nonzero: u64, params: u64) -> f64 {
    if params == 0 {
        0.0
    } else {
        1.0 - nonzero as f64 / params as f64
    }
}

/// Evaluation counts that treat names ending in `"weight"` as applied once per sample
/// and everything else (biases) as costing no multiply-add.
pub fn weights_once(name: &str) -> u64 {
    u64::from(name.ends_with("weight"))
}

impl Report {
    /// Reports on `tensors`; `evaluations(name)` says how many times each is applied
    /// per evaluation (see [`weights_once`]).
    pub fn new(tensors: &[TensorRef<'_>], evaluations: impl Fn(&str) -> u64) -> Self {
        let lines: Vec<TensorReport> = tensors
            .iter()
            .map(|t| {
                let params = t.numel() as u64;
                let nonzero = t.data().iter().filter(|&&x| x != 0.0).count() as u64;
                let evals = evaluations(t.name());
                TensorReport {
                    name: t.name().to_string(),
                    params,
                    nonzero,
                    sparsity: sparsity(nonzero, params),
                    evaluations: evals,
                    dense_macs: params * evals,
                    nonzero_macs: nonzero * evals,
                }
            })
            .collect();
        let params = lines.iter().map(|l| l.params).sum();
        let nonzero = lines.iter().map(|l| l.nonzero).sum();
        Self {
            params,
            nonzero,
            sparsity: sparsity(nonzero, params),
            dense_macs: lines.iter().map(|l| l.dense_macs).sum(),
            nonzero_macs: lines.iter().map(|l| l.nonzero_macs).sum(),
            tensors: lines,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_macs() {
        let w = [0.0, 1.0, 0.0, -2.0, 3.0, 0.0]; // (2, 3), 3 nonzero
        let b = [0.5, 0.0]; // 1 nonzero
        let t = [
            TensorRef::new("l.weight", &[2, 3], &w).unwrap(),
            TensorRef::new("l.bias", &[2], &b).unwrap(),
        ];
        let r = Report::new(&t, |n| if n.ends_with("weight") { 64 } else { 0 });
        // weight: 6 params, 3 nonzero, sparsity 1 - 3/6 = 0.5; MACs 6*64 = 384 dense, 3*64 = 192.
        assert_eq!(r.tensors[0].nonzero, 3);
        assert_eq!(r.tensors[0].sparsity, 0.5);
        assert_eq!(r.tensors[0].dense_macs, 384);
        assert_eq!(r.tensors[0].nonzero_macs, 192);
        // bias: evaluations 0, so no MACs; totals: 8 params, 4 nonzero -> sparsity 0.5.
        assert_eq!(r.tensors[1].nonzero_macs, 0);
        assert_eq!((r.params, r.nonzero, r.sparsity), (8, 4, 0.5));
        assert_eq!((r.dense_macs, r.nonzero_macs), (384, 192));
    }

    #[test]
    fn weights_once_skips_biases() {
        assert_eq!(weights_once("layers.0.weight"), 1);
        assert_eq!(weights_once("layers.0.bias"), 0);
    }
}
