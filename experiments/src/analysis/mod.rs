//! Everything a reader gets from a replay, built from the cells' rows by pure functions: the
//! paper's tables beside ours, the claims with their verdicts, `report.md`, and `merge`, which
//! writes them all (with the figures) from the cells' files.

pub mod claims;
pub mod criteria;
pub mod figures;
pub mod merge;
pub mod renders;
pub mod report;
pub mod scales;
pub mod tables;
pub mod verdicts;
