//! The fused training step: both fields' forward and backward passes, the compositing and
//! its backward, and the importance sampling, computed block by block over a batch's rays.
//!
//! Why: the dfdx path ([`crate::renderer::train_grads`]) builds every layer's activation for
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

mod field;
mod precision;
mod slots;
mod step;
mod workspace;

pub use field::Packed;
pub use precision::{round_bf16, Precision};
pub use step::{train_grads_fused, FusedOptions, StepSplit};
pub use workspace::{FieldGrads, Workspace};

use serde::{Deserialize, Serialize};

/// Which implementation computes a training step's gradients.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// The fields on dfdx's tape, one fused layer at a time ([`crate::renderer::train_grads`]),
    /// the reference.
    Dfdx,
    /// The whole step fused block by block ([`train_grads_fused`]).
    #[default]
    Fused,
}

impl Engine {
    /// The name used on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dfdx => "dfdx",
            Self::Fused => "fused",
        }
    }

    /// What configs written before the fused engine existed trained with.
    pub fn legacy() -> Self {
        Self::Dfdx
    }

    /// True for [`Engine::legacy`] (not written into configs, so their hashes are unchanged).
    pub fn is_legacy(&self) -> bool {
        *self == Self::legacy()
    }
}

impl std::str::FromStr for Engine {
    type Err = crate::NerfError;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "dfdx" => Ok(Self::Dfdx),
            "fused" => Ok(Self::Fused),
            other => Err(crate::NerfError::Config(format!(
                "unknown engine '{other}' (expected dfdx or fused)"
            ))),
        }
    }
}
