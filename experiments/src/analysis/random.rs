//! Table R (beyond the paper): random pruning at equal sparsity against the paper's magnitude
//! pruning, the control that says what choosing weights by magnitude buys over chance.
//!
//! Each R cell prunes one network one-shot, as A1 (coarse) and A2 (fine) do, with the same
//! schedule and retraining; only the criterion differs ([`prune::Random`]). The comparison is
//! paired by seed: a seed counts where both cells have the checkpoint.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::analysis::tables::{fmt, mean_std, write_csv};
use crate::replay::cell::within_paper;
use crate::replay::record::{Method, Network, Row, Table};

/// One network and sparsity: magnitude (A1/A2) against random (R), means over the paired
/// seeds, at step 0 (right after pruning) and at the paper's last checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomRow {
    pub network: Network,
    /// Target sparsity (%).
    pub pct: i64,
    /// Seeds with both cells at both checkpoints.
    pub seeds: usize,
    pub magnitude_step0: f64,
    pub random_step0: f64,
    pub magnitude_final: f64,
    pub random_final: f64,
}

impl RandomRow {
    /// What magnitude buys over random after retraining (dB; positive: magnitude is better).
    pub fn gain_final(&self) -> f64 {
        self.magnitude_final - self.random_final
    }
}

/// (network, pct, seed) -> (step-0 PSNR, PSNR at the paper's last checkpoint) of one table's
/// one-shot cells; `ok` rows only are given.
fn by_cell(rows: &[Row], table: Table) -> BTreeMap<(Network, i64, u64), (f64, f64)> {
    let mut last: BTreeMap<(Network, i64, u64), (usize, f64, f64)> = BTreeMap::new();
    for r in rows
        .iter()
        .filter(|r| r.table == table && r.method == Method::OneShot && within_paper(r))
    {
        let target = if r.network == Network::Fine {
            r.target_fine
        } else {
            r.target_coarse
        };
        let e = last
            .entry((r.network, (target * 100.0).round() as i64, r.seed))
            .or_insert((0, f64::NAN, f64::NAN));
        if r.step == 0 {
            e.1 = r.psnr_test;
        }
        if r.step >= e.0 {
            (e.0, e.2) = (r.step, r.psnr_test);
        }
    }
    last.into_iter().map(|(k, (_, s0, end))| (k, (s0, end))).collect()
}

/// Table R beside the magnitude cells it mirrors, from `ok` rows (empty without R cells).
pub fn random_vs_magnitude(rows: &[Row]) -> Vec<RandomRow> {
    let random = by_cell(rows, Table::Random);
    let mut paired: BTreeMap<(Network, i64), Vec<[f64; 4]>> = BTreeMap::new();
    for ((net, pct, seed), (r0, rend)) in random {
        let table = if net == Network::Coarse { Table::A1 } else { Table::A2 };
        let Some(&(m0, mend)) = by_cell(rows, table).get(&(net, pct, seed)) else {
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
            RandomRow {
                network,
                pct,
                seeds: v.len(),
                magnitude_step0: mean(0),
                random_step0: mean(1),
                magnitude_final: mean(2),
                random_final: mean(3),
            }
        })
        .collect()
}

/// Writes Table R as CSV (`tableR.csv`).
pub fn write_random(path: &Path, rows: &[RandomRow]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "network",
        "weights_pruned_pct",
        "seeds",
        "magnitude_step0",
        "random_step0",
        "magnitude_final",
        "random_final",
        "magnitude_gain_final_db",
    ])?;
    for r in rows {
        w.write_record([
            r.network.name().to_string(),
            r.pct.to_string(),
            r.seeds.to_string(),
            fmt(r.magnitude_step0),
            fmt(r.random_step0),
            fmt(r.magnitude_final),
            fmt(r.random_final),
            fmt(r.gain_final()),
        ])?;
    }
    write_csv(path, w)
}

/// The report's section on Table R (empty without R cells).
pub fn section(rows: &[RandomRow]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let mut o = String::from(
        "## Table R (beyond the paper): random pruning at equal sparsity\n\n\
         Each network pruned one-shot at random (a fixed random order per seed and layer) and \
         retrained exactly as its magnitude cell (A1 coarse, A2 fine). PSNR means over the seeds \
         that have both cells; the last column is what magnitude buys over chance after \
         retraining.\n\n\
         | network | pruned | seeds | step 0 magnitude / random | final magnitude / random | magnitude gain (dB) |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            o,
            "| {} | {}% | {} | {} / {} | {} / {} | {} |",
            r.network.name(),
            r.pct,
            r.seeds,
            fmt(r.magnitude_step0),
            fmt(r.random_step0),
            fmt(r.magnitude_final),
            fmt(r.random_final),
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
        let t = random_vs_magnitude(&rows);
        assert_eq!(t.len(), 1, "{t:?}");
        let r = &t[0];
        assert_eq!((r.network, r.pct, r.seeds), (Network::Fine, 90, 2));
        assert!((r.magnitude_final - 22.5).abs() < 1e-9 && (r.random_final - 20.0).abs() < 1e-9);
        assert!((r.magnitude_step0 - 17.5).abs() < 1e-9 && (r.random_step0 - 10.0).abs() < 1e-9);
        assert!((r.gain_final() - 2.5).abs() < 1e-9);
        let s = section(&t);
        assert!(
            s.contains("| fine | 90% | 2 | 17.50 / 10.00 | 22.50 / 20.00 | 2.50 |"),
            "{s}"
        );
        assert!(section(&[]).is_empty());
    }
}
