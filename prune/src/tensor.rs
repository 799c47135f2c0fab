//! Named parameter tensors: the only thing `prune` knows about a model.
//!
//! A tensor is a name, a shape and a flat row-major `f32` buffer. Whatever owns the
//! parameters (a dfdx module, a checkpoint, a test) lends them as [`TensorRef`] or
//! [`TensorMut`]; [`NamedTensor`] is the owned form used for baked and compacted output.

use serde::{Deserialize, Serialize};

use crate::error::PruneError;

fn check_len(name: &str, shape: &[usize], len: usize) -> Result<(), PruneError> {
    let expected: usize = shape.iter().product();
    if expected == len {
        Ok(())
    } else {
        Err(PruneError::DataLength {
            name: name.to_string(),
            shape: shape.to_vec(),
            expected,
            actual: len,
        })
    }
}

/// A read-only view of a named parameter tensor.
#[derive(Clone, Copy, Debug)]
pub struct TensorRef<'a> {
    name: &'a str,
    shape: &'a [usize],
    data: &'a [f32],
}

impl<'a> TensorRef<'a> {
    /// A view of `data`, a row-major buffer of shape `shape`.
    ///
    /// # Errors
    /// [`PruneError::DataLength`] when `data.len()` is not the product of `shape`.
    pub fn new(name: &'a str, shape: &'a [usize], data: &'a [f32]) -> Result<Self, PruneError> {
        check_len(name, shape, data.len())?;
        Ok(Self { name, shape, data })
    }

    /// The tensor's name, e.g. `"layers.0.weight"`.
    pub fn name(&self) -> &'a str {
        self.name
    }

    /// The tensor's shape, e.g. `[out, in]` for a weight matrix.
    pub fn shape(&self) -> &'a [usize] {
        self.shape
    }

    /// The values, row-major, `shape.iter().product()` of them.
    pub fn data(&self) -> &'a [f32] {
        self.data
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }
}

/// A mutable view of a named parameter tensor (weights, or their gradients).
#[derive(Debug)]
pub struct TensorMut<'a> {
    name: &'a str,
    shape: &'a [usize],
    data: &'a mut [f32],
}

impl<'a> TensorMut<'a> {
    /// A mutable view of `data`, a row-major buffer of shape `shape`.
    ///
    /// # Errors
    /// [`PruneError::DataLength`] when `data.len()` is not the product of `shape`.
    pub fn new(name: &'a str, shape: &'a [usize], data: &'a mut [f32]) -> Result<Self, PruneError> {
        check_len(name, shape, data.len())?;
        Ok(Self { name, shape, data })
    }

    /// The tensor's name.
    pub fn name(&self) -> &'a str {
        self.name
    }

    /// The tensor's shape.
    pub fn shape(&self) -> &'a [usize] {
        self.shape
    }

    /// The values, row-major.
    pub fn data(&self) -> &[f32] {
        self.data
    }

    /// The values, row-major, for writing.
    pub fn data_mut(&mut self) -> &mut [f32] {
        self.data
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// A read-only view borrowing this one.
    pub fn view(&self) -> TensorRef<'_> {
        TensorRef {
            name: self.name,
            shape: self.shape,
            data: self.data,
        }
    }
}

/// An owned named tensor: the output of baking and of structured compaction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NamedTensor {
    /// Tensor name.
    pub name: String,
    /// Shape; its product is `data.len()`.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f32>,
}

impl NamedTensor {
    /// An owned tensor.
    ///
    /// # Errors
    /// [`PruneError::DataLength`] when `data.len()` is not the product of `shape`.
    pub fn new(name: impl Into<String>, shape: Vec<usize>, data: Vec<f32>) -> Result<Self, PruneError> {
        let name = name.into();
        check_len(&name, &shape, data.len())?;
        Ok(Self { name, shape, data })
    }

    /// A read-only view.
    pub fn view(&self) -> TensorRef<'_> {
        TensorRef {
            name: &self.name,
            shape: &self.shape,
            data: &self.data,
        }
    }

    /// A mutable view.
    pub fn view_mut(&mut self) -> TensorMut<'_> {
        TensorMut {
            name: &self.name,
            shape: &self.shape,
            data: &mut self.data,
        }
    }
}

/// Views of every tensor in `tensors`, in order.
pub fn views(tensors: &[NamedTensor]) -> Vec<TensorRef<'_>> {
    tensors.iter().map(NamedTensor::view).collect()
}

/// Mutable views of every tensor in `tensors`, in order.
pub fn views_mut(tensors: &mut [NamedTensor]) -> Vec<TensorMut<'_>> {
    tensors.iter_mut().map(NamedTensor::view_mut).collect()
}
