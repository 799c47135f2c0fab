//! Criteria: which weights a unit loses first, as a score per weight (lowest pruned first).
//!
//! A [`Scope`](crate::Scope) decides which tensors form a unit and how many of its entries
//! are pruned; a criterion decides which. The pruning order is the score's magnitude
//! ([`magnitude_order`](crate::magnitude_order): `|score|`, ties to the lower index), so a
//! criterion only has to say how it scores a unit's flat vector of weights.
//!
//! - [`Magnitude`]: the score is the weight (the paper's magnitude pruning).
//! - [`Random`]: the score is a fixed pseudo-random number per weight, drawn from the seed,
//!   the unit's name and the weight's index. Pruning at equal sparsity by it is the control a
//!   reviewer asks for first: what magnitude buys over chance. Since the scores do not change
//!   as the weights do, an iterative schedule prunes the same weights as one shot to its
//!   final sparsity (the masks grow along one random order).
//! - [`Movement`]: movement pruning (Sanh, Wolf and Rush 2020, first order): the score of a
//!   weight is `-sum over the steps trained of w * dL/dw`, accumulated from the gradients a
//!   training hook sees; the weights moving towards zero go first. It needs training between
//!   rounds (an iterative schedule whose first round comes after some steps).

/// How a unit's weights are ranked for pruning.
pub trait Criterion: Send + Sync {
    /// Name as in tables and on the command line.
    fn name(&self) -> &'static str;

    /// One score per entry of `values` (the unit `unit`'s weights, flat, the tensors named
    /// in `members` concatenated in that order); entries of smallest `|score|` are pruned
    /// first, ties to the lower index.
    fn scores(&self, unit: &str, members: &[&str], values: &[f32]) -> Vec<f32>;
}

/// Magnitude pruning: the smallest `|w|` first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Magnitude;

impl Criterion for Magnitude {
    fn name(&self) -> &'static str {
        "magnitude"
    }

    fn scores(&self, _unit: &str, _members: &[&str], values: &[f32]) -> Vec<f32> {
        values.to_vec()
    }
}

/// Random pruning: a uniform score in `[0, 1)` per weight from `(seed, unit, index)`, the
/// same on every call, independent of the weights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Random {
    pub seed: u64,
}

/// splitmix64's finaliser: a bijection of `u64` whose outputs pass as independent.
fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a of a name: units of one model get unrelated orders.
fn fnv(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

impl Criterion for Random {
    fn name(&self) -> &'static str {
        "random"
    }

    fn scores(&self, unit: &str, _members: &[&str], values: &[f32]) -> Vec<f32> {
        let base = splitmix(self.seed ^ fnv(unit));
        (0..values.len() as u64)
            // The top 24 bits: exact in f32, so distinct draws stay distinct.
            .map(|i| (splitmix(base.wrapping_add(i)) >> 40) as f32 / 16_777_216.0)
            .collect()
    }
}

/// Movement pruning's scores, by tensor name: `S -= w * g` at every step trained
/// ([`Movement::accumulate`]), so a weight that training pushes away from zero gains and one it
/// pulls towards zero loses. As a criterion the lowest `S` goes first; a unit with a member
/// never accumulated scores 0 everywhere (its ties fall to the lower index).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Movement {
    scores: std::collections::BTreeMap<String, Vec<f32>>,
}

impl Movement {
    /// No scores yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one step: `S[i] -= weights[i] * grads[i]` for the tensor `name`.
    ///
    /// # Panics
    /// If `weights` and `grads` differ in length, or differ from an earlier step's length.
    pub fn accumulate(&mut self, name: &str, weights: &[f32], grads: &[f32]) {
        assert_eq!(
            weights.len(),
            grads.len(),
            "movement: {name}: weights and gradients differ in length"
        );
        let s = self
            .scores
            .entry(name.to_string())
            .or_insert_with(|| vec![0.0; weights.len()]);
        assert_eq!(s.len(), weights.len(), "movement: {name} changed length");
        for ((s, &w), &g) in s.iter_mut().zip(weights).zip(grads) {
            *s -= w * g;
        }
    }

