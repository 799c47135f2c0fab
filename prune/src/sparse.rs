//! Sparse weights that skip pruned connections: CSR matrices and a kernel multiplying
//! them with a batch of activations stored feature-major.
//!
//! A zeroed weight in a dense matrix costs as much as any other; here only nonzeros are
//! stored and multiplied. Layout: activations are (features, samples) row-major, so one
//! weight `w[o][c]` scales the contiguous row `x[c][..]` into `y[o][..]`; the kernel keeps
//! a tile of samples of one output in registers while it walks that output's nonzeros.
//! The SIMD width is chosen at run time (AVX-512, AVX2+FMA, or portable code).

use rayon::prelude::*;

/// A matrix in compressed sparse row form (rows = outputs, columns = inputs).
///
/// The kernels trust its parts (they index without bounds checks), so they are private
/// and every `Csr` is valid: built by [`Csr::from_dense`] or checked by [`Csr::new`].
///
/// ```compile_fail
/// // A column index past `cols` cannot be smuggled in by building the struct by hand.
/// let w = prune::Csr { rows: 1, cols: 1, indptr: vec![0, 1], indices: vec![5], values: vec![1.0] };
/// ```
///
/// ```
/// assert!(prune::Csr::new(1, 1, vec![0, 1], vec![5], vec![1.0]).is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Csr {
    rows: usize,
    cols: usize,
    /// Row `r`'s entries are `indptr[r]..indptr[r + 1]`.
    indptr: Vec<u32>,
    indices: Vec<u32>,
    values: Vec<f32>,
}

/// Why a set of CSR parts is not a (rows, cols) matrix.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CsrError {
    /// `indptr` must hold rows + 1 offsets.
    #[error("indptr has {got} entries, expected rows + 1 = {want}")]
    IndptrLength {
        /// Entries given.
        got: usize,
        /// rows + 1.
        want: usize,
    },
    /// The first row must start at entry 0.
    #[error("indptr starts at {first}, expected 0")]
    IndptrStart {
        /// `indptr[0]`.
        first: u32,
    },
    /// Row offsets must not decrease.
    #[error("indptr decreases at row {row}: {start} > {end}")]
    IndptrDecreasing {
        /// The row whose end is before its start.
        row: usize,
        /// `indptr[row]`.
        start: u32,
        /// `indptr[row + 1]`.
        end: u32,
    },
    /// The last offset must be the number of stored entries.
    #[error("indptr ends at {last} but there are {nnz} values")]
    IndptrEnd {
        /// `indptr[rows]`.
        last: u32,
        /// `values.len()`.
        nnz: usize,
    },
    /// One column index per value.
    #[error("{indices} column indices but {values} values")]
    Lengths {
        /// `indices.len()`.
        indices: usize,
        /// `values.len()`.
        values: usize,
    },
    /// Every column index must be below `cols`.
    #[error("column index {index} at entry {entry} is not below cols = {cols}")]
    ColumnOutOfRange {
        /// Position in `indices`.
        entry: usize,
        /// The index stored there.
        index: u32,
        /// The matrix's columns.
        cols: usize,
    },
}

impl Csr {
    /// A (rows, cols) matrix from its parts: row `r`'s entries are
    /// `indptr[r]..indptr[r + 1]`, each a column index in `indices` and a value in `values`.
    ///
    /// # Errors
    /// [`CsrError`] unless `indptr` has rows + 1 non-decreasing offsets from 0 to
    /// `values.len()`, `indices` has as many entries as `values`, and every index is below
    /// `cols`.
    pub fn new(
        rows: usize,
        cols: usize,
        indptr: Vec<u32>,
        indices: Vec<u32>,
        values: Vec<f32>,
    ) -> Result<Self, CsrError> {
        if rows.checked_add(1) != Some(indptr.len()) {
            return Err(CsrError::IndptrLength {
                got: indptr.len(),
                want: rows.saturating_add(1),
            });
        }
        if indptr[0] != 0 {
            return Err(CsrError::IndptrStart { first: indptr[0] });
        }
        if let Some(row) = indptr.windows(2).position(|w| w[0] > w[1]) {
            return Err(CsrError::IndptrDecreasing {
                row,
                start: indptr[row],
                end: indptr[row + 1],
            });
        }
        let last = indptr[rows];
        if last as usize != values.len() {
            return Err(CsrError::IndptrEnd {
                last,
                nnz: values.len(),
            });
        }
        if indices.len() != values.len() {
            return Err(CsrError::Lengths {
                indices: indices.len(),
                values: values.len(),
            });
        }
        if let Some(entry) = indices.iter().position(|&c| c as usize >= cols) {
            return Err(CsrError::ColumnOutOfRange {
                entry,
                index: indices[entry],
                cols,
            });
        }
        Ok(Self {
            rows,
            cols,
            indptr,
            indices,
            values,
        })
    }

