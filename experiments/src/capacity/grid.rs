//! The capacity sweep's grid: the widths, depths and sample counts it tries, the sizes of a
//! grid, and its jobs (a dense size, or a large size pruned and retrained).

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

use crate::replay::record::Method;

/// Widths, depths and (coarse, fine) samples of the sweep.
pub const WIDTHS: [usize; 5] = [16, 32, 64, 128, 256];
pub const DEPTHS: [usize; 3] = [2, 4, 8];
pub const SAMPLES: [(usize, usize); 3] = [(16, 32), (32, 64), (64, 128)];
/// The size every axis of [`Grid::Axes`] is varied around: the `reduced` preset's.
pub const BASE: Size = Size {
    width: 64,
    depth: 4,
    n_coarse: 32,
    n_fine: 64,
};

/// Which sizes a sweep trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grid {
    /// Every width x depth x samples (45 sizes).
    Full,
    /// [`BASE`] with one of width, depth or samples changed at a time (9 sizes).
    Axes,
}

impl std::str::FromStr for Grid {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "full" => Ok(Self::Full),
            "axes" => Ok(Self::Axes),
            other => bail!("unknown grid {other:?}; expected full or axes"),
        }
    }
}

/// A field's width and depth (skip layer at depth / 2) and its samples per ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Size {
    pub width: usize,
    pub depth: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
}

impl Size {
    /// `4x64-32+64`: depth x width, coarse + fine samples.
    pub fn id(&self) -> String {
        format!("{}x{}-{}+{}", self.depth, self.width, self.n_coarse, self.n_fine)
    }
}

/// The sizes of a grid, smallest first (by width, then depth, then samples).
pub fn grid(g: Grid) -> Vec<Size> {
    let mut out = Vec::new();
    for &width in &WIDTHS {
        for &depth in &DEPTHS {
            for &(n_coarse, n_fine) in &SAMPLES {
                let s = Size {
                    width,
                    depth,
                    n_coarse,
                    n_fine,
                };
                let changed = [width != BASE.width, depth != BASE.depth, n_coarse != BASE.n_coarse];
                if g == Grid::Full || changed.iter().filter(|c| **c).count() <= 1 {
                    out.push(s);
                }
            }
        }
    }
    out
}

/// A large-sparse model of the sweep: a trained dense size magnitude-pruned (per layer, as
/// the paper, both networks) to `sparsity` and retrained on the paper's schedule scaled to
/// the sweep's steps (one-shot: a tenth of them; iterative: 15%, the first third pruning).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pruned {
    pub from: Size,
    pub method: Method,
    pub sparsity: f64,
}

impl Pruned {
    /// `4x256-32+64-one-shot-90`.
    pub fn id(&self) -> String {
        format!("{}-{}-{:.0}", self.from.id(), self.method.name(), self.sparsity * 100.0)
    }
}

/// The large-sparse models: every size of `sizes` at width 128 or 256 with the base depth
/// and samples, pruned one-shot and iteratively to 50, 75, 90 and 95%.
pub fn pruned_grid(sizes: &[Size]) -> Vec<Pruned> {
    let mut out = Vec::new();
    for from in sizes
        .iter()
        .filter(|s| [128, 256].contains(&s.width) && s.depth == BASE.depth && s.n_coarse == BASE.n_coarse)
    {
        for method in [Method::OneShot, Method::Iterative] {
            for sparsity in [0.5, 0.75, 0.9, 0.95] {
                out.push(Pruned {
                    from: *from,
                    method,
                    sparsity,
                });
            }
        }
    }
    out
}

/// One unit of work of a sweep: a dense size, or a large model pruned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Job {
    Dense(Size),
    Pruned(Pruned),
    /// Under a work budget, the pretraining of a large size that its pruned jobs start from:
    /// shorter than the dense cell, so that pretraining and retraining together spend the
    /// budget. Makes a model, not a row.
    Pretrain(Size),
}

impl Job {
    /// The job's name within a scene's cells (`4x64-32+64`, or the pruned model's).
    pub(crate) fn id(&self) -> String {
        match self {
            Job::Dense(s) => s.id(),
            Job::Pruned(p) => p.id(),
            Job::Pretrain(s) => format!("{}-pretrain", s.id()),
        }
    }
    /// A rough cost, to run the biggest first so that small ones fill the lanes at the end.
    pub(crate) fn cost(&self) -> usize {
        let size = |s: &Size| s.width * s.width * s.depth * (2 * s.n_coarse + s.n_fine);
        match self {
            Job::Dense(s) | Job::Pretrain(s) => size(s) * 10,
            Job::Pruned(p) => size(&p.from),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_have_the_issue_sizes() {
        assert_eq!(grid(Grid::Full).len(), 5 * 3 * 3);
        let axes = grid(Grid::Axes);
        // The base, 4 other widths, 2 other depths, 2 other sample counts.
        assert_eq!(axes.len(), 1 + 4 + 2 + 2);
        assert!(axes.contains(&BASE));
        assert!(axes.iter().all(|s| {
            let changed = [s.width != 64, s.depth != 4, s.n_coarse != 32];
            changed.iter().filter(|c| **c).count() <= 1
        }));
        assert_eq!(BASE.id(), "4x64-32+64");
        assert!("diag".parse::<Grid>().is_err());
    }
}
