use super::*;

/// Values in [-1, 1] from a simple hash, so shapes of any size get varied operands.
fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i + 1) * 2_654_435_761 + seed * 40_503) % 2001) as f32 / 1000.0 - 1.0)
        .collect()
}

/// The product in f64, C (m x n) = A (m x k) B (k x n), A(i, p) = a[i * a_rs + p * a_cs].
#[allow(clippy::too_many_arguments)]
fn naive(m: usize, n: usize, k: usize, a: &[f32], a_rs: usize, a_cs: usize, b: &[f32], ldb: usize) -> Vec<f64> {
    let mut c = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            c[i * n + j] = (0..k)
                .map(|p| a[i * a_rs + p * a_cs] as f64 * b[p * ldb + j] as f64)
                .sum();
        }
    }
    c
}

/// Which parts of the epilogue a test case uses.
#[derive(Clone, Copy, Debug)]
struct Flags {
    accumulate: bool,
    bias: bool,
    row_bias: bool,
    relu: bool,
}

impl Flags {
    const NONE: Flags = Flags {
        accumulate: false,
        bias: false,
        row_bias: false,
        relu: false,
    };
    const ALL: Flags = Flags {
        accumulate: true,
        bias: true,
        row_bias: true,
        relu: true,
    };

    /// The epilogue of these flags with these biases.
    fn epilogue<'a>(self, bias: &'a [f32], row_bias: &'a [f32]) -> Epilogue<'a> {
        Epilogue {
            accumulate: self.accumulate,
            bias: self.bias.then_some(bias),
            row_bias: self.row_bias.then_some(row_bias),
            relu: self.relu,
        }
    }
}

/// Every combination of the epilogue's parts.
fn all_flags() -> impl Iterator<Item = Flags> {
    (0..16).map(|b| Flags {
        accumulate: b & 1 != 0,
        bias: b & 2 != 0,
        row_bias: b & 4 != 0,
        relu: b & 8 != 0,
    })
}

/// What C's element should hold: the product `sum`, after the epilogue (accumulate onto
/// C's `start`, add the column's `bias` and the row's `row_bias`, ReLU) of `flags`.
fn expected(sum: f64, start: f32, (bias, row_bias): (f32, f32), flags: Flags) -> f64 {
    let mut w = sum + if flags.accumulate { start as f64 } else { 0.0 };
    if flags.bias {
        w += bias as f64;
    }
    if flags.row_bias {
        w += row_bias as f64;
    }
    if flags.relu {
        w = w.max(0.0);
    }
    w
}

fn close(got: f32, want: f64, k: usize) -> bool {
    (got as f64 - want).abs() <= 1e-5 * (k as f64 + 1.0)
}

/// Shapes crossing every edge: partial row tiles (6, 8, 12 and 24 rows), partial column
/// panels (16 and 32 columns), narrow products (8 columns and fewer, rows left over after
/// 12-row tiles in every combination of 8, 4, 2 and 1), half-width ones (16 columns and
/// fewer, rows left over after 24-row tiles), a wide product's last panel of 16 columns or
/// fewer, one column, an empty reduction, and the field's own shapes.
const SHAPES: [(usize, usize, usize); 23] = [
    (1, 256, 64),
    (3, 188, 32),
    (64, 188, 63),
    (1, 1, 1),
    (13, 40, 7),
    (7, 33, 64),
    (384, 64, 63),
    (96, 3, 32),
    (17, 1, 65),
    (5, 17, 0),
    (64, 128, 384),
    (9, 256, 10),
    (23, 8, 9),
    (512, 8, 8),
    (8, 8, 512),
    (31, 4, 63),
    (15, 5, 3),
    (4, 2, 20),
    (25, 16, 33),
    (55, 12, 5),
    (30, 48, 17),
    (50, 79, 20),
    (3, 16, 1),
];

