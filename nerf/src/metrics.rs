//! Image metrics: PSNR and SSIM, pure functions over (H, W, 3) images in [0, 1].

/// PSNR in dB of `a` against `b`: -10 log10(MSE). Images of any equal length.
pub fn psnr(a: &[f32], b: &[f32]) -> f32 {
    -10.0 * mse(a, b).log10()
}

/// Mean squared error over all values.
pub fn mse(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "mse: lengths differ");
    let s: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    (s / a.len() as f64) as f32
}

/// SSIM (Wang et al. 2004) with an 11x11 Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03,
/// data range 1, computed per channel over the "valid" region and averaged — the form
/// used by nerf-pytorch / JaxNeRF. a, b: (h, w, 3). Images smaller than the window use a
/// window cropped to the image.
pub fn ssim(a: &[f32], b: &[f32], w: usize, h: usize) -> f32 {
    assert_eq!(a.len(), w * h * 3);
    assert_eq!(b.len(), w * h * 3);
    let size = 11.min(w).min(h);
    let sigma = 1.5f64;
    let half = (size as f64 - 1.0) / 2.0;
    let mut g: Vec<f64> = (0..size)
        .map(|i| (-((i as f64 - half).powi(2)) / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = g.iter().sum();
    g.iter_mut().for_each(|v| *v /= total);
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let (ow, oh) = (w - size + 1, h - size + 1);
    let mut acc = 0.0f64;
    for c in 0..3 {
        let chan = |img: &[f32]| -> Vec<f64> { (0..w * h).map(|i| img[3 * i + c] as f64).collect() };
        let (x, y) = (chan(a), chan(b));
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
        let filt = |img: &[f64]| -> Vec<f64> {
            // separable: rows then columns, valid region only.
            let mut tmp = vec![0.0; ow * h];
            for r in 0..h {
                for cc in 0..ow {
                    tmp[r * ow + cc] = (0..size).map(|k| g[k] * img[r * w + cc + k]).sum();
                }
            }
            let mut out = vec![0.0; ow * oh];
            for r in 0..oh {
                for cc in 0..ow {
                    out[r * ow + cc] = (0..size).map(|k| g[k] * tmp[(r + k) * ow + cc]).sum();
                }
            }
            out
        };
        let (mx, my, sxx, syy, sxy) = (filt(&x), filt(&y), filt(&xx), filt(&yy), filt(&xy));
        let mut s = 0.0;
        for i in 0..ow * oh {
            let (vx, vy, cxy) = (sxx[i] - mx[i] * mx[i], syy[i] - my[i] * my[i], sxy[i] - mx[i] * my[i]);
            s += ((2.0 * mx[i] * my[i] + c1) * (2.0 * cxy + c2))
                / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (vx + vy + c2));
        }
        acc += s / (ow * oh) as f64;
    }
    (acc / 3.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_by_hand() {
        // MSE = 0.01 -> PSNR = -10 log10(0.01) = 20 dB.
        let a = vec![0.5; 12];
        let b = vec![0.6; 12];
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-3);
    }

    #[test]
    fn ssim_identity_and_constant_shift() {
        let (w, h) = (16, 16);
        let a: Vec<f32> = (0..w * h * 3).map(|i| ((i * 37 % 101) as f32) / 100.0).collect();
        assert!((ssim(&a, &a, w, h) - 1.0).abs() < 1e-6);
        // Two constant images c1, c2 have zero variance, so SSIM is the luminance term
        // (2 c1 c2 + C1) / (c1^2 + c2^2 + C1): for 0.5 and 0.7, (0.7 + 1e-4) / (0.74 + 1e-4).
        let (p, q) = (vec![0.5; w * h * 3], vec![0.7; w * h * 3]);
        let want = (0.7 + 1e-4) / (0.74 + 1e-4);
        assert!((ssim(&p, &q, w, h) - want as f32).abs() < 1e-5);
    }

    /// splitmix64, as `tests/data/ssim_reference.py` computes it.
    fn splitmix(x: u64) -> u64 {
        let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// n values in [0, 1), exact in f32: the top 24 bits of splitmix(seed * 2^32 + i) / 2^24.
    fn uniform(seed: u64, n: usize) -> Vec<f64> {
        (0..n as u64)
            .map(|i| (splitmix((seed << 32) + i) >> 40) as f64 / 16_777_216.0)
            .collect()
    }

    /// The script's image pairs, (h, w, 3) each, pixel for pixel (the same f64 arithmetic on
    /// dyadic rationals, then rounded to f32).
    fn reference_images(w: usize, h: usize) -> Vec<(&'static str, Vec<f32>, Vec<f32>)> {
        let n = w * h * 3;
        let f32s = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
        let (u1, u2, u3, u4, u5) = (
            uniform(1, n),
            uniform(2, n),
            uniform(3, n),
            uniform(4, n),
            uniform(5, n),
        );
        let noise: Vec<f64> = u1.iter().map(|u| 0.25 + 0.5 * u).collect();
        let degraded: Vec<f64> = noise
            .iter()
            .zip(&u2)
            .map(|(x, u)| (x + 0.25 * (u - 0.5)).clamp(0.0, 1.0))
            .collect();
        let dark: Vec<f64> = u4.iter().map(|u| 0.03125 * u).collect();
        let dark_degraded: Vec<f64> = dark.iter().zip(&u5).map(|(x, u)| x + 0.015625 * u).collect();
        let checker: Vec<f64> = (0..n)
            .map(|i| {
                let (r, c) = (i / 3 / w, i / 3 % w);
                ((r / 4 + c / 4) % 2) as f64 * 0.625 + 0.125 + 0.0625 * u3[i]
            })
            .collect();
        // Moved right by 1 pixel, the first column repeated.
        let shifted: Vec<f64> = (0..n)
            .map(|i| {
                let (r, c, ch) = (i / 3 / w, i / 3 % w, i % 3);
                checker[(r * w + c.saturating_sub(1)) * 3 + ch]
            })
            .collect();
        let flat: Vec<f64> = checker.iter().map(|x| 0.5 + 0.5 * (x - 0.5)).collect();
        vec![
            ("noise vs noise + noise", f32s(noise), f32s(degraded)),
            ("dark noise vs dark noise + noise", f32s(dark), f32s(dark_degraded)),
            ("checker vs checker shifted 1 px", f32s(checker.clone()), f32s(shifted)),
            ("checker vs half contrast", f32s(checker), f32s(flat)),
        ]
    }

    /// SSIM against values computed independently: printed by
    /// `python3 tests/data/ssim_reference.py` (numpy, a direct transcription of Wang et al.'s
    /// formula with JaxNeRF's window; scikit-image 0.26's `structural_similarity` with
    /// Gaussian weights, sigma 1.5 and population covariance printed the same values to 1e-9).
    /// The pairs: noise against noisier noise, dark noise (where K1 matters), a checker
    /// against itself shifted by a pixel, and against its contrast halved, on a 23 x 17
    /// (not square) and a 32 x 32 image. Checked to fail: sigma 1.0 instead of 1.5, a 9-tap
    /// window, K1 = 0.02 and K2 = 0.02, each put into `ssim` in turn, moved a value by
    /// 1.5e-3 to 1.9e-2.
    #[test]
    fn ssim_matches_independent_reference_values() {
        let want: [((usize, usize), [f64; 4]); 2] = [
            ((23, 17), [0.877203685, 0.911283976, 0.489513348, 0.798214245]),
            ((32, 32), [0.891054144, 0.910969272, 0.489635435, 0.798241564]),
        ];
        for ((w, h), values) in want {
            for ((name, a, b), v) in reference_images(w, h).into_iter().zip(values) {
                let got = ssim(&a, &b, w, h) as f64;
                assert!((got - v).abs() < 1e-6, "{w}x{h} {name}: {got} vs reference {v}");
                // Symmetric in its arguments, as the formula is.
                assert!((ssim(&b, &a, w, h) as f64 - v).abs() < 1e-6, "{w}x{h} {name} swapped");
            }
        }
    }
}
