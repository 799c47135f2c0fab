//! The sparse kernels against a dense reference, on every path the dispatcher can take.

use super::*;

#[test]
#[cfg_attr(miri, ignore = "minutes under Miri: see products_small_enough_for_miri")]
fn matches_dense_product() {
    let (rows, cols, n) = (13, 29, 1500);
    // Every third weight zero.
    let w: Vec<f32> = (0..rows * cols)
        .map(|i| {
            if i % 3 == 0 {
                0.0
            } else {
                ((i * 31 % 17) as f32 + 1.0) / 8.0
            }
        })
        .collect();
    let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 23) as f32 - 11.0) / 11.0).collect();
    let csr = Csr::from_dense(rows, cols, &w);
    assert_eq!(csr.to_dense(), w);
    // nnz: 2/3 of 377 rounded: 377 - ceil(377/3) = 377 - 126 = 251.
    assert_eq!(csr.nnz(), 251);
    let mut y = vec![1.0; rows * n];
    spmm(&csr, &x, n, &mut y, true);
    for r in 0..rows {
        for s in 0..n {
            let want: f32 = 1.0 + (0..cols).map(|c| w[r * cols + c] * x[c * n + s]).sum::<f32>();
            assert!(
                (y[r * n + s] - want).abs() < 1e-4,
                "({r},{s}) {} vs {want}",
                y[r * n + s]
            );
        }
    }
}

/// `Csr::new` takes what `from_dense` builds and refuses every part a kernel would read
/// out of bounds with (checked to fail: with the column check removed from `new`,
/// `ColumnOutOfRange` is not returned and spmm on that matrix reads past x).
#[test]
fn new_accepts_valid_parts_and_refuses_each_bad_one() {
    let w = [1.0, 0.0, 2.0, 0.0, 0.0, 3.0];
    let d = Csr::from_dense(2, 3, &w);
    let (ip, ix, vs) = (d.indptr().to_vec(), d.indices().to_vec(), d.values().to_vec());
    assert_eq!(
        (ip.as_slice(), ix.as_slice(), vs.as_slice()),
        (&[0, 2, 3][..], &[0, 2, 2][..], &[1.0, 2.0, 3.0][..])
    );
    assert_eq!(Csr::new(2, 3, ip.clone(), ix.clone(), vs.clone()), Ok(d.clone()));
    let err = |ip: &[u32], ix: &[u32], vs: &[f32]| Csr::new(2, 3, ip.to_vec(), ix.to_vec(), vs.to_vec()).unwrap_err();
    assert_eq!(err(&[0, 2], &ix, &vs), CsrError::IndptrLength { got: 2, want: 3 });
    assert_eq!(err(&[1, 2, 3], &ix, &vs), CsrError::IndptrStart { first: 1 });
    assert_eq!(
        err(&[0, 3, 2], &ix, &vs),
        CsrError::IndptrDecreasing {
            row: 1,
            start: 3,
            end: 2
        }
    );
    assert_eq!(err(&[0, 2, 2], &ix, &vs), CsrError::IndptrEnd { last: 2, nnz: 3 });
    assert_eq!(err(&ip, &[0, 2], &vs), CsrError::Lengths { indices: 2, values: 3 });
    assert_eq!(
        err(&ip, &[0, 2, 3], &vs),
        CsrError::ColumnOutOfRange {
            entry: 2,
            index: 3,
            cols: 3
        }
    );
    let msg = err(&ip, &[0, 7, 2], &vs).to_string();
    assert_eq!(msg, "column index 7 at entry 1 is not below cols = 3");
    // An empty matrix is valid, and its product writes nothing but the bias.
    let e = Csr::new(0, 0, vec![0], vec![], vec![]).unwrap();
    assert_eq!((e.rows(), e.cols(), e.nnz()), (0, 0, 0));
    assert!(Csr::new(usize::MAX, 1, vec![0], vec![], vec![]).is_err());
}

#[test]
#[should_panic(expected = "spmm: x must be (cols, n)")]
fn a_wrapping_shape_is_refused() {
    // cols * n wraps to 0 = x.len() in unchecked arithmetic.
    let w = Csr::from_dense(1, 2, &[1.0, 1.0]);
    let mut y = [];
    spmm(&w, &[], 1 << (usize::BITS - 1), &mut y, false);
}

