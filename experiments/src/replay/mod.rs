//! The paper's replay: its configuration scaled from a NeRF preset, the cells and the rows they
//! record, one cell's prune-retrain-evaluate, the resumable runner, and the paper's numbers.

pub mod cell;
pub mod controls;
pub mod paper;
pub mod preset;
pub mod record;
pub mod runner;
