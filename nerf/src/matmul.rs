//! Single-precision matrix products for the fused layer: an AVX-512 kernel chosen at run
//! time where the CPU has it, the `gemm` crate (AVX2/FMA or scalar) elsewhere.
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
mod avx512 {
    use super::*;
    use std::arch::x86_64::*;

    /// Rows of C per micro-tile.
    const MR: usize = 8;
    /// Columns of C per micro-tile (two 16-lane registers).
    const NR: usize = 32;
    /// Rows of B packed at a time.
    const KC: usize = 256;

    /// B[k0..k0+kc, :] packed as ceil(n/NR) panels of (kc x NR), zero-padded.
    fn pack_b(b: &[f32], b_s: (usize, usize), k0: usize, kc: usize, n: usize, out: &mut Vec<f32>) {
        let panels = n.div_ceil(NR);
        out.clear();
        out.resize(panels * kc * NR, 0.0);
        for jp in 0..panels {
            let dst = &mut out[jp * kc * NR..(jp + 1) * kc * NR];
            let cols = NR.min(n - jp * NR);
            for p in 0..kc {
                let row = &mut dst[p * NR..p * NR + cols];
                let base = (k0 + p) * b_s.0 + jp * NR * b_s.1;
                if b_s.1 == 1 {
                    row.copy_from_slice(&b[base..base + cols]);
                } else {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = b[base + j * b_s.1];
                    }
                }
            }
        }
    }

    /// C tile (R x cols <= MR x NR) [+]= A[R rows, kc] . packed panel.
    ///
    /// # Safety
    /// The CPU has AVX-512F; C's R rows of `cols` values from `c` (row stride `c_rs`), A's
    /// R x kc elements from `a` (strides `a_s`), the panel's kc rows of NR values from `panel`
    /// (row stride `pst`) lie in their buffers, a bias has at least R values, and no one else
    /// touches that part of C during the call.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tile<const R: usize>(
        kc: usize,
        c: *mut f32,
        c_rs: usize,
        cols: usize,
        load_c: bool,
        a: *const f32,
        a_s: (usize, usize),
        panel: *const f32,
        pst: usize,
        epi: Epi,
    ) {
        let m0: __mmask16 = if cols >= 16 {
            0xFFFF
        } else {
            ((1u32 << cols) - 1) as __mmask16
        };
        let m1: __mmask16 = if cols >= 32 {
            0xFFFF
        } else if cols > 16 {
            ((1u32 << (cols - 16)) - 1) as __mmask16
        } else {
            0
        };
        // SAFETY: the caller's contract bounds every unmasked access: m0 and m1 cover only C's
        // `cols` columns, so masked lanes of C are never touched. A row's second half (`+ 16`)
        // is addressed with wrapping_add: it may lie past C when its mask is empty, and then
        // the masked load and store touch no memory. The panel's rows hold NR values each.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); 2]; R];
            if load_c {
                for (r, row) in acc.iter_mut().enumerate() {
                    let cp = c.add(r * c_rs);
                    row[0] = _mm512_maskz_loadu_ps(m0, cp);
                    row[1] = _mm512_maskz_loadu_ps(m1, cp.wrapping_add(16));
                }
            }
            for p in 0..kc {
                let b0 = _mm512_loadu_ps(panel.add(p * pst));
                let b1 = _mm512_loadu_ps(panel.add(p * pst + 16));
                let ap = a.add(p * a_s.1);
                for (r, row) in acc.iter_mut().enumerate() {
                    let av = _mm512_set1_ps(*ap.add(r * a_s.0));
                    row[0] = _mm512_fmadd_ps(av, b0, row[0]);
                    row[1] = _mm512_fmadd_ps(av, b1, row[1]);
                }
            }
            if let Some(bias) = epi.bias {
                for (r, row) in acc.iter_mut().enumerate() {
                    let b = _mm512_set1_ps(*bias.as_ptr().add(r));
                    row[0] = _mm512_add_ps(row[0], b);
                    row[1] = _mm512_add_ps(row[1], b);
                }
            }
            if epi.relu {
                let zero = _mm512_setzero_ps();
                for row in acc.iter_mut() {
                    row[0] = _mm512_max_ps(row[0], zero);
                    row[1] = _mm512_max_ps(row[1], zero);
                }
            }
            for (r, row) in acc.iter().enumerate() {
                let cp = c.add(r * c_rs);
                _mm512_mask_storeu_ps(cp, m0, row[0]);
                _mm512_mask_storeu_ps(cp.wrapping_add(16), m1, row[1]);
            }
        }
    }

    /// What a tile does to its sums before storing them: add `bias[row]` (when given), then
    /// ReLU. Only the last chunk of the reduction carries one.
    #[derive(Clone, Copy)]
    pub(super) struct Epi<'a> {
        /// One value per row of C, from the tile's first row on.
        pub bias: Option<&'a [f32]>,
        pub relu: bool,
    }

    impl Epi<'_> {
        pub const NONE: Epi<'static> = Epi {
            bias: None,
            relu: false,
        };
        /// The epilogue of C's rows from `i` on.
        fn rows_from(self, i: usize) -> Self {
            Epi {
                bias: self.bias.map(|b| &b[i..]),
                relu: self.relu,
            }
        }
    }

    /// Serial C (m x n) [+]= A (m x k) B over all of k, packing B in chunks of KC rows.
    #[allow(clippy::too_many_arguments)]
    fn serial(
        m: usize,
        n: usize,
        k0: usize,
        k1: usize,
        c: &mut [f32],
        c_rs: usize,
        accumulate: bool,
        a: &[f32],
        a_s: (usize, usize),
        b: &[f32],
        b_s: (usize, usize),
        packed: &mut Vec<f32>,
        epi: Epi,
    ) {
        // Rows of B already hold whole panels when they are contiguous and n is a multiple
        // of NR: read B in place (saves copying a whole activation per weight gradient).
        let in_place = b_s.1 == 1 && n.is_multiple_of(NR);
        let mut kk = k0;
        while kk < k1 {
            let kc = KC.min(k1 - kk);
            let load_c = accumulate || kk > k0;
            let e = if kk + kc == k1 { epi } else { Epi::NONE };
            let (panels, ps): (&[f32], _) = if in_place {
                (&b[kk * b_s.0..], (b_s.0, NR))
            } else {
                pack_b(b, b_s, kk, kc, n, packed);
                (packed.as_slice(), (NR, kc * NR))
            };
            block(m, n, kc, c, c_rs, load_c, &a[kk * a_s.1..], a_s, panels, ps, e);
            kk += kc;
        }
    }

    /// C [+]= A[:, 0..kc] . B-panels (kc rows), over every tile. `ps`: (row stride within a
    /// panel, offset from one panel to the next).
    #[allow(clippy::too_many_arguments)]
    fn block(
        m: usize,
        n: usize,
        kc: usize,
        c: &mut [f32],
        c_rs: usize,
        load_c: bool,
        a: &[f32],
        a_s: (usize, usize),
        panels_data: &[f32],
        ps: (usize, usize),
        epi: Epi,
    ) {
        let panels = n.div_ceil(NR);
        // What the tiles below read and write through raw pointers (checked here, where the
        // unsafe call is, whatever the callers checked).
        assert!(m == 1 || c_rs >= n, "matmul: C's rows overlap");
        assert!(fits(c.len(), m, n, (c_rs, 1)), "matmul: C too short");
        assert!(fits(a.len(), m, kc, a_s), "matmul: A too short");
        // Every panel's kc rows of NR values: the last one ends NR - 1 past its first.
        assert!(
            fits(panels_data.len().saturating_sub(NR - 1), kc, panels, ps),
            "matmul: panels too short"
        );
        assert!(epi.bias.is_none_or(|b| b.len() >= m), "matmul: one bias per row of C");
        assert!(std::arch::is_x86_feature_detected!("avx512f"), "matmul: no AVX-512F");
        for i in (0..m).step_by(MR) {
            let rows = MR.min(m - i);
            for jp in 0..panels {
                let cols = NR.min(n - jp * NR);
                // SAFETY: tile reads rows x kc of A from a[i * a_s.0 ..], the panel's kc rows
                // of NR values from jp * ps.1, rows bias values from i, and writes rows x cols
                // of C from c[i * c_rs + jp * NR ..]: all inside their buffers (asserted above,
                // i + rows <= m, jp * NR + cols <= n), C through its `&mut`; and the CPU has
                // AVX-512F, the one feature `tile` is compiled for (asserted above).
                unsafe {
                    let cp = c.as_mut_ptr().add(i * c_rs + jp * NR);
                    let ap = a.as_ptr().add(i * a_s.0);
                    let pp = panels_data.as_ptr().add(jp * ps.1);
                    let pst = ps.0;
                    let e = epi.rows_from(i);
                    match rows {
                        8 => tile::<8>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        7 => tile::<7>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        6 => tile::<6>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        5 => tile::<5>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        4 => tile::<4>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        3 => tile::<3>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        2 => tile::<2>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                        _ => tile::<1>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst, e),
                    }
                }
            }
        }
    }

    /// One thread's product with an epilogue on its last reduction chunk.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn serial_with(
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
        epi: Epi,
    ) {
        serial(m, n, 0, k, c, c_rs, accumulate, a, a_s, b, b_s, &mut Vec::new(), epi);
    }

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
        let threads = threads_here();
        let work = m * n * k;
        if threads == 1 || work < 1 << 18 {
            serial(
                m,
                n,
                0,
                k,
                c,
                c_rs,
                accumulate,
                a,
                a_s,
                b,
                b_s,
                &mut Vec::new(),
                Epi::NONE,
            );
        } else if m >= 4 * MR * threads {
            // Tall C: split rows across threads, B packed per thread.
            let rows_per = m.div_ceil(threads).div_ceil(MR) * MR;
            // Only C's m rows: a longer slice would give chunks past row m.
            let c_len = (m - 1) * c_rs + n;
            c[..c_len]
                .par_chunks_mut(rows_per * c_rs)
                .enumerate()
                .for_each(|(t, cs)| {
                    let i0 = t * rows_per;
                    let rows = rows_per.min(m - i0);
                    serial(
                        rows,
                        n,
                        0,
                        k,
                        cs,
                        c_rs,
                        accumulate,
                        &a[i0 * a_s.0..],
                        a_s,
                        b,
                        b_s,
                        &mut Vec::new(),
                        Epi::NONE,
                    );
                });
        } else {
            // Small C, long reduction (weight gradients): split k, sum the partials in order.
            let k_per = k.div_ceil(threads);
            let partials: Vec<Vec<f32>> = (0..threads)
                .into_par_iter()
                .map(|t| {
                    let (k0, k1) = (t * k_per, ((t + 1) * k_per).min(k));
                    let mut part = vec![0.0f32; m * n];
                    if k0 < k1 {
                        serial(
                            m,
                            n,
                            k0,
                            k1,
                            &mut part,
                            n,
                            false,
                            a,
                            a_s,
                            b,
                            b_s,
                            &mut Vec::new(),
                            Epi::NONE,
                        );
                    }
                    part
                })
                .collect();
            for i in 0..m {
                let row = &mut c[i * c_rs..i * c_rs + n];
                if !accumulate {
                    row.fill(0.0);
                }
                for p in &partials {
                    row.iter_mut().zip(&p[i * n..(i + 1) * n]).for_each(|(x, y)| *x += y);
                }
            }
        }
    }
}

