//! From measured rows to a curve per cell (seeds averaged per checkpoint) and the checkpoint a
//! protocol picks from it.
//!
//! Rows of several seeds are first averaged per (cell spec without seed, step) into a
//! [`Curve`]; the protocol then picks one checkpoint of the curve. Only checkpoints where
//! pruning is complete take part (see [`Curve::eligible`]), so an iterative cell is never
//! credited with its still-dense step 0.

use std::collections::BTreeMap;

use crate::replay::cell::within_paper;
use crate::replay::convergence::Trend;
use crate::replay::record::{Method, Network, Row, Status, Table};

/// How one PSNR is chosen among a cell's checkpoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Protocol {
    /// The paper's: the maximum test PSNR over the checkpoints (selects on the test set).
    MaxOverCheckpoints,
    /// The test PSNR at the last checkpoint.
    Final,
    /// The test PSNR at the checkpoint with the best val PSNR (ties: the earliest).
    ValSelected,
}

impl Protocol {
    /// All protocols, the paper's first.
    pub const ALL: [Protocol; 3] = [Protocol::MaxOverCheckpoints, Protocol::Final, Protocol::ValSelected];

    /// Name as in CSV files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::MaxOverCheckpoints => "max-over-checkpoints",
            Self::Final => "final",
            Self::ValSelected => "val-selected",
        }
    }
}

/// Measured sparsity within this of the cell's final sparsity counts as "pruning complete".
/// Iterative rounds step by at least 5 points, so this only absorbs stray exact zeros.
pub const SPARSITY_TOL: f64 = 1e-3;

/// A fraction as whole percent, the key cells are matched by (0.95 -> 95).
pub fn percent(fraction: f64) -> u32 {
    (fraction * 100.0).round() as u32
}

/// A cell's spec without its seed: what seeds are averaged over.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CellKey {
    pub table: Table,
    pub network: Network,
    pub method: Method,
    /// Target sparsities in whole percent.
    pub coarse_pct: u32,
    pub fine_pct: u32,
}

impl CellKey {
    /// The key of the cell `row` belongs to.
    pub fn of(row: &Row) -> Self {
        Self {
            table: row.table,
            network: row.network,
            method: row.method,
            coarse_pct: percent(row.target_coarse),
            fine_pct: percent(row.target_fine),
        }
    }

    /// The target of the pruned network (coarse for a CFP or dense cell).
    pub fn pct(&self) -> u32 {
        match self.network {
            Network::Fine => self.fine_pct,
            _ => self.coarse_pct,
        }
    }
}

/// One checkpoint of a cell, averaged over its seeds (non-finite values left out of each mean;
/// NaN where no seed has a finite value).
#[derive(Clone, Debug, PartialEq)]
pub struct CurvePoint {
    pub step: usize,
    pub paper_step: usize,
    pub psnr_test: f64,
    pub psnr_val: f64,
    pub sparsity_coarse: f64,
    pub sparsity_fine: f64,
    pub removed_frac: f64,
    /// Rows (seeds) averaged into this point.
    pub seeds: usize,
}

/// A cell's checkpoints, sorted by step.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub key: CellKey,
    pub points: Vec<CurvePoint>,
}

/// Mean of the finite values; NaN if there are none. Summed as offsets from the first
/// value, so equal values (e.g. the shared pretrained model's step 0) average exactly.
pub(super) fn finite_mean(values: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = values.filter(|v| v.is_finite()).collect();
    match v.first() {
        None => f64::NAN,
        Some(&x0) => x0 + v.iter().map(|x| x - x0).sum::<f64>() / v.len() as f64,
    }
}