    /// The scores as named tensors (flat), to be saved beside a checkpoint.
    pub fn to_tensors(&self) -> Vec<crate::NamedTensor> {
        self.scores
            .iter()
            .map(|(n, s)| {
                crate::NamedTensor::new(n.clone(), vec![s.len()], s.clone()).expect("a flat tensor fits its shape")
            })
            .collect()
    }

    /// Scores read back from [`Movement::to_tensors`].
    pub fn from_tensors(tensors: Vec<crate::NamedTensor>) -> Self {
        Self {
            scores: tensors.into_iter().map(|t| (t.name, t.data)).collect(),
        }
    }

    /// The score of tensor `name` (None before its first step).
    pub fn get(&self, name: &str) -> Option<&[f32]> {
        self.scores.get(name).map(Vec::as_slice)
    }
}

impl Criterion for Movement {
    fn name(&self) -> &'static str {
        "movement"
    }

    fn scores(&self, _unit: &str, members: &[&str], values: &[f32]) -> Vec<f32> {
        let mut s = Vec::with_capacity(values.len());
        for m in members {
            match self.scores.get(*m) {
                Some(v) => s.extend_from_slice(v),
                None => return vec![0.0; values.len()],
            }
        }
        if s.len() != values.len() {
            return vec![0.0; values.len()];
        }
        // The order is by |score|: shifted to start at 0, the lowest S comes first.
        let min = s.iter().copied().fold(f32::INFINITY, f32::min);
        s.iter().map(|x| x - min).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_scores_repeat_and_depend_on_seed_and_unit() {
        let w = vec![0.0f32; 1000];
        let a = Random { seed: 1 }.scores("fc.weight", &[], &w);
        assert_eq!(a, Random { seed: 1 }.scores("fc.weight", &[], &w));
        assert_ne!(a, Random { seed: 2 }.scores("fc.weight", &[], &w));
        assert_ne!(a, Random { seed: 1 }.scores("fc2.weight", &[], &w));
        assert!(a.iter().all(|s| (0.0..1.0).contains(s)));
        // Uniform enough: each tenth of [0, 1) holds 100 +- 40 of 1000 draws.
        for d in 0..10 {
            let n = a.iter().filter(|&&s| (s * 10.0) as usize == d).count();
            assert!((60..=140).contains(&n), "decile {d} holds {n} of 1000");
        }
    }

    #[test]
    fn random_scores_ignore_the_weights() {
        let r = Random { seed: 7 };
        assert_eq!(
            r.scores("u", &[], &[1.0, 2.0, 3.0]),
            r.scores("u", &[], &[-9.0, 0.0, 5.0])
        );
    }

    #[test]
    fn magnitude_scores_are_the_weights() {
        assert_eq!(Magnitude.scores("u", &[], &[1.0, -2.0]), vec![1.0, -2.0]);
    }

    #[test]
    fn movement_prunes_what_training_pulls_towards_zero_first() {
        // Weights 1, 1, -1, -1; gradients push entry 0 up (away from 0: g < 0 for w > 0),
        // entry 1 down (towards 0), entry 2 towards 0 (w < 0, g < 0), entry 3 away.
        let mut m = Movement::new();
        m.accumulate("a", &[1.0, 1.0, -1.0, -1.0], &[-2.0, 3.0, -1.0, 0.5]);
        assert_eq!(m.get("a").unwrap(), &[2.0, -3.0, -1.0, 0.5]);
        // As one unit with b (not accumulated: the unit falls back to zeros) or alone.
        let s = m.scores("u", &["a"], &[0.0; 4]);
        let scope_order = crate::smallest(&s, 2);
        assert_eq!(scope_order, vec![1, 2], "the two pulled towards zero go first");
        assert_eq!(m.scores("u", &["a", "b"], &[0.0; 6]), vec![0.0; 6]);
        // Round trip through tensors.
        assert_eq!(Movement::from_tensors(m.to_tensors()), m);
    }
}
