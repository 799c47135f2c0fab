//! Command-line arguments of the `experiments` binary.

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
    /// Train a dense NeRF (resumes from OUT/checkpoint.safetensors if present).
    Train {
        #[arg(long)]
        data: PathBuf,
        #[arg(long, default_value = "reduced")]
        preset: String,
        #[arg(long)]
        out: PathBuf,
        /// Override the preset's step count.
        #[arg(long)]
        steps: Option<usize>,
        /// Override the preset's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override the field width (e.g. 32, 64, 128, 256).
        #[arg(long)]
        width: Option<usize>,
        /// Override the field depth.
        #[arg(long)]
        depth: Option<usize>,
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
    /// Measure training throughput (rays per second) at a preset.
    Bench {
        #[arg(long, default_value = "data/lego_100")]
        data: PathBuf,
        #[arg(long, default_value = "reduced")]
        preset: String,
        /// Steps to time (after 3 warm-up steps).
        #[arg(long, default_value_t = 20)]
        steps: usize,
        #[arg(long)]
        width: Option<usize>,
        #[arg(long)]
        depth: Option<usize>,
        /// Override coarse samples per ray.
        #[arg(long)]
        nc: Option<usize>,
        /// Override fine samples per ray.
        #[arg(long)]
        nf: Option<usize>,
        /// Override rays per step.
        #[arg(long)]
        rays: Option<usize>,
    },
}
