//! Tables R, G and M (beyond the paper): other ways of choosing the weights than the paper's at
//! equal sparsity, schedule and retraining. R, random pruning ([`prune::Random`]), one-shot as
//! A1 (coarse) and A2 (fine): what choosing weights by magnitude buys over chance. G, global
//! magnitude pruning, one-shot as A1 and A2: one threshold per network against the paper's one
//! per layer. M, movement pruning
//! ([`prune::Movement`]), iterative as A3 and A4: what choosing them by how retraining moves
//! them buys over magnitude. Only the criterion differs from the twin cell. The comparison is
//! paired by seed: a seed counts where both cells have the checkpoints.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::analysis::tables::{fmt, mean_std, write_csv};
use crate::replay::cell::{last_pruning_step, within_paper};
use crate::replay::record::{Method, Network, Row, Table};

/// The tables beyond the paper that change how weights are chosen, with the schedule they
/// share with their magnitude twins (coarse, fine).
pub use crate::replay::study::TWINS as CRITERIA;

/// One network and sparsity: magnitude (the paper's twin cell) against another criterion,
/// means over the paired seeds, when pruning has ended (step 0 one-shot; the paper's 10k
/// iterative) and at the paper's last checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct CriterionRow {
    pub network: Network,
    /// Target sparsity (%).
    pub pct: i64,
    /// Seeds with both cells at both checkpoints.
    pub seeds: usize,
    pub magnitude_pruned: f64,
    pub other_pruned: f64,
    pub magnitude_final: f64,
    pub other_final: f64,
}

impl CriterionRow {
    /// What magnitude buys over the other criterion after retraining (dB; positive:
    /// magnitude is better).
    pub fn gain_final(&self) -> f64 {
        self.magnitude_final - self.other_final
    }
}

/// (network, pct, seed) -> (PSNR when pruning has ended, PSNR at the paper's last checkpoint)
/// of one table's cells of `method`; `ok` rows only are given.
fn by_cell(rows: &[Row], table: Table, method: Method) -> BTreeMap<(Network, i64, u64), (f64, f64)> {
    let pruned_at = last_pruning_step(method);
    let mut last: BTreeMap<(Network, i64, u64), (usize, f64, f64)> = BTreeMap::new();
    for r in rows
        .iter()
        .filter(|r| r.table == table && r.method == method && within_paper(r))
    {
        let target = if r.network == Network::Fine {
            r.target_fine
        } else {
            r.target_coarse
        };
        let e = last
            .entry((r.network, (target * 100.0).round() as i64, r.seed))
            .or_insert((0, f64::NAN, f64::NAN));
        if r.paper_step == pruned_at {
            e.1 = r.psnr_test;
        }
        if r.step >= e.0 {
            (e.0, e.2) = (r.step, r.psnr_test);
        }
    }
    last.into_iter().map(|(k, (_, s0, end))| (k, (s0, end))).collect()
}

/// Table `table` (R or M) beside the magnitude cells it mirrors, from `ok` rows (empty
/// without its cells).
///
/// # Panics
/// If `table` is not one of [`CRITERIA`].
pub fn vs_magnitude(rows: &[Row], table: Table) -> Vec<CriterionRow> {
    let &(_, method, coarse, fine) = CRITERIA.iter().find(|c| c.0 == table).expect("a criterion table");
    let other = by_cell(rows, table, method);
    let mut paired: BTreeMap<(Network, i64), Vec<[f64; 4]>> = BTreeMap::new();
    for ((net, pct, seed), (r0, rend)) in other {
        let twin = if net == Network::Coarse { coarse } else { fine };
        let Some(&(m0, mend)) = by_cell(rows, twin, method).get(&(net, pct, seed)) else {
            continue;
        };
        let v = [m0, r0, mend, rend];
        if v.iter().all(|x| x.is_finite()) {
            paired.entry((net, pct)).or_default().push(v);
        }
    }
    paired
        .into_iter()
        .map(|((network, pct), v)| {
            let mean = |i: usize| mean_std(&v.iter().map(|x| x[i]).collect::<Vec<_>>()).0;
            CriterionRow {
                network,
                pct,
                seeds: v.len(),
                magnitude_pruned: mean(0),
                other_pruned: mean(1),
                magnitude_final: mean(2),
                other_final: mean(3),
            }
        })
        .collect()
}

/// Writes Table R or M as CSV (`tableR.csv`, `tableM.csv`).
pub fn write_table(path: &Path, rows: &[CriterionRow]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "network",
        "weights_pruned_pct",
        "seeds",
        "magnitude_pruned",
        "other_pruned",
        "magnitude_final",
        "other_final",
        "magnitude_gain_final_db",
    ])?;
    for r in rows {
        w.write_record([
            r.network.name().to_string(),
            r.pct.to_string(),
            r.seeds.to_string(),
            fmt(r.magnitude_pruned),
            fmt(r.other_pruned),
            fmt(r.magnitude_final),
            fmt(r.other_final),
            fmt(r.gain_final()),
        ])?;
    }
    write_csv(path, w)
}

