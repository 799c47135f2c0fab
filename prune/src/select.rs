//! Magnitude selection: which weights to prune, as pure functions over slices.
//!
//! The order is total: weights are compared by `|w|` (IEEE `total_cmp` on the absolute
//! value, so `-0.0 == 0.0` and NaN counts as the largest magnitude), then by index, the
//! lower index being pruned first. Hence every kept `|w|` is `>=` every pruned `|w|`,
//! and the result never depends on the sort algorithm.

use std::cmp::Ordering;

use crate::error::{check_sparsity, PruneError};

/// How many of `n` weights a sparsity prunes: `round(sparsity * n)`.
///
/// The product is taken in `f64` and rounded half away from zero (`f64::round`), so
/// pruning 25% of 10 weights prunes 3 (2.5 rounds up). Exact for `n < 2^53`.
///
/// # Errors
/// [`PruneError::SparsityOutOfRange`] when `sparsity` is outside `[0, 1]`.
pub fn prune_count(sparsity: f64, n: usize) -> Result<usize, PruneError> {
    let s = check_sparsity(sparsity)?;
    // s <= 1, so the rounded product never exceeds n; `min` guards the cast anyway.
    Ok(((s * n as f64).round() as usize).min(n))
}

/// The pruning order of entries `a` and `b` of `values`: smaller `|w|` first, then lower index.
pub fn magnitude_order(values: &[f32], a: usize, b: usize) -> Ordering {
    values[a].abs().total_cmp(&values[b].abs()).then(a.cmp(&b))
}

/// The `k` first entries in pruning order among `candidates` (indices into `values`).
///
/// values: (n,), candidates: (m,) distinct indices `< n`. Returns `min(k, m)` indices,
/// sorted ascending. O(m) expected time (`select_nth_unstable_by`).
///
/// # Panics
/// If a candidate is out of bounds of `values`.
pub fn smallest_among(values: &[f32], mut candidates: Vec<usize>, k: usize) -> Vec<usize> {
    if k == 0 {
        return Vec::new();
    }
    if k < candidates.len() {
        candidates.select_nth_unstable_by(k - 1, |&a, &b| magnitude_order(values, a, b));
        candidates.truncate(k);
    }
    candidates.sort_unstable();
    candidates
}

/// Indices of the `k` smallest-magnitude entries of `values`, sorted ascending.
///
/// values: (n,). Returns `min(k, n)` indices. Ties go to the lower index.
pub fn smallest(values: &[f32], k: usize) -> Vec<usize> {
    smallest_among(values, (0..values.len()).collect(), k)
}

/// Grows a pruned set to `target` entries without reviving any.
///
/// values: (n,), pruned: (n,), `true` = pruned. Among the entries not yet pruned, the
/// smallest in pruning order are pruned until `target` entries are pruned in all.
/// Already-pruned entries count toward `target`; if there are more than `target` of
/// them, nothing changes (masks only grow).
///
/// # Panics
/// If `values` and `pruned` differ in length.
pub fn grow_pruned(values: &[f32], pruned: &mut [bool], target: usize) {
    assert_eq!(values.len(), pruned.len(), "values and pruned differ in length");
    let already = pruned.iter().filter(|&&p| p).count();
    if already >= target {
        return;
    }
    let alive: Vec<usize> = (0..values.len()).filter(|&i| !pruned[i]).collect();
    for i in smallest_among(values, alive, target - already) {
        pruned[i] = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_rounds_half_away_from_zero() {
        // 0.25 * 10 = 2.5 exactly in f64 -> 3; 0.15 * 10 = 1.5 -> 2; 0.5 * 3 = 1.5 -> 2.
        assert_eq!(prune_count(0.25, 10).unwrap(), 3);
        assert_eq!(prune_count(0.15, 10).unwrap(), 2);
        assert_eq!(prune_count(0.5, 3).unwrap(), 2);
        // 0.9 * 256 * 256 = 58982.4 -> 58982 (the paper's 90% of a 256x256 layer).
        assert_eq!(prune_count(0.9, 256 * 256).unwrap(), 58982);
    }

    #[test]
    fn count_rejects_out_of_range() {
        for bad in [-0.01, 1.01, f64::NAN] {
            assert!(matches!(
                prune_count(bad, 5),
                Err(PruneError::SparsityOutOfRange { .. })
            ));
        }
    }

    #[test]
    fn smallest_breaks_ties_by_index() {
        // |w| = [1, 0.5, 0.5, 0, 0.5]: 0 (idx 3) first, then the 0.5s in index order 1, 2, 4.
        let w = [1.0, -0.5, 0.5, -0.0, 0.5];
        assert_eq!(smallest(&w, 1), vec![3]);
        assert_eq!(smallest(&w, 3), vec![1, 2, 3]);
        assert_eq!(smallest(&w, 4), vec![1, 2, 3, 4]);
        assert_eq!(smallest(&w, 9), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn negative_zero_ties_with_zero() {
        // total_cmp alone orders -0.0 < 0.0; on |w| they tie and the index decides.
        let w = [0.0, -0.0];
        assert_eq!(smallest(&w, 1), vec![0]);
    }

    #[test]
    fn grow_keeps_old_pruned_and_reaches_target() {
        // Entry 0 is large but already pruned; growing to 2 adds only the smallest alive (idx 2).
        let w = [9.0, 5.0, 1.0, 3.0];
        let mut pruned = [true, false, false, false];
        grow_pruned(&w, &mut pruned, 2);
        assert_eq!(pruned, [true, false, true, false]);
        // A target below the pruned count changes nothing.
        grow_pruned(&w, &mut pruned, 1);
        assert_eq!(pruned, [true, false, true, false]);
    }
}
