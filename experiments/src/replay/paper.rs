//! The paper's numbers, carried into the repository as data (`data/paper_tables.csv`).
//!
//! The CSV is tidy: `table,network,method,sparsity,step,psnr`, one printed value per line.
//! - `A1`..`A4`: every cell of Tables A1-A4 (test PSNR in dB at each retraining step). The
//!   paper's appendix text says "Tables A1, A2, A3, and A5"; the tables are A1-A4.
//! - `1`: Table 1 as printed (`step` empty).
//! - `dense`: the unpruned model, 37.02 dB (`method` and `step` empty), the step-0 value of
//!   every row of Tables A3/A4.
//!
//! `sparsity` is the fraction of weights pruned in the named network (0.50 = "50%").
//!
//! The paper states no PSNR for CFP (90% coarse + 50% fine, iterative, Fig. 9): the text only
//! says the images before and after pruning are "nearly identical". Hence
//! [`PAPER_CFP_PSNR`] is `None`.
//!
//! Known inconsistencies of the paper with itself (the data keeps what each table prints):
//! - Table 1, iterative fine 70%: printed 32.32, while the maximum of Table A4's row after
//!   pruning completes is 33.32 (step 30k). Every other entry of Table 1 equals its
//!   derivation from Tables A1-A4 (see [`derived_table1`]).
//! - Section 4.3 quotes 34.04 dB for one-shot coarse 60% at step 0; Table A1 prints 33.44.
//!   It also says one-shot coarse 95% is "above 35" at steps 5k and 20k; Table A1 prints
//!   32.77 and 33.04.

use serde::Deserialize;

use crate::replay::record::{Method, Network, Row, Status, Table};

/// The embedded CSV.
pub const PAPER_TABLES_CSV: &str = include_str!("../../data/paper_tables.csv");

/// PSNR (dB) of the dense, fully trained model on the test views (Tables A3/A4, step 0).
pub const PAPER_DENSE_PSNR: f64 = 37.02;

/// PSNR of CFP: the paper states none (Fig. 9 shows images only).
pub const PAPER_CFP_PSNR: Option<f64> = None;

/// The paper's schedule, in its steps, written once: retraining after one-shot pruning,
/// iterative pruning's whole run (its rounds, then retraining at the final sparsity), the
/// interval between checkpoints, and the rounds of iterative pruning.
pub const PAPER_ONE_SHOT_STEPS: usize = 20_000;
/// See [`PAPER_ONE_SHOT_STEPS`].
pub const PAPER_ITERATIVE_STEPS: usize = 30_000;
/// See [`PAPER_ONE_SHOT_STEPS`].
pub const PAPER_CHECKPOINT_EVERY: usize = 5_000;
/// Iterative pruning's rounds, one every [`PAPER_ROUND_EVERY`] steps.
pub const PAPER_ROUNDS: usize = 10;
/// See [`PAPER_ROUNDS`].
pub const PAPER_ROUND_EVERY: usize = 1_000;

/// The paper step at which iterative pruning is complete: ten rounds, one every 1k steps.
pub const PAPER_ITERATIVE_PRUNING_END: usize = PAPER_ROUNDS * PAPER_ROUND_EVERY;

/// The columns of Table 1, in the paper's order.
pub const TABLE1_COLUMNS: [(Method, Network); 4] = [
    (Method::OneShot, Network::Coarse),
    (Method::OneShot, Network::Fine),
    (Method::Iterative, Network::Coarse),
    (Method::Iterative, Network::Fine),
];

/// The paper's sparsity levels, as fractions.
pub const PAPER_SPARSITIES: [f64; 6] = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95];

/// The appendix table holding each (method, network).
pub fn appendix_table(method: Method, network: Network) -> Option<&'static str> {
    match (method, network) {
        (Method::OneShot, Network::Coarse) => Some("A1"),
        (Method::OneShot, Network::Fine) => Some("A2"),
        (Method::Iterative, Network::Coarse) => Some("A3"),
        (Method::Iterative, Network::Fine) => Some("A4"),
        (_, Network::Both) => None,
    }
}

/// One printed value of the paper.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct PaperRow {
    /// `1`, `A1`..`A4` or `dense`.
    pub table: String,
    pub network: Network,
    /// `None` for the dense model.
    pub method: Option<Method>,
    /// Fraction of the named network's weights pruned.
    pub sparsity: f64,
    /// Retraining step (paper steps); `None` for Table 1 and the dense model.
    pub step: Option<usize>,
    /// Test PSNR, dB.
    pub psnr: f64,
}

