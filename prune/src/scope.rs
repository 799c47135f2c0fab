//! Scopes: which tensors are pruned, and which of them share one ranking (by magnitude, or
//! by another [`Criterion`]).
//!
//! A scope resolves a list of tensors into *units*; each unit is pruned to the requested
//! sparsity as one flat vector (exact count `round(s * n_unit)`, see
//! [`prune_count`](crate::prune_count)).
//! - [`ScopeKind::PerLayer`] (the default, the paper's "weights pruned (%)"): every
//!   tensor the filter selects is its own unit, except that the members of a [`Group`]
//!   form one unit together (a weight matrix stored as several tensors, e.g. a skip
//!   layer's `h` and `x` column blocks).
//! - [`ScopeKind::Global`]: everything selected (filter and groups) is one unit, so one
//!   threshold holds over the whole set and the total count is exact.
//!
//! Within a unit, ties in `|w|` go to the earlier position in the concatenation, then
//! pruned first: a group's members in their declared order; a global unit's tensors in
//! the order they were passed in; within a tensor, row-major index order.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::criterion::{Criterion, Magnitude};
use crate::error::{check_sparsity, PruneError};
use crate::mask::{Mask, MaskSet};
use crate::select::{grow_pruned, prune_count};
use crate::tensor::{TensorMut, TensorRef};

/// A predicate on tensor names. The default, [`NameFilter::weights`], selects names
/// ending in `"weight"`, so biases are not pruned.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NameFilter {
    /// Every name.
    All,
    /// Names ending in the string.
    EndsWith(String),
    /// Names starting with the string (e.g. `"coarse."` for one network).
    StartsWith(String),
    /// Names containing the string.
    Contains(String),
    /// Exactly these names.
    Names(Vec<String>),
    /// Names the inner filter rejects.
    Not(Box<NameFilter>),
    /// Names every inner filter accepts.
    AllOf(Vec<NameFilter>),
    /// Names some inner filter accepts.
    AnyOf(Vec<NameFilter>),
}

impl Default for NameFilter {
    fn default() -> Self {
        Self::weights()
    }
}

impl NameFilter {
    /// Names ending in `"weight"`: weight matrices, not biases.
    pub fn weights() -> Self {
        Self::EndsWith("weight".to_string())
    }

    /// Whether `name` passes the filter.
    pub fn matches(&self, name: &str) -> bool {
        match self {
            Self::All => true,
            Self::EndsWith(s) => name.ends_with(s.as_str()),
            Self::StartsWith(s) => name.starts_with(s.as_str()),
            Self::Contains(s) => name.contains(s.as_str()),
            Self::Names(names) => names.iter().any(|n| n == name),
            Self::Not(f) => !f.matches(name),
            Self::AllOf(fs) => fs.iter().all(|f| f.matches(name)),
            Self::AnyOf(fs) => fs.iter().any(|f| f.matches(name)),
        }
    }
}

/// Tensors pruned jointly, as if they were one matrix.
///
/// Members are always in scope, whether or not the filter selects them: naming a
/// tensor in a group is the stronger statement.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Group {
    /// The unit's name in errors and reports, e.g. `"layers.5"`.
    pub name: String,
    /// Member tensor names, in tie-breaking order.
    pub members: Vec<String>,
}

/// Whether each selected tensor (or group) is ranked alone or all are ranked together.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScopeKind {
    /// Each tensor or group pruned to the sparsity on its own.
    #[default]
    PerLayer,
    /// One threshold over everything selected.
    Global,
}

/// Which tensors are pruned and how they are ranked; see the module docs.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Scope {
    /// Per-layer or global ranking.
    pub kind: ScopeKind,
    /// Which tensors are prunable.
    pub filter: NameFilter,
    /// Tensors that form one unit.
    pub groups: Vec<Group>,
}

/// A set of tensors ranked together: indices into the tensor list, in concatenation order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Unit {
    /// A tensor name, a group name, or `"global"`.
    pub name: String,
    /// Indices into the tensor list the scope was resolved against.
    pub members: Vec<usize>,
}

impl Scope {
    /// Per-layer scope over names ending in `"weight"` (the default).
    pub fn per_layer() -> Self {
        Self::default()
    }

    /// Global scope over names ending in `"weight"`.
    pub fn global() -> Self {
        Self {
            kind: ScopeKind::Global,
            ..Self::default()
        }
    }

    /// The same scope with another filter.
    pub fn with_filter(mut self, filter: NameFilter) -> Self {
        self.filter = filter;
        self
    }

    /// The same scope with one more group.
    pub fn with_group(mut self, name: impl Into<String>, members: &[&str]) -> Self {
        self.groups.push(Group {
            name: name.into(),
            members: members.iter().map(|m| m.to_string()).collect(),
        });
        self
    }

    fn describe(&self) -> String {
        format!("{:?} {:?}", self.kind, self.filter)
    }

