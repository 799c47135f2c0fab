//! The fused training step: both fields' forward and backward passes, the compositing and
//! its backward, and the importance sampling, computed block by block over a batch's rays.
//!
//! Why: the dfdx path ([`crate::render::renderer::train_grads`]) builds every layer's activation for
//! the whole batch (131,072 samples at the `reduced` preset), so each layer streams tens of
//! megabytes through memory, and the per-ray stages run between the layers as passes of
//! their own. A ray's loss depends on that ray's samples alone, so the whole step can run on
//! a few rays at a time instead: a block's samples are encoded, pushed through the coarse
//! field, composited, differentiated back through the coarse field, resampled, and pushed
//! through the fine field and back, without leaving the cache. This is the CPU counterpart
//! of tiny-cuda-nn's fully fused MLP, extended to the whole NeRF step.
//!
//! Each worker thread owns a fixed, contiguous range of the batch's rays and one gradient
//! accumulator; the accumulators are summed in thread order, so a step's result depends only
//! on the seed, the thread count and the precision. The random numbers are drawn up front in
//! the dfdx path's order, so both paths sample the same depths.
//!
//! The products run on [`crate::kernels`]; [`Precision::Bf16`] rounds every operand of a
//! product to bfloat16 (accumulating in fp32, with fp32 master weights and fp32 elementwise
//! work): on the CPU's bf16 kernel where it has one (AVX512-BF16's pair dot products, which
//! round as they pack), otherwise by rounding passes before the fp32 kernels
//! ([`Precision::kernel`]).

mod clock;
mod elementwise;
mod field;
mod precision;
mod slots;
mod step;
mod workspace;

pub use crate::config::{Precision, TrainEngine};
pub use clock::StepSplit;
pub use field::Packed;
pub use precision::round_bf16;
pub use step::{train_grads_fused, FusedOptions};
pub use workspace::{FieldGrads, Workspace};
