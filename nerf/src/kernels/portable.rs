//! The products in plain Rust: C's rows one at a time, the inner loop over C's columns
//! (which the compiler vectorises for the baseline instruction set).

use super::Args;

/// Runs `args`' product.
pub(super) fn gemm(args: &Args) {
    let Args {
        m,
        n,
        k,
        a,
        a_rs,
        a_cs,
        b,
        ldb,
        c,
        ldc,
        // Only the bf16 kernel takes a prepacked B (`Kernel::product_packed` checks).
        b_panels: _,
        accumulate,
        bias,
        row_bias,
        relu,
    } = *args;
    for i in 0..m {
        // SAFETY: the entry points checked that C's row i (n values from i * ldc) lies in C.
        let row = unsafe { std::slice::from_raw_parts_mut(c.add(i * ldc), n) };
        if !accumulate {
            row.fill(0.0);
        }
        for p in 0..k {
            // SAFETY: A's element (i, p) and B's row p (n values) were checked to lie in A and B.
            let (av, brow) = unsafe {
                (
                    *a.add(i * a_rs + p * a_cs),
                    std::slice::from_raw_parts(b.add(p * ldb), n),
                )
            };
            row.iter_mut().zip(brow).for_each(|(cv, bv)| *cv += av * bv);
        }
        if !bias.is_null() {
            // SAFETY: a non-null bias holds n values (checked).
            let bias = unsafe { std::slice::from_raw_parts(bias, n) };
            row.iter_mut().zip(bias).for_each(|(cv, bv)| *cv += bv);
        }
        if !row_bias.is_null() {
            // SAFETY: a non-null row bias holds m values (checked), and i < m.
            let bv = unsafe { *row_bias.add(i) };
            row.iter_mut().for_each(|cv| *cv += bv);
        }
        if relu {
            row.iter_mut().for_each(|cv| *cv = cv.max(0.0));
        }
    }
}
