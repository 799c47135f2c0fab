"""Where a render's squared error lies on a textured object: within 2 pixels of the ground
truth's silhouette, within 1 pixel of a colour edge of the texture inside it, the flat rest
of the object, or the background.

usage: python texture_error.py GT_RGBA.png RENDER.png [RENDER.png ...]   (needs numpy, Pillow)

A texture edge is an interior pixel whose colour differs from a 4-neighbour's by more than
0.1 (of the 0-1 range) in some channel (both sides of a jump count).
"""
import sys

import numpy as np
from PIL import Image


def ring(mask, r):
    """Pixels within `r` (Chebyshev) of a change of `mask`."""
    out = np.zeros_like(mask)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(mask, dy, 0), dx, 1) != mask
    return out


a = np.asarray(Image.open(sys.argv[1]).convert("RGBA")).astype(float) / 255
gt = a[..., :3] * a[..., 3:] + (1 - a[..., 3:])
inside = a[..., 3] > 0.5
silhouette = ring(inside, 2)
jump = np.zeros_like(inside)
for axis in (0, 1):
    d = np.abs(np.diff(gt, axis=axis)).max(-1) > 0.1
    pad = [(0, 0), (0, 0)]
    pad[axis] = (0, 1)
    jump |= np.pad(d, pad)
    pad[axis] = (1, 0)
    jump |= np.pad(d, pad)
texture = jump & inside & ~silhouette
flat = inside & ~silhouette & ~texture
background = ~inside & ~silhouette
bands = [("silhouette", silhouette), ("texture edges", texture), ("flat interior", flat), ("background", background)]
print("ground truth: " + ", ".join(f"{n} {100 * m.mean():.1f}%" for n, m in bands) + " of pixels")


def psnr(se):
    return -10 * np.log10(max(se.mean(), 1e-12)) if se.size else float("nan")


for path in sys.argv[2:]:
    r = np.asarray(Image.open(path).convert("RGB")).astype(float) / 255
    se = ((r - gt) ** 2).mean(-1)
    parts = ", ".join(f"{n} {100 * se[m].sum() / se.sum():.1f}% ({psnr(se[m]):.2f} dB)" for n, m in bands)
    print(f"{path}: PSNR {psnr(se):.2f} dB; share of the squared error (and PSNR) by band: {parts}")
