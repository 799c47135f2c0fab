//! Positional encoding gamma(p) = (p, sin(2^0 p), cos(2^0 p), ..., sin(2^(L-1) p), cos(2^(L-1) p)).

/// Width of the encoding of a 3-vector with `n_freqs` frequencies, input included.
pub const fn encoded_dim(n_freqs: usize) -> usize {
    3 + 3 * 2 * n_freqs
}

/// sin and cos in f64 for |x| <= [`FAST_LIMIT`]: a Cody-Waite reduction by pi/2 and fdlibm's
/// kernel polynomials, branch-free so that loops over points vectorise (libm's `sin_cos` is a
/// call per point). Within a few f64 ulp of libm, far below the f32 the encoding stores.
#[inline(always)]
#[allow(clippy::excessive_precision)] // fdlibm's constants, as published
fn sin_cos(x: f64) -> (f64, f64) {
    // Round-to-nearest by the 1.5 * 2^52 trick: the low bits of `t` hold the quadrant.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17; // first 33 bits of pi/2
    const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11; // pi/2 - PIO2_1
    let t = x * std::f64::consts::FRAC_2_PI + MAGIC;
    let quadrant = t.to_bits();
    let q = t - MAGIC;
    let r = (x - q * PIO2_1) - q * PIO2_1T;
    let z = r * r;
    let sin = r + r
        * z
        * (-1.666_666_666_666_663_243_48e-1
            + z * (8.333_333_333_322_489_461_24e-3
                + z * (-1.984_126_982_985_794_931_34e-4
                    + z * (2.755_731_370_707_006_767_89e-6
                        + z * (-2.505_076_025_340_686_341_95e-8 + z * 1.589_690_995_211_550_102_21e-10)))));
    let cos = 1.0 - 0.5 * z
        + z * z
            * (4.166_666_666_666_660_190_37e-2
                + z * (-1.388_888_888_887_410_957_49e-3
                    + z * (2.480_158_728_947_672_941_78e-5
                        + z * (-2.755_731_435_139_066_330_35e-7
                            + z * (2.087_572_321_298_174_827_90e-9 + z * -1.135_964_755_778_819_482_65e-11)))));
    // x = r + q pi/2: odd quadrants swap sin and cos (cos negated), quadrants 2 and 3 negate.
    let odd = quadrant & 1 == 1;
    let (s, c) = (if odd { cos } else { sin }, if odd { -sin } else { cos });
    let sign = if quadrant & 2 == 2 { -1.0 } else { 1.0 };
    (s * sign, c * sign)
}

/// Above this |x| [`sin_cos`] hands over to libm (its reduction is exact up to 2^20 pi/2).
const FAST_LIMIT: f64 = 1.0e6;

/// sin and cos of one coordinate, as [`encode_into`] and [`encode_columns`] both compute it.
#[inline(always)]
fn sin_cos_any(x: f64) -> (f64, f64) {
    if x.abs() <= FAST_LIMIT {
        sin_cos(x)
    } else {
        x.sin_cos()
    }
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
            let (mut s, mut co) = sin_cos_any(p[c] as f64);
            for k in 0..n_freqs {
                let base = 3 + 6 * k;
                o[base + c] = s as f32;
                o[base + 3 + c] = co as f32;
                (s, co) = (2.0 * s * co, (co - s) * (co + s));
            }
        }
    }
}

/// Points per vector group of [`encode_columns`].
const LANES: usize = 8;

