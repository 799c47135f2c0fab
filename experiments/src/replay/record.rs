//! What the replay measures: the cells it runs and one row per (cell, seed, step).

use serde::{Deserialize, Serialize};

/// Which network a cell prunes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Network {
    Coarse,
    Fine,
    /// Both at once (CFP) or neither (the dense control).
    Both,
}

/// How a cell prunes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    OneShot,
    Iterative,
}

/// The paper's table a cell belongs to, and the cells beyond the paper. Declared in the order
/// of their names as strings (upper case first), which sorted outputs keep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum Table {
    /// One-shot pruning of the coarse network.
    A1,
    /// One-shot pruning of the fine network.
    A2,
    /// Iterative pruning of the coarse network.
    A3,
    /// Iterative pruning of the fine network.
    A4,
    /// Coarse-Fine-Pruning: both networks, iteratively (Table 1's last line).
    #[serde(rename = "CFP")]
    Cfp,
    /// Global magnitude pruning of one network, one-shot (beyond the paper: one threshold over
    /// all the network's weight matrices instead of one per layer, as
    /// `torch.nn.utils.prune.global_unstructured`; [`prune::Scope::global`]).
    #[serde(rename = "G")]
    Global,
    /// Movement pruning of one network, iteratively (beyond the paper: pruning by what
    /// retraining does to each weight; [`prune::Movement`]).
    #[serde(rename = "M")]
    Movement,
    /// Random pruning of one network at equal sparsity, one-shot (beyond the paper: the
    /// control for magnitude's choice; [`prune::Random`]).
    #[serde(rename = "R")]
    Random,
    /// Structured pruning of both networks (beyond the paper).
    #[serde(rename = "S")]
    Structured,
    /// A large model pruned inside the capacity sweep (its large-sparse comparison).
    #[serde(rename = "capacity")]
    Capacity,
    /// The dense control: retrained as long as CFP, nothing pruned.
    #[serde(rename = "dense")]
    Dense,
    /// A cell run by hand (`experiments prune`).
    #[serde(rename = "manual")]
    Manual,
}

impl Table {
    /// Every table, in the order of their names.
    pub const ALL: [Table; 12] = [
        Table::A1,
        Table::A2,
        Table::A3,
        Table::A4,
        Table::Cfp,
        Table::Global,
        Table::Movement,
        Table::Random,
        Table::Structured,
        Table::Capacity,
        Table::Dense,
        Table::Manual,
    ];

    /// The four single-network tables, in the paper's order.
    pub const SINGLE: [Table; 4] = [Table::A1, Table::A2, Table::A3, Table::A4];

    /// Name as in cell ids, CSV files and file names (`tableA1.csv`).
    pub fn name(self) -> &'static str {
        match self {
            Self::A1 => "A1",
            Self::A2 => "A2",
            Self::A3 => "A3",
            Self::A4 => "A4",
            Self::Cfp => "CFP",
            Self::Global => "G",
            Self::Movement => "M",
            Self::Random => "R",
            Self::Structured => "S",
            Self::Capacity => "capacity",
            Self::Dense => "dense",
            Self::Manual => "manual",
        }
    }

    /// One of Tables A1-A4 (one network pruned, the paper's per-network study).
    pub fn is_single(self) -> bool {
        Self::SINGLE.contains(&self)
    }
}

impl std::fmt::Display for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Table {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> anyhow::Result<Self> {
        Self::ALL.into_iter().find(|t| t.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.map(Table::name).to_vec();
            anyhow::anyhow!("unknown table '{s}' (expected one of {})", names.join(", "))
        })
    }
}

impl Network {
    /// Name as in CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Coarse => "coarse",
            Self::Fine => "fine",
            Self::Both => "both",
        }
    }
}

impl Method {
    /// Name as in CSV files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::OneShot => "one-shot",
            Self::Iterative => "iterative",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> anyhow::Result<Self> {
        match s {
            "one-shot" => Ok(Self::OneShot),
            "iterative" => Ok(Self::Iterative),
            other => anyhow::bail!("unknown method '{other}' (expected one-shot or iterative)"),
        }
    }
}

