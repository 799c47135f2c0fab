//! Command-line arguments of the `experiments` binary.

mod args;
pub mod capacity;
mod config;

pub use args::{ConfigArgs, ReplayArgs, SchedulerArgs, SweepArgs};
pub use config::config_from;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Replays and extends "Accelerating Neural Radiance Field by network pruning".
#[derive(Parser, Debug)]
#[command(name = "experiments", version)]
pub struct Cli {
    /// Worker threads (rayon and gemm); results are deterministic for a given count.
    #[arg(long, global = true, default_value_t = 2)]
    pub threads: usize,
    /// Hide progress bars.
    #[arg(long, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Replay the paper's study (the default with no subcommand): pretrain, run every cell,
    /// merge the tables, plots and report.
    Replay {
        #[command(flatten)]
        replay: ReplayArgs,
    },
    /// Print one command per cell (pretraining first), for a scheduler.
    Plan {
        #[command(flatten)]
        replay: ReplayArgs,
        /// Plan the stability study instead.
        #[arg(long)]
        stability: bool,
        #[command(flatten)]
        schedule: SchedulerArgs,
    },
    /// Pretrain the dense model of a seed (cached).
    Pretrain {
        #[command(flatten)]
        replay: ReplayArgs,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Run one cell by id (as printed by `plan`).
    RunCell {
        id: String,
        #[command(flatten)]
        replay: ReplayArgs,
    },
    /// Write `report.md` from a tidy CSV of a replay (as `merge` writes it), judged by the code
    /// of this build: re-judge a recorded replay without its cells' files.
    Report {
        /// The tidy CSV (one row per cell, seed and checkpoint).
        #[arg(long)]
        tidy: PathBuf,
        /// The preset the replay ran (its schedule and evaluated views).
        #[arg(long, default_value = "reduced")]
        preset: nerf::Preset,
        /// The scene it ran on (for the all-white PSNR on the test views).
        #[arg(long, default_value = "data/lego_100")]
        data: PathBuf,
        /// Pretrained checkpoints to run the coarse-network controls on, one per seed
        /// (`SEED=PATH`), comma-separated.
        #[arg(long, value_delimiter = ',')]
        pretrained: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Replays at several scales side by side with the paper: each one's setup, what makes
    /// claims testable there, and every claim's verdict and testability (one markdown file).
    Scales {
        /// Replay folders after `merge` (config.json, tidy.csv, controls.json), comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        replay: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Build the tables, plots and report from the cells' files.
    Merge {
        #[command(flatten)]
        replay: ReplayArgs,
        /// Only the cells of these seeds, comma-separated (e.g. `0` for seed 0 of a 3-seed
        /// replay still running; the planned cells of other seeds are not waited for).
        #[arg(long, value_delimiter = ',')]
        only_seeds: Option<Vec<u64>>,
    },
    /// Repeat the cells where the paper sees failure (fine >= 70%, both methods) and CFP
    /// over several seeds.
    Stability {
        #[command(flatten)]
        replay: ReplayArgs,
    },
    /// Prune a trained checkpoint, retrain it and evaluate it (one cell by hand).
    Prune {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        data: PathBuf,
        /// Fraction of the coarse network's weights to prune, in [0, 1].
        #[arg(long, default_value_t = 0.0)]
        coarse: f64,
        /// Fraction of the fine network's weights to prune, in [0, 1].
        #[arg(long, default_value_t = 0.0)]
        fine: f64,
        /// one-shot or iterative.
        #[arg(long, default_value = "one-shot")]
        method: crate::replay::record::Method,
        /// Preset whose time scale sets the retraining length.
        #[arg(long, default_value = "reduced")]
        preset: nerf::Preset,
        #[arg(long)]
        out: PathBuf,
    },
    /// Train a dense NeRF (resumes from OUT/checkpoint.safetensors if present).
    Train {
        #[arg(long)]
        data: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        config: ConfigArgs,
        /// Evaluate on `test` at the end (all views).
        #[arg(long)]
        eval: bool,
        /// Print the mean train PSNR and loss every this many steps (0: never).
        #[arg(long, default_value_t = 0)]
        log_every: usize,
        /// Train on past the collapse check (to watch a slow start with --log-every); the
        /// config, and so a resumed --out, records it.
        #[arg(long)]
        no_collapse_check: bool,
    },
    /// Evaluate a checkpoint; the last stdout line is one JSON object.
    Eval {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        data: PathBuf,
        #[arg(long, default_value = "test")]
        split: String,
    },
    /// Render a split to PNG files.
    Render {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        data: PathBuf,
        #[arg(long, default_value = "test")]
        split: String,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write an analytic scene (sphere, boxes, checker; or all, at 64 and 100 pixels) in the
    /// Blender layout.
    Scene {
        /// sphere, boxes, checker, or all (each at 64 and 100 pixels, in OUT/NAME_SIZE).
        name: String,
        /// Image width and height in pixels.
        #[arg(long, default_value_t = 64)]
        size: usize,
        #[arg(long)]
        out: PathBuf,
    },
    /// The capacity sweep: dense models of every size on each scene, the same steps and rays
    /// per step; writes capacity.csv, capacity_choice.csv, capacity.md and charts.
    Capacity {
        #[command(flatten)]
        sweep: SweepArgs,
        /// Scene folders, comma-separated (`experiments scene all` writes the analytic ones).
        #[arg(long, value_delimiter = ',')]
        scenes: Vec<PathBuf>,
        /// Print one command per cell (for a scheduler) instead of running.
        #[arg(long)]
        plan: bool,
        /// With --plan: how it is written.
        #[command(flatten)]
        schedule: SchedulerArgs,
        /// Run only this cell (as `--plan` prints them).
        #[arg(long)]
        cell: Option<String>,
        /// Also prune the 128- and 256-wide models (one-shot and iterative, 50-95%) and set
        /// them against the small dense ones.
        #[arg(long)]
        large_sparse: bool,
        /// Train nothing: render every finished cell's model again alone on all threads (the
        /// sweep's own timings ran beside the other lanes, on one thread each), rewrite
        /// render_ms and the outputs. Run it once the sweep is done.
        #[arg(long)]
        retime: bool,
        /// Train nothing: write the tables, report and charts from the cells finished so far
        /// (a sweep spread over sessions, or one still running elsewhere); a dense cell from
        /// before `train_macs` gets it from its kept model.
        #[arg(long)]
        report: bool,
        /// Fixed PSNRs, comma-separated: the report also names each scene's smallest model
        /// that reaches each (for scenes whose own best is far above what is needed).
        #[arg(long, value_delimiter = ',')]
        target_db: Vec<f64>,
    },
    /// Recommend a width, depth and sample count for a scene from a short sweep.
    Size {
        #[arg(long)]
        data: PathBuf,
        /// How far below the best PSNR the recommended model may be.
        #[arg(long, default_value_t = 0.5)]
        tolerance_db: f64,
        /// Recommend the smallest model reaching this PSNR instead (a fixed quality, rather
        /// than one relative to the sweep's best).
        #[arg(long, conflicts_with = "tolerance_db")]
        target_db: Option<f64>,
        #[command(flatten)]
        sweep: SweepArgs,
    },
    /// Export a checkpoint's model without optimizer state: sparse (pruned weights take no
    /// space; loadable by the inference engine) or --dense.
    Export {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Every weight as F32, zeros included (for comparison).
        #[arg(long)]
        dense: bool,
    },
    /// The capacity report (capacity.csv, capacity_choice.csv, capacity.md, charts) from
    /// the tables of sweeps run apart (one scene per session, say): trains nothing.
    CapacityReport {
        /// Sweep output folders (their capacity.csv) or capacity CSV files, comma-separated;
        /// all at one budget.
        #[arg(long, value_delimiter = ',', required = true)]
        sweeps: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Fixed PSNRs, comma-separated: also name each scene's smallest model that reaches each.
        #[arg(long, value_delimiter = ',')]
        target_db: Vec<f64>,
    },
    /// Capacity sweeps run at different budgets set side by side by their training work:
    /// which size is best for a given number of training multiply-adds; writes budget.md,
    /// budget.csv and charts.
    Budget {
        /// Sweep output folders (each with a capacity.csv) or capacity CSV files, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        sweeps: Vec<PathBuf>,
        #[arg(long, default_value = "results/budget")]
        out: PathBuf,
    },
    /// The pilot: dense runs of candidate configurations (scene, width, depth, samples, rays,
    /// steps) with their validation curves and the coarse-network controls, judged against
    /// the testability criteria; writes pilot.csv, pilot.md, curves.csv and a chart.
    Pilot {
        /// The folder holding the candidates' scenes (`lego_100`, `lego_200`).
        #[arg(long, default_value = "data")]
        data_root: PathBuf,
        #[arg(long, default_value = "results/pilot")]
        out: PathBuf,
        /// Candidates as SCENE:DEPTHxWIDTH:NC+NF:RAYS:STEPS (repeatable or comma-separated;
        /// default: the built-in grid, `pilot --list` prints it).
        #[arg(long, value_delimiter = ',')]
        candidate: Vec<String>,
        /// Seeds, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// Runs at once, each on threads / jobs worker threads.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Print the candidates and their training work, and run nothing.
        #[arg(long)]
        list: bool,
        /// Only rewrite the report from the finished runs in OUT.
        #[arg(long)]
        report_only: bool,
        /// Print the runs as units of work for a scheduler instead of running them: one per
        /// candidate and seed, then the report (see --scheduler).
        #[arg(long)]
        plan: bool,
        /// With --plan: how it is written.
        #[command(flatten)]
        schedule: SchedulerArgs,
    },
    /// Measure training throughput (rays per second) at a config.
    BenchTrain {
        #[arg(long, default_value = "data/lego_100")]
        data: PathBuf,
        #[command(flatten)]
        config: ConfigArgs,
        /// Steps to time (after 3 warm-up steps).
        #[arg(long, default_value_t = 20)]
        timed: usize,
        /// Fine samples per block of the fused step (default: the trainer's).
        #[arg(long)]
        block_samples: Option<usize>,
    },
    /// Render benchmark of the replay's models (dense, sparse and dfdx paths) and the
    /// kernel benchmark: writes bench.csv, kernels.csv, charts and speed.md.
    Bench {
        /// smoke, reduced, testable, regime or paper: whose replay's models are timed.
        #[arg(long, default_value = "reduced")]
        preset: nerf::Preset,
        /// The replay folder holding the models (default: results/PRESET).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Output folder (default: the models' folder, so `merge` adds speed.md to report.md).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Scenes to render, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "data/lego_100,data/lego_200")]
        scenes: Vec<PathBuf>,
        /// Timed repetitions of every render (medians and spreads are over them); kernels
        /// take at least 10.
        #[arg(long, default_value_t = 3)]
        reps: usize,
        /// Time the kernels only (kernels.csv and speed.md; no models needed).
        #[arg(long)]
        kernels_only: bool,
        /// Time only the cells of these tables, comma-separated (e.g. CFP,S,dense); the
        /// pretrained model is always timed.
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
    },
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every subcommand says what it does in `--help`, in its own words (a doc comment
    /// misplaced above the wrong variant leaves one empty and doubles another's).
    #[test]
    fn every_subcommand_has_its_own_help_line() {
        let cli = super::Cli::command();
        let mut seen = Vec::new();
        for sub in cli.get_subcommands() {
            let about = sub.get_about().map(|a| a.to_string()).unwrap_or_default();
            assert!(!about.trim().is_empty(), "{} has no help text", sub.get_name());
            assert!(!seen.contains(&about), "{} repeats another's help", sub.get_name());
            seen.push(about);
        }
        assert!(seen.len() > 10);
        let report = cli.find_subcommand("capacity-report").expect("exists");
        let about = report.get_about().expect("has help").to_string();
        assert!(!about.contains("budget.md"), "capacity-report's help: {about}");
    }
}
