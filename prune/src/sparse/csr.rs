//! The compressed sparse row matrix the kernels multiply: valid by construction (checked
//! or built from a dense matrix), its parts private to this file.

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
