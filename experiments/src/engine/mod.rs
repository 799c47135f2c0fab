//! Trained models at work: the fast inference engine (dense or CSR per layer, by a rule or by
//! measurement), models on disk
//! without optimizer state (export), the render benchmark's timing, and a training step's
//! arithmetic and split for `bench-train`.

pub mod calibrate;
pub mod export;
pub mod infer;
pub mod kernel_bench;
pub mod roofline;
pub mod timing;
pub mod train_cost;
pub mod weight;
