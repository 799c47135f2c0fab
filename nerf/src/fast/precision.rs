//! The precision of the fused step's products, and the rounding that gives bf16 operands.

use crate::kernels::Kernel;
use serde::{Deserialize, Serialize};

/// The precision of the products' operands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// fp32 operands and sums.
    #[default]
    Fp32,
    /// bfloat16 operands, fp32 sums.
    Bf16,
}

impl Precision {
    /// The name used on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fp32 => "fp32",
            Self::Bf16 => "bf16",
        }
    }

    /// The kernel for this precision's products on this CPU: [`Kernel::detect`] for fp32;
    /// for bf16 [`Kernel::detect_bf16`], the CPU's bf16 kernel where it has one, otherwise an
    /// fp32 kernel on operands the step rounds.
    pub fn kernel(self) -> Kernel {
        match self {
            Self::Fp32 => Kernel::detect(),
            Self::Bf16 => Kernel::detect_bf16(),
        }
    }

    /// True for fp32 (the default, not written into configs).
    pub fn is_fp32(&self) -> bool {
        *self == Self::Fp32
    }
}

impl std::str::FromStr for Precision {
    type Err = crate::NerfError;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "fp32" => Ok(Self::Fp32),
            "bf16" => Ok(Self::Bf16),
            other => Err(crate::NerfError::Config(format!(
                "unknown precision '{other}' (expected fp32 or bf16)"
            ))),
        }
    }
}

/// Rounds every value to the nearest bfloat16 (ties to even), kept as f32: the operand a
/// bf16 kernel would read. NaN stays NaN.
pub fn round_bf16(v: &mut [f32]) {
    for x in v {
        let b = x.to_bits();
        if x.is_nan() {
            continue;
        }
        let rounded = b.wrapping_add(0x7FFF + ((b >> 16) & 1)) & 0xFFFF_0000;
        *x = f32::from_bits(rounded);
    }
}