/// Groups `rows` by cell (seed dropped) and averages each step over the seeds present at it;
/// rows of cells that did not end `ok` (collapsed or diverged) are left out: they are counted
/// and named by the report, never averaged in.
/// Past the paper's length (a replay retrained until converged), a seed that stopped earlier,
/// converged or at its cap, holds its last checkpoint's values at the steps other seeds went
/// on to, so every point past it averages the same seeds. Curves come out sorted by key.
pub fn curves(rows: &[Row]) -> Vec<Curve> {
    let mut groups: BTreeMap<CellKey, BTreeMap<usize, Vec<&Row>>> = BTreeMap::new();
    let mut last: BTreeMap<(CellKey, u64), &Row> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.status == Status::Ok) {
        groups
            .entry(CellKey::of(r))
            .or_default()
            .entry(r.step)
            .or_default()
            .push(r);
        let l = last.entry((CellKey::of(r), r.seed)).or_insert(r);
        if r.step > l.step {
            *l = r;
        }
    }
    for ((key, _), l) in last {
        let steps = groups.get_mut(&key).expect("grouped above");
        for (_, rs) in steps.range_mut(l.step + 1..) {
            // Only at checkpoints past the paper's length: a seed that failed within it holds nothing.
            if rs.iter().all(|r| !within_paper(r)) && !rs.iter().any(|r| r.seed == l.seed) {
                rs.push(l);
            }
        }
    }
    groups
        .into_iter()
        .map(|(key, steps)| Curve {
            key,
            points: steps
                .into_iter()
                .map(|(step, rs)| {
                    let mean = |f: fn(&Row) -> f64| finite_mean(rs.iter().map(|r| f(r)));
                    CurvePoint {
                        step,
                        paper_step: rs[0].paper_step,
                        psnr_test: mean(|r| r.psnr_test),
                        psnr_val: mean(|r| r.psnr_val),
                        sparsity_coarse: mean(|r| r.sparsity_coarse),
                        sparsity_fine: mean(|r| r.sparsity_fine),
                        removed_frac: mean(|r| r.removed_frac),
                        seeds: rs.len(),
                    }
                })
                .collect(),
        })
        .collect()
}

/// Index of the checkpoint `protocol` picks among `points` (all assumed eligible, sorted by
/// step); `None` if no point has the values the protocol needs finite.
///
/// Max: the largest finite test PSNR (ties: earliest). Final: the last point with a finite
/// test PSNR. ValSelected: the largest finite val PSNR among points whose test PSNR is
/// finite (ties: earliest).
pub fn select(points: &[CurvePoint], protocol: Protocol) -> Option<usize> {
    let argmax = |key: fn(&CurvePoint) -> f64| {
        let mut best: Option<usize> = None;
        for (i, p) in points.iter().enumerate() {
            if p.psnr_test.is_finite() && key(p).is_finite() && best.is_none_or(|b| key(p) > key(&points[b])) {
                best = Some(i);
            }
        }
        best
    };
    match protocol {
        Protocol::MaxOverCheckpoints => argmax(|p| p.psnr_test),
        Protocol::Final => points.iter().rposition(|p| p.psnr_test.is_finite()),
        Protocol::ValSelected => argmax(|p| p.psnr_val),
    }
}

impl Curve {
    /// The checkpoints where pruning is complete: both networks' measured sparsity within
    /// [`SPARSITY_TOL`] of the cell's last checkpoint. All of a one-shot or dense cell; from
    /// the last pruning round on for an iterative cell (paper step 10k at the paper's schedule).
    pub fn eligible(&self) -> Vec<CurvePoint> {
        let Some(last) = self.points.last() else {
            return Vec::new();
        };
        let done = |p: &CurvePoint| {
            p.sparsity_coarse >= last.sparsity_coarse - SPARSITY_TOL
                && p.sparsity_fine >= last.sparsity_fine - SPARSITY_TOL
        };
        self.points.iter().filter(|p| done(p)).cloned().collect()
    }

    /// The eligible checkpoint `protocol` picks.
    pub fn selected(&self, protocol: Protocol) -> Option<CurvePoint> {
        let eligible = self.eligible();
        select(&eligible, protocol).map(|i| eligible[i].clone())
    }

    /// The test PSNR `protocol` reports for this cell.
    pub fn psnr(&self, protocol: Protocol) -> Option<f64> {
        self.selected(protocol).map(|p| p.psnr_test)
    }

    /// The least-squares trend of the last half of the eligible checkpoints' test PSNRs.
    pub fn trend(&self) -> Option<Trend> {
        let pts: Vec<(f64, f64)> = self.eligible().iter().map(|p| (p.step as f64, p.psnr_test)).collect();
        Trend::of(&pts)
    }

    /// The checkpoint at step 0, if recorded.
    pub fn step0(&self) -> Option<&CurvePoint> {
        self.points.first().filter(|p| p.step == 0)
    }
}
