//! Keep-masks per tensor, and the set of them for a model.
//!
//! A [`Mask`] is a keep vector (`true` = weight kept, `false` = pruned) with the shape
//! of its tensor. A [`MaskSet`] maps tensor names to masks (a `BTreeMap`, so iteration,
//! files and reports are in name order). Holding a mask means calling
//! [`MaskSet::apply`] after *every* optimizer step: Adam's moments move pruned weights
//! away from zero otherwise, even with masked gradients.

use std::collections::BTreeMap;

use crate::error::PruneError;
use crate::tensor::{TensorMut, TensorRef};

/// Zeroes the entries of `data` whose `keep` flag is false.
///
/// keep: (n,), data: (n,).
///
/// # Panics
/// If the lengths differ.
pub fn apply_keep(keep: &[bool], data: &mut [f32]) {
    assert_eq!(keep.len(), data.len(), "keep and data differ in length");
    for (x, &k) in data.iter_mut().zip(keep) {
        if !k {
            *x = 0.0;
        }
    }
}

/// Which entries of one tensor are kept.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    shape: Vec<usize>,
    keep: Vec<bool>,
}

impl Mask {
    /// A mask that keeps every entry of a tensor of shape `shape`.
    pub fn dense(shape: &[usize]) -> Self {
        Self {
            shape: shape.to_vec(),
            keep: vec![true; shape.iter().product()],
        }
    }

    /// A mask from a keep vector (row-major, `true` = kept).
    ///
    /// # Errors
    /// [`PruneError::DataLength`] when `keep.len()` is not the product of `shape`
    /// (`name` is used in the message).
    pub fn from_keep(name: &str, shape: Vec<usize>, keep: Vec<bool>) -> Result<Self, PruneError> {
        let expected: usize = shape.iter().product();
        if expected != keep.len() {
            return Err(PruneError::DataLength {
                name: name.to_string(),
                shape,
                expected,
                actual: keep.len(),
            });
        }
        Ok(Self { shape, keep })
    }

    /// A mask from a pruned vector (`true` = pruned), the negation of a keep vector.
    ///
    /// # Errors
    /// As [`Mask::from_keep`].
    pub fn from_pruned(name: &str, shape: Vec<usize>, pruned: &[bool]) -> Result<Self, PruneError> {
        Self::from_keep(name, shape, pruned.iter().map(|&p| !p).collect())
    }

    /// The tensor shape this mask belongs to.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The keep flags, row-major (`true` = kept).
    pub fn keep(&self) -> &[bool] {
        &self.keep
    }

    /// Number of entries (kept + pruned).
    pub fn numel(&self) -> usize {
        self.keep.len()
    }

    /// Number of kept entries.
    pub fn kept_count(&self) -> usize {
        self.keep.iter().filter(|&&k| k).count()
    }

    /// Number of pruned entries.
    pub fn pruned_count(&self) -> usize {
        self.numel() - self.kept_count()
    }

    /// Fraction of entries pruned; 0 for an empty tensor.
    pub fn sparsity(&self) -> f64 {
        if self.numel() == 0 {
            0.0
        } else {
            self.pruned_count() as f64 / self.numel() as f64
        }
    }

    /// Whether this mask prunes every entry that `earlier` prunes (masks only grow).
    pub fn contains(&self, earlier: &Mask) -> bool {
        self.shape == earlier.shape && self.keep.iter().zip(&earlier.keep).all(|(&now, &was)| was || !now)
    }

    fn check_shape(&self, name: &str, shape: &[usize]) -> Result<(), PruneError> {
        if self.shape == shape {
            Ok(())
        } else {
            Err(PruneError::ShapeMismatch {
                name: name.to_string(),
                mask: self.shape.clone(),
                tensor: shape.to_vec(),
            })
        }
    }

    /// Zeroes the pruned entries of `tensor` (weights, or their gradients).
    ///
    /// # Errors
    /// [`PruneError::ShapeMismatch`] when the shapes differ.
    pub fn apply(&self, tensor: &mut TensorMut<'_>) -> Result<(), PruneError> {
        self.check_shape(tensor.name(), tensor.shape())?;
        apply_keep(&self.keep, tensor.data_mut());
        Ok(())
    }
}

/// Masks for a set of tensors, by name.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MaskSet {
    masks: BTreeMap<String, Mask>,
}

impl MaskSet {
    /// An empty set: nothing pruned.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces the mask for `name`; returns the mask it replaced.
    pub fn insert(&mut self, name: impl Into<String>, mask: Mask) -> Option<Mask> {
        self.masks.insert(name.into(), mask)
    }

    /// The mask for `name`, if any.
    pub fn get(&self, name: &str) -> Option<&Mask> {
        self.masks.get(name)
    }

