//! Composes `nerf` and `prune` into the paper's experiments: presets, tables, figures, CSV.

pub mod alloc;
pub mod cli;
pub mod commands;
pub mod record;
