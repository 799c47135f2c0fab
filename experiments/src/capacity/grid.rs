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
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Grid {
    /// Every width x depth x samples (45 sizes).
    Full,
    /// [`BASE`] with one of width, depth or samples changed at a time (9 sizes).
    Axes,
    /// These sizes: for example below the grid's edge, when the best size was its smallest.
    Sizes(Vec<Size>),
}

impl Grid {
    /// As typed on the command line: `full`, `axes`, or the sizes' ids joined by commas.
    pub fn name(&self) -> String {
        match self {
            Self::Full => "full".into(),
            Self::Axes => "axes".into(),
            Self::Sizes(s) => s.iter().map(Size::id).collect::<Vec<_>>().join(","),
        }
    }
}

impl std::str::FromStr for Grid {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "full" => Ok(Self::Full),
            "axes" => Ok(Self::Axes),
            list => {
                let sizes = list
                    .split(',')
                    .map(|one| {
                        one.trim().parse::<Size>().map_err(|e| {
                            anyhow::anyhow!(
                                "unknown grid {list:?}: {e}; expected full, axes or sizes like 4x16-32+64,2x16-32+64"
                            )
                        })
                    })
                    .collect::<Result<Vec<Size>>>()?;
                Ok(Self::Sizes(sizes))
            }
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

    /// The sizes one step smaller than this one along each axis: half the width (kept even),
    /// half the depth, half the samples; what to sweep next when this size was the best and
    /// the grid's smallest.
    pub fn below(&self) -> Vec<Size> {
        let mut out = Vec::new();
        if self.width >= 4 {
            let width = (self.width / 2) & !1;
            out.push(Size { width, ..*self });
        }
        if self.depth >= 2 {
            out.push(Size {
                depth: self.depth / 2,
                ..*self
            });
        }
        if self.n_coarse >= 2 && self.n_fine >= 2 {
            out.push(Size {
                n_coarse: self.n_coarse / 2,
                n_fine: self.n_fine / 2,
                ..*self
            });
        }
        out
    }
}

impl std::str::FromStr for Size {
    type Err = anyhow::Error;
    /// The form [`Size::id`] writes: `DEPTHxWIDTH-COARSE+FINE`, each a positive whole number,
    /// the width even (the fused step's pairs).
    fn from_str(s: &str) -> Result<Self> {
        let bad = || anyhow::anyhow!("size {s:?} is not DEPTHxWIDTH-COARSE+FINE (e.g. 4x16-32+64)");
        let (dw, samples) = s.split_once('-').ok_or_else(bad)?;
        let (d, w) = dw.split_once('x').ok_or_else(bad)?;
        let (c, f) = samples.split_once('+').ok_or_else(bad)?;
        let n = |t: &str| t.parse::<usize>().ok().filter(|&v| v > 0).ok_or_else(bad);
        let size = Size {
            depth: n(d)?,
            width: n(w)?,
            n_coarse: n(c)?,
            n_fine: n(f)?,
        };
        if !size.width.is_multiple_of(2) {
            bail!("size {s:?}: the width must be even");
        }
        Ok(size)
    }
}

/// The sizes of a grid, smallest first (by width, then depth, then samples).
pub fn grid(g: &Grid) -> Vec<Size> {
    if let Grid::Sizes(list) = g {
        let mut out = list.clone();
        out.sort_by_key(|s| (s.width, s.depth, s.n_coarse, s.n_fine));
        out.dedup();
        return out;
    }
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
                if *g == Grid::Full || changed.iter().filter(|c| **c).count() <= 1 {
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
        assert_eq!(grid(&Grid::Full).len(), 5 * 3 * 3);
        let s: Size = "4x8-16+32".parse().unwrap();
        let below: Vec<String> = s.below().iter().map(Size::id).collect();
        assert_eq!(below, ["4x4-16+32", "2x8-16+32", "4x8-8+16"]);
        let tiny: Size = "1x2-1+1".parse().unwrap();
        assert!(tiny.below().is_empty());
        let axes = grid(&Grid::Axes);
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

    #[test]
    fn a_grid_of_named_sizes_reads_back_as_it_prints() {
        let g: Grid = "4x16-32+64,2x8-16+32,4x16-32+64".parse().unwrap();
        let sizes = grid(&g);
        // Sorted smallest first, the repeat dropped; printed as typed, so --plan's cells hash
        // like the whole run's.
        assert_eq!(
            sizes.iter().map(Size::id).collect::<Vec<_>>(),
            ["2x8-16+32", "4x16-32+64"]
        );
        assert_eq!(g.name().parse::<Grid>().unwrap(), g);
        for bad in [
            "4x16",
            "4x16-32",
            "0x16-32+64",
            "4x15-32+64",
            "4x16-32+64,",
            "ax16-32+64",
        ] {
            let e = bad.parse::<Grid>().unwrap_err().to_string();
            assert!(
                e.contains("expected full, axes or sizes") || e.contains("even"),
                "{bad}: {e}"
            );
        }
    }
}