    /// (name, mask) pairs in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Mask)> {
        self.masks.iter().map(|(n, m)| (n.as_str(), m))
    }

    /// Number of masked tensors.
    pub fn len(&self) -> usize {
        self.masks.len()
    }

    /// Whether no tensor is masked.
    pub fn is_empty(&self) -> bool {
        self.masks.is_empty()
    }

    /// Total entries over all masks.
    pub fn numel(&self) -> usize {
        self.masks.values().map(Mask::numel).sum()
    }

    /// Total pruned entries over all masks.
    pub fn pruned_count(&self) -> usize {
        self.masks.values().map(Mask::pruned_count).sum()
    }

    /// Pruned fraction over all masked tensors together; 0 when there are none.
    pub fn sparsity(&self) -> f64 {
        let n = self.numel();
        if n == 0 {
            0.0
        } else {
            self.pruned_count() as f64 / n as f64
        }
    }

    /// Whether every mask of `earlier` is here and contained in its successor.
    pub fn contains(&self, earlier: &MaskSet) -> bool {
        earlier
            .iter()
            .all(|(name, was)| self.get(name).is_some_and(|now| now.contains(was)))
    }

    /// Zeroes the pruned weights of `tensors`. Call after every optimizer step.
    ///
    /// Tensors without a mask are left alone. Every mask must find its tensor: a mask
    /// that silently applied to nothing would let pruned weights revive.
    ///
    /// # Errors
    /// [`PruneError::UnknownTensor`] for a mask whose tensor is not in `tensors`;
    /// [`PruneError::ShapeMismatch`] when a mask and its tensor differ in shape.
    /// Shapes and names are checked before anything is written.
    pub fn apply(&self, tensors: &mut [TensorMut<'_>]) -> Result<(), PruneError> {
        self.check(tensors.iter().map(|t| (t.name(), t.shape())))?;
        for t in tensors.iter_mut() {
            if let Some(mask) = self.masks.get(t.name()) {
                apply_keep(&mask.keep, t.data_mut());
            }
        }
        Ok(())
    }

    /// Zeroes the gradients of pruned weights; `grads` are named like their weights.
    ///
    /// # Errors
    /// As [`MaskSet::apply`].
    pub fn mask_gradients(&self, grads: &mut [TensorMut<'_>]) -> Result<(), PruneError> {
        self.apply(grads)
    }

    /// Checks that every mask has a tensor in `tensors` with its shape.
    ///
    /// # Errors
    /// As [`MaskSet::apply`].
    pub fn check_against(&self, tensors: &[TensorRef<'_>]) -> Result<(), PruneError> {
        self.check(tensors.iter().map(|t| (t.name(), t.shape())))
    }

    fn check<'a>(&self, tensors: impl Iterator<Item = (&'a str, &'a [usize])>) -> Result<(), PruneError> {
        let mut seen = std::collections::BTreeSet::new();
        for (name, shape) in tensors {
            if let Some(mask) = self.masks.get(name) {
                mask.check_shape(name, shape)?;
            }
            seen.insert(name);
        }
        match self.masks.keys().find(|n| !seen.contains(n.as_str())) {
            Some(name) => Err(PruneError::UnknownTensor { name: name.clone() }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::{views_mut, NamedTensor};

    #[test]
    fn apply_zeroes_pruned_and_counts() {
        let m = Mask::from_keep("w", vec![2, 2], vec![true, false, false, true]).unwrap();
        let mut t = NamedTensor::new("w", vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
        m.apply(&mut t.view_mut()).unwrap();
        assert_eq!(t.data, vec![1.0, 0.0, 0.0, 4.0]);
        // 2 of 4 pruned.
        assert_eq!((m.kept_count(), m.pruned_count(), m.sparsity()), (2, 2, 0.5));
    }

    #[test]
    fn contains_means_prunes_at_least_the_same() {
        let early = Mask::from_keep("w", vec![3], vec![true, false, true]).unwrap();
        let later = Mask::from_keep("w", vec![3], vec![false, false, true]).unwrap();
        let revived = Mask::from_keep("w", vec![3], vec![false, true, true]).unwrap();
        assert!(later.contains(&early));
        assert!(!early.contains(&later));
        assert!(!revived.contains(&early));
    }

    #[test]
    fn set_apply_checks_before_writing() {
        let mut set = MaskSet::new();
        set.insert("a", Mask::from_keep("a", vec![2], vec![false, true]).unwrap());
        set.insert("b", Mask::dense(&[3]));
        let mut ts = vec![
            NamedTensor::new("a", vec![2], vec![1.0, 2.0]).unwrap(),
            NamedTensor::new("b", vec![2], vec![1.0, 2.0]).unwrap(),
        ];
        let err = set.apply(&mut views_mut(&mut ts)).unwrap_err();
        assert!(matches!(&err, PruneError::ShapeMismatch { name, mask, tensor }
            if name == "b" && mask == &[3] && tensor == &[2]));
        assert_eq!(ts[0].data, vec![1.0, 2.0], "nothing written on error");
        // A mask whose tensor is missing is an error, not a silent no-op.
        let err = set.apply(&mut views_mut(&mut ts[..1])).unwrap_err();
        assert!(matches!(err, PruneError::UnknownTensor { name } if name == "b"));
    }

    #[test]
    fn from_keep_checks_length() {
        assert!(matches!(
            Mask::from_keep("w", vec![2, 3], vec![true; 5]),
            Err(PruneError::DataLength {
                expected: 6,
                actual: 5,
                ..
            })
        ));
    }
}