#[test]
fn every_kernel_matches_the_product_in_f64() {
    for kernel in Kernel::available() {
        for &(m, n, k) in &SHAPES {
            // Strides above the row length: each operand is a window into a wider matrix.
            let (lda, ldb, ldc) = (k + 3, n + 5, n + 2);
            let a = values(m * lda + 1, 1);
            let b = values(k.max(1) * ldb, 2);
            let (bias, row_bias) = (values(n, 3), values(m, 14));
            let start = values(m * ldc, 4);
            let want = naive(m, n, k, &a, lda, 1, &b, ldb);
            for flags in all_flags() {
                let mut c = start.clone();
                let epi = flags.epilogue(&bias, &row_bias);
                kernel.gemm_nn(m, n, k, &a, lda, &b, ldb, &mut c, ldc, epi);
                for i in 0..m {
                    for j in 0..n {
                        let w = expected(want[i * n + j], start[i * ldc + j], (bias[j], row_bias[i]), flags);
                        let got = c[i * ldc + j];
                        assert!(close(got, w, k), "{kernel:?} nn {m}x{n}x{k} ({i},{j}): {got} vs {w}");
                    }
                    // Padding between rows is never written.
                    for j in n..ldc {
                        assert_eq!(c[i * ldc + j], start[i * ldc + j], "{kernel:?} wrote padding");
                    }
                }
            }
            // A^T B with A stored (k x m): the same product through the other entry point.
            let at_ld = m + 1;
            let at = values(k.max(1) * at_ld, 5);
            let want = naive(m, n, k, &at, 1, at_ld, &b, ldb);
            for flags in all_flags() {
                let mut c = start.clone();
                let epi = flags.epilogue(&bias, &row_bias);
                kernel.gemm_tn(m, n, k, &at, at_ld, &b, ldb, &mut c, ldc, epi);
                for i in 0..m {
                    for j in 0..n {
                        let w = expected(want[i * n + j], start[i * ldc + j], (bias[j], row_bias[i]), flags);
                        let got = c[i * ldc + j];
                        assert!(close(got, w, k), "{kernel:?} tn {m}x{n}x{k} ({i},{j}): {got} vs {w}");
                    }
                }
            }
        }
    }
}

#[test]
fn every_kernel_agrees_with_the_portable_one_to_rounding() {
    for kernel in Kernel::available() {
        let (m, n, k) = (200, 72, 90);
        let (a, b) = (values(m * k, 6), values(k * n, 7));
        let (mut c, mut p) = (vec![0.0; m * n], vec![0.0; m * n]);
        kernel.gemm_nn(m, n, k, &a, k, &b, n, &mut c, n, Epilogue::STORE);
        Kernel::Portable.gemm_nn(m, n, k, &a, k, &b, n, &mut p, n, Epilogue::STORE);
        let worst = c.iter().zip(&p).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{kernel:?}: {worst}");
    }
}

/// `product(args)` over C = `start` (m x n, stride n) with A (m x k, stride k), B (k x n),
/// the epilogue's flags, a bias of n values and a row bias of m.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
fn run_args(
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    b: &[f32],
    (bias, row_bias): (&[f32], &[f32]),
    start: &[f32],
    flags: Flags,
    product: unsafe fn(&Args),
) -> Vec<f32> {
    assert!(a.len() >= m * k && b.len() >= k * n && start.len() >= m * n);
    assert!(bias.len() >= n && row_bias.len() >= m);
    let mut c = start[..m * n].to_vec();
    let args = Args {
        m,
        n,
        k,
        a: a.as_ptr(),
        a_rs: k,
        a_cs: 1,
        b: b.as_ptr(),
        ldb: n,
        c: c.as_mut_ptr(),
        ldc: n,
        b_panels: std::ptr::null(),
        accumulate: flags.accumulate,
        bias: if flags.bias { bias.as_ptr() } else { std::ptr::null() },
        row_bias: if flags.row_bias {
            row_bias.as_ptr()
        } else {
            std::ptr::null()
        },
        relu: flags.relu,
    };
    // SAFETY: A is m x k (row stride k), B k x n, C m x n (stride n), the bias n values and
    // the row bias m, all inside the slices (asserted above); each caller checks that the CPU has the
    // features of `product` and that the shape is one `product` takes.
    unsafe { product(&args) };
    c
}

/// Runs `narrow` and `wide` on each shape, with and without the epilogue, and asserts they
/// give the same bits.
#[cfg(target_arch = "x86_64")]
fn same_bits(shapes: &[(usize, usize, usize)], narrow: unsafe fn(&Args), wide: unsafe fn(&Args)) {
    for &(m, n, k) in shapes {
        let (a, b, bias) = (values(m * k, 10), values(k * n, 11), values(n, 12));
        let (start, row_bias) = (values(m * n, 13), values(m, 15));
        for flags in [Flags::NONE, Flags::ALL] {
            let biases = (&bias[..], &row_bias[..]);
            let got = run_args((m, n, k), &a, &b, biases, &start, flags, narrow);
            let want = run_args((m, n, k), &a, &b, biases, &start, flags, wide);
            assert_eq!(got, want, "{m}x{n}x{k}");
        }
    }
}

/// The AVX2 kernel's narrow tiles (C at most 8 columns wide) sum in the wide tiles' order:
/// which one runs never changes a bit of the result.
#[cfg(target_arch = "x86_64")]
#[test]
fn the_narrow_avx2_tiles_equal_the_wide_ones_bit_for_bit() {
    if !Kernel::Avx2.supported() {
        return;
    }
    let shapes = [
        (23, 8, 9),
        (512, 8, 8),
        (8, 8, 512),
        (31, 4, 63),
        (29, 3, 64),
        (40, 1, 16),
    ];
    same_bits(&shapes, avx2::gemm_narrow, avx2::gemm_wide);
}

