//! Training: the trainer (batches, schedule, hooks, checks), Adam, checkpoints, and the
//! fused training step that computes a step's gradients block by block.

pub mod adam;
pub mod checkpoint;
pub mod fused_step;
pub mod trainer;