    /// The nonzeros of a dense (rows, cols) row-major matrix.
    ///
    /// # Panics
    /// If `w` does not hold rows * cols values, or a column index or the count of nonzeros
    /// does not fit in `u32`.
    pub fn from_dense(rows: usize, cols: usize, w: &[f32]) -> Self {
        assert_eq!(
            Some(w.len()),
            rows.checked_mul(cols),
            "Csr::from_dense: w must be (rows, cols)"
        );
        assert!(
            u32::try_from(cols.saturating_sub(1)).is_ok(),
            "Csr::from_dense: {cols} columns do not fit u32 indices"
        );
        let mut indptr = Vec::with_capacity(rows + 1);
        let (mut indices, mut values) = (Vec::new(), Vec::new());
        indptr.push(0);
        for r in 0..rows {
            for (c, &v) in w[r * cols..(r + 1) * cols].iter().enumerate() {
                if v != 0.0 {
                    indices.push(c as u32);
                    values.push(v);
                }
            }
            indptr.push(u32::try_from(indices.len()).expect("Csr::from_dense: over u32::MAX nonzeros"));
        }
        Self {
            rows,
            cols,
            indptr,
            indices,
            values,
        }
    }

    /// Rows (outputs).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns (inputs).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row offsets, rows + 1: row `r`'s entries are `indptr()[r]..indptr()[r + 1]`.
    pub fn indptr(&self) -> &[u32] {
        &self.indptr
    }

    /// Each stored entry's column.
    pub fn indices(&self) -> &[u32] {
        &self.indices
    }

    /// Each stored entry's value.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Number of stored nonzeros.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// nnz / (rows * cols).
    pub fn density(&self) -> f64 {
        self.nnz() as f64 / (self.rows as f64 * self.cols as f64).max(1.0)
    }

    /// Back to a dense (rows, cols) matrix.
    pub fn to_dense(&self) -> Vec<f32> {
        let len = self
            .rows
            .checked_mul(self.cols)
            .expect("Csr::to_dense: rows * cols overflows");
        let mut w = vec![0.0; len];
        for r in 0..self.rows {
            for k in self.indptr[r] as usize..self.indptr[r + 1] as usize {
                w[r * self.cols + self.indices[k] as usize] = self.values[k];
            }
        }
        w
    }
}

/// Samples per register tile of the portable kernel.
const TILE: usize = 64;
/// Samples per parallel task (a multiple of every tile, fixed so results do not depend on
/// scheduling).
const CHUNK: usize = 1024;

/// What a product does to each output after its sum: add the output's bias, then clamp at
/// zero. The same bits as adding and clamping in a separate pass.
#[derive(Clone, Copy, Debug, Default)]
pub struct Epilogue<'a> {
    /// One per output row.
    pub bias: Option<&'a [f32]>,
    pub relu: bool,
}

/// y (rows, n) [+]= W x, with W sparse and x (cols, n); both feature-major, row-major.
///
/// # Panics
/// As [`spmm_bias_act`].
pub fn spmm(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool) {
    spmm_bias_act(w, x, n, y, accumulate, Epilogue::default())
}

