//! Command-line arguments of the `experiments` binary.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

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

/// A preset and the fields a user may override on the command line.
#[derive(Args, Debug, Clone)]
pub struct ConfigArgs {
    /// smoke, reduced or paper.
    #[arg(long, default_value = "reduced")]
    pub preset: String,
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
}

#[derive(Subcommand, Debug)]
pub enum Command {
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
    /// Measure training throughput (rays per second) at a config.
    Bench {
        #[arg(long, default_value = "data/lego_100")]
        data: PathBuf,
        #[command(flatten)]
        config: ConfigArgs,
        /// Steps to time (after 3 warm-up steps).
        #[arg(long, default_value_t = 20)]
        timed: usize,
    },
}
