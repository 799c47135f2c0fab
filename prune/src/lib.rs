//! Magnitude pruning for named parameter tensors: exact-count masks, scopes, criteria
//! (magnitude, random), schedules, reports, mask files, and structured (neuron) pruning.
//!
//! `prune` knows nothing about NeRF or dfdx: it works on named tensors (name, shape,
//! row-major `f32` slice) lent by whoever owns the parameters.
//!
//! ```
//! use prune::{MaskSet, NamedTensor, Scope, views_mut};
//!
//! let mut params = vec![
//!     NamedTensor::new("fc.weight", vec![2, 2], vec![0.1, -3.0, 2.0, -0.2]).unwrap(),
//!     NamedTensor::new("fc.bias", vec![2], vec![0.01, 0.02]).unwrap(),
//! ];
//! let mut masks = MaskSet::new();
//! // Prune half of each weight matrix (round(0.5 * 4) = 2 weights); biases are left alone.
//! Scope::per_layer().prune(&mut views_mut(&mut params), 0.5, &mut masks).unwrap();
//! assert_eq!(params[0].data, vec![0.0, -3.0, 2.0, 0.0]);
//! assert_eq!(params[1].data, vec![0.01, 0.02]);
//! // After every optimizer step: masks.apply(&mut views_mut(&mut params)).
//! ```

#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

mod criterion;
mod error;
mod mask;
mod report;
mod schedule;
mod scope;
mod select;
mod serialize;
mod sparse;
mod sparse_file;
mod structured;
mod tensor;

pub use criterion::{Criterion, Magnitude, Movement, Random};
pub use error::{check_sparsity, PruneError};
pub use mask::{apply_keep, Mask, MaskSet};
pub use report::{weights_once, Report, TensorReport};
pub use schedule::{Event, Schedule};
pub use scope::{Group, NameFilter, Scope, ScopeKind, Unit};
pub use select::{grow_pruned, magnitude_order, prune_count, smallest, smallest_among};
pub use serialize::{bake, load_masks, load_tensors, save_masks, save_tensors, write_atomic, MASK_PREFIX};
pub use sparse::{
    bf16_bits, bf16_supported, spmm, spmm_bias_act, spmm_pairs_bias_act, Csr, CsrError, CsrPairs, Epilogue,
};
pub use sparse_file::{csr_bytes, load_sparse, save_sparse};
pub use structured::{Block, Layer, NeuronMask, Source, Structure};
pub use tensor::{views, views_mut, NamedTensor, TensorMut, TensorRef};
