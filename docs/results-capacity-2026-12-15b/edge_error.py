"""Where a render's squared error lies: within 2 pixels of the ground truth's silhouette
(alpha > 0.5 against its neighbours), the object's interior, or the background.

usage: python edge_error.py GT_RGBA.png RENDER.png [RENDER.png ...]   (needs numpy, Pillow)
"""
import sys

import numpy as np
from PIL import Image

a = np.asarray(Image.open(sys.argv[1]).convert("RGBA")).astype(float) / 255
gt = a[..., :3] * a[..., 3:] + (1 - a[..., 3:])
inside = a[..., 3] > 0.5
edge = np.zeros_like(inside)
for dy in range(-2, 3):
    for dx in range(-2, 3):
        edge |= np.roll(np.roll(inside, dy, 0), dx, 1) != inside
partial = ((a[..., 3] > 0) & (a[..., 3] < 1)).mean()
print(f"ground truth: {100 * partial:.1f}% of pixels partly covered; edge band {100 * edge.mean():.1f}% of pixels")


def psnr(se):
    return -10 * np.log10(max(se.mean(), 1e-12))


for path in sys.argv[2:]:
    r = np.asarray(Image.open(path).convert("RGB")).astype(float) / 255
    se = ((r - gt) ** 2).mean(-1)
    print(
        f"{path}: PSNR {psnr(se):.2f} dB; edge band holds {100 * se[edge].sum() / se.sum():.1f}% of the squared error;"
        f" PSNR interior {psnr(se[inside & ~edge]):.2f}, edge band {psnr(se[edge]):.2f}, background {psnr(se[~inside & ~edge]):.2f} dB"
    )
