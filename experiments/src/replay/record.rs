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
    /// The paper table it belongs to: `A1`..`A4`, `CFP`, or `dense`.
    pub table: String,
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
    pub table: String,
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
    /// Wall seconds since the cell started.
    pub wall_s: f64,
}

/// Outcome of a finished cell: each is a result about the model and is saved. A failure of
/// the code or the machine (pruning or mask-holding that errs, a file that cannot be read or
/// written) is not an outcome: the cell is reported, not saved, and a rerun retries it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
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
