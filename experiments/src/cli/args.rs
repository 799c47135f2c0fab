//! The argument groups several subcommands share: a preset with its overrides
//! ([`ConfigArgs`]), a replay's ([`ReplayArgs`]), a capacity sweep's ([`SweepArgs`]) and how
//! a plan is written for a scheduler ([`SchedulerArgs`]).

use std::path::PathBuf;

use clap::Args;

/// How a study's units of work are written for a scheduler (`plan`, `capacity --plan`,
/// `pilot --plan`).
#[derive(Args, Debug, Clone, Copy)]
pub struct SchedulerArgs {
    /// Command lines, a GNU parallel script, or a Slurm submission script (the pretraining
    /// first, the cells as one array after it, then the merge).
    #[arg(long, value_enum, default_value = "lines")]
    pub scheduler: crate::runtime::schedule::Scheduler,
    /// CPUs per task (its `--threads`) in the parallel and Slurm scripts.
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    pub task_threads: usize,
    /// Leave out what `--out` already holds, finished on `--task-threads` threads: finished
    /// cells (and runs), the pretraining of seeds (and sizes) pretrained or with no cell left;
    /// the closing merge is always written.
    #[arg(long)]
    pub resume: bool,
}

impl Default for SchedulerArgs {
    fn default() -> Self {
        Self {
            scheduler: crate::runtime::schedule::Scheduler::Lines,
            task_threads: 1,
            resume: false,
        }
    }
}

/// A count of at least 1.
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("must be a whole number at least 1, not {s:?}")),
    }
}

/// A preset and the fields a user may override on the command line.
#[derive(Args, Debug, Clone)]
pub struct ConfigArgs {
    /// smoke, reduced, testable, regime or paper.
    #[arg(long, default_value = "reduced")]
    pub preset: nerf::Preset,
    /// Training steps (the learning-rate decay is scaled with them).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Field width (any even width; 32, 64, 128 and 256 are tested).
    #[arg(long)]
    pub width: Option<usize>,
    /// Field depth (the skip layer moves to depth / 2).
    #[arg(long)]
    pub depth: Option<usize>,
    /// Coarse samples per ray.
    #[arg(long)]
    pub nc: Option<usize>,
    /// Extra fine samples per ray.
    #[arg(long)]
    pub nf: Option<usize>,
    /// Rays per training step.
    #[arg(long)]
    pub rays: Option<usize>,
    /// Random seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Start both fields' density bias at this value instead of PyTorch's random init
    /// (0.1 keeps a depth-8 field's density from starting dead; see `TrainConfig`).
    #[arg(long)]
    pub sigma_bias_init: Option<f32>,
    /// Report a run collapsed when its train PSNR at the collapse check is within this many
    /// dB of the all-white image's (the presets: 1.5; 0.5 lets slow small models through).
    #[arg(long)]
    pub collapse_margin_db: Option<f32>,
    /// What computes a step's gradients: fused (the whole step block by block) or dfdx (the
    /// reference, one layer at a time on dfdx's tape).
    #[arg(long, default_value = "fused")]
    pub engine: nerf::TrainEngine,
    /// Operands of the fused step's products: fp32, or bf16 (fp32 sums, master weights and
    /// optimizer state).
    #[arg(long, default_value = "fp32")]
    pub precision: nerf::Precision,
}

/// Where a replay runs and what it covers.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// smoke, reduced, testable, regime or paper.
    #[arg(long, default_value = "reduced")]
    pub preset: nerf::Preset,
    /// The scene (default: the preset's, `data/lego_200` for regime, else `data/lego_100`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Output folder (default: results/PRESET).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Repeat every cell with seeds 0..N.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Only these tables, comma-separated: dense, A1, A2, A3, A4, CFP, S (structured, beyond
    /// the paper), table1 (= A1-A4); R (random pruning at equal sparsity, one-shot), G (global
    /// magnitude pruning, one threshold per network, one-shot) and M (movement pruning,
    /// iterative), beyond the paper, run only when named here (e.g. `--only table1,R,G,M`).
    #[arg(long, value_delimiter = ',')]
    pub only: Option<Vec<String>>,
    /// Cells run at once, each on threads / jobs worker threads (default: one cell per
    /// thread). A cell's numbers depend on its thread count, so keep it fixed across a study.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// What computes the training steps' gradients (as `train --engine`).
    #[arg(long, default_value = "fused")]
    pub engine: nerf::TrainEngine,
    /// Operands of the fused step's products (as `train --precision`).
    #[arg(long, default_value = "fp32")]
    pub precision: nerf::Precision,
    /// Steps of one-shot retraining, the paper's 20,000 (iterative cells take 1.5x, their
    /// first third pruning; checkpoints every quarter). Default: scaled with pretraining.
    #[arg(long)]
    pub retrain_steps: Option<usize>,
    /// Retrain every cell past the paper's length, a checkpoint interval at a time, until the
    /// convergence rule says its test and val scores have stopped rising, or until this many
    /// times the paper's length (e.g. 3). Default: the paper's length only.
    #[arg(long)]
    pub until_converged: Option<f64>,
    /// The checkpoint noise (dB, sd of one checkpoint's score) that --until-converged's rule
    /// draws its significance bar from; the report measures the replay's own afterwards.
    #[arg(long, default_value_t = crate::replay::preset::UntilConverged::DEFAULT_NOISE_DB)]
    pub noise_db: f64,
    /// Views of test and of val scored at every checkpoint (default: the preset's; 0 for all).
    #[arg(long)]
    pub eval_views: Option<usize>,
}

/// What a capacity sweep trains and where it writes.
#[derive(Args, Debug, Clone)]
pub struct SweepArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// full (45 sizes), axes (9: the reduced preset's 4x64 32+64 with one of width,
    /// depth or samples changed), or sizes by name, comma-separated (e.g.
    /// 2x16-32+64,4x8-32+64: below the grid's edge).
    #[arg(long, default_value = "axes")]
    pub grid: crate::capacity::Grid,
    /// Test views scored per model.
    #[arg(long, default_value_t = 5)]
    pub eval_views: usize,
    /// Output folder (default: results/capacity-PRESET, or results/size-SCENE for `size`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Models trained at once, each on threads / jobs threads (default: one per thread).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Training multiply-adds per model (e.g. 2e12; the capacity rows' `train_macs`): every
    /// size trains for the steps this buys it, instead of --steps, and a large-sparse model
    /// spends it on pretraining and retraining together.
    #[arg(long)]
    pub work: Option<f64>,
    /// Rounds below the grid's edge: after the grid, train the missing halvings (half the
    /// width, half the depth, half the samples) of each scene's best model, then of the new
    /// best, this many times at most. At equal work the grid's smallest size often wins, and
    /// only a smaller one says whether it is small enough.
    #[arg(long, default_value_t = 0)]
    pub descend: usize,
    /// With --work: leave out the grid's sizes the budget buys fewer steps than this (a wide
    /// size given a few dozen steps ends at about the all-white image and costs as much
    /// training as any other cell). The sizes left out are named on stderr.
    #[arg(long)]
    pub min_steps: Option<usize>,
}

impl ReplayArgs {
    /// The scene folder: `--data`, else the preset's under `data/`.
    pub fn data(&self) -> PathBuf {
        self.data
            .clone()
            .unwrap_or_else(|| PathBuf::from("data").join(self.preset.scene()))
    }
}
