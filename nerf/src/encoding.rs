//! Positional encoding gamma(p) = (p, sin(2^0 p), cos(2^0 p), ..., sin(2^(L-1) p), cos(2^(L-1) p)).

/// Width of the encoding of a 3-vector with `n_freqs` frequencies, input included.
pub const fn encoded_dim(n_freqs: usize) -> usize {
    3 + 3 * 2 * n_freqs
}

/// Encodes points into `out`, row-major.
///
/// x: (n, 3); out: (n, encoded_dim(n_freqs)). Layout per row, as nerf-pytorch:
/// `[x, y, z, sin(x), sin(y), sin(z), cos(x), cos(y), cos(z), sin(2x), ...]`.
///
/// # Panics
/// If `x.len()` is not a multiple of 3 or `out` has the wrong length.
pub fn encode_into(x: &[f32], n_freqs: usize, out: &mut [f32]) {
    let d = encoded_dim(n_freqs);
    assert_eq!(x.len() % 3, 0, "encode_into: x must be (n, 3)");
    assert_eq!(out.len(), x.len() / 3 * d, "encode_into: out must be (n, {d})");
    for (p, o) in x.chunks_exact(3).zip(out.chunks_exact_mut(d)) {
        o[..3].copy_from_slice(p);
        for c in 0..3 {
            // One sin/cos in f64, then the double-angle formulas: after 9 doublings the
            // f64 error is ~1e-13, far below f32 resolution, so each value equals
            // sin(2^k p) rounded to f32 (within an ulp of `f32::sin`) at a fraction of the
            // cost of 2L single-precision sin/cos calls.
            let (mut s, mut co) = (p[c] as f64).sin_cos();
            for k in 0..n_freqs {
                let base = 3 + 6 * k;
                o[base + c] = s as f32;
                o[base + 3 + c] = co as f32;
                (s, co) = (2.0 * s * co, (co - s) * (co + s));
            }
        }
    }
}

/// Allocating form of [`encode_into`]. x: (n, 3) -> (n, encoded_dim(n_freqs)).
pub fn encode(x: &[f32], n_freqs: usize) -> Vec<f32> {
    let mut out = vec![0.0; x.len() / 3 * encoded_dim(n_freqs)];
    encode_into(x, n_freqs, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dims_match_the_paper() {
        // 3 + 3*2*10 = 63 for positions, 3 + 3*2*4 = 27 for directions.
        assert_eq!(encoded_dim(10), 63);
        assert_eq!(encoded_dim(4), 27);
    }

    #[test]
    fn matches_direct_sin_cos() {
        // Against f64 sin/cos of 2^k p, the reference value of nerf-pytorch's encoding.
        let pts: Vec<f32> = (0..300).map(|i| (i as f32 * 0.37).sin() * 4.0).collect();
        let e = encode(&pts, 10);
        for (p, o) in pts.chunks(3).zip(e.chunks(63)) {
            for k in 0..10 {
                for c in 0..3 {
                    let a = (p[c] as f64) * 2f64.powi(k as i32);
                    assert!((o[3 + 6 * k + c] as f64 - a.sin()).abs() < 2e-7, "sin 2^{k} {}", p[c]);
                    assert!((o[6 + 6 * k + c] as f64 - a.cos()).abs() < 2e-7, "cos 2^{k} {}", p[c]);
                }
            }
        }
    }

    #[test]
    fn layout_and_values() {
        let e = encode(&[0.5, -1.0, 2.0], 2);
        assert_eq!(e.len(), 15);
        assert_eq!(&e[..3], &[0.5, -1.0, 2.0]);
        // frequency 0: sin/cos of p; frequency 1: sin/cos of 2p.
        assert!((e[3] - 0.5f32.sin()).abs() < 1e-7);
        assert!((e[7] - (-1.0f32).cos()).abs() < 1e-7);
        assert!((e[9 + 2] - 4.0f32.sin()).abs() < 1e-7);
        assert!((e[12] - 1.0f32.cos()).abs() < 1e-7);
    }
}
