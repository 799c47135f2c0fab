//! The paper's tables built from measured rows, and CSV output (readable by
//! `pandas.read_csv` as is).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;

use crate::record::{Method, Network, Row};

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

/// Table A1-A4 (`table`), from the rows of its cells.
pub fn step_table(rows: &[Row], table: &str) -> StepTable {
    let mut by: BTreeMap<(i64, usize), Vec<f64>> = BTreeMap::new();
    let target = |r: &Row| {
        if r.network == Network::Fine {
            r.target_fine
        } else {
            r.target_coarse
        }
    };
    for r in rows.iter().filter(|r| r.table == table) {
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
        name: table.into(),
        steps,
        rows,
    }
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

/// How a cell's checkpoints become one number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Protocol {
    /// The paper's: the maximum test PSNR over the cell's checkpoints (selects on test).
    Max,
    /// The last checkpoint's test PSNR.
    Final,
    /// The test PSNR of the checkpoint with the best val PSNR.
    ValSelected,
}

impl Protocol {
    pub const ALL: [Protocol; 3] = [Protocol::Max, Protocol::Final, Protocol::ValSelected];
    pub fn name(self) -> &'static str {
        match self {
            Self::Max => "max_test",
            Self::Final => "final",
            Self::ValSelected => "val_selected",
        }
    }
    /// Applies the protocol to one cell's rows (one seed), in step order.
    pub fn apply(self, cell: &[&Row]) -> f64 {
        match self {
            Self::Max => cell.iter().map(|r| r.psnr_test).fold(f64::NAN, f64::max),
            Self::Final => cell
                .iter()
                .max_by_key(|r| r.step)
                .map_or(f64::NAN, |r| r.psnr_test),
            Self::ValSelected => cell
                .iter()
                .max_by(|a, b| a.psnr_val.total_cmp(&b.psnr_val))
                .map_or(f64::NAN, |r| r.psnr_test),
        }
    }
}

/// One number per (table, target, protocol): mean and std over seeds of the protocol's value.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub table: String,
    pub network: Network,
    pub method: Method,
    pub target_coarse: f64,
    pub target_fine: f64,
    pub protocol: Protocol,
    pub mean: f64,
    pub std: f64,
    pub seeds: usize,
    /// Fraction of all weights removed at the cell's end (mean over seeds).
    pub removed_frac: f64,
}

/// Summaries of every cell under every protocol.
pub fn summaries(rows: &[Row]) -> Vec<Summary> {
    let mut cells: BTreeMap<String, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        cells.entry(r.cell.clone()).or_default().push(r);
    }
    // Group cells that differ only by seed.
    let mut groups: BTreeMap<(String, i64, i64), Vec<Vec<&Row>>> = BTreeMap::new();
    for (_, mut c) in cells {
        c.sort_by_key(|r| r.step);
        let r0 = c[0];
        let key = (
            r0.table.clone(),
            (r0.target_coarse * 1000.0).round() as i64,
            (r0.target_fine * 1000.0).round() as i64,
        );
        groups.entry(key).or_default().push(c);
    }
    let mut out = Vec::new();
    for ((table, _, _), cells) in groups {
        let r0 = cells[0][0];
        let removed: Vec<f64> = cells
            .iter()
            .map(|c| c.last().map_or(0.0, |r| r.removed_frac))
            .collect();
        for p in Protocol::ALL {
            let v: Vec<f64> = cells.iter().map(|c| p.apply(c)).collect();
            let (mean, std) = mean_std(&v);
            out.push(Summary {
                table: table.clone(),
                network: r0.network,
                method: r0.method,
                target_coarse: r0.target_coarse,
                target_fine: r0.target_fine,
                protocol: p,
                mean,
                std,
                seeds: v.len(),
                removed_frac: mean_std(&removed).0,
            });
        }
    }
    out
}

/// Table 1 in the paper's layout: max PSNR per sparsity for one-shot coarse, one-shot fine,
/// iterative coarse, iterative fine, under `protocol`.
pub fn table1(sums: &[Summary], protocol: Protocol) -> Vec<(f64, [f64; 4])> {
    let mut levels: Vec<i64> = sums
        .iter()
        .filter(|s| s.table.starts_with('A'))
        .map(|s| key(s))
        .collect();
    levels.sort();
    levels.dedup();
    levels
        .into_iter()
        .map(|l| {
            let get = |t: &str| {
                sums.iter()
                    .find(|s| s.table == t && s.protocol == protocol && key(s) == l)
                    .map_or(f64::NAN, |s| s.mean)
            };
            (
                l as f64 / 1000.0,
                [get("A1"), get("A2"), get("A3"), get("A4")],
            )
        })
        .collect()
}

fn key(s: &Summary) -> i64 {
    let t = if s.network == Network::Fine {
        s.target_fine
    } else {
        s.target_coarse
    };
    (t * 1000.0).round() as i64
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

/// Writes every summary (all protocols, mean and std over seeds).
pub fn write_summaries(path: &Path, sums: &[Summary]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "table",
        "network",
        "method",
        "target_coarse",
        "target_fine",
        "protocol",
        "psnr_mean",
        "psnr_std",
        "seeds",
        "removed_frac",
    ])?;
    for s in sums {
        w.write_record([
            s.table.clone(),
            s.network.name().into(),
            s.method.name().into(),
            s.target_coarse.to_string(),
            s.target_fine.to_string(),
            s.protocol.name().into(),
            fmt(s.mean),
            fmt(s.std),
            s.seeds.to_string(),
            format!("{:.4}", s.removed_frac),
        ])?;
    }
    write_csv(path, w)
}

/// Writes the tidy CSV: one line per (cell, seed, step).
pub fn write_tidy(path: &Path, rows: &[Row]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r)?;
    }
    write_csv(path, w)
}

fn fmt(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        String::new()
    }
}

fn write_csv(path: &Path, w: csv::Writer<Vec<u8>>) -> Result<()> {
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("csv: {e}"))?;
    nerf::write_atomic(path, &bytes)?;
    Ok(())
}
