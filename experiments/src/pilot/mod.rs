//! The pilot: which configuration is the cheapest at which the paper's claims are testable?
//!
//! Each candidate (a scene and the levers of a dense run: width, depth, coarse and fine
//! samples, rays per step, steps) is trained densely on one or more seeds, its validation
//! PSNR recorded along the way (`run.rs`), then the coarse-network controls are run on its
//! final model; `guidance.rs` measures what the coarse network's guidance is worth along the
//! curve (guidance removed, an untrained coarse network, the coarse network pruned to 95%).
//! `criteria.rs` judges the testability criteria (plateau, distance from the
//! all-white image, whether the coarse network matters, weights left per row at 95%),
//! `report.rs` writes the table and the curves. The pilot chooses on `val`, never `test`.

pub mod candidate;
pub mod criteria;
pub mod guidance;
pub mod report;
pub mod run;

pub use candidate::Candidate;
pub use run::PilotRun;
