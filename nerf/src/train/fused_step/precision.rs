//! The rounding that gives the fused step's products bf16 operands ([`crate::config::Precision::Bf16`]).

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
