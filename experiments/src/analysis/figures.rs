//! The replay's charts, built from its rows (seeds averaged, see [`crate::analysis::claims::curves`]).

use std::collections::BTreeMap;

use crate::analysis::claims::{curves, Protocol, Summary};
use crate::plots::{pareto_front, Chart, Marker, Series, PALETTE};
use crate::replay::paper::{paper_table1, TABLE1_COLUMNS};
use crate::replay::record::{Row, Table};

/// "one-shot coarse" etc., Table 1's column names.
fn column_names() -> [String; 4] {
    TABLE1_COLUMNS.map(|(m, n)| format!("{} {}", m.name(), n.name()))
}

/// Fig. 6: PSNR against sparsity (%), one series per (method, network) in Table 1's column
/// order, each cell's PSNR chosen by `protocol` (the paper's is max over checkpoints): the
/// mean over seeds, with error bars from the lowest to the highest seed where there are two
/// or more.
pub fn fig6(rows: &[Row], protocol: Protocol) -> Chart {
    let table = Summary::from_rows(rows, protocol).table1();
    let per_seed: Vec<_> = Summary::per_seed(rows, protocol)
        .into_values()
        .map(|s| s.table1())
        .collect();
    let spread = |j: usize, sparsity: f64| -> Option<(f64, f64, f64)> {
        let vals: Vec<f64> = per_seed
            .iter()
            .filter_map(|t| t.iter().find(|(s, _)| *s == sparsity).and_then(|(_, c)| c[j]))
            .collect();
        let (lo, hi) = vals
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        (vals.len() >= 2).then_some((sparsity * 100.0, lo, hi))
    };
    let mut chart = Chart::new(
        format!("Fig. 6: PSNR vs sparsity ({})", protocol.name()),
        "weights pruned (%)",
        "PSNR (dB)",
    );
    for (j, name) in column_names().into_iter().enumerate() {
        let points = table
            .iter()
            .filter_map(|(s, cols)| cols[j].map(|v| (s * 100.0, v)))
            .collect();
        let bars = table.iter().filter_map(|(s, _)| spread(j, *s)).collect();
        chart
            .series
            .push(Series::line(name, points).with_color(PALETTE[j]).with_spread(bars));
    }
    chart
}

/// [`fig6`] with the paper's Table 1 beside it: four more series, dashed, in the same colours,
/// named `paper <column>`.
pub fn fig6_vs_paper(rows: &[Row], protocol: Protocol) -> Chart {
    let mut chart = fig6(rows, protocol);
    chart.title = format!("Fig. 6: ours ({}) vs paper", protocol.name());
    let paper = paper_table1();
    for (j, name) in column_names().into_iter().enumerate() {
        let points = paper.iter().map(|(s, cols)| (s * 100.0, cols[j])).collect();
        let mut s = Series::line(format!("paper {name}"), points)
            .with_color(PALETTE[j])
            .dashed();
        s.style.marker = Marker::Square;
        chart.series.push(s);
    }
    chart
}

/// Retraining curves of one table (`A1`..`A4`, `CFP`, `dense`): test PSNR against the paper
/// step, one series per cell, by target sparsity (`90%`, or `90/50` for CFP).
pub fn retraining_curves(rows: &[Row], table: Table) -> Chart {
    let mut chart = Chart::new(
        format!("Table {table}: PSNR during retraining"),
        "paper step",
        "PSNR (dB)",
    );
    for c in curves(rows).into_iter().filter(|c| c.key.table == table) {
        let name = match table {
            Table::Cfp => format!("{}/{}", c.key.coarse_pct, c.key.fine_pct),
            _ => format!("{}%", c.key.pct()),
        };
        let points = c.points.iter().map(|p| (p.paper_step as f64, p.psnr_test)).collect();
        chart.series.push(Series::line(name, points));
    }
    chart
}

/// PSNR against the share of all weights removed (%), one point per cell at the checkpoint
/// `protocol` picks, one scatter series per table; the Pareto front (most removed, best
/// PSNR) is marked.
pub fn psnr_vs_removed(rows: &[Row], protocol: Protocol) -> Chart {
    let mut by_table: BTreeMap<Table, Vec<(f64, f64)>> = BTreeMap::new();
    for c in curves(rows) {
        if let Some(p) = c.selected(protocol) {
            by_table
                .entry(c.key.table)
                .or_default()
                .push((p.removed_frac * 100.0, p.psnr_test));
        }
    }
    let title = format!("PSNR vs weights removed ({})", protocol.name());
    let mut chart = Chart::new(title, "weights removed, both networks (%)", "PSNR (dB)");
    let all: Vec<(f64, f64)> = by_table.values().flatten().copied().collect();
    // Cost = share of weights kept.
    let cost: Vec<(f64, f64)> = all.iter().map(|&(r, q)| (100.0 - r, q)).collect();
    chart.marked = pareto_front(&cost).into_iter().map(|i| all[i]).collect();
    chart.marked_name = "Pareto front".into();
    chart.series = by_table
        .into_iter()
        .map(|(t, pts)| Series::scatter(t.name(), pts))
        .collect();
    chart
}