/// The AVX-512 kernel's choice of tiles (24 x 16 for at most 16 columns or a last panel that
/// narrow, AVX2's 12 x 8 for at most 8) and of reading B in place (at most 12 rows) gives the
/// bits of its 12 x 32 tiles alone, and of the AVX2 kernel.
#[cfg(target_arch = "x86_64")]
#[test]
fn the_avx512_tile_choice_never_changes_a_bit() {
    if !Kernel::Avx512.supported() {
        return;
    }
    let shapes = [
        (23, 8, 9),
        (31, 4, 63),
        (25, 16, 33),
        (55, 12, 5),
        (512, 16, 16),
        (30, 48, 17),
        (50, 79, 20),
        (40, 71, 9),
        (64, 64, 64),
        (12, 64, 33),
        (1, 96, 7),
        (3, 80, 64),
    ];
    same_bits(&shapes, avx512::gemm, avx512::gemm_wide);
    same_bits(&shapes, avx512::gemm, avx2::gemm);
}

/// `v` with every value rounded to bf16.
fn rounded(v: &[f32]) -> Vec<f32> {
    let mut r = v.to_vec();
    crate::train::fused_step::round_bf16(&mut r);
    r
}

/// The bf16 kernel, given fp32 operands, computes the product of their bf16 roundings: every
/// product exact, only the sums rounded, so to the fp32 kernels' bound.
#[test]
fn the_bf16_kernel_computes_the_product_of_the_rounded_operands() {
    for kernel in Kernel::available_bf16() {
        for &(m, n, k) in &SHAPES {
            let (lda, ldb, ldc) = (k + 3, n + 5, n + 2);
            let a = values(m * lda + 1, 1);
            let b = values(k.max(1) * ldb, 2);
            let (bias, row_bias) = (values(n, 3), values(m, 14));
            let start = values(m * ldc, 4);
            let want = naive(m, n, k, &rounded(&a), lda, 1, &rounded(&b), ldb);
            let at_ld = m + 1;
            let at = values(k.max(1) * at_ld, 5);
            let want_t = naive(m, n, k, &rounded(&at), 1, at_ld, &rounded(&b), ldb);
            for flags in [Flags::NONE, Flags::ALL] {
                let epi = flags.epilogue(&bias, &row_bias);
                let (mut c, mut ct) = (start.clone(), start.clone());
                kernel.gemm_nn(m, n, k, &a, lda, &b, ldb, &mut c, ldc, epi);
                kernel.gemm_tn(m, n, k, &at, at_ld, &b, ldb, &mut ct, ldc, epi);
                for i in 0..m {
                    for j in 0..n {
                        let start = start[i * ldc + j];
                        for (what, got, sum) in [("nn", &c, &want), ("tn", &ct, &want_t)] {
                            let w = expected(sum[i * n + j], start, (bias[j], row_bias[i]), flags);
                            let got = got[i * ldc + j];
                            assert!(
                                close(got, w, k),
                                "{kernel:?} {what} {m}x{n}x{k} ({i},{j}): {got} vs {w}"
                            );
                        }
                    }
                    for j in n..ldc {
                        assert_eq!(c[i * ldc + j], start[i * ldc + j], "{kernel:?} wrote padding");
                    }
                }
            }
        }
        // It does round: on unrounded operands it is not the fp32 product.
        let (m, n, k) = (64, 64, 64);
        let (a, b) = (values(m * k, 6), values(k * n, 7));
        let (mut c, mut f) = (vec![0.0; m * n], vec![0.0; m * n]);
        kernel.gemm_nn(m, n, k, &a, k, &b, n, &mut c, n, Epilogue::STORE);
        Kernel::Portable.gemm_nn(m, n, k, &a, k, &b, n, &mut f, n, Epilogue::STORE);
        let worst = c.iter().zip(&f).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst > 1e-3, "{kernel:?} equals fp32 ({worst:.2e})");
    }
}

#[test]
fn the_products_are_deterministic() {
    for kernel in Kernel::available().into_iter().chain(Kernel::available_bf16()) {
        let (a, b) = (values(300 * 64, 8), values(300 * 64, 9));
        let run = || {
            let mut c = vec![0.0; 64 * 64];
            kernel.gemm_tn(64, 64, 300, &a, 64, &b, 64, &mut c, 64, Epilogue::ACCUMULATE);
            c
        };
        assert_eq!(run(), run(), "{kernel:?}");
    }
}

#[test]
#[should_panic(expected = "does not fit")]
fn a_short_operand_is_refused_before_any_kernel_runs() {
    let (a, b, mut c) = (vec![0.0; 10], vec![0.0; 16], vec![0.0; 16]);
    // A should be 4 x 4 = 16 values.
    Kernel::detect().gemm_nn(4, 4, 4, &a, 4, &b, 4, &mut c, 4, Epilogue::STORE);
}

