//! Composes `nerf` and `prune` into the paper's experiments: presets, tables, figures, CSV.

pub mod alloc;
pub mod bench;
pub mod budget;
pub mod capacity;
pub mod cell;
pub mod claims;
pub mod cli;
pub mod commands;
pub mod export;
pub mod infer;
pub mod lanes;
pub mod merge;
pub mod paper;
pub mod plots;
pub mod preset;
pub mod pruning;
pub mod record;
pub mod replay;
pub mod report;
pub mod scene;
pub mod size;
pub mod speed;
pub mod stop;
pub mod structured;
pub mod sweep;
pub mod tables;
