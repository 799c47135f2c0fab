//! The backward pass's elementwise work between its products (ReLU masks with their bias
//! sums, column sums, the sigmoid's and the density ReLU's derivatives), compiled for the
//! CPU's widest vectors (AVX-512 or AVX2, detected at run time).
//!
//! Why: the rest of the crate is built for the baseline x86-64 (SSE2), so these loops ran four
//! lanes wide, and at narrow fields (4x64 in bf16) they were the largest cost outside the
//! products. Each pass computes the same values in the same order as its plain loop (sums run
//! down a column, row by row; vectors span columns), so a step is the same to the bit on
//! every CPU.

/// One elementwise pass, as [`run`] dispatches it.
enum Pass<'a> {
    /// g = 0 where y <= 0, then `sums[j] +=` column j of g (rows of `sums.len()` values).
    ReluMaskSum {
        g: &'a mut [f32],
        y: &'a [f32],
        sums: &'a mut [f32],
    },
    /// `out[j] +=` the sum of column j of `m` (rows of `out.len()` values), rows in order.
    ColSums { m: &'a [f32], out: &'a mut [f32] },
    /// g = d c (1 - c): the sigmoid's derivative at output c, times the incoming d.
    SigmoidGrad {
        g: &'a mut [f32],
        d: &'a [f32],
        c: &'a [f32],
    },
    /// g = d where s > 0, else 0: the ReLU's derivative at output s, times d.
    ReluGate {
        g: &'a mut [f32],
        d: &'a [f32],
        s: &'a [f32],
    },
}

/// g = 0 where the layer's output `y` (after ReLU) is 0, and `sums[j] +=` column j of the
/// result (the bias gradient), in one pass over rows of `sums.len()` values.
///
/// # Panics
/// If `g` and `y` differ in length or are not whole rows.
pub fn relu_mask_sum(g: &mut [f32], y: &[f32], sums: &mut [f32]) {
    assert!(
        g.len() == y.len() && !sums.is_empty() && g.len().is_multiple_of(sums.len()),
        "relu_mask_sum: g and y must be the same whole rows"
    );
    run(Pass::ReluMaskSum { g, y, sums });
}

/// `out[j] +=` the sum over rows of `m` (rows of `out.len()` values), rows in order.
///
/// # Panics
/// If `m` is not whole rows.
pub fn col_sums(m: &[f32], out: &mut [f32]) {
    assert!(
        !out.is_empty() && m.len().is_multiple_of(out.len()),
        "col_sums: m must be whole rows"
    );
    run(Pass::ColSums { m, out });
}

/// g = d c (1 - c) for the sigmoid's outputs `c` and incoming gradients `d`.
///
/// # Panics
/// If the three differ in length.
pub fn sigmoid_grad(g: &mut [f32], d: &[f32], c: &[f32]) {
    assert!(
        g.len() == d.len() && d.len() == c.len(),
        "sigmoid_grad: one value per output"
    );
    run(Pass::SigmoidGrad { g, d, c });
}

/// g = d where the ReLU's output `s` is positive, else 0.
///
/// # Panics
/// If the three differ in length.
pub fn relu_gate(g: &mut [f32], d: &[f32], s: &[f32]) {
    assert!(
        g.len() == d.len() && d.len() == s.len(),
        "relu_gate: one value per output"
    );
    run(Pass::ReluGate { g, d, s });
}

/// Runs `p` on the widest vectors this CPU has.
fn run(p: Pass) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the one feature the function is compiled for.
            return unsafe { run_avx512(p) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            return unsafe { run_avx2(p) };
        }
    }
    body(p)
}

/// [`body`] compiled for AVX-512F.
///
/// # Safety
/// The CPU must have AVX-512F. (The body is safe code: slices indexed with checks.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn run_avx512(p: Pass) {
    body(p)
}

/// [`body`] compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn run_avx2(p: Pass) {
    body(p)
}

#[inline(always)]
fn body(p: Pass) {
    match p {
        Pass::ReluMaskSum { g, y, sums } => {
            let cols = sums.len();
            for (t, acc) in sums.chunks_mut(TILE).enumerate() {
                let c0 = t * TILE;
                match <&mut [f32; TILE]>::try_from(&mut *acc) {
                    Ok(acc) => mask_sum::<TILE>(g, y, cols, c0, acc),
                    Err(_) => mask_sum_slice(g, y, cols, c0, acc),
                }
            }
        }
        Pass::ColSums { m, out } => {
            let cols = out.len();
            for (t, acc) in out.chunks_mut(TILE).enumerate() {
                let c0 = t * TILE;
                match <&mut [f32; TILE]>::try_from(&mut *acc) {
                    Ok(acc) => {
                        let mut a = *acc;
                        for row in m.chunks_exact(cols) {
                            let row: &[f32; TILE] = row[c0..c0 + TILE].try_into().expect("a tile");
                            for j in 0..TILE {
                                a[j] += row[j];
                            }
                        }
                        *acc = a;
                    }
                    Err(_) => {
                        for row in m.chunks_exact(cols) {
                            let row = &row[c0..c0 + acc.len()];
                            acc.iter_mut().zip(row).for_each(|(o, v)| *o += v);
                        }
                    }
                }
            }
        }
        Pass::SigmoidGrad { g, d, c } => {
            for ((g, &d), &c) in g.iter_mut().zip(d).zip(c) {
                *g = d * c * (1.0 - c);
            }
        }
        Pass::ReluGate { g, d, s } => {
            for ((g, &d), &s) in g.iter_mut().zip(d).zip(s) {
                *g = if s > 0.0 { d } else { 0.0 };
            }
        }
    }
}