/// Every path of `spmm_bias_act` on operands small enough for Miri (scripts/miri.sh):
/// the split into parallel tasks (n > CHUNK), the call from inside a rayon task, tails
/// of every length, empty rows, accumulation, bias and ReLU, against the dense product.
#[test]
fn products_small_enough_for_miri() {
    let (rows, cols) = (3, 4);
    // Row 1 empty: its output is the bias alone.
    let w = [0.5, 0.0, -1.25, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 0.0, -0.75];
    let csr = Csr::from_dense(rows, cols, &w);
    let bias = [0.25, -0.5, 0.125];
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    for (n, inside) in [
        (1, false),
        (9, true),
        (17, false),
        (CHUNK + 7, false),
        (CHUNK + 7, true),
    ] {
        let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 4.0).collect();
        let y0: Vec<f32> = (0..rows * n).map(|i| (i % 3) as f32 - 1.0).collect();
        let mut y = y0.clone();
        let ep = Epilogue {
            bias: Some(&bias),
            relu: true,
        };
        if inside {
            pool.install(|| spmm_bias_act(&csr, &x, n, &mut y, true, ep));
        } else {
            spmm_bias_act(&csr, &x, n, &mut y, true, ep);
        }
        for r in 0..rows {
            for s in 0..n {
                let sum: f32 = (0..cols).map(|c| w[r * cols + c] * x[c * n + s]).sum();
                let want = (y0[r * n + s] + sum + bias[r]).max(0.0);
                assert!((y[r * n + s] - want).abs() < 1e-5, "n {n} ({r},{s})");
            }
        }
    }
}

/// A (rows, cols) matrix of varied values with every `zero_every`-th entry pruned.
fn pruned_matrix(rows: usize, cols: usize, zero_every: usize) -> Vec<f32> {
    (0..rows * cols)
        .map(|i| {
            if i % zero_every == 1 {
                0.0
            } else {
                ((i * 13 % 11) as f32 - 5.0) / 4.0
            }
        })
        .collect()
}

/// Every tail length of the vector kernels (full tiles, single registers, portable
/// remainders), with and without accumulation: the fused epilogue gives the
/// same values as the sum followed by a separate bias and ReLU pass, and both match
/// the dense product.
#[test]
#[cfg_attr(miri, ignore = "minutes under Miri: see products_small_enough_for_miri")]
fn fused_epilogue_matches_separate_pass_at_every_tail() {
    let (rows, cols) = (7, 19);
    let w = pruned_matrix(rows, cols, 4);
    let csr = Csr::from_dense(rows, cols, &w);
    let bias: Vec<f32> = (0..rows).map(|r| r as f32 * 0.25 - 0.75).collect();
    for n in [1, 7, 8, 15, 16, 17, 63, 64, 65, 127, 128, 129, 200, 256, 1031] {
        let x: Vec<f32> = (0..cols * n).map(|i| ((i * 5 % 19) as f32 - 9.0) / 9.0).collect();
        for accumulate in [false, true] {
            let y0: Vec<f32> = (0..rows * n).map(|i| (i % 3) as f32 - 1.0).collect();
            let mut sep = y0.clone();
            spmm(&csr, &x, n, &mut sep, accumulate);
            for (r, row) in sep.chunks_exact_mut(n).enumerate() {
                row.iter_mut().for_each(|v| *v = (*v + bias[r]).max(0.0));
            }
            let mut fused = y0.clone();
            let ep = Epilogue {
                bias: Some(&bias),
                relu: true,
            };
            spmm_bias_act(&csr, &x, n, &mut fused, accumulate, ep);
            assert_eq!(fused, sep, "n = {n}, accumulate = {accumulate}");
            for r in 0..rows {
                for s in 0..n {
                    let base = if accumulate { y0[r * n + s] } else { 0.0 };
                    let sum: f32 = (0..cols).map(|c| w[r * cols + c] * x[c * n + s]).sum();
                    let want = (base + sum + bias[r]).max(0.0);
                    assert!((fused[r * n + s] - want).abs() < 1e-4, "n {n} ({r},{s})");
                }
            }
        }
    }
}

