//! Single-precision matrix products for the reference engine's layer ([`crate::field::reference_layer`], on
//! dfdx's tape): an AVX-512 kernel chosen at run time where the CPU has it, the `gemm` crate
//! (AVX2/FMA or scalar) elsewhere. The fused training step and the inference engine use
//! [`crate::kernels`] instead.
//!
//! Why a kernel of our own: `gemm` 0.15 (dfdx's) and 0.18 enable AVX-512 only with their
//! `nightly` feature, which needs a nightly compiler; AVX-512 intrinsics are stable Rust
//! since 1.89. NeRF's products are tall and thin (n samples x <= 320 features), which a
//! simple register-blocked kernel with a packed right-hand side serves well.
//!
//! Results are deterministic for a given thread count (the split of the work depends only
//! on the shapes and `rayon::current_num_threads()`).

use rayon::prelude::*;

/// C (m x n) = [C +] A (m x k) B (k x n). `c_rs`: C's row stride (columns contiguous);
/// A and B are given with (row stride, column stride).
///
/// # Panics
/// If C, A or B is too short for its shape and strides, or C's rows overlap (`c_rs < n`
/// with more than one row).
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    m: usize,
    n: usize,
    k: usize,
    c: &mut [f32],
    c_rs: usize,
    accumulate: bool,
    a: &[f32],
    a_s: (usize, usize),
    b: &[f32],
    b_s: (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    check_operands(m, n, k, c.len(), c_rs, a.len(), a_s, b.len(), b_s);
    if k == 0 {
        if !accumulate {
            c.chunks_mut(c_rs).take(m).for_each(|r| r[..n].fill(0.0));
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") && !force_portable() {
        avx512::matmul(m, n, k, c, c_rs, accumulate, a, a_s, b, b_s);
        return;
    }
    portable(m, n, k, c, c_rs, accumulate, a, a_s, b, b_s);
}

/// Threads a product may split over: one when already running inside a rayon task (the
/// caller parallelises at a coarser grain, e.g. over blocks of samples), else the pool's.
pub fn threads_here() -> usize {
    if rayon::current_thread_index().is_some() {
        1
    } else {
        rayon::current_num_threads().max(1)
    }
}

/// Panics unless C (m x n, row stride `c_rs`, rows not overlapping), A (m x k) and B (k x n)
/// with their (row, column) strides fit in their slices: what every kernel below reads and
/// writes through raw pointers. All arithmetic is checked, so no wrapped product passes.
#[allow(clippy::too_many_arguments)]
fn check_operands(
    m: usize,
    n: usize,
    k: usize,
    c_len: usize,
    c_rs: usize,
    a_len: usize,
    a_s: (usize, usize),
    b_len: usize,
    b_s: (usize, usize),
) {
    assert!(
        m == 1 || c_rs >= n,
        "matmul: C's row stride {c_rs} is below its {n} columns"
    );
    assert!(fits(c_len, m, n, (c_rs, 1)), "matmul: C too short");
    assert!(fits(a_len, m, k, a_s), "matmul: A too short");
    assert!(fits(b_len, k, n, b_s), "matmul: B too short");
    let strides = [c_rs, a_s.0, a_s.1, b_s.0, b_s.1];
    assert!(
        strides.iter().all(|&s| isize::try_from(s).is_ok()),
        "matmul: a stride exceeds isize::MAX"
    );
}

/// Whether a (rows x cols) matrix whose element (i, j) is at `i * s.0 + j * s.1` lies in
/// `len` values.
fn fits(len: usize, rows: usize, cols: usize, s: (usize, usize)) -> bool {
    if rows == 0 || cols == 0 {
        return true;
    }
    let last = (rows - 1)
        .checked_mul(s.0)
        .and_then(|r| (cols - 1).checked_mul(s.1).and_then(|c| r.checked_add(c)));
    last.is_some_and(|last| last < len)
}

/// `CFP_PORTABLE_GEMM=1` forces the `gemm` crate path (for comparing the two).
fn force_portable() -> bool {
    static FLAG: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FLAG.get_or_init(|| std::env::var("CFP_PORTABLE_GEMM").is_ok_and(|v| v == "1"))
}

/// The `gemm` crate's product (AVX2/FMA or scalar, chosen by `gemm` at run time).
///
/// # Panics
/// As [`matmul`]: it checks its own operands, as it hands raw pointers to `gemm`.
#[allow(clippy::too_many_arguments)]
fn portable(
    m: usize,
    n: usize,
    k: usize,
    c: &mut [f32],
    c_rs: usize,
    accumulate: bool,
    a: &[f32],
    a_s: (usize, usize),
    b: &[f32],
    b_s: (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    check_operands(m, n, k, c.len(), c_rs, a.len(), a_s, b.len(), b_s);
    let threads = threads_here();
    let par = if threads > 1 && m * n * k > 1 << 16 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: `check_operands` above: every element of C, A and B that gemm addresses
    // (C's (i, j) at i * c_rs + j, A's and B's at their strides) lies in its slice, C's rows
    // do not overlap (so gemm's threads write disjoint elements), the strides fit isize, and
    // C is a `&mut` distinct from A and B.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            c_rs as isize,
            accumulate,
            a.as_ptr(),
            a_s.1 as isize,
            a_s.0 as isize,
            b.as_ptr(),
            b_s.1 as isize,
            b_s.0 as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            par,
        )
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512;

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, n: usize, k: usize, a: &[f32], a_s: (usize, usize), b: &[f32], b_s: (usize, usize)) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|p| a[i * a_s.0 + p * a_s.1] as f64 * b[p * b_s.0 + j * b_s.1] as f64)
                    .sum::<f64>() as f32;
            }
        }
        c
    }

    /// A C longer than its m rows: the rows past m are left alone, on every path (checked
    /// to fail: with the tall-C split over all of `c.len()`, a chunk starts past row m and
    /// `m - i0` overflows; in a release build it read A out of bounds).
    #[test]
    fn rows_of_c_past_m_are_not_touched() {
        // m = 100 >= 4 * MR * threads on up to 3 threads: the tall-C split, where it runs.
        let (m, n, k) = (100, 40, 100);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919 % 101) as f32 - 50.0) / 50.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 104_729 % 97) as f32 - 48.0) / 48.0).collect();
        let want = naive(m, n, k, &a, (k, 1), &b, (n, 1));
        let mut c = vec![7.0f32; (m + 60) * n];
        matmul(m, n, k, &mut c, n, false, &a, (k, 1), &b, (n, 1));
        assert!(c[m * n..].iter().all(|&v| v == 7.0), "rows past m written");
        for (x, y) in c.iter().zip(&want) {
            assert!((x - y).abs() < 1e-3 * (1.0 + y.abs()), "{x} vs {y}");
        }
        let mut p = vec![7.0f32; (m + 60) * n];
        portable(m, n, k, &mut p, n, false, &a, (k, 1), &b, (n, 1));
        assert!(p[m * n..].iter().all(|&v| v == 7.0));
    }

    #[test]
    #[should_panic(expected = "matmul: C's row stride 3 is below its 4 columns")]
    fn overlapping_rows_of_c_are_refused() {
        // Rows 3 apart and 4 wide overlap: two threads' tiles would write the same values.
        let mut c = vec![0.0; 64];
        matmul(2, 4, 1, &mut c, 3, false, &[1.0, 1.0], (1, 1), &[1.0; 4], (4, 1));
    }

    #[test]
    #[should_panic(expected = "matmul: A too short")]
    fn a_stride_that_wraps_is_refused() {
        // (m - 1) * a_s.0 wraps to 0 in unchecked arithmetic: the kernel would read far past A.
        let mut c = vec![0.0; 3 * 4];
        matmul(
            3,
            4,
            1,
            &mut c,
            4,
            false,
            &[1.0],
            (1 << (usize::BITS - 1), 1),
            &[1.0; 4],
            (4, 1),
        );
    }

    #[test]
    fn matches_naive_on_odd_shapes_and_strides() {
        for &(m, n, k) in &[(1, 1, 1), (9, 33, 7), (70, 17, 300), (5, 64, 1000), (300, 40, 63)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919 % 101) as f32 - 50.0) / 50.0).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 104_729 % 97) as f32 - 48.0) / 48.0).collect();
            // A row-major and transposed-in-memory; B row-major and transposed.
            for (a_s, b_s) in [((k, 1), (n, 1)), ((1, m), (1, k))] {
                let want = naive(m, n, k, &a, a_s, &b, b_s);
                let mut c = vec![1.0f32; m * n];
                // Called outside any rayon task, so the parallel splits run (on a multi-core machine).
                matmul(m, n, k, &mut c, n, true, &a, a_s, &b, b_s);
                for (x, y) in c.iter().zip(&want) {
                    assert!(
                        (x - 1.0 - y).abs() < 1e-3 * (1.0 + y.abs()),
                        "{m}x{n}x{k}: {x} vs 1 + {y}"
                    );
                }
                matmul(m, n, k, &mut c, n, false, &a, a_s, &b, b_s);
                let mut p = vec![0.0f32; m * n];
                portable(m, n, k, &mut p, n, false, &a, a_s, &b, b_s);
                for ((x, y), q) in c.iter().zip(&want).zip(&p) {
                    assert!((x - y).abs() < 1e-3 * (1.0 + y.abs()) && (q - y).abs() < 1e-3 * (1.0 + y.abs()));
                }
            }
        }
    }
}
