//! Volume rendering (alpha compositing onto a white background) and its exact backward.
//!
//! Pure functions over slices, independent of the field: for one ray with n samples,
//! `delta_i = (z_{i+1} - z_i) |d|` (the last is 1e10 |d|), `alpha_i = 1 - exp(-sigma_i delta_i)`,
//! `T_i = prod_{j<i} (1 - alpha_j + 1e-10)`, `w_i = alpha_i T_i`, and the colour is
//! `sum_i w_i rgb_i + (1 - sum_i w_i)` (white background), as nerf-pytorch's `raw2outputs`.

/// Distance given to the last sample of a ray (nerf-pytorch's 1e10).
pub const LAST_DELTA: f32 = 1e10;
const EPS_T: f32 = 1e-10;

/// Composites every ray.
///
/// sigma: (n_rays, n), non-negative; rgb: (n_rays, n, 3); z: (n_rays, n); dir_norm: (n_rays).
/// Writes colours (n_rays, 3) and weights (n_rays, n).
pub fn composite(
    sigma: &[f32],
    rgb: &[f32],
    z: &[f32],
    dir_norm: &[f32],
    n: usize,
    color: &mut [f32],
    weights: &mut [f32],
) {
    let n_rays = dir_norm.len();
    debug_assert_eq!(sigma.len(), n_rays * n);
    for r in 0..n_rays {
        let (s, c, zr) = (&sigma[r * n..][..n], &rgb[r * 3 * n..][..3 * n], &z[r * n..][..n]);
        let w = &mut weights[r * n..][..n];
        let mut t = 1.0f32;
        let mut out = [0.0f32; 3];
        let mut acc = 0.0f32;
        for i in 0..n {
            let delta = if i + 1 < n { zr[i + 1] - zr[i] } else { LAST_DELTA } * dir_norm[r];
            let alpha = 1.0 - (-s[i] * delta).exp();
            w[i] = alpha * t;
            acc += w[i];
            for k in 0..3 {
                out[k] += w[i] * c[3 * i + k];
            }
            t *= 1.0 - alpha + EPS_T;
        }
        for k in 0..3 {
            color[3 * r + k] = out[k] + (1.0 - acc);
        }
    }
}

/// Exact gradient of [`composite`]'s colours.
///
/// grad_color: (n_rays, 3) = dL/dcolor. Writes dL/dsigma (n_rays, n) and dL/drgb (n_rays, n, 3).
/// With g_i = dL/dw_i = grad_color . (rgb_i - 1) and R_k = sum_{i>k} g_i alpha_i prod_{k<j<i}(1 - alpha_j + eps),
/// dL/dalpha_k = T_k (g_k - R_k) (no division, so it is stable when alpha -> 1), and
/// dalpha/dsigma = delta exp(-sigma delta).
#[allow(clippy::too_many_arguments)]
pub fn composite_backward(
    sigma: &[f32],
    rgb: &[f32],
    z: &[f32],
    dir_norm: &[f32],
    n: usize,
    grad_color: &[f32],
    grad_sigma: &mut [f32],
    grad_rgb: &mut [f32],
) {
    let n_rays = dir_norm.len();
    let mut alpha = vec![0.0f32; n];
    let mut decay = vec![0.0f32; n];
    let mut trans = vec![0.0f32; n];
    let mut dalpha_dsigma = vec![0.0f32; n];
    for r in 0..n_rays {
        let (s, c, zr) = (&sigma[r * n..][..n], &rgb[r * 3 * n..][..3 * n], &z[r * n..][..n]);
        let gc = &grad_color[3 * r..3 * r + 3];
        let mut t = 1.0f32;
        for i in 0..n {
            let delta = if i + 1 < n { zr[i + 1] - zr[i] } else { LAST_DELTA } * dir_norm[r];
            decay[i] = (-s[i] * delta).exp();
            alpha[i] = 1.0 - decay[i];
            dalpha_dsigma[i] = delta * decay[i];
            trans[i] = t;
            t *= 1.0 - alpha[i] + EPS_T;
        }
        let gs = &mut grad_sigma[r * n..][..n];
        let gr = &mut grad_rgb[r * 3 * n..][..3 * n];
        let mut rk = 0.0f32; // R_k, built from the back.
        for k in (0..n).rev() {
            let w = alpha[k] * trans[k];
            let g = (0..3).map(|j| gc[j] * (c[3 * k + j] - 1.0)).sum::<f32>();
            for j in 0..3 {
                gr[3 * k + j] = w * gc[j];
            }
            gs[k] = trans[k] * (g - rk) * dalpha_dsigma[k];
            rk = g * alpha[k] + (1.0 - alpha[k] + EPS_T) * rk;
        }
    }
}