/// The report's section on Table R, G or M (empty without its cells).
pub fn section(table: Table, rows: &[CriterionRow]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    // (title, how the other cell prunes, its twins, when pruning has ended, the paper's
    // criterion's name, the other's).
    let (title, how, twins, when, ours, other) = match table {
        Table::Random => (
            "random pruning at equal sparsity",
            "one-shot at random (a fixed random order per seed and layer)",
            "A1 coarse, A2 fine",
            "step 0",
            "magnitude",
            "random",
        ),
        Table::Global => (
            "global magnitude pruning at equal sparsity",
            "one-shot by magnitude under one threshold for all its weight matrices (the paper's: \
             one per layer), so layers end at different sparsities",
            "A1 coarse, A2 fine",
            "step 0",
            "per-layer",
            "global",
        ),
        _ => (
            "movement pruning at equal sparsity",
            "iteratively by movement (the weights retraining pulls towards zero first)",
            "A3 coarse, A4 fine",
            "after pruning (10k)",
            "magnitude",
            "movement",
        ),
    };
    let mut o = format!(
        "## Table {table} (beyond the paper): {title}\n\n\
         Each network pruned {how} and retrained exactly as its magnitude cell ({twins}). PSNR \
         means over the seeds that have both cells; the last column is what {ours} buys over \
         {other} after retraining (negative: {other} is better).\n\n\
         | network | pruned | seeds | {when} {ours} / {other} | final {ours} / {other} | {ours} gain (dB) |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            o,
            "| {} | {}% | {} | {} / {} | {} / {} | {} |",
            r.network.name(),
            r.pct,
            r.seeds,
            fmt(r.magnitude_pruned),
            fmt(r.other_pruned),
            fmt(r.magnitude_final),
            fmt(r.other_final),
            fmt(r.gain_final())
        );
    }
    o.push('\n');
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::record::Status;

    fn row(table: Table, network: Network, pct: f64, seed: u64, step: usize, psnr: f64) -> Row {
        Row {
            cell: format!("{table}-{}-{pct}-s{seed}", network.name()),
            table,
            network,
            method: Method::OneShot,
            target_coarse: pct,
            target_fine: pct,
            seed,
            step,
            paper_step: step,
            sparsity_coarse: 0.0,
            sparsity_fine: 0.0,
            nonzero_params: 0,
            removed_frac: 0.0,
            nonzero_macs_per_ray: 0,
            psnr_test: psnr,
            psnr_val: psnr,
            ssim_test: 0.0,
            status: Status::Ok,
            wall_s: 0.0,
        }
    }

    #[test]
    fn pairs_by_seed_and_compares_at_step0_and_the_paper_end() {
        let end = *crate::replay::cell::paper_checkpoints(Method::OneShot).last().unwrap();
        let mut rows = Vec::new();
        for (seed, m, r) in [(0, 22.0, 20.0), (1, 23.0, 20.0)] {
            rows.push(row(Table::A2, Network::Fine, 0.9, seed, 0, m - 5.0));
            rows.push(row(Table::A2, Network::Fine, 0.9, seed, end, m));
            rows.push(row(Table::Random, Network::Fine, 0.9, seed, 0, r - 10.0));
            rows.push(row(Table::Random, Network::Fine, 0.9, seed, end, r));
        }
        // Past the paper's length (until converged): not the paper's end.
        rows.push(row(Table::Random, Network::Fine, 0.9, 0, end * 2, 99.0));
        // A random cell without its magnitude twin (seed 2) is not paired.
        rows.push(row(Table::Random, Network::Fine, 0.9, 2, 0, 1.0));
        rows.push(row(Table::Random, Network::Coarse, 0.5, 0, end, 1.0));
        let t = vs_magnitude(&rows, Table::Random);
        assert_eq!(t.len(), 1, "{t:?}");
        let r = &t[0];
        assert_eq!((r.network, r.pct, r.seeds), (Network::Fine, 90, 2));
        assert!((r.magnitude_final - 22.5).abs() < 1e-9 && (r.other_final - 20.0).abs() < 1e-9);
        assert!((r.magnitude_pruned - 17.5).abs() < 1e-9 && (r.other_pruned - 10.0).abs() < 1e-9);
        assert!((r.gain_final() - 2.5).abs() < 1e-9);
        let s = section(Table::Random, &t);
        assert!(
            s.contains("| fine | 90% | 2 | 17.50 / 10.00 | 22.50 / 20.00 | 2.50 |"),
            "{s}"
        );
        assert!(section(Table::Random, &[]).is_empty());
        // No movement cells here.
        assert!(vs_magnitude(&rows, Table::Movement).is_empty());
    }
}