/// Encodes `m` points feature-major: out (encoded_dim(n_freqs), m), row `f` holding feature
/// `f` of every point. The same arithmetic as [`encode_into`], so the values are identical;
/// inference engines that run on feature-major blocks encode straight into their input. The
/// points are taken eight at a time, so that the polynomial sin/cos and the doublings run as
/// vector instructions (AVX-512 or AVX2, detected at run time).
///
/// # Panics
/// If `x.len()` is not a multiple of 3 or `out` has the wrong length.
pub fn encode_columns(x: &[f32], n_freqs: usize, out: &mut [f32]) {
    let d = encoded_dim(n_freqs);
    assert_eq!(x.len() % 3, 0, "encode_columns: x must be (m, 3)");
    let m = x.len() / 3;
    assert_eq!(out.len(), m * d, "encode_columns: out must be ({d}, m)");
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq") {
            // SAFETY: the CPU has both features the function is compiled for.
            return unsafe { columns_avx512(x, n_freqs, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { columns_avx2(x, n_freqs, out) };
        }
    }
    columns(x, n_freqs, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn columns_avx512(x: &[f32], n_freqs: usize, out: &mut [f32]) {
    columns(x, n_freqs, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn columns_avx2(x: &[f32], n_freqs: usize, out: &mut [f32]) {
    columns(x, n_freqs, out)
}

#[inline(always)]
fn columns(x: &[f32], n_freqs: usize, out: &mut [f32]) {
    let m = x.len() / 3;
    for (j, p) in x.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * m + j] = p[c];
        }
    }
    let (head, rest) = out.split_at_mut(3 * m);
    for c in 0..3 {
        let coord = &head[c * m..(c + 1) * m];
        for j0 in (0..m).step_by(LANES) {
            let len = LANES.min(m - j0);
            let (mut s, mut co) = ([0.0f64; LANES], [1.0f64; LANES]);
            let mut v = [0.0f64; LANES];
            for (t, vt) in v.iter_mut().take(len).enumerate() {
                *vt = coord[j0 + t] as f64;
            }
            if v.iter().all(|a| a.abs() <= FAST_LIMIT) {
                for t in 0..LANES {
                    (s[t], co[t]) = sin_cos(v[t]);
                }
            } else {
                for t in 0..LANES {
                    (s[t], co[t]) = sin_cos_any(v[t]);
                }
            }
            for k in 0..n_freqs {
                // Rows 3 + 6k + c (sin) and 6 + 6k + c (cos), counted from the end of `head`.
                let (rs, rc) = ((6 * k + c) * m + j0, (6 * k + 3 + c) * m + j0);
                for t in 0..len {
                    rest[rs + t] = s[t] as f32;
                    rest[rc + t] = co[t] as f32;
                }
                for t in 0..LANES {
                    (s[t], co[t]) = (2.0 * s[t] * co[t], (co[t] - s[t]) * (co[t] + s[t]));
                }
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
        // Against f64 sin/cos of 2^k p, the reference value of nerf-pytorch's encoding, for
        // both layouts.
        let pts: Vec<f32> = (0..300).map(|i| (i as f32 * 0.37).sin() * 4.0).collect();
        let e = encode(&pts, 10);
        let mut cols = vec![0.0; e.len()];
        encode_columns(&pts, 10, &mut cols);
        for (j, o) in e.chunks(63).enumerate() {
            assert!((0..63).all(|f| cols[f * 100 + j].to_bits() == o[f].to_bits()));
        }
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
    fn polynomial_sin_cos_is_libm_to_a_few_ulp() {
        // Every quadrant, both signs, small and large arguments, and libm's hand-over.
        let mut xs: Vec<f64> = (-4000..=4000).map(|i| i as f64 * 0.012_345_67).collect();
        xs.extend([
            0.0,
            -0.0,
            1e-300,
            std::f64::consts::FRAC_PI_2,
            3.0e5,
            -7.5e5,
            2.0e6,
            -3.0e7,
        ]);
        for x in xs {
            let (s, c) = sin_cos_any(x);
            let (ws, wc) = x.sin_cos();
            assert!((s - ws).abs() <= 4e-16 * (1.0 + x.abs() * 1e-3), "sin {x}: {s} vs {ws}");
            assert!((c - wc).abs() <= 4e-16 * (1.0 + x.abs() * 1e-3), "cos {x}: {c} vs {wc}");
        }
    }

    #[test]
    fn columns_are_the_rows_transposed() {
        // 13 points (a group of 8 and a partial one), one with a coordinate libm must take.
        let mut pts: Vec<f32> = (0..39).map(|i| (i as f32 * 0.91).cos() * 3.0).collect();
        pts[10] = 3.0e7;
        let rows = encode(&pts, 10);
        let mut cols = vec![0.0; rows.len()];
        encode_columns(&pts, 10, &mut cols);
        let m = pts.len() / 3;
        for j in 0..m {
            for f in 0..63 {
                assert_eq!(
                    cols[f * m + j].to_bits(),
                    rows[j * 63 + f].to_bits(),
                    "point {j} feature {f}"
                );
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
