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

/// The pairs hold each row's nonzeros two columns at a time, rounded to bf16: back to dense
/// they are the rounded matrix, and a pair whose two weights are both zero is not stored.
#[test]
fn pairs_hold_the_rounded_matrix_and_skip_empty_pairs() {
    // Row 0: columns 0, 1 (one pair), 4 (a pair with its odd half zero); row 1 empty; row 2:
    // column 3 (the even half zero) and column 4, the last column of an odd width.
    let w = [
        1.0, 3.1, 0.0, 0.0, -2.5, //
        0.0, 0.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, 0.0, 1.0e-3, 7.0,
    ];
    let p = CsrPairs::from_csr(&Csr::from_dense(3, 5, &w));
    assert_eq!(p.indptr(), &[0, 2, 2, 4]);
    assert_eq!(p.pairs(), &[0, 2, 1, 2]);
    assert_eq!((p.nnz(), p.stored_pairs()), (5, 4));
    let rounded: Vec<f32> = w
        .iter()
        .map(|&v| f32::from_bits(u32::from(bf16_bits(v)) << 16))
        .collect();
    assert_eq!(p.to_dense(), rounded);
    assert_ne!(rounded[1], 3.1, "3.1 is not a bf16 value: the test rounds");
}

/// Rounding to bf16: to nearest, ties to even, NaN quiet, subnormals to signed zero.
#[test]
fn bf16_rounding_is_nearest_even_and_flushes_subnormals() {
    assert_eq!(bf16_bits(1.0), 0x3F80);
    // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties to the even 1.0.
    assert_eq!(bf16_bits(1.0 + 1.0 / 256.0), 0x3F80);
    // 1 + 3 * 2^-8 is halfway between 1 + 2^-7 (odd) and 1 + 2^-6: up to the even.
    assert_eq!(bf16_bits(1.0 + 3.0 / 256.0), 0x3F82);
    assert_eq!(bf16_bits(-0.0), 0x8000);
    assert_eq!(bf16_bits(f32::from_bits(0x8000_0001)), 0x8000);
    assert_eq!(bf16_bits(f32::from_bits(0x007F_FFFF)), 0x0000);
    assert_eq!(bf16_bits(f32::MAX), 0x7F80, "the largest finite rounds to infinity");
    assert_eq!(
        bf16_bits(f32::from_bits(0x7F80_0001)) & 0x7FC0,
        0x7FC0,
        "NaN stays NaN, quiet"
    );
}