/// y (rows, n) <- epilogue(W x [+ y]): the product with its bias and ReLU applied in
/// registers, so the output is written once.
///
/// # Panics
/// If x is not (cols, n), y is not (rows, n), or a bias does not have one value per row.
pub fn spmm_bias_act(w: &Csr, x: &[f32], n: usize, y: &mut [f32], accumulate: bool, ep: Epilogue) {
    // Checked products: a wrapped cols * n equal to x.len() would let the kernel read past x.
    assert_eq!(Some(x.len()), w.cols.checked_mul(n), "spmm: x must be (cols, n)");
    assert_eq!(Some(y.len()), w.rows.checked_mul(n), "spmm: y must be (rows, n)");
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), w.rows, "spmm: one bias per output row");
    }
    if n == 0 {
        return;
    }
    if rayon::current_thread_index().is_some() {
        // Already inside a parallel task: the caller splits the work.
        // SAFETY: x is (cols, n) and y (rows, n) (asserted above), w is a valid Csr (its
        // constructors), and this thread alone writes the whole range [0, n) of y.
        unsafe { dispatch(w, x, n, y.as_mut_ptr(), 0, n, accumulate, ep) };
        return;
    }
    // Split the sample axis: every task writes its own column range of every output row.
    let tasks: Vec<usize> = (0..n).step_by(CHUNK).collect();
    let yp = SendPtr(y.as_mut_ptr());
    tasks.par_iter().for_each(|&s0| {
        let s1 = (s0 + CHUNK).min(n);
        // SAFETY: as above, and the tasks write disjoint sample ranges [s0, s1) of each row
        // of y, which outlives them (`for_each` returns after every task).
        unsafe { dispatch(w, x, n, yp.get(), s0, s1, accumulate, ep) }
    });
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: used only to hand disjoint ranges of one buffer to parallel tasks (spmm_bias_act).
unsafe impl Send for SendPtr {}
// SAFETY: as for Send: the tasks sharing it write disjoint ranges and read none.
unsafe impl Sync for SendPtr {}
impl SendPtr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// One call's operands: W, x (cols, n) and y (rows, n), and what to do after the sum.
#[derive(Clone, Copy)]
struct Operands<'a> {
    w: &'a Csr,
    x: *const f32,
    n: usize,
    y: *mut f32,
    accumulate: bool,
    ep: Epilogue<'a>,
}

/// Runs the fastest kernel this CPU has over samples [s0, s1).
///
/// # Safety
/// x is (w.cols, n); y points to (w.rows, n) values that no one else reads or writes in
/// columns [s0, s1) during the call; s0 <= s1 <= n; a bias has w.rows values.
#[allow(clippy::too_many_arguments)]
unsafe fn dispatch(w: &Csr, x: &[f32], n: usize, y: *mut f32, s0: usize, s1: usize, acc: bool, ep: Epilogue) {
    let o = Operands {
        w,
        x: x.as_ptr(),
        n,
        y,
        accumulate: acc,
        ep,
    };
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the caller's contract, and the CPU has AVX-512F, the one feature
            // `range_avx512` is compiled for.
            return unsafe { simd::range_avx512(o, s0, s1) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the caller's contract, and the CPU has AVX2 and FMA, the features
            // `range_avx2` is compiled for.
            return unsafe { simd::range_avx2(o, s0, s1) };
        }
    }
    // SAFETY: the caller's contract.
    unsafe { range(o, s0, s1) }
}

/// The portable kernel over samples [s0, s1): a tile of samples of one output row in an
/// array the compiler keeps in registers, while it walks that row's nonzeros.
///
/// # Safety
/// As [`dispatch`], for `o`'s operands.
unsafe fn range(o: Operands, s0: usize, s1: usize) {
    let (w, n) = (o.w, o.n);
    let mut s = s0;
    while s < s1 {
        let len = TILE.min(s1 - s);
        for r in 0..w.rows {
            let mut tile = [0.0f32; TILE];
            // SAFETY: r < rows and s + len <= s1 <= n, so y[r * n + s..][..len] lies in y's
            // (rows, n) values, in the columns this call alone touches.
            let out = unsafe { std::slice::from_raw_parts_mut(o.y.add(r * n + s), len) };
            if o.accumulate {
                tile[..len].copy_from_slice(out);
            }
            for k in w.indptr[r] as usize..w.indptr[r + 1] as usize {
                // SAFETY: a valid Csr's offsets are at most nnz = values.len() = indices.len(),
                // and its column indices are below cols, so x[c * n + s..][..len] lies in x.
                let (v, xr) = unsafe {
                    let v = *w.values.get_unchecked(k);
                    let c = *w.indices.get_unchecked(k) as usize;
                    (v, std::slice::from_raw_parts(o.x.add(c * n + s), len))
                };
                for j in 0..len {
                    tile[j] += v * xr[j];
                }
            }
            let b = o.ep.bias.map_or(0.0, |b| b[r]);
            for (t, v) in out.iter_mut().zip(&tile) {
                let z = if o.ep.bias.is_some() { v + b } else { *v };
                *t = if o.ep.relu { z.max(0.0) } else { z };
            }
        }
        s += len;
    }
}

