//! The transpose of a row-major matrix, for the products that read a weight both ways.

/// The transpose (cols x rows) of `v` (rows x cols, row-major), in square tiles so that
/// both the reads and the writes stay within a few cache lines.
///
/// # Panics
/// If `v` does not hold rows x cols values.
pub fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    assert_eq!(v.len(), rows * cols, "transpose: v must be rows x cols");
    const T: usize = 16;
    let mut t = vec![0.0; v.len()];
    for r0 in (0..rows).step_by(T) {
        for c0 in (0..cols).step_by(T) {
            for r in r0..(r0 + T).min(rows) {
                for c in c0..(c0 + T).min(cols) {
                    t[c * rows + r] = v[r * cols + c];
                }
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    #[test]
    fn transpose_swaps_every_index() {
        for (rows, cols) in [(1, 1), (3, 17), (40, 33), (64, 63)] {
            let v: Vec<f32> = (0..rows * cols).map(|i| i as f32).collect();
            let t = super::transpose(&v, rows, cols);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(t[c * rows + r], v[r * cols + c]);
                }
            }
        }
    }
}