/// [`Pass::ReluMaskSum`] on the `N` columns from `c0`, their running sums in a fixed-size
/// array (which the compiler keeps in vector registers down the rows). Each column's sum
/// still runs row by row, so the order of its additions is unchanged.
#[inline(always)]
fn mask_sum<const N: usize>(g: &mut [f32], y: &[f32], cols: usize, c0: usize, sums: &mut [f32; N]) {
    let mut acc = *sums;
    for (gr, yr) in g.chunks_exact_mut(cols).zip(y.chunks_exact(cols)) {
        let gr: &mut [f32; N] = (&mut gr[c0..c0 + N]).try_into().expect("a tile");
        let yr: &[f32; N] = yr[c0..c0 + N].try_into().expect("a tile");
        for j in 0..N {
            // A select, not a branch: the signs are random, and a branch mispredicts on half.
            let v = if yr[j] > 0.0 { gr[j] } else { 0.0 };
            gr[j] = v;
            acc[j] += v;
        }
    }
    *sums = acc;
}

/// [`mask_sum`] on the last, narrower columns, summing through memory.
#[inline(always)]
fn mask_sum_slice(g: &mut [f32], y: &[f32], cols: usize, c0: usize, sums: &mut [f32]) {
    let c = c0..c0 + sums.len();
    for (gr, yr) in g.chunks_exact_mut(cols).zip(y.chunks_exact(cols)) {
        for ((g, &y), s) in gr[c.clone()].iter_mut().zip(&yr[c.clone()]).zip(sums.iter_mut()) {
            *g = if y > 0.0 { *g } else { 0.0 };
            *s += *g;
        }
    }
}

/// Columns a tile's sums hold: four AVX-512 registers, eight AVX2 ones.
const TILE: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain loops the passes replace, for comparison.
    fn plain(g: &mut [f32], y: &[f32], sums: &mut [f32]) {
        for (gr, yr) in g.chunks_exact_mut(sums.len()).zip(y.chunks_exact(sums.len())) {
            for ((g, &y), s) in gr.iter_mut().zip(yr).zip(sums.iter_mut()) {
                *g = if y > 0.0 { *g } else { 0.0 };
                *s += *g;
            }
        }
    }

    fn values(n: usize, seed: u32) -> Vec<f32> {
        // A fixed spread of signs and magnitudes (no rand needed): sums of these are
        // order-sensitive in their last bits, so a reordered sum would show.
        (0..n)
            .map(|i| {
                let x = (i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8;
                (x as f32 / (1 << 24) as f32 - 0.5) * (1.0 + (i % 7) as f32 * 1e3)
            })
            .collect()
    }

    #[test]
    fn every_pass_gives_the_plain_loops_bits() {
        for cols in [1, 3, 17, 64, 128] {
            let rows = 37;
            let (g0, y) = (values(rows * cols, 1), values(rows * cols, 2));
            let (mut g, mut s) = (g0.clone(), values(cols, 3));
            let (mut gw, mut sw) = (g0.clone(), s.clone());
            relu_mask_sum(&mut g, &y, &mut s);
            plain(&mut gw, &y, &mut sw);
            assert_eq!(g, gw);
            assert_eq!(
                s.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                sw.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            assert!(g.contains(&0.0) && g.iter().any(|&v| v != 0.0));

            let mut out = values(cols, 4);
            let mut want = out.clone();
            col_sums(&y, &mut out);
            for row in y.chunks_exact(cols) {
                for (o, v) in want.iter_mut().zip(row) {
                    *o += v;
                }
            }
            assert_eq!(out, want);
        }
        let (d, c) = (values(1000, 5), values(1000, 6));
        let mut g = vec![0.0; 1000];
        sigmoid_grad(&mut g, &d, &c);
        for i in 0..1000 {
            assert_eq!(g[i].to_bits(), (d[i] * c[i] * (1.0 - c[i])).to_bits());
        }
        relu_gate(&mut g, &d, &c);
        for i in 0..1000 {
            assert_eq!(g[i], if c[i] > 0.0 { d[i] } else { 0.0 });
        }
    }

    #[test]
    #[should_panic(expected = "whole rows")]
    fn a_ragged_block_is_refused() {
        relu_mask_sum(&mut [0.0; 5], &[0.0; 5], &mut [0.0; 2]);
    }
}