/// Each instruction set's kernel this CPU has (not only the one `spmm` dispatches to)
/// gives the portable kernel's values to 1e-5 at every tail length.
#[test]
fn every_available_kernel_matches_the_portable_one() {
    type Kernel = unsafe fn(Operands, usize, usize);
    let (rows, cols) = (5, 23);
    let w = pruned_matrix(rows, cols, 3);
    let csr = Csr::from_dense(rows, cols, &w);
    let bias: Vec<f32> = (0..rows).map(|r| 0.3 - r as f32 * 0.2).collect();
    for n in [3, 8, 16, 70, 128, 129, 300] {
        let x: Vec<f32> = (0..cols * n).map(|i| ((i * 11 % 17) as f32 - 8.0) / 8.0).collect();
        let run = |kernel: Kernel| {
            let mut y: Vec<f32> = (0..rows * n).map(|i| (i % 5) as f32 * 0.1).collect();
            let ep = Epilogue {
                bias: Some(&bias),
                relu: true,
            };
            let o = Operands {
                w: &csr,
                x: x.as_ptr(),
                n,
                y: y.as_mut_ptr(),
                accumulate: true,
                ep,
            };
            // SAFETY: x and y are (cols, n) and (rows, n); the caller checked the CPU.
            unsafe { kernel(o, 0, n) };
            y
        };
        let want = run(range);
        #[cfg(target_arch = "x86_64")]
        {
            let mut kernels: Vec<(&str, Kernel)> = Vec::new();
            if std::arch::is_x86_feature_detected!("avx512f") {
                kernels.push(("avx512", simd::range_avx512));
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                kernels.push(("avx2", simd::range_avx2));
            }
            for (name, k) in kernels {
                let got = run(k);
                for (g, w) in got.iter().zip(&want) {
                    assert!((g - w).abs() < 1e-5, "{name}, n {n}: {g} vs {w}");
                }
            }
        }
    }
}

/// The kernels run over any sample range a parallel task is given: [0, n) in two ranges
/// split anywhere (mid-tile, mid-register) gives the values of one call over [0, n), so a
/// tile packed from an offset reads and writes the right columns.
#[test]
fn split_ranges_give_the_whole_range() {
    let (rows, cols, n) = (6, 37, 300);
    let w = pruned_matrix(rows, cols, 3);
    let csr = Csr::from_dense(rows, cols, &w);
    let bias: Vec<f32> = (0..rows).map(|r| r as f32 * 0.1 - 0.2).collect();
    let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 6.0).collect();
    let ep = Epilogue {
        bias: Some(&bias),
        relu: true,
    };
    let run = |cuts: &[usize]| {
        let mut y: Vec<f32> = (0..rows * n).map(|i| (i % 4) as f32 * 0.25).collect();
        for r in cuts.windows(2) {
            // SAFETY: x is (cols, n), y (rows, n), ranges within [0, n), one thread.
            unsafe { dispatch(&csr, &x, n, y.as_mut_ptr(), r[0], r[1], true, ep) };
        }
        y
    };
    let whole = run(&[0, n]);
    for cut in [1, 8, 63, 64, 65, 128, 129, 200, 299] {
        // A sample can fall in a vector tile in one split and in the portable tail (a
        // separate multiply and add) in the other: equal to rounding, not bit for bit.
        let got = run(&[0, cut, n]);
        let worst = got
            .iter()
            .zip(&whole)
            .map(|(g, w)| (g - w).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "cut at {cut}: off by {worst}");
    }
    let mut want = vec![0.0; rows * n];
    for r in 0..rows {
        for s in 0..n {
            let sum: f32 = (0..cols).map(|c| w[r * cols + c] * x[c * n + s]).sum();
            want[r * n + s] = (((r * n + s) % 4) as f32 * 0.25 + sum + bias[r]).max(0.0);
        }
    }
    for (g, e) in whole.iter().zip(&want) {
        assert!((g - e).abs() < 1e-4, "{g} vs {e}");
    }
}
