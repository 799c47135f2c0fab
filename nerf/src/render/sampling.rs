//! Depths along rays: stratified or evenly spaced coarse samples, and inverse-CDF
//! importance sampling from the coarse weights for the fine network.

use rand::Rng;

/// Coarse depths for `n_rays` rays, `n` per ray, between `near` and `far`.
///
/// Evenly spaced (`linspace(near, far, n)`) when `rng` is `None`; otherwise stratified:
/// one uniform draw inside each interval between the midpoints of the even grid, as
/// nerf-pytorch's `perturb`. Returns (n_rays, n), sorted along each ray, in [near, far].
pub fn coarse_depths<R: Rng>(n_rays: usize, n: usize, near: f32, far: f32, rng: Option<&mut R>) -> Vec<f32> {
    let u: Option<Vec<f32>> = rng.map(|rng| (0..n_rays * n).map(|_| rng.gen::<f32>()).collect());
    coarse_depths_from(n_rays, n, near, far, u.as_deref())
}

/// [`coarse_depths`] with its uniform draws given: `u` (n_rays * n) in [0, 1), in the order
/// `coarse_depths` draws them (ray by ray), or `None` for the even grid. Lets a caller draw
/// a whole batch's numbers up front and sample groups of rays in parallel.
pub fn coarse_depths_from(n_rays: usize, n: usize, near: f32, far: f32, u: Option<&[f32]>) -> Vec<f32> {
    let grid: Vec<f32> = (0..n)
        .map(|i| {
            let t = if n > 1 { i as f32 / (n - 1) as f32 } else { 0.0 };
            near * (1.0 - t) + far * t
        })
        .collect();
    let mut z = Vec::with_capacity(n_rays * n);
    match u {
        None => (0..n_rays).for_each(|_| z.extend_from_slice(&grid)),
        Some(u) => {
            assert_eq!(u.len(), n_rays * n, "coarse_depths_from: one draw per sample");
            for r in 0..n_rays {
                for i in 0..n {
                    let lo = if i == 0 { grid[0] } else { 0.5 * (grid[i - 1] + grid[i]) };
                    let hi = if i + 1 == n {
                        grid[n - 1]
                    } else {
                        0.5 * (grid[i] + grid[i + 1])
                    };
                    z.push(lo + (hi - lo) * u[r * n + i]);
                }
            }
        }
    }
    z
}

/// Draws `n` depths from the piecewise-constant density given by `weights` over `bins`.
///
/// bins: (m + 1) edges, sorted; weights: (m); returns (n) depths in `[bins[0], bins[m]]`.
/// As nerf-pytorch's `sample_pdf`: 1e-5 is added to every weight; `u` is
/// `linspace(0, 1, n)` when `rng` is `None` (deterministic, for evaluation), else uniform.
pub fn sample_pdf<R: Rng>(bins: &[f32], weights: &[f32], n: usize, rng: Option<&mut R>, out: &mut Vec<f32>) {
    let u: Option<Vec<f32>> = rng.map(|rng| (0..n).map(|_| rng.gen::<f32>()).collect());
    sample_pdf_from(bins, weights, n, u.as_deref(), out);
}

/// [`sample_pdf`] with its `n` uniform draws given (`None`: the even grid).
pub fn sample_pdf_from(bins: &[f32], weights: &[f32], n: usize, u: Option<&[f32]>, out: &mut Vec<f32>) {
    let m = weights.len();
    debug_assert_eq!(bins.len(), m + 1);
    let total: f32 = weights.iter().map(|w| w + 1e-5).sum();
    let mut cdf = Vec::with_capacity(m + 1);
    cdf.push(0.0f32);
    let mut acc = 0.0f32;
    for w in weights {
        acc += (w + 1e-5) / total;
        cdf.push(acc);
    }
    let draw = |u: f32| {
        // searchsorted(cdf, u, right=True): first index with cdf[idx] > u.
        let idx = cdf.partition_point(|&c| c <= u);
        let below = idx.saturating_sub(1);
        let above = idx.min(m);
        let mut den = cdf[above] - cdf[below];
        if den < 1e-5 {
            den = 1.0;
        }
        let t = (u - cdf[below]) / den;
        bins[below] + t * (bins[above] - bins[below])
    };
    match u {
        None => {
            for i in 0..n {
                let u = if n > 1 { i as f32 / (n - 1) as f32 } else { 0.0 };
                out.push(draw(u));
            }
        }
        Some(u) => {
            assert_eq!(u.len(), n, "sample_pdf_from: one draw per depth");
            out.extend(u.iter().map(|&u| draw(u)));
        }
    }
}

