//! A CSR matrix of bf16 weight pairs: the storage of the bf16 sparse kernel.
//!
//! `vdpbf16ps` multiplies pairs of bf16 values along the reduction and adds both products into
//! one fp32 lane, so a sparse product on it needs its weights in pairs of consecutive inputs:
//! this is CSR with 1 x 2 blocks. A row keeps every pair `(w[r][2p], w[r][2p + 1])` of which
//! at least one weight is nonzero, with the other as a zero; the pairs are along the inputs
//! exactly as the dense bf16 kernel pairs them, so both sum the same pairs in the same order.
//! An unstructured mask at sparsity s keeps about 1 - s^2 of the pairs, so a pair carries
//! 2 (1 - s) / (1 - s^2) = 2 / (1 + s) nonzeros: 1.33 at 50%, 1.05 at 90%.

use super::Csr;

/// A (rows, cols) matrix of bf16 weights stored as CSR over pairs of columns.
///
/// Valid by construction ([`CsrPairs::from_csr`] is its only constructor; its parts are
/// private): every pair index is below `cols.div_ceil(2)`, so the kernel may index without
/// bounds checks.
#[derive(Clone, Debug, PartialEq)]
pub struct CsrPairs {
    rows: usize,
    cols: usize,
    /// Row `r`'s pairs are `indptr[r]..indptr[r + 1]`.
    indptr: Vec<u32>,
    /// Each stored pair's index p: it covers columns 2p and 2p + 1.
    pairs: Vec<u32>,
    /// Each stored pair's weights as bf16 bits: column 2p's in the low half, 2p + 1's in the
    /// high half (zero past the last column).
    values: Vec<u32>,
    /// Nonzero weights (before rounding).
    nnz: usize,
}

impl CsrPairs {
    /// The pairs of `csr`, each weight rounded to bf16 as the CPU's `vcvtneps2bf16` rounds
    /// ([`bf16_bits`]).
    pub fn from_csr(csr: &Csr) -> Self {
        let mut indptr = Vec::with_capacity(csr.rows() + 1);
        let (mut pairs, mut values) = (Vec::new(), Vec::new());
        indptr.push(0u32);
        for r in 0..csr.rows() {
            let lo = csr.indptr()[r] as usize;
            let hi = csr.indptr()[r + 1] as usize;
            // A row's indices ascend, so the entries of one pair are adjacent.
            for (&c, &v) in csr.indices()[lo..hi].iter().zip(&csr.values()[lo..hi]) {
                let (p, half) = (c / 2, 16 * (c % 2));
                let bits = u32::from(bf16_bits(v)) << half;
                if pairs.last() == Some(&p) && indptr.last().is_some_and(|&s| (s as usize) < pairs.len()) {
                    *values.last_mut().expect("a value per pair") |= bits;
                } else {
                    pairs.push(p);
                    values.push(bits);
                }
            }
            indptr.push(u32::try_from(pairs.len()).expect("fewer pairs than a Csr's u32 nonzeros"));
        }
        Self {
            rows: csr.rows(),
            cols: csr.cols(),
            indptr,
            pairs,
            values,
            nnz: csr.nnz(),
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

    /// Row offsets, rows + 1: row `r`'s pairs are `indptr()[r]..indptr()[r + 1]`.
    pub fn indptr(&self) -> &[u32] {
        &self.indptr
    }

    /// Each stored pair's index (columns 2p and 2p + 1).
    pub fn pairs(&self) -> &[u32] {
        &self.pairs
    }

    /// Each stored pair's two bf16 weights (column 2p in the low 16 bits).
    pub fn values(&self) -> &[u32] {
        &self.values
    }

    /// Stored pairs: the `vdpbf16ps` lanes' work per sample is twice this.
    pub fn stored_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// Nonzero weights of the matrix it was built from.
    pub fn nnz(&self) -> usize {
        self.nnz
    }

    /// The weights as fp32 (each the bf16 it was rounded to), dense (rows, cols).
    pub fn to_dense(&self) -> Vec<f32> {
        let mut w = vec![0.0; self.rows * self.cols];
        for r in 0..self.rows {
            for k in self.indptr[r] as usize..self.indptr[r + 1] as usize {
                let c = 2 * self.pairs[k] as usize;
                w[r * self.cols + c] = f32::from_bits(self.values[k] << 16);
                if c + 1 < self.cols {
                    w[r * self.cols + c + 1] = f32::from_bits(self.values[k] & 0xFFFF_0000);
                }
            }
        }
        w
    }
}

/// `v` rounded to bf16 as `vcvtneps2bf16` rounds: to nearest, ties to even; a NaN quiet (its
/// sign and top bits kept); a subnormal to a zero of its sign.
pub fn bf16_bits(v: f32) -> u16 {
    let b = v.to_bits();
    if v.is_nan() {
        return ((b >> 16) | 0x40) as u16;
    }
    if b & 0x7F80_0000 == 0 {
        return ((b >> 16) & 0x8000) as u16;
    }
    (b.wrapping_add(0x7FFF + ((b >> 16) & 1)) >> 16) as u16
}