/// The bf16 kernel against a reference on the same rounded operands (exact products, fp32
/// sums pair by pair), at every tail length, with and without accumulation, bias and ReLU,
/// split into parallel tasks and called from one; and the CPU's own rounding of the
/// activations is [`bf16_bits`]'s.
#[test]
#[cfg_attr(miri, ignore = "Miri runs no AVX-512")]
fn bf16_kernel_matches_the_rounded_reference() {
    if !bf16_supported() {
        eprintln!("skipped: this CPU has no AVX512-BF16");
        return;
    }
    let (rows, cols) = (9, 23);
    let w = pruned_matrix(rows, cols, 3);
    let p = CsrPairs::from_csr(&Csr::from_dense(rows, cols, &w));
    let wr = p.to_dense();
    let round = |v: f32| f32::from_bits(u32::from(bf16_bits(v)) << 16);
    let bias: Vec<f32> = (0..rows).map(|r| r as f32 * 0.25 - 1.0).collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    for n in [1, 15, 16, 17, 100, 127, 128, 129, 256, 300, CHUNK + 33] {
        let x: Vec<f32> = (0..cols * n).map(|i| ((i * 7 % 29) as f32 - 14.0) / 3.7).collect();
        for (accumulate, relu, inside) in [(false, false, false), (true, true, false), (true, false, true)] {
            let y0: Vec<f32> = (0..rows * n).map(|i| (i % 5) as f32 - 2.0).collect();
            let mut y = y0.clone();
            let ep = Epilogue {
                bias: Some(&bias),
                relu,
            };
            if inside {
                pool.install(|| spmm_pairs_bias_act(&p, &x, n, &mut y, accumulate, ep));
            } else {
                spmm_pairs_bias_act(&p, &x, n, &mut y, accumulate, ep);
            }
            for r in 0..rows {
                for s in 0..n {
                    let mut acc = if accumulate { y0[r * n + s] } else { 0.0 };
                    for c in 0..cols {
                        acc += wr[r * cols + c] * round(x[c * n + s]);
                    }
                    let z = acc + bias[r];
                    let want = if relu { z.max(0.0) } else { z };
                    let got = y[r * n + s];
                    assert!(
                        (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
                        "n {n} ({r},{s}): {got} vs {want}"
                    );
                }
            }
        }
    }
}

/// The kernel's own rounding of activations (the CPU's `vcvtneps2bf16`) is [`bf16_bits`]'s:
/// a weight of 1 passes each rounded activation through exactly, ties, subnormals and
/// values next to a power of two included.
#[test]
#[cfg_attr(miri, ignore = "Miri runs no AVX-512")]
fn the_kernel_rounds_activations_as_bf16_bits() {
    if !bf16_supported() {
        eprintln!("skipped: this CPU has no AVX512-BF16");
        return;
    }
    let mut x: Vec<f32> = [
        0x3F80_8000u32,
        0x3F81_8000,
        0x3F80_7FFF,
        0x3F80_8001,
        0x0000_0001,
        0x807F_FFFF,
        0x0080_0000,
    ]
    .iter()
    .map(|&b| f32::from_bits(b))
    .collect();
    x.extend((0..4000u32).map(|i| f32::from_bits(0x3E00_0000 + i * 0x1_0F0F)));
    let n = x.len();
    let p = CsrPairs::from_csr(&Csr::from_dense(1, 1, &[1.0]));
    let mut y = vec![0.0; n];
    spmm_pairs_bias_act(&p, &x, n, &mut y, false, Epilogue::default());
    for (v, got) in x.iter().zip(&y) {
        let want = f32::from_bits(u32::from(bf16_bits(*v)) << 16);
        // (Compared as values: a flushed negative subnormal's -0 added to the zero sum is +0.)
        assert_eq!(*got, want, "{v:e} ({:#x})", v.to_bits());
    }
}

/// The AVX-512 kernel takes wide layers on small tiles, several rows in step; the AVX2
/// kernel one row at a time on 8-register tiles. Both sum each row's nonzeros in the same
/// order with fused multiply-adds, so on sample counts both cover with vector registers
/// (multiples of 16) they agree to the bit: 200 columns (2-register tiles, rows in groups of
/// 4 and one left over), packed (two thirds dense) and in place (a tenth), with accumulation,
/// bias and ReLU. (Checked to fail: with a group's bias taken from its first row, the values
/// differ.)
#[test]
#[cfg_attr(miri, ignore = "Miri runs no AVX-512")]
fn row_groups_and_small_tiles_never_change_a_bit() {
    #[cfg(target_arch = "x86_64")]
    {
        if !(std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            eprintln!("skipped: this CPU lacks AVX-512F or AVX2");
            return;
        }
        let (rows, cols) = (9, 200);
        let bias: Vec<f32> = (0..rows).map(|r| 0.3 - r as f32 * 0.2).collect();
        let dense = pruned_matrix(rows, cols, 3);
        let tenth: Vec<f32> = (0..rows * cols)
            .map(|i| {
                if (i * 7919) % 10 == 0 {
                    ((i % 13) as f32 - 6.0) / 3.0
                } else {
                    0.0
                }
            })
            .collect();
        for w in [dense, tenth] {
            let csr = Csr::from_dense(rows, cols, &w);
            for n in [16, 128, 256, 400] {
                let x: Vec<f32> = (0..cols * n).map(|i| ((i * 11 % 17) as f32 - 8.0) / 8.0).collect();
                let run = |kernel: unsafe fn(Operands, usize, usize)| {
                    let mut y: Vec<f32> = (0..rows * n).map(|i| (i % 5) as f32 * 0.1).collect();
                    let o = Operands {
                        w: &csr,
                        x: x.as_ptr(),
                        n,
                        y: y.as_mut_ptr(),
                        accumulate: true,
                        ep: Epilogue {
                            bias: Some(&bias),
                            relu: true,
                        },
                    };
                    // SAFETY: x and y are (cols, n) and (rows, n); the CPU was checked above.
                    unsafe { kernel(o, 0, n) };
                    y
                };
                let (a, b) = (run(simd::range_avx512), run(simd::range_avx2));
                assert!(
                    a.iter().zip(&b).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "n {n}, nnz {}",
                    csr.nnz()
                );
            }
        }
    }
}
