//! The paper's replay: its configuration scaled from a NeRF preset, the cells and the rows they
//! record, one cell's prune-retrain-evaluate (retrained until the convergence rule is met, where asked), the resumable runner, and the paper's numbers.

pub mod cell;
pub mod choice;
pub mod controls;
pub mod convergence;
pub mod estimate;
pub mod extend;
pub mod paper;
pub mod partial;
pub mod preset;
pub mod record;
pub mod runner;
pub mod study;
