//! From measured rows to one PSNR per cell under a checkpoint-selection protocol.
//!
//! Rows of several seeds are first averaged per (cell spec without seed, step) into a
//! [`Curve`]; the protocol then picks one checkpoint of the curve. Only checkpoints where
//! pruning is complete take part (see [`Curve::eligible`]), so an iterative cell is never
//! credited with its still-dense step 0.

use std::collections::{BTreeMap, BTreeSet};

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
fn finite_mean(values: impl Iterator<Item = f64>) -> f64 {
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
