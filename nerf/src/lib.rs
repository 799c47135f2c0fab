//! Vanilla NeRF (Mildenhall et al. 2020, as nerf-pytorch runs it) on the CPU: scenes, rays,
//! positional encoding, coarse and fine fields in dfdx, hierarchical sampling, volume
//! rendering with an exact hand-written backward, training and evaluation.
//!
//! Knows nothing about pruning: parameters are plain named tensors ([`ParamStore`]) that
//! other crates may edit between steps through a [`StepHook`].

#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

pub mod adam;
pub mod analytic;
pub mod checkpoint;
pub mod composite;
pub mod config;
pub mod dataset;
pub mod encoding;
pub mod error;
pub mod eval;
pub mod fast;
pub mod field;
pub mod fused;
pub mod kernels;
pub mod layers;
pub mod matmul;
pub mod metrics;
pub mod model;
pub mod orbit;
pub mod params;
pub mod progress;
pub mod ray;
pub mod renderer;
pub mod sampling;
pub mod train;

pub use adam::{AdamConfig, AdamState};
pub use checkpoint::{write_atomic, Checkpoint};
pub use config::{NerfConfig, Preset, TrainConfig};
pub use dataset::Scene;
pub use error::{NerfError, Result};
pub use eval::{evaluate, evaluate_with, save_png, EvalResult, ViewMetrics};
pub use field::{Field, FieldConfig};
pub use layers::FieldLayers;
pub use model::{Model, RenderConfig};
pub use params::{Param, ParamStore};
pub use ray::{Camera, Pose};
pub use renderer::{render_rays, train_grads, Rays, Rendered};
pub use train::{NoHook, Run, StepHook, StepProfile, StepStats, Trainer};