/// The x86 kernels: explicit vector accumulators, one row's tile of samples in registers
/// (128 samples in 8 zmm, or 64 in 8 ymm), each nonzero one broadcast and a fused
/// multiply-add per register; single registers, then the portable kernel, for the tail.
/// Every load and store is a full, unmasked vector inside [s0, s1).
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{range, Operands};
    use std::arch::x86_64::*;

    /// Registers of samples per full tile.
    const R: usize = 8;

    /// One instruction set's kernel: `$range` over samples [s0, s1) in full tiles of R
    /// registers, then single registers, then the portable kernel; `$rows` does every
    /// output row over the `T * $lanes` samples from `s`.
    macro_rules! kernel {
        ($range:ident, $rows:ident, $feature:literal, $lanes:literal, $zero:ident, $set1:ident,
         $load:ident, $store:ident, $fmadd:ident, $add:ident, $max:ident) => {
            /// # Safety
            /// As [`super::dispatch`], and the CPU has every feature in `$feature`.
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $range(o: Operands, s0: usize, s1: usize) {
                let mut s = s0;
                while s + $lanes * R <= s1 {
                    // SAFETY: samples s..s + lanes * R lie in [s0, s1); the caller's contract.
                    unsafe { $rows::<R>(o, s) };
                    s += $lanes * R;
                }
                while s + $lanes <= s1 {
                    // SAFETY: as above, for lanes samples.
                    unsafe { $rows::<1>(o, s) };
                    s += $lanes;
                }
                if s < s1 {
                    // SAFETY: the caller's contract, for [s, s1).
                    unsafe { range(o, s, s1) };
                }
            }

            /// # Safety
            /// As [`super::dispatch`] for samples [s, s + T * lanes), and the CPU has every
            /// feature in `$feature`.
            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn $rows<const T: usize>(o: Operands, s: usize) {
                let (w, n) = (o.w, o.n);
                let zero = $zero();
                for r in 0..w.rows {
                    // SAFETY: r < rows, so y[r * n + s..][..T * lanes] lies in y (s + T * lanes
                    // <= n) in the columns this call alone touches; a valid Csr's offsets of
                    // row r are at most nnz, its indices below cols, so x[c * n + s..][..T *
                    // lanes] lies in x; a bias has one value per row.
                    unsafe {
                        let yp = o.y.add(r * n + s);
                        let mut a = [zero; T];
                        if o.accumulate {
                            for (j, a) in a.iter_mut().enumerate() {
                                *a = $load(yp.add($lanes * j));
                            }
                        }
                        let (lo, hi) = (
                            *w.indptr.get_unchecked(r) as usize,
                            *w.indptr.get_unchecked(r + 1) as usize,
                        );
                        for k in lo..hi {
                            let v = $set1(*w.values.get_unchecked(k));
                            let xp = o.x.add(*w.indices.get_unchecked(k) as usize * n + s);
                            for (j, a) in a.iter_mut().enumerate() {
                                *a = $fmadd(v, $load(xp.add($lanes * j)), *a);
                            }
                        }
                        if let Some(b) = o.ep.bias {
                            let b = $set1(*b.get_unchecked(r));
                            a.iter_mut().for_each(|a| *a = $add(*a, b));
                        }
                        if o.ep.relu {
                            a.iter_mut().for_each(|a| *a = $max(*a, zero));
                        }
                        for (j, a) in a.iter().enumerate() {
                            $store(yp.add($lanes * j), *a);
                        }
                    }
                }
            }
        };
    }

    kernel!(
        range_avx512,
        rows_avx512,
        "avx512f",
        16,
        _mm512_setzero_ps,
        _mm512_set1_ps,
        _mm512_loadu_ps,
        _mm512_storeu_ps,
        _mm512_fmadd_ps,
        _mm512_add_ps,
        _mm512_max_ps
    );
    kernel!(
        range_avx2,
        rows_avx2,
        "avx2,fma",
        8,
        _mm256_setzero_ps,
        _mm256_set1_ps,
        _mm256_loadu_ps,
        _mm256_storeu_ps,
        _mm256_fmadd_ps,
        _mm256_add_ps,
        _mm256_max_ps
    );
}

#[cfg(test)]
mod tests {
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
        let err =
            |ip: &[u32], ix: &[u32], vs: &[f32]| Csr::new(2, 3, ip.to_vec(), ix.to_vec(), vs.to_vec()).unwrap_err();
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
}
