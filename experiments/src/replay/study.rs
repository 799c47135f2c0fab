//! Which cells a study has: the replay's tables (the paper's, S, and the opt-in R), the
//! stability study's failure cells, and a cell's id.

use anyhow::{bail, Result};

use crate::replay::preset::ReplayConfig;
use crate::replay::record::{CellSpec, Method, Network, Table};

/// The tables a cell can belong to, in run order.
pub const TABLES: [Table; 7] = [
    Table::Dense,
    Table::A1,
    Table::A2,
    Table::A3,
    Table::A4,
    Table::Cfp,
    Table::Structured,
];

/// The tables run only when `--only` names them (beyond the paper, and not in a replay's
/// default set, so that adding them changes no earlier record), each the twin of the paper's
/// magnitude tables with one thing changed, and the method they share with their twins
/// (coarse, fine): R, random pruning, and G, global magnitude pruning (one-shot, A1's and
/// A2's twins); M, movement pruning (iterative, A3's and A4's).
pub const TWINS: [(Table, Method, Table, Table); 3] = [
    (Table::Random, Method::OneShot, Table::A1, Table::A2),
    (Table::Global, Method::OneShot, Table::A1, Table::A2),
    (Table::Movement, Method::Iterative, Table::A3, Table::A4),
];

/// The opt-in tables ([`TWINS`]).
pub const OPT_IN: [Table; 3] = [TWINS[0].0, TWINS[1].0, TWINS[2].0];

/// Table S (beyond the paper): structured one-shot pruning of both networks, removing these
/// fractions of the neurons of every hidden layer (about 1 - (1 - s)^2 of the weights).
pub const STRUCTURED_LEVELS: [f64; 2] = [0.25, 0.5];

fn pct(s: f64) -> String {
    format!("{}", (s * 100.0).round() as i64)
}

/// A cell's spec; its id names the table, network, method, target(s) and seed.
pub fn cell(table: Table, network: Network, method: Method, coarse: f64, fine: f64, seed: u64) -> CellSpec {
    let target = match network {
        Network::Coarse => pct(coarse),
        Network::Fine => pct(fine),
        Network::Both => format!("{}-{}", pct(coarse), pct(fine)),
    };
    let id = format!("{table}-{}-{}-{target}-s{seed}", network.name(), method.name());
    CellSpec {
        id,
        table,
        network,
        method,
        coarse,
        fine,
        seed,
    }
}

/// The tables `only` names (`table1` stands for A1-A4; the [`OPT_IN`] ones only when named),
/// or the paper's study ([`TABLES`]) without it.
///
/// # Errors
/// A name that is no table of the replay.
pub fn tables(only: Option<&[String]>) -> Result<Vec<Table>> {
    let Some(list) = only else {
        return Ok(TABLES.to_vec());
    };
    let names = || {
        TABLES
            .iter()
            .chain(&OPT_IN)
            .map(|t| t.name())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut w = Vec::new();
    for name in list {
        match name.as_str() {
            "table1" => w.extend(Table::SINGLE),
            t => match t.parse::<Table>() {
                Ok(t) if TABLES.contains(&t) || OPT_IN.contains(&t) => w.push(t),
                _ => bail!("unknown table '{t}' in --only (expected one of {}, table1)", names()),
            },
        }
    }
    Ok(w)
}

/// Every cell of the paper's study for each seed: the dense control (retrained as long as
/// the iterative cells), Tables A1-A4, CFP and S. `only` keeps the named tables (`table1`
/// stands for A1-A4) and may add the [`OPT_IN`] ones.
pub fn replay_cells(cfg: &ReplayConfig, seeds: &[u64], only: Option<&[String]>) -> Result<Vec<CellSpec>> {
    let wanted = tables(only)?;
    let mut cells = Vec::new();
    for &seed in seeds {
        for t in TABLES.into_iter().chain(OPT_IN).filter(|t| wanted.contains(t)) {
            let (net, method) = match t {
                Table::A1 => (Network::Coarse, Method::OneShot),
                Table::A2 => (Network::Fine, Method::OneShot),
                Table::A3 => (Network::Coarse, Method::Iterative),
                Table::A4 => (Network::Fine, Method::Iterative),
                Table::Structured => {
                    for &s in &STRUCTURED_LEVELS {
                        cells.push(cell(Table::Structured, Network::Both, Method::OneShot, s, s, seed));
                    }
                    continue;
                }
                Table::Cfp => {
                    cells.push(cfp_cell(cfg, seed));
                    continue;
                }
                Table::Random | Table::Global | Table::Movement => {
                    // Twins of the magnitude tables ([`TWINS`]): each network at every
                    // sparsity, by the twins' method.
                    let method = TWINS.iter().find(|o| o.0 == t).map_or(Method::OneShot, |o| o.1);
                    for net in [Network::Coarse, Network::Fine] {
                        for &s in &cfg.sparsities {
                            cells.push(cell(t, net, method, s, s, seed));
                        }
                    }
                    continue;
                }
                Table::Dense | Table::Capacity | Table::Manual => {
                    cells.push(dense_cell(seed));
                    continue;
                }
            };
            for &s in &cfg.sparsities {
                cells.push(cell(t, net, method, s, s, seed));
            }
        }
    }
    Ok(cells)
}

/// Every cell a study of these seeds can have: the replay's tables, the opt-in ones and the
/// stability study's (what `run-cell` looks an id up in, whatever `--only` the plan had).
pub fn every_cell(cfg: &ReplayConfig, seeds: &[u64]) -> Vec<CellSpec> {
    let all: Vec<String> = TABLES.iter().chain(&OPT_IN).map(|t| t.name().to_string()).collect();
    let mut cells = replay_cells(cfg, seeds, Some(&all)).expect("every table's name is known");
    cells.extend(stability_cells(cfg, seeds));
    cells
}

/// The stability study: where the paper sees failure (the fine network at 70% and up, both
/// methods), CFP, and the dense control, for every seed.
pub fn stability_cells(cfg: &ReplayConfig, seeds: &[u64]) -> Vec<CellSpec> {
    let mut cells = Vec::new();
    for &seed in seeds {
        cells.push(dense_cell(seed));
        for (t, method) in [(Table::A2, Method::OneShot), (Table::A4, Method::Iterative)] {
            for &s in cfg.sparsities.iter().filter(|s| **s >= 0.7 - 1e-9) {
                cells.push(cell(t, Network::Fine, method, s, s, seed));
            }
        }
        cells.push(cfp_cell(cfg, seed));
    }
    cells
}

/// CFP: both networks pruned iteratively, the coarse and fine sparsities of the preset.
fn cfp_cell(cfg: &ReplayConfig, seed: u64) -> CellSpec {
    cell(Table::Cfp, Network::Both, Method::Iterative, cfg.cfp.0, cfg.cfp.1, seed)
}

/// The dense control: retrained as the pruned cells are, nothing pruned.
fn dense_cell(seed: u64) -> CellSpec {
    cell(Table::Dense, Network::Both, Method::Iterative, 0.0, 0.0, seed)
}