#[test]
#[should_panic(expected = "one bias per column")]
fn a_bias_of_the_wrong_length_is_refused() {
    let (a, b, mut c) = (vec![0.0; 16], vec![0.0; 16], vec![0.0; 16]);
    let epi = Epilogue {
        bias: Some(&[1.0; 3]),
        ..Epilogue::STORE
    };
    Kernel::Portable.gemm_nn(4, 4, 4, &a, 4, &b, 4, &mut c, 4, epi);
}

#[test]
#[should_panic(expected = "one row bias per row")]
fn a_row_bias_of_the_wrong_length_is_refused() {
    let (a, b, mut c) = (vec![0.0; 12], vec![0.0; 16], vec![0.0; 12]);
    let epi = Epilogue {
        row_bias: Some(&[1.0; 4]),
        ..Epilogue::STORE
    };
    // C is 3 x 4: three rows, so three row biases.
    Kernel::Portable.gemm_nn(3, 4, 4, &a, 4, &b, 4, &mut c, 4, epi);
}

#[test]
fn names_round_trip() {
    for k in Kernel::ALL {
        assert_eq!(Kernel::parse(k.name()), Some(k));
    }
    assert!(Kernel::available().contains(&Kernel::Portable));
    assert!(Kernel::detect().supported() && !Kernel::detect().rounds_to_bf16());
    assert!(Kernel::detect_bf16().supported());
    assert!(Kernel::available().iter().all(|k| !k.rounds_to_bf16()));
    assert!(Kernel::available_bf16().iter().all(|k| k.rounds_to_bf16()));
}

/// B packed once gives every product the bits of B packed per call: gemm_nn and gemm_tn,
/// widths with a partial last panel, odd k, accumulation and both biases; a B of another
/// shape is refused; the fp32 kernels pack nothing.
#[test]
fn a_prepacked_b_gives_the_same_bits() {
    for k in Kernel::ALL.into_iter().filter(|k| !k.rounds_to_bf16() && k.supported()) {
        assert!(k.pack_b(2, 2, &[1.0; 4], 2).is_none(), "{}", k.name());
    }
    let Some(&kernel) = Kernel::available_bf16().first() else {
        return;
    };
    let val = |i: usize| ((i * 2654435761usize) % 1009) as f32 / 211.0 - 2.3;
    for (m, n, k) in [(13, 45, 7), (1, 1, 1), (24, 64, 256), (40, 3, 63), (5, 128, 27)] {
        let a: Vec<f32> = (0..m * k).map(val).collect();
        let b: Vec<f32> = (0..k * n).map(|i| val(i + 7)).collect();
        let bias: Vec<f32> = (0..n).map(|i| val(i + 3)).collect();
        let row_bias: Vec<f32> = (0..m).map(|i| val(i + 5)).collect();
        let packed = kernel.pack_b(k, n, &b, n).expect("the bf16 kernel packs");
        let epi = Epilogue {
            accumulate: true,
            bias: Some(&bias),
            row_bias: Some(&row_bias),
            relu: true,
        };
        let start: Vec<f32> = (0..m * n).map(|i| val(i + 11)).collect();
        let (mut c0, mut c1) = (start.clone(), start.clone());
        kernel.gemm_nn(m, n, k, &a, k, &b, n, &mut c0, n, epi);
        kernel.gemm_nn_packed(m, n, k, &a, k, &packed, &mut c1, n, epi);
        assert!(
            c0.iter().zip(&c1).all(|(x, y)| x.to_bits() == y.to_bits()),
            "nn {m}x{n}x{k}"
        );
        // A^T stored (k x m).
        let at: Vec<f32> = (0..k * m).map(|i| val(i + 13)).collect();
        let (mut c0, mut c1) = (start.clone(), start);
        kernel.gemm_tn(m, n, k, &at, m, &b, n, &mut c0, n, epi);
        kernel.gemm_tn_packed(m, n, k, &at, m, &packed, &mut c1, n, epi);
        assert!(
            c0.iter().zip(&c1).all(|(x, y)| x.to_bits() == y.to_bits()),
            "tn {m}x{n}x{k}"
        );
    }
    let packed = kernel.pack_b(4, 8, &[0.5; 32], 8).unwrap();
    let wrong = std::panic::catch_unwind(|| {
        let mut c = [0.0; 8];
        kernel.gemm_nn_packed(1, 8, 3, &[1.0; 3], 3, &packed, &mut c, 8, Epilogue::STORE);
    });
    assert!(wrong.is_err(), "a B packed as 4 x 8 used as 3 x 8");
}
