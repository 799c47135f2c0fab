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
}
