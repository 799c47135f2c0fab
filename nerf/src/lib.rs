//! Vanilla NeRF (Mildenhall et al. 2020, as nerf-pytorch runs it) on the CPU: scenes, rays,
//! positional encoding, coarse and fine fields in dfdx, hierarchical sampling, volume
//! rendering with an exact hand-written backward, training and evaluation.
//!
//! Knows nothing about pruning: parameters are plain named tensors ([`ParamStore`]) that
//! other crates may edit between steps through a [`StepHook`].

#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

pub mod atomic;
pub mod config;
pub mod data;
pub mod error;
pub mod eval;
pub mod field;
pub mod kernels;
pub mod metrics;
pub mod model;
pub mod overrides;
pub mod progress;
pub mod render;
pub mod train;

pub use atomic::write_atomic;
pub use config::{NerfConfig, Precision, Preset, TrainConfig, TrainEngine};
pub use data::image::save_png;
pub use data::ray::{Camera, Pose};
pub use data::scene::Scene;
pub use error::{NerfError, Result};
pub use eval::{evaluate, evaluate_with, EvalResult, ViewMetrics};
pub use field::layers::FieldLayers;
pub use field::params::{Param, ParamStore};
pub use field::{Field, FieldConfig};
pub use model::{Model, RenderConfig};
pub use overrides::Overrides;
pub use render::renderer::{render_rays, train_grads, Rays, Rendered};
pub use train::adam::{AdamConfig, AdamState};
pub use train::checkpoint::Checkpoint;
pub use train::trainer::{NoHook, Run, StepHook, StepProfile, StepStats, Trainer};
