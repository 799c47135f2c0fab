//! Seed-to-seed spread: whether a difference between two methods exceeds it.

use std::collections::BTreeMap;

use super::summary::Summary;

/// Mean and sample standard deviation of per-seed values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (divides by n - 1).
    pub std: f64,
}

/// The spread of the finite `values`; `None` with fewer than two (no sample std).
pub fn spread(values: &[f64]) -> Option<Spread> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Some(Spread {
        n: v.len(),
        mean,
        std: var.sqrt(),
    })
}

/// Two methods compared across seeds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stability {
    pub a: Spread,
    pub b: Spread,
    /// `a.mean - b.mean`.
    pub diff: f64,
    /// The rule: `|a.mean - b.mean| > a.std + b.std`.
    pub beyond_spread: bool,
}

impl Stability {
    /// `a` is better than `b` by more than the combined seed-to-seed spread.
    pub fn a_beats_b(&self) -> bool {
        self.diff > 0.0 && self.beyond_spread
    }
}

/// Compares per-seed values of method `a` against method `b` (e.g. iterative vs one-shot).
/// `None` unless each has at least two finite values.
pub fn stability(a: &[f64], b: &[f64]) -> Option<Stability> {
    let (a, b) = (spread(a)?, spread(b)?);
    let diff = a.mean - b.mean;
    Some(Stability {
        a,
        b,
        diff,
        beyond_spread: diff.abs() > a.std + b.std,
    })
}

/// One value per seed, picked from per-seed summaries (seeds lacking it are skipped), e.g.
/// `per_seed_values(&s, |s| s.psnr(Method::Iterative, Network::Fine, 90))`.
pub fn per_seed_values(per_seed: &BTreeMap<u64, Summary>, get: impl Fn(&Summary) -> Option<f64>) -> Vec<f64> {
    per_seed.values().filter_map(get).collect()
}
