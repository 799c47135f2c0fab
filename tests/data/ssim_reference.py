#!/usr/bin/env python3
"""Reference SSIM values for nerf::metrics::ssim (nerf/src/metrics.rs, test
`ssim_matches_independent_reference_values`).

Run: python3 tests/data/ssim_reference.py   (needs numpy; scikit-image, if installed, is
used as a second, independent implementation and must agree).

The images are defined by exact arithmetic (a splitmix64 hash, sums and products of
dyadic rationals), so the Rust test builds the same f32 pixels bit for bit. SSIM here is
Wang et al. 2004 as JaxNeRF's `compute_ssim` computes it: an 11-tap Gaussian window with
sigma 1.5 (separable, normalised), K1 = 0.01, K2 = 0.03, data range 1, the mean over the
"valid" region (where the window lies inside the image), per channel, then averaged over
the channels.
"""

import numpy as np

MASK = (1 << 64) - 1


def splitmix(x: int) -> int:
    z = (x + 0x9E3779B97F4A7C15) & MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def uniform(seed: int, n: int) -> np.ndarray:
    """n values in [0, 1): the top 24 bits of splitmix(seed * 2^32 + i), / 2^24 (exact in f32)."""
    return np.array([(splitmix((seed << 32) + i) >> 40) / 16777216.0 for i in range(n)])


def images(w: int, h: int):
    """(name, a, b) pairs of (h, w, 3) float32 images."""
    n = w * h * 3
    noise = (0.25 + 0.5 * uniform(1, n)).reshape(h, w, 3)
    degraded = np.clip(noise + 0.25 * (uniform(2, n).reshape(h, w, 3) - 0.5), 0.0, 1.0)
    r, c = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    checker = (((r // 4 + c // 4) % 2) * 0.625 + 0.125)[..., None] + 0.0625 * uniform(3, n).reshape(h, w, 3)
    # The checker moved right by 1 pixel (the first column repeats).
    shifted = np.concatenate([checker[:, :1], checker[:, :-1]], axis=1)
    # Contrast halved around 0.5: luminance and structure kept, contrast lost.
    flat = 0.5 + 0.5 * (checker - 0.5)
    # Dark: means near 0, where C1 = (K1 L)^2 weighs in the luminance term.
    dark = 0.03125 * uniform(4, n).reshape(h, w, 3)
    dark_degraded = dark + 0.015625 * uniform(5, n).reshape(h, w, 3)
    return [
        ("noise vs noise + noise", noise, degraded),
        ("dark noise vs dark noise + noise", dark, dark_degraded),
        ("checker vs checker shifted 1 px", checker, shifted),
        ("checker vs half contrast", checker, flat),
    ]


def gaussian(size: int = 11, sigma: float = 1.5) -> np.ndarray:
    half = (size - 1) / 2
    g = np.exp(-((np.arange(size) - half) ** 2) / (2 * sigma * sigma))
    return g / g.sum()


def filt_valid(x: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Separable correlation of a (h, w) image with g along rows then columns, valid region."""
    k = len(g)
    h, w = x.shape
    rows = np.stack([x[:, j : j + k] @ g for j in range(w - k + 1)], axis=1)
    return np.stack([g @ rows[i : i + k, :] for i in range(h - k + 1)], axis=0)


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    g = gaussian()
    c1, c2 = 0.01**2, 0.03**2
    per_channel = []
    for ch in range(3):
        x, y = a[..., ch].astype(np.float64), b[..., ch].astype(np.float64)
        mx, my = filt_valid(x, g), filt_valid(y, g)
        sxx = filt_valid(x * x, g) - mx * mx
        syy = filt_valid(y * y, g) - my * my
        sxy = filt_valid(x * y, g) - mx * my
        s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
        per_channel.append(s.mean())
    return float(np.mean(per_channel))


def main() -> None:
    try:
        from skimage.metrics import structural_similarity
    except ImportError:
        structural_similarity = None
    for w, h in [(23, 17), (32, 32)]:
        for name, a, b in images(w, h):
            a, b = a.astype(np.float32), b.astype(np.float32)
            v = ssim(a, b)
            line = f"{w}x{h} {name}: {v:.9f}"
            if structural_similarity is not None:
                # Gaussian weights, sigma 1.5 (an 11-tap window at skimage's truncate 3.5),
                # population covariance: the same definition, padded and cropped to the same
                # valid region.
                sk = structural_similarity(
                    a.astype(np.float64), b.astype(np.float64), channel_axis=2, data_range=1.0,
                    gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                )
                assert abs(sk - v) < 1e-9, (name, sk, v)
                line += f"  (scikit-image: {sk:.9f})"
            print(line)


if __name__ == "__main__":
    main()
