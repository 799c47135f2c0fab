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

/// How a unit's weights are ranked for pruning.
pub trait Criterion: Send + Sync {
    /// Name as in tables and on the command line.
    fn name(&self) -> &'static str;

    /// One score per entry of `values` (the unit `unit`'s weights, flat, in concatenation
    /// order); entries of smallest `|score|` are pruned first, ties to the lower index.
    fn scores(&self, unit: &str, values: &[f32]) -> Vec<f32>;
}

/// Magnitude pruning: the smallest `|w|` first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Magnitude;

impl Criterion for Magnitude {
    fn name(&self) -> &'static str {
        "magnitude"
    }

    fn scores(&self, _unit: &str, values: &[f32]) -> Vec<f32> {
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

    fn scores(&self, unit: &str, values: &[f32]) -> Vec<f32> {
        let base = splitmix(self.seed ^ fnv(unit));
        (0..values.len() as u64)
            // The top 24 bits: exact in f32, so distinct draws stay distinct.
            .map(|i| (splitmix(base.wrapping_add(i)) >> 40) as f32 / 16_777_216.0)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_scores_repeat_and_depend_on_seed_and_unit() {
        let w = vec![0.0f32; 1000];
        let a = Random { seed: 1 }.scores("fc.weight", &w);
        assert_eq!(a, Random { seed: 1 }.scores("fc.weight", &w));
        assert_ne!(a, Random { seed: 2 }.scores("fc.weight", &w));
        assert_ne!(a, Random { seed: 1 }.scores("fc2.weight", &w));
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
        assert_eq!(r.scores("u", &[1.0, 2.0, 3.0]), r.scores("u", &[-9.0, 0.0, 5.0]));
    }

    #[test]
    fn magnitude_scores_are_the_weights() {
        assert_eq!(Magnitude.scores("u", &[1.0, -2.0]), vec![1.0, -2.0]);
    }
}