/// C (m x n) = [C +] A B, then `bias[i]` added to row i and, with `relu`, max(0, .): a
/// layer of an engine that keeps activations feature-major (rows of C are output features),
/// with bias and activation applied to the sums in registers (AVX-512, when the product runs
/// on one thread) instead of in a pass of their own. The same arithmetic either way: each
/// element is rounded as sum, + bias, max.
///
/// # Panics
/// As [`matmul`], and if `bias` does not have m values.
#[allow(clippy::too_many_arguments)]
pub fn matmul_bias_act(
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
    bias: &[f32],
    relu: bool,
) {
    assert_eq!(bias.len(), m, "matmul_bias_act: one bias per row of C");
    #[cfg(target_arch = "x86_64")]
    if m > 0
        && n > 0
        && k > 0
        && threads_here() == 1
        && std::arch::is_x86_feature_detected!("avx512f")
        && !force_portable()
    {
        check_operands(m, n, k, c.len(), c_rs, a.len(), a_s, b.len(), b_s);
        let epi = avx512::Epi { bias: Some(bias), relu };
        avx512::serial_with(m, n, k, c, c_rs, accumulate, a, a_s, b, b_s, epi);
        return;
    }
    matmul(m, n, k, c, c_rs, accumulate, a, a_s, b, b_s);
    for (row, bv) in c.chunks_mut(c_rs).take(m).zip(bias) {
        for v in &mut row[..n] {
            *v += bv;
            if relu {
                *v = v.max(0.0);
            }
        }
    }
}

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

    #[test]
    fn bias_and_relu_in_registers_equal_a_separate_pass() {
        // Inside a pool thread the fused AVX-512 path runs (where the CPU has it); k = 300
        // spans two reduction chunks, n = 40 a partial panel, m = 13 a partial row tile.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        for &(m, n, k) in &[(13, 40, 300), (64, 256, 63), (3, 5, 2)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919 % 101) as f32 - 50.0) / 50.0).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 104_729 % 97) as f32 - 48.0) / 48.0).collect();
            let bias: Vec<f32> = (0..m).map(|i| i as f32 * 0.37 - 2.0).collect();
            for (accumulate, relu) in [(false, true), (true, true), (false, false)] {
                let start: Vec<f32> = (0..m * n).map(|i| (i % 7) as f32 * 0.1).collect();
                let mut want = start.clone();
                pool.install(|| matmul(m, n, k, &mut want, n, accumulate, &a, (k, 1), &b, (n, 1)));
                for (row, bv) in want.chunks_mut(n).zip(&bias) {
                    for v in row {
                        *v += bv;
                        if relu {
                            *v = v.max(0.0);
                        }
                    }
                }
                let mut got = start.clone();
                pool.install(|| matmul_bias_act(m, n, k, &mut got, n, accumulate, &a, (k, 1), &b, (n, 1), &bias, relu));
                assert!(
                    got.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{m}x{n}x{k} accumulate {accumulate} relu {relu}"
                );
            }
        }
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