/// Every printed value, in file order.
///
/// # Panics
/// If the embedded CSV is malformed; the tests parse it, so a shipped build cannot.
pub fn paper_rows() -> Vec<PaperRow> {
    csv::Reader::from_reader(PAPER_TABLES_CSV.as_bytes())
        .deserialize()
        .collect::<Result<Vec<PaperRow>, _>>()
        .expect("data/paper_tables.csv parses (checked by tests/claims.rs)")
}

/// The rows of one table (`"1"`, `"A1"`..`"A4"`, `"dense"`).
pub fn paper_table(table: &str) -> Vec<PaperRow> {
    paper_rows().into_iter().filter(|r| r.table == table).collect()
}

/// The sparsity of `r` in whole percent, the key rows are matched by.
fn percent(s: f64) -> u32 {
    (s * 100.0).round() as u32
}

/// Table 1 as printed: per sparsity, the columns of [`TABLE1_COLUMNS`].
pub fn paper_table1() -> Vec<(f64, [f64; 4])> {
    let rows = paper_table("1");
    table1_by(|method, network, s| {
        rows.iter()
            .find(|r| r.method == Some(method) && r.network == network && percent(r.sparsity) == percent(s))
            .map(|r| r.psnr)
    })
}

/// Table 1 derived from Tables A1-A4 the way the paper describes it: the maximum PSNR over
/// the checkpoints "after all pruning is complete", i.e. every step of a one-shot cell and
/// the steps from [`PAPER_ITERATIVE_PRUNING_END`] on of an iterative cell (steps 0 and 5k
/// of Tables A3/A4 are still being pruned; including 5k would raise 11 of the 12 entries).
pub fn derived_table1() -> Vec<(f64, [f64; 4])> {
    let rows = paper_rows();
    table1_by(|method, network, s| {
        let table = appendix_table(method, network)?;
        let done = |step: usize| method == Method::OneShot || step >= PAPER_ITERATIVE_PRUNING_END;
        rows.iter()
            .filter(|r| r.table == table && percent(r.sparsity) == percent(s))
            .filter(|r| r.step.is_some_and(done))
            .map(|r| r.psnr)
            .reduce(f64::max)
    })
}

/// Builds a Table-1 layout from a lookup; a missing entry is NaN.
fn table1_by(get: impl Fn(Method, Network, f64) -> Option<f64>) -> Vec<(f64, [f64; 4])> {
    PAPER_SPARSITIES
        .iter()
        .map(|&s| (s, TABLE1_COLUMNS.map(|(m, n)| get(m, n, s).unwrap_or(f64::NAN))))
        .collect()
}

/// Tables A1-A4 as measurement rows, so the claim checks and plots can run on the paper's
/// own numbers.
///
/// What the paper does not state is filled in as follows: measured sparsity = the target
/// (one-shot) or the target times the fraction of the ten rounds done by that step
/// (iterative, one round per 1k steps); `removed_frac` = the mean of the two networks'
/// sparsities (nerf-pytorch's coarse and fine networks have the same size);
/// `psnr_val`, `ssim_test` and `wall_s` are NaN; `nonzero_params` and
/// `nonzero_macs_per_ray` are 0; `seed` 0; `step` = `paper_step`.
pub fn paper_as_rows() -> Vec<Row> {
    paper_rows()
        .into_iter()
        .filter(|r| r.table.starts_with('A'))
        .filter_map(|r| {
            let (method, step) = (r.method?, r.step?);
            let table: Table = r.table.parse().ok()?;
            let done = match method {
                Method::OneShot => 1.0,
                Method::Iterative => {
                    (step.min(PAPER_ITERATIVE_PRUNING_END) / PAPER_ROUND_EVERY) as f64 / PAPER_ROUNDS as f64
                }
            };
            let (target_coarse, target_fine) = match r.network {
                Network::Coarse => (r.sparsity, 0.0),
                _ => (0.0, r.sparsity),
            };
            let (sparsity_coarse, sparsity_fine) = (target_coarse * done, target_fine * done);
            Some(Row {
                cell: format!(
                    "paper-{}-{}-{}-{}",
                    r.table,
                    r.network.name(),
                    method.name(),
                    percent(r.sparsity)
                ),
                table,
                network: r.network,
                method,
                target_coarse,
                target_fine,
                seed: 0,
                step,
                paper_step: step,
                sparsity_coarse,
                sparsity_fine,
                nonzero_params: 0,
                removed_frac: (sparsity_coarse + sparsity_fine) / 2.0,
                nonzero_macs_per_ray: 0,
                psnr_test: r.psnr,
                psnr_val: f64::NAN,
                ssim_test: f64::NAN,
                wall_s: f64::NAN,
                status: Status::Ok,
            })
        })
        .collect()
}
