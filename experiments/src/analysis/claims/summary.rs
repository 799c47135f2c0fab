//! One PSNR per cell under a checkpoint-selection protocol ([`Summary`]), read from the
//! cells' curves (`curve.rs`), and the values a claim compares ([`Side`]).

use std::collections::{BTreeMap, BTreeSet};

use super::curve::{curves, finite_mean, percent, CellKey, Protocol, SPARSITY_TOL};
use crate::replay::convergence::Trend;
use crate::replay::record::{Method, Network, Row, Status, Table};

/// Where the dense reference of a [`Summary`] came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DenseSource {
    /// The dense control cell (table `dense`), under the summary's protocol.
    Control,
    /// The unpruned model at step 0 (the paper's 37.02).
    Pretrained,
}

/// One value a claim compares, as a [`Summary`] holds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Side {
    /// A single-network cell (Tables A1-A4) under the summary's protocol.
    Cell(Method, Network, u32),
    /// The same cell at its last checkpoint, whatever the protocol.
    Last(Method, Network, u32),
    /// The same cell at a checkpoint on the paper's time axis (e.g. 5,000).
    At(Method, Network, u32, usize),
    /// A one-shot cell at step 0: just pruned, not retrained.
    Step0(Network, u32),
    /// A cell of table `CFP` by (coarse %, fine %), under the protocol.
    Cfp(u32, u32),
    /// The dense reference (see [`Summary::dense`]).
    Dense,
    /// The unpruned model at step 0.
    Pretrained,
}

impl Side {
    /// How a report names the value: `fine one-shot 80%`, `CFP 90/50`, `dense`.
    pub fn name(self) -> String {
        match self {
            Side::Cell(m, n, p) => format!("{} {} {p}%", n.name(), m.name()),
            Side::Last(m, n, p) => format!("{} {} {p}% final", n.name(), m.name()),
            Side::At(m, n, p, s) => format!("{} {} {p}% at {}k", n.name(), m.name(), s / 1000),
            Side::Step0(n, p) => format!("{} one-shot {p}% step 0", n.name()),
            Side::Cfp(c, f) => format!("CFP {c}/{f}"),
            Side::Dense => "dense".into(),
            Side::Pretrained => "pretrained".into(),
        }
    }
}

/// Table 1 and the references the claims need, under one protocol. PSNRs in dB (test).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub protocol: Protocol,
    /// Single-network cells (Tables A1-A4) by (method, pruned network, target %).
    pub cells: BTreeMap<(Method, Network, u32), f64>,
    /// Step-0 PSNR (just pruned, not retrained) of one-shot cells by (network, target %).
    pub step0: BTreeMap<(Network, u32), f64>,
    /// Cells of table `CFP` by (coarse %, fine %).
    pub cfp: BTreeMap<(u32, u32), f64>,
    /// The dense control cell (table `dense`) under the protocol.
    pub dense_control: Option<f64>,
    /// Mean step-0 PSNR of the cells still unpruned at step 0 (iterative, CFP, dense control).
    pub pretrained: Option<f64>,
    /// Single-network cells' test PSNR at every checkpoint, by (method, network, %, paper step).
    pub at: BTreeMap<(Method, Network, u32, usize), f64>,
    /// Single-network cells' test PSNR at their last checkpoint.
    pub last: BTreeMap<(Method, Network, u32), f64>,
    /// Each trained value's trend over the last half of its checkpoints where pruning is
    /// complete ([`Trend`]): how far from converged it still was. Keyed by [`Side::Cell`],
    /// [`Side::Cfp`] and [`Side::Dense`] (the dense control only).
    pub trends: BTreeMap<Side, Trend>,
    /// Cells of these rows that did not end `ok` on some seed (their rows are left out).
    pub failed: BTreeSet<CellKey>,
}

impl Summary {
    /// Summarises `rows` (any mix of cells and seeds; seeds are averaged) under `protocol`.
    pub fn from_rows(rows: &[Row], protocol: Protocol) -> Self {
        let mut s = Self {
            protocol,
            cells: BTreeMap::new(),
            step0: BTreeMap::new(),
            cfp: BTreeMap::new(),
            dense_control: None,
            pretrained: None,
            at: BTreeMap::new(),
            last: BTreeMap::new(),
            trends: BTreeMap::new(),
            failed: rows
                .iter()
                .filter(|r| r.status != Status::Ok)
                .map(CellKey::of)
                .collect(),
        };
        let mut unpruned_step0 = Vec::new();
        for c in curves(rows) {
            let k = &c.key;
            if let Some(p) = c
                .step0()
                .filter(|p| p.sparsity_coarse < SPARSITY_TOL && p.sparsity_fine < SPARSITY_TOL)
            {
                unpruned_step0.push(p.psnr_test);
            }
            // Tables A1-A4 only: the paper's claims are about magnitude pruning.
            let single = k.table.is_single();
            if let Some(p) = c
                .step0()
                .filter(|p| single && k.method == Method::OneShot && p.psnr_test.is_finite())
            {
                s.step0.insert((k.network, k.pct()), p.psnr_test);
            }
            if single {
                for p in c.points.iter().filter(|p| p.psnr_test.is_finite()) {
                    s.at.insert((k.method, k.network, k.pct(), p.paper_step), p.psnr_test);
                }
                if let Some(p) = c.points.last().filter(|p| p.psnr_test.is_finite()) {
                    s.last.insert((k.method, k.network, k.pct()), p.psnr_test);
                }
            }
            let side = match k.table {
                Table::Dense => Some(Side::Dense),
                Table::Cfp => Some(Side::Cfp(k.coarse_pct, k.fine_pct)),
                _ if single => Some(Side::Cell(k.method, k.network, k.pct())),
                _ => None,
            };
            // The trend reads the checkpoints, not the protocol's pick: it exists where the
            // protocol has no value (the paper under a val-selected protocol).
            if let (Some(side), Some(t)) = (side, c.trend()) {
                s.trends.entry(side).or_insert(t);
            }
            let Some(psnr) = c.psnr(protocol) else {
                continue;
            };
            match side {
                Some(Side::Dense) => s.dense_control = s.dense_control.or(Some(psnr)),
                Some(Side::Cfp(cp, fp)) => {
                    s.cfp.insert((cp, fp), psnr);
                }
                Some(Side::Cell(m, n, p)) => {
                    s.cells.insert((m, n, p), psnr);
                }
                _ => {}
            }
        }
        let pre = finite_mean(unpruned_step0.into_iter());
        s.pretrained = pre.is_finite().then_some(pre);
        s
    }

