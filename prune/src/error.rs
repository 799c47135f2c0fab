//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in `prune`; each message names the offending value.
#[derive(Debug, thiserror::Error)]
pub enum PruneError {
    /// A sparsity (fraction of weights to prune) outside `[0, 1]`, or NaN.
    #[error("sparsity {value} is outside [0, 1]")]
    SparsityOutOfRange {
        /// The rejected value.
        value: f64,
    },

    /// A tensor's data length disagrees with the product of its shape.
    #[error("tensor `{name}` has shape {shape:?} ({expected} elements) but {actual} values")]
    DataLength {
        /// Tensor name.
        name: String,
        /// Declared shape.
        shape: Vec<usize>,
        /// Product of `shape`.
        expected: usize,
        /// Length of the data slice.
        actual: usize,
    },

    /// A mask (or gradient, or group member) whose shape differs from its tensor's.
    #[error("mask for tensor `{name}` has shape {mask:?} but the tensor has shape {tensor:?}")]
    ShapeMismatch {
        /// Tensor name.
        name: String,
        /// The mask's shape.
        mask: Vec<usize>,
        /// The tensor's shape.
        tensor: Vec<usize>,
    },

    /// A scope that selects no tensor (or only tensors with no elements).
    #[error("scope `{scope}` selects no tensors")]
    EmptyScope {
        /// Description of the scope (its filter or group name).
        scope: String,
    },

    /// A name that refers to no tensor in the set passed in.
    #[error("unknown tensor `{name}`")]
    UnknownTensor {
        /// The name that was looked up.
        name: String,
    },

    /// The same tensor name given twice (in a tensor list, or in two groups).
    #[error("tensor `{name}` appears more than once")]
    DuplicateTensor {
        /// The repeated name.
        name: String,
    },

    /// A schedule whose parameters cannot describe a pruning run.
    #[error("invalid schedule: {reason}")]
    InvalidSchedule {
        /// What is wrong, naming the field and value.
        reason: String,
    },

    /// A layer chain for structured pruning that does not fit together.
    #[error("structure: layer `{layer}`: {reason}")]
    InvalidStructure {
        /// The layer at fault.
        layer: String,
        /// What is wrong, naming the field and value.
        reason: String,
    },

    /// Reading or writing a file failed.
    #[error("I/O error on `{path}`: {source}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A safetensors file could not be parsed or written.
    #[error("safetensors error in `{path}`: {message}")]
    Safetensors {
        /// The file involved.
        path: PathBuf,
        /// The library's message.
        message: String,
    },

    /// A mask file whose content is not a mask: wrong tensor name, dtype or value.
    #[error("mask file `{path}`: tensor `{tensor}`: {reason}")]
    BadMaskFile {
        /// The file involved.
        path: PathBuf,
        /// The stored tensor name.
        tensor: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// Checks that `value` is a sparsity in `[0, 1]` (NaN is rejected).
///
/// # Errors
/// [`PruneError::SparsityOutOfRange`] naming `value`.
pub fn check_sparsity(value: f64) -> Result<f64, PruneError> {
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(PruneError::SparsityOutOfRange { value })
    }
}
