//! Sparse weights that skip pruned connections: CSR matrices and a kernel multiplying
//! them with a batch of activations stored feature-major.
//!
//! A zeroed weight in a dense matrix costs as much as any other; here only nonzeros are
//! stored and multiplied. Layout: activations are (features, samples) row-major, so one
//! weight `w[o][c]` scales the contiguous row `x[c][..]` into `y[o][..]`; the kernel keeps
//! a tile of samples of one output in registers while it walks that output's nonzeros, over
//! a copy of the tile's activations packed contiguous (the same sums in the same order).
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
    /// The dense matrix would not fit in memory (or rows x cols overflows).
    #[error("a {rows}x{cols} matrix does not fit in memory")]
    TooLarge {
        /// The matrix's rows.
        rows: usize,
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
        if rows.checked_mul(cols).is_none_or(|n| n > isize::MAX as usize / 4) {
            return Err(CsrError::TooLarge { rows, cols });
        }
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
        // `new` checked that rows * cols fits.
        let mut w = vec![0.0; self.rows * self.cols];
        self.fill_dense(&mut w);
        w
    }

    /// [`Csr::to_dense`], with a matrix too large for memory an error, not an abort (a shape
    /// read from a file).
    ///
    /// # Errors
    /// [`CsrError::TooLarge`] when the dense matrix cannot be allocated.
    pub fn try_to_dense(&self) -> Result<Vec<f32>, CsrError> {
        let len = self.rows * self.cols;
        let mut w = Vec::new();
        w.try_reserve_exact(len).map_err(|_| CsrError::TooLarge {
            rows: self.rows,
            cols: self.cols,
        })?;
        w.resize(len, 0.0);
        self.fill_dense(&mut w);
        Ok(w)
    }

    /// Writes the stored entries into `w`, a zeroed rows x cols row-major matrix.
    fn fill_dense(&self, w: &mut [f32]) {
        for r in 0..self.rows {
            for k in self.indptr[r] as usize..self.indptr[r + 1] as usize {
                w[r * self.cols + self.indices[k] as usize] = self.values[k];
            }
        }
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
/// multiply-add per register, the tile's activations packed contiguous first so that they
/// stay in cache while the rows are walked; single registers, then the portable kernel,
/// for the tail.
/// Every load and store is a full, unmasked vector inside [s0, s1).
#[cfg(target_arch = "x86_64")]
mod simd;

#[cfg(test)]
mod tests;