    /// The checkpoint noise pooled over the trends of every summary in `seeds`.
    pub fn noise<'a>(seeds: impl IntoIterator<Item = &'a Summary>) -> Option<crate::replay::convergence::Noise> {
        crate::replay::convergence::Noise::pooled(seeds.into_iter().flat_map(|s| s.trends.values()))
    }

    /// One summary per seed, for the stability study.
    pub fn per_seed(rows: &[Row], protocol: Protocol) -> BTreeMap<u64, Summary> {
        let mut by_seed: BTreeMap<u64, Vec<Row>> = BTreeMap::new();
        for r in rows {
            by_seed.entry(r.seed).or_default().push(r.clone());
        }
        by_seed
            .into_iter()
            .map(|(seed, rs)| (seed, Self::from_rows(&rs, protocol)))
            .collect()
    }

    /// PSNR of a single-network cell.
    pub fn psnr(&self, method: Method, network: Network, pct: u32) -> Option<f64> {
        self.cells.get(&(method, network, pct)).copied()
    }

    /// The value of `side`, if the rows have it.
    pub fn value(&self, side: Side) -> Option<f64> {
        match side {
            Side::Cell(m, n, p) => self.psnr(m, n, p),
            Side::Last(m, n, p) => self.last.get(&(m, n, p)).copied(),
            Side::At(m, n, p, s) => self.at.get(&(m, n, p, s)).copied(),
            Side::Step0(n, p) => self.step0.get(&(n, p)).copied(),
            Side::Cfp(c, f) => self.cfp.get(&(c, f)).copied(),
            Side::Dense => self.dense().map(|d| d.0),
            Side::Pretrained => self.pretrained,
        }
    }

    /// Whether `side` was retrained (and so can be unconverged): cells, CFP, the dense control.
    pub fn trained(&self, side: Side) -> bool {
        match side {
            Side::Cell(..) | Side::Cfp(..) => true,
            Side::Dense => self.dense_control.is_some(),
            _ => false,
        }
    }

    /// The dense reference: the dense control cell if there is one, else the pretrained model
    /// (but not in place of a dense control that failed).
    pub fn dense(&self) -> Option<(f64, DenseSource)> {
        if self.dense_control.is_none() && self.lost(Side::Dense) {
            return None;
        }
        self.dense_control
            .map(|v| (v, DenseSource::Control))
            .or(self.pretrained.map(|v| (v, DenseSource::Pretrained)))
    }

    /// Whether the retrained value `side` is still rising by `rule` (a trained value without
    /// a trend counts as rising: nothing shows it settled).
    pub fn rising(&self, side: Side, rule: &crate::replay::convergence::Rule) -> bool {
        self.trained(side) && self.trends.get(&side).is_none_or(|t| rule.rising(t))
    }

    /// Whether `side` belongs to a cell that failed (collapsed or diverged) in these rows.
    pub fn lost(&self, side: Side) -> bool {
        let single = |k: &CellKey| k.table.is_single();
        self.failed.iter().any(|k| match side {
            Side::Cell(m, n, p) | Side::Last(m, n, p) | Side::At(m, n, p, _) => {
                single(k) && (k.method, k.network, k.pct()) == (m, n, p)
            }
            Side::Step0(n, p) => single(k) && (k.method, k.network, k.pct()) == (Method::OneShot, n, p),
            Side::Cfp(c, f) => k.table == Table::Cfp && (k.coarse_pct, k.fine_pct) == (c, f),
            Side::Dense => k.table == Table::Dense,
            Side::Pretrained => false,
        })
    }

    /// Table 1's layout: per paper sparsity, the columns of [`crate::replay::paper::TABLE1_COLUMNS`].
    pub fn table1(&self) -> Vec<(f64, [Option<f64>; 4])> {
        crate::replay::paper::PAPER_SPARSITIES
            .iter()
            .map(|&sp| {
                (
                    sp,
                    crate::replay::paper::TABLE1_COLUMNS.map(|(m, n)| self.psnr(m, n, percent(sp))),
                )
            })
            .collect()
    }
}