    /// Resolves the scope against `tensors` into units, in the order of their first tensor.
    ///
    /// # Errors
    /// [`PruneError::DuplicateTensor`] for a name passed twice or in two groups;
    /// [`PruneError::UnknownTensor`] for a group member not in `tensors`;
    /// [`PruneError::EmptyScope`] for an empty group, or when the units hold no element.
    pub fn units(&self, tensors: &[TensorRef<'_>]) -> Result<Vec<Unit>, PruneError> {
        let mut index = BTreeMap::new();
        for (i, t) in tensors.iter().enumerate() {
            if index.insert(t.name(), i).is_some() {
                return Err(PruneError::DuplicateTensor {
                    name: t.name().to_string(),
                });
            }
        }
        // Tensor index -> group index.
        let mut group_of = BTreeMap::new();
        for (g, group) in self.groups.iter().enumerate() {
            if group.members.is_empty() {
                return Err(PruneError::EmptyScope {
                    scope: group.name.clone(),
                });
            }
            for m in &group.members {
                let &i = index
                    .get(m.as_str())
                    .ok_or_else(|| PruneError::UnknownTensor { name: m.clone() })?;
                if group_of.insert(i, g).is_some() {
                    return Err(PruneError::DuplicateTensor { name: m.clone() });
                }
            }
        }
        let mut units = Vec::new();
        let mut groups_done = BTreeSet::new();
        for (i, t) in tensors.iter().enumerate() {
            match group_of.get(&i) {
                Some(&g) if groups_done.insert(g) => {
                    let group = &self.groups[g];
                    let members = group.members.iter().map(|m| index[m.as_str()]).collect();
                    units.push(Unit {
                        name: group.name.clone(),
                        members,
                    });
                }
                Some(_) => {}
                None if self.filter.matches(t.name()) => units.push(Unit {
                    name: t.name().to_string(),
                    members: vec![i],
                }),
                None => {}
            }
        }
        if self.kind == ScopeKind::Global {
            let mut members: Vec<usize> = units.into_iter().flat_map(|u| u.members).collect();
            members.sort_unstable();
            units = vec![Unit {
                name: "global".to_string(),
                members,
            }];
        }
        let total: usize = units.iter().flat_map(|u| &u.members).map(|&i| tensors[i].numel()).sum();
        if total == 0 {
            return Err(PruneError::EmptyScope { scope: self.describe() });
        }
        Ok(units)
    }

    /// Masks that prune every unit of the scope to `sparsity`, grown from `previous`.
    ///
    /// Each unit ends with exactly `round(sparsity * n_unit)` pruned entries, chosen by
    /// magnitude among the entries `previous` still keeps; entries `previous` prunes
    /// stay pruned and count toward the target (if they exceed it, none is revived).
    /// Masks in `previous` for tensors outside the scope are carried over unchanged.
    ///
    /// # Errors
    /// [`PruneError::SparsityOutOfRange`]; those of [`Scope::units`];
    /// [`PruneError::ShapeMismatch`] when a mask in `previous` differs from its tensor.
    pub fn masks(&self, tensors: &[TensorRef<'_>], sparsity: f64, previous: &MaskSet) -> Result<MaskSet, PruneError> {
        self.masks_by(&Magnitude, tensors, sparsity, previous)
    }

    /// [`Scope::masks`] with the entries ranked by `criterion` instead of by magnitude.
    ///
    /// # Errors
    /// Those of [`Scope::masks`].
    pub fn masks_by(
        &self,
        criterion: &dyn Criterion,
        tensors: &[TensorRef<'_>],
        sparsity: f64,
        previous: &MaskSet,
    ) -> Result<MaskSet, PruneError> {
        check_sparsity(sparsity)?;
        let mut out = previous.clone();
        for unit in self.units(tensors)? {
            let members: Vec<&TensorRef<'_>> = unit.members.iter().map(|&i| &tensors[i]).collect();
            let mut values = Vec::new();
            let mut pruned = Vec::new();
            for t in &members {
                values.extend_from_slice(t.data());
                match previous.get(t.name()) {
                    Some(m) if m.shape() != t.shape() => {
                        return Err(PruneError::ShapeMismatch {
                            name: t.name().to_string(),
                            mask: m.shape().to_vec(),
                            tensor: t.shape().to_vec(),
                        })
                    }
                    Some(m) => pruned.extend(m.keep().iter().map(|&k| !k)),
                    None => pruned.extend(std::iter::repeat_n(false, t.numel())),
                }
            }
            let target = prune_count(sparsity, values.len())?;
            let names: Vec<&str> = members.iter().map(|t| t.name()).collect();
            grow_pruned(&criterion.scores(&unit.name, &names, &values), &mut pruned, target);
            let mut offset = 0;
            for t in members {
                let part = &pruned[offset..offset + t.numel()];
                offset += t.numel();
                out.insert(t.name(), Mask::from_pruned(t.name(), t.shape().to_vec(), part)?);
            }
        }
        Ok(out)
    }

    /// Grows `masks` to `sparsity` (as [`Scope::masks`]) and zeroes the pruned weights.
    ///
    /// On error, neither `masks` nor `tensors` is changed.
    ///
    /// # Errors
    /// Those of [`Scope::masks`] and [`MaskSet::apply`].
    pub fn prune(&self, tensors: &mut [TensorMut<'_>], sparsity: f64, masks: &mut MaskSet) -> Result<(), PruneError> {
        self.prune_by(&Magnitude, tensors, sparsity, masks)
    }

    /// [`Scope::prune`] with the entries ranked by `criterion`.
    ///
    /// # Errors
    /// Those of [`Scope::prune`].
    pub fn prune_by(
        &self,
        criterion: &dyn Criterion,
        tensors: &mut [TensorMut<'_>],
        sparsity: f64,
        masks: &mut MaskSet,
    ) -> Result<(), PruneError> {
        let views: Vec<TensorRef<'_>> = tensors.iter().map(TensorMut::view).collect();
        let next = self.masks_by(criterion, &views, sparsity, masks)?;
        next.apply(tensors)?;
        *masks = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::NamedTensor;

    fn t(name: &str, data: Vec<f32>) -> NamedTensor {
        NamedTensor::new(name, vec![data.len()], data).unwrap()
    }

    #[test]
    fn default_filter_skips_biases() {
        let ts = [t("a.weight", vec![1.0, 2.0]), t("a.bias", vec![0.1, 0.2])];
        let v: Vec<_> = ts.iter().map(NamedTensor::view).collect();
        let units = Scope::per_layer().units(&v).unwrap();
        assert_eq!(
            units,
            vec![Unit {
                name: "a.weight".into(),
                members: vec![0]
            }]
        );
    }

    #[test]
    fn group_is_ranked_as_one_matrix() {
        // h holds the 3 largest |w|, x the 3 smallest: as one unit of 6, round(0.5 * 6) = 3
        // prunes all of x and none of h.
        let ts = [t("skip.h", vec![4.0, 5.0, 6.0]), t("skip.x", vec![1.0, 2.0, 3.0])];
        let v: Vec<_> = ts.iter().map(NamedTensor::view).collect();
        let scope = Scope::per_layer().with_group("skip", &["skip.h", "skip.x"]);
        let m = scope.masks(&v, 0.5, &MaskSet::new()).unwrap();
        assert_eq!(m.get("skip.h").unwrap().keep(), &[true, true, true]);
        assert_eq!(m.get("skip.x").unwrap().keep(), &[false, false, false]);
        // Without the group each tensor loses round(0.5 * 3) = 2.
        let ungrouped = Scope::per_layer().with_filter(NameFilter::All);
        let m = ungrouped.masks(&v, 0.5, &MaskSet::new()).unwrap();
        assert_eq!(m.get("skip.h").unwrap().pruned_count(), 2);
        assert_eq!(m.get("skip.x").unwrap().pruned_count(), 2);
    }

    #[test]
    fn resolution_errors_name_the_tensor() {
        let ts = [t("a.weight", vec![1.0]), t("b.weight", vec![2.0])];
        let v: Vec<_> = ts.iter().map(NamedTensor::view).collect();
        let missing = Scope::per_layer().with_group("g", &["a.weight", "nope"]);
        assert!(matches!(missing.units(&v), Err(PruneError::UnknownTensor { name }) if name == "nope"));
        let twice = Scope::per_layer()
            .with_group("g1", &["a.weight"])
            .with_group("g2", &["a.weight"]);
        assert!(matches!(twice.units(&v), Err(PruneError::DuplicateTensor { name }) if name == "a.weight"));
        let none = Scope::per_layer().with_filter(NameFilter::StartsWith("fine.".into()));
        assert!(matches!(none.units(&v), Err(PruneError::EmptyScope { .. })));
        let dup = [t("a.weight", vec![1.0]), t("a.weight", vec![2.0])];
        let v: Vec<_> = dup.iter().map(NamedTensor::view).collect();
        assert!(matches!(
            Scope::per_layer().units(&v),
            Err(PruneError::DuplicateTensor { .. })
        ));
    }

    #[test]
    fn previous_mask_of_wrong_shape_is_rejected() {
        let ts = [t("a.weight", vec![1.0, 2.0])];
        let v: Vec<_> = ts.iter().map(NamedTensor::view).collect();
        let mut prev = MaskSet::new();
        prev.insert("a.weight", Mask::dense(&[3]));
        assert!(matches!(
            Scope::per_layer().masks(&v, 0.5, &prev),
            Err(PruneError::ShapeMismatch { name, .. }) if name == "a.weight"
        ));
    }

    #[test]
    fn filter_serde_reads_as_config() {
        let f: NameFilter =
            serde_json::from_str(r#"{"all_of":[{"starts_with":"coarse."},{"ends_with":"weight"}]}"#).unwrap();
        assert!(f.matches("coarse.layers.0.weight"));
        assert!(!f.matches("fine.layers.0.weight"));
        assert!(!f.matches("coarse.layers.0.bias"));
    }
}
