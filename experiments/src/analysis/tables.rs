//! The paper's tables built from measured rows, and CSV output (readable by
//! `pandas.read_csv` as is).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;

use crate::analysis::claims::{curves, CellKey, Protocol, Summary};
use crate::replay::cell::{paper_checkpoints, within_paper};
use crate::replay::record::{Network, Row, Table};

/// The distinct values of `items`, each once, in the order they first appear (a table's
/// scenes, whether or not its rows are grouped by scene).
pub fn first_seen<T: PartialEq>(items: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for x in items {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

/// Mean and sample standard deviation (0 for one value).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// A table in the paper's layout: one row per sparsity, one column per paper step, mean
/// test PSNR over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct StepTable {
    pub name: String,
    pub steps: Vec<usize>,
    /// (sparsity, PSNR per step; NaN where missing).
    pub rows: Vec<(f64, Vec<f64>)>,
}

/// Table A1-A4 (`table`), from the rows of its cells: the paper's checkpoints only (a cell
/// retrained until converged has its later ones in [`converged`]).
pub fn step_table(rows: &[Row], table: Table) -> StepTable {
    let mut by: BTreeMap<(i64, usize), Vec<f64>> = BTreeMap::new();
    let target = |r: &Row| {
        if r.network == Network::Fine {
            r.target_fine
        } else {
            r.target_coarse
        }
    };
    for r in rows.iter().filter(|r| r.table == table && within_paper(r)) {
        by.entry(((target(r) * 1000.0).round() as i64, r.paper_step))
            .or_default()
            .push(r.psnr_test);
    }
    let mut steps: Vec<usize> = by.keys().map(|k| k.1).collect();
    steps.sort();
    steps.dedup();
    let mut levels: Vec<i64> = by.keys().map(|k| k.0).collect();
    levels.dedup();
    let rows = levels
        .iter()
        .map(|&l| {
            (
                l as f64 / 1000.0,
                steps
                    .iter()
                    .map(|&s| by.get(&(l, s)).map_or(f64::NAN, |v| mean_std(v).0))
                    .collect(),
            )
        })
        .collect();
    StepTable {
        name: table.name().into(),
        steps,
        rows,
    }
}

/// One cell and seed retrained past the paper's length, or not: where it stopped and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Converged {
    pub cell: String,
    pub seed: u64,
    /// The paper's last checkpoint (paper step) and its test PSNR.
    pub paper_end: usize,
    pub paper_end_db: f64,
    /// The cell's last checkpoint: paper step, preset step, test PSNR.
    pub last_paper_step: usize,
    pub last_step: usize,
    pub last_db: f64,
    /// The trend of the last half at its final sparsity (test PSNR, dB across the half).
    pub trend_db: Option<f64>,
    /// The same over the half before it (the last half of the first half). Each half is one
    /// doubling of the retraining since the last pruning event, so a curve that rises like
    /// the log of its steps gains the same across every half, and passes the rule only once
    /// its gain per doubling falls under [`crate::replay::convergence::MATERIAL_DB`].
    pub prev_trend_db: Option<f64>,
    /// Still rising at its last checkpoint by the rule it was retrained under.
    pub rising: bool,
    /// For a cell still rising: [`crate::replay::cell::projected_end`]. An extrapolation, for
    /// sizing a longer cap, not a result.
    pub projected_paper_step: Option<usize>,
}

/// Per cell and seed, where a replay retrained until converged stopped (empty for a replay
/// that retrained for the paper's length only: no row past it).
pub fn converged(rows: &[Row], rule: crate::replay::convergence::Rule) -> Vec<Converged> {
    if rows.iter().all(within_paper) {
        return Vec::new();
    }
    let mut by: BTreeMap<(String, u64), Vec<Row>> = BTreeMap::new();
    for r in rows {
        by.entry((r.cell.clone(), r.seed)).or_default().push(r.clone());
    }
    by.into_iter()
        .filter_map(|((cell, seed), mut rs)| {
            rs.sort_by_key(|r| r.step);
            let end = *paper_checkpoints(rs[0].method).last()?;
            let at_end = rs.iter().rfind(|r| r.paper_step <= end)?;
            let last = rs.last()?;
            let (prev_trend, trend) = crate::replay::cell::halves(&rs, |r| r.psnr_test);
            let rising = crate::replay::cell::still_rising(&rs, rule);
            let projected = if rising {
                crate::replay::cell::projected_end(&rs, rule)
            } else {
                None
            };
            Some(Converged {
                cell,
                seed,
                paper_end: at_end.paper_step,
                paper_end_db: at_end.psnr_test,
                last_paper_step: last.paper_step,
                last_step: last.step,
                last_db: last.psnr_test,
                trend_db: trend.map(|t| t.gain_db),
                prev_trend_db: prev_trend.map(|t| t.gain_db),
                rising,
                projected_paper_step: projected,
            })
        })
        .collect()
}

/// Writes [`converged`] as CSV.
pub fn write_converged(path: &Path, rows: &[Converged]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "cell",
        "seed",
        "paper_end",
        "psnr_paper_end",
        "last_paper_step",
        "last_step",
        "psnr_last",
        "trend_last_half_db",
        "still_rising",
        "trend_previous_half_db",
        "projected_converged_paper_step",
    ])?;
    for c in rows {
        w.write_record([
            c.cell.clone(),
            c.seed.to_string(),
            c.paper_end.to_string(),
            fmt(c.paper_end_db),
            c.last_paper_step.to_string(),
            c.last_step.to_string(),
            fmt(c.last_db),
            c.trend_db.map_or(String::new(), fmt),
            c.rising.to_string(),
            c.prev_trend_db.map_or(String::new(), fmt),
            c.projected_paper_step.map_or(String::new(), |s| s.to_string()),
        ])?;
    }
    write_csv(path, w)
}