/// Fine depths for every ray: coarse depths merged with `n_fine` importance samples.
///
/// z: (n_rays, nc) coarse depths; w: (n_rays, nc) coarse weights. As nerf-pytorch, the
/// pdf is over the midpoints of the coarse depths with the interior weights `w[1..nc-1]`.
/// Returns (n_rays, nc + n_fine), sorted along each ray.
pub fn fine_depths<R: Rng>(z: &[f32], w: &[f32], nc: usize, n_fine: usize, rng: Option<&mut R>) -> Vec<f32> {
    let n_rays = z.len() / nc;
    let u: Option<Vec<f32>> = rng.map(|rng| (0..n_rays * n_fine).map(|_| rng.gen::<f32>()).collect());
    fine_depths_from(z, w, nc, n_fine, u.as_deref())
}

/// [`fine_depths`] with its uniform draws given: `u` (n_rays * n_fine), ray by ray as
/// `fine_depths` draws them, or `None` for the even grid.
pub fn fine_depths_from(z: &[f32], w: &[f32], nc: usize, n_fine: usize, u: Option<&[f32]>) -> Vec<f32> {
    let n_rays = z.len() / nc;
    let mut out = Vec::with_capacity(n_rays * (nc + n_fine));
    let mut mids = Vec::with_capacity(nc);
    for r in 0..n_rays {
        let zr = &z[r * nc..(r + 1) * nc];
        let wr = &w[r * nc..(r + 1) * nc];
        mids.clear();
        mids.extend(zr.windows(2).map(|p| 0.5 * (p[0] + p[1])));
        let start = out.len();
        out.extend_from_slice(zr);
        let ur = u.map(|u| &u[r * n_fine..(r + 1) * n_fine]);
        sample_pdf_from(&mids, &wr[1..nc - 1], n_fine, ur, &mut out);
        out[start..].sort_by(|a, b| a.total_cmp(b));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn even_and_stratified_are_sorted_and_inside() {
        let z = coarse_depths::<ChaCha8Rng>(1, 5, 2.0, 6.0, None);
        assert_eq!(z, vec![2.0, 3.0, 4.0, 5.0, 6.0]);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let z = coarse_depths(50, 16, 2.0, 6.0, Some(&mut rng));
        for r in z.chunks(16) {
            assert!(r.windows(2).all(|p| p[0] <= p[1]));
            assert!(r.iter().all(|&t| (2.0..=6.0).contains(&t)));
        }
    }

    #[test]
    fn pdf_inversion_on_a_known_density() {
        // All mass in the second of two bins [0,1], [1,2]: cdf = (0, 1e-5/(1+2e-5), 1).
        // Every u > 0 lands in [1, 2], u = 0.5 at about the bin's middle; u = 0 maps to
        // bins[0] (the first bin's cdf step is below nerf-pytorch's 1e-5 floor).
        let mut out = vec![];
        sample_pdf::<ChaCha8Rng>(&[0.0, 1.0, 2.0], &[0.0, 1.0], 3, None, &mut out);
        assert_eq!(out[0], 0.0, "{out:?}");
        assert!(out[1..].iter().all(|&t| (0.99..=2.0).contains(&t)), "{out:?}");
        assert!((out[1] - 1.5).abs() < 1e-3, "{out:?}");
        // Uniform weights: the inverse CDF is the identity map on [0, 2].
        out.clear();
        sample_pdf::<ChaCha8Rng>(&[0.0, 1.0, 2.0], &[1.0, 1.0], 5, None, &mut out);
        for (i, t) in out.iter().enumerate() {
            assert!((t - 0.5 * i as f32).abs() < 1e-5, "{out:?}");
        }
    }

    #[test]
    fn fine_depths_sorted_and_count() {
        let z = coarse_depths::<ChaCha8Rng>(2, 8, 2.0, 6.0, None);
        let w = vec![0.1; 16];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let f = fine_depths(&z, &w, 8, 16, Some(&mut rng));
        assert_eq!(f.len(), 2 * 24);
        for r in f.chunks(24) {
            assert!(r.windows(2).all(|p| p[0] <= p[1]));
            assert!(r.iter().all(|&t| (2.0..=6.0).contains(&t)));
        }
    }
}
