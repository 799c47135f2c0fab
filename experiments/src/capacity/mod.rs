//! The capacity sweep and what it says: the grid of sizes, the sweep's resumable cells and
//! their rows, the choice of the smallest model a scene needs, budgets set side by side by
//! training work, and the capacity report and charts.

pub mod budget;
mod cell;
pub mod choice;
pub mod descend;
mod grid;
mod passes;
pub mod report;
mod row;
mod sweep;

pub use grid::{grid, pruned_grid, Grid, Job, Pruned, Size, BASE, DEPTHS, SAMPLES, WIDTHS};
pub use row::{CapacityRow, Kind, Outcome, Partial};
pub use sweep::{steps_under, Sweep, SweepScene};