/// Writes a [`StepTable`] as `weights_pruned_pct,<step>,<step>...`.
pub fn write_step_table(path: &Path, t: &StepTable) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["weights_pruned_pct".to_string()];
    header.extend(t.steps.iter().map(|s| s.to_string()));
    w.write_record(&header)?;
    for (s, vals) in &t.rows {
        let mut rec = vec![format!("{}", (s * 100.0).round())];
        rec.extend(vals.iter().map(|v| fmt(*v)));
        w.write_record(&rec)?;
    }
    write_csv(path, w)
}

/// Table 1 in the paper's layout under `protocol` (NaN where a cell is missing): per
/// sparsity, one-shot coarse, one-shot fine, iterative coarse, iterative fine. Seeds are
/// averaged per checkpoint first; only checkpoints after pruning is complete count
/// (see [`crate::analysis::claims`]).
pub fn table1(rows: &[Row], protocol: Protocol) -> Vec<(f64, [f64; 4])> {
    Summary::from_rows(rows, protocol)
        .table1()
        .into_iter()
        .map(|(s, v)| (s, v.map(|x| x.unwrap_or(f64::NAN))))
        .collect()
}

/// Writes Table 1 (`weights_pruned_pct,one_shot_coarse,one_shot_fine,iterative_coarse,iterative_fine`).
pub fn write_table1(path: &Path, t: &[(f64, [f64; 4])]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "weights_pruned_pct",
        "one_shot_coarse",
        "one_shot_fine",
        "iterative_coarse",
        "iterative_fine",
    ])?;
    for (s, v) in t {
        let mut rec = vec![format!("{}", (s * 100.0).round())];
        rec.extend(v.iter().map(|x| fmt(*x)));
        w.write_record(&rec)?;
    }
    write_csv(path, w)
}

/// Writes one line per (cell without seed, protocol): mean and sample std over seeds of
/// the protocol's test PSNR, the number of seeds, and the fraction of all weights removed.
pub fn write_summaries(path: &Path, rows: &[Row]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "table",
        "network",
        "method",
        "target_coarse_pct",
        "target_fine_pct",
        "protocol",
        "psnr_mean",
        "psnr_std",
        "seeds",
        "removed_frac",
    ])?;
    let mut by_seed: BTreeMap<u64, Vec<Row>> = BTreeMap::new();
    for r in rows {
        by_seed.entry(r.seed).or_default().push(r.clone());
    }
    for p in Protocol::ALL {
        let mut per_key: BTreeMap<CellKey, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
        for rs in by_seed.values() {
            for c in curves(rs) {
                if let Some(pt) = c.selected(p) {
                    let e = per_key.entry(c.key.clone()).or_default();
                    e.0.push(pt.psnr_test);
                    e.1.push(pt.removed_frac);
                }
            }
        }
        for (k, (v, removed)) in per_key {
            let (m, sd) = mean_std(&v);
            w.write_record([
                k.table.name().into(),
                k.network.name().into(),
                k.method.name().into(),
                k.coarse_pct.to_string(),
                k.fine_pct.to_string(),
                p.name().into(),
                fmt(m),
                if v.len() > 1 { fmt(sd) } else { String::new() },
                v.len().to_string(),
                format!("{:.4}", mean_std(&removed).0),
            ])?;
        }
    }
    write_csv(path, w)
}

/// Writes the tidy CSV: one line per (cell, seed, step).
/// Reads a tidy CSV back (as `write_tidy` writes it); a malformed row is named by its line.
///
/// # Errors
/// The file cannot be read, a row is malformed, or there are no rows.
pub fn read_tidy(path: &Path) -> Result<Vec<Row>> {
    use anyhow::Context as _;
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let rows: Vec<Row> = reader
        .deserialize()
        .enumerate()
        .map(|(i, r)| r.with_context(|| format!("{}: malformed row {}", path.display(), i + 2)))
        .collect::<Result<_>>()?;
    anyhow::ensure!(!rows.is_empty(), "{} has no rows", path.display());
    Ok(rows)
}

/// The rows of cells that ended `ok`: what every table, mean and plot is built from.
pub fn ok_rows(rows: &[Row]) -> Vec<Row> {
    rows.iter()
        .filter(|r| r.status == crate::replay::record::Status::Ok)
        .cloned()
        .collect()
}

pub fn write_tidy(path: &Path, rows: &[Row]) -> Result<()> {
    write_rows(path, rows)
}

/// Writes serialisable rows as a CSV with a header, atomically.
pub fn write_rows<T: serde::Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r)?;
    }
    write_csv(path, w)
}

pub(crate) fn fmt(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        String::new()
    }
}

pub(crate) fn write_csv(path: &Path, w: csv::Writer<Vec<u8>>) -> Result<()> {
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("csv: {e}"))?;
    nerf::write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::first_seen;

    #[test]
    fn first_seen_keeps_each_value_once_where_it_first_appears() {
        assert_eq!(first_seen(["b", "a", "b", "c", "a"]), vec!["b", "a", "c"]);
        assert!(first_seen(Vec::<u8>::new()).is_empty());
    }
}