/// One experiment of the replay: prune the named network(s) of the pretrained model to the
/// target sparsities with a method, retrain, and evaluate at the paper's checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSpec {
    /// e.g. `A1-coarse-one-shot-90-s0`.
    pub id: String,
    /// The paper table it belongs to.
    pub table: Table,
    pub network: Network,
    pub method: Method,
    /// Target fraction of weights pruned per layer in each network.
    pub coarse: f64,
    pub fine: f64,
    pub seed: u64,
}

/// One measurement: a cell at one checkpoint step. The tidy CSV has one of these per line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub cell: String,
    pub table: Table,
    pub network: Network,
    pub method: Method,
    pub target_coarse: f64,
    pub target_fine: f64,
    pub seed: u64,
    /// Retraining steps since the cell started (preset steps).
    pub step: usize,
    /// The same point on the paper's time axis (`step / time_scale`).
    pub paper_step: usize,
    /// Measured fraction of zero weights (weight matrices only) in each network.
    pub sparsity_coarse: f64,
    pub sparsity_fine: f64,
    /// Nonzero parameters (weights and biases) of both networks.
    pub nonzero_params: usize,
    /// Fraction of all weights of both networks that are zero.
    pub removed_frac: f64,
    /// Nonzero multiply-adds to render one ray (coarse at n_coarse samples, fine at
    /// n_coarse + n_fine).
    pub nonzero_macs_per_ray: u64,
    pub psnr_test: f64,
    pub psnr_val: f64,
    pub ssim_test: f64,
    /// How the row's cell ended (`merge` stamps it from the cell's file; a tidy CSV written
    /// before the column existed reads as `ok`). Only `ok` rows enter a table, a mean or a
    /// verdict; the others are counted and named.
    #[serde(default)]
    pub status: Status,
    /// Wall seconds since the cell started (the last column: comparisons of runs drop it).
    pub wall_s: f64,
}

/// Outcome of a finished cell: each is a result about the model and is saved. A failure of
/// the code or the machine (pruning or mask-holding that errs, a file that cannot be read or
/// written) is not an outcome: the cell is reported, not saved, and a rerun retries it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    #[default]
    Ok,
    /// Training fell to the all-white image; the message names the step and PSNR.
    Collapsed,
    /// Training produced a non-finite loss or PSNR; the message names the step.
    Diverged,
}

/// A finished cell as stored in `cells/<id>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    pub spec: CellSpec,
    /// Hash of the replay config the cell ran under; a changed config reruns the cell.
    pub config_hash: String,
    pub status: Status,
    pub message: String,
    pub rows: Vec<Row>,
    /// Worker threads the cell ran on: results are deterministic for a given count.
    #[serde(default)]
    pub threads: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_keep_the_names_cell_files_were_written_with() {
        // A cell file of the testable replay as it was written while `table` was a string.
        let old = r#"{"id":"CFP-both-iterative-90-50-s0","table":"CFP","network":"both","method":"iterative","coarse":0.9,"fine":0.5,"seed":0}"#;
        let spec: CellSpec = serde_json::from_str(old).unwrap();
        assert_eq!(spec.table, Table::Cfp);
        assert_eq!(serde_json::to_string(&spec).unwrap(), old);
        for t in Table::ALL {
            assert_eq!(serde_json::to_string(&t).unwrap(), format!("\"{}\"", t.name()));
            assert_eq!(t.name().parse::<Table>().unwrap(), t);
        }
        // Sorted as their names were (upper case first).
        let mut tables = [
            Table::Dense,
            Table::Structured,
            Table::A2,
            Table::Random,
            Table::Movement,
            Table::Global,
            Table::Cfp,
        ];
        let mut names: Vec<&str> = tables.map(Table::name).to_vec();
        names.sort();
        tables.sort();
        assert_eq!(tables.map(Table::name).to_vec(), names);
        assert!("table1".parse::<Table>().is_err());
    }
}
