"""Classical inverse tone mapping: linearise, then expand saturated blobs (light sources, the sun).

1. ``lin = srgb_eotf(code / 255)`` — the camera response is taken as sRGB (``gamma=`` gives a pure
   power law instead).
2. Saturated pixels: largest channel ≥ 250. Each 8-connected blob ``b`` of them, of solid angle
   ``Ω_b`` (sr), is given a mean radiance of ``R(Ω_b) = clip(a · Ω_b^(−k), 1, R_MAX)`` times its
   clipped value — small blobs are bright, compact sources (the sun, lamps), large ones are sky or
   windows barely over the clip level (the fitted ``a``, ``k`` are below).
3. Inside a blob the extra energy follows ``w = (0.25 + 0.75 · white) · (dt / max dt)^p``: ``dt`` is the
   distance transform to the blob's edge (a smooth boost peaked at the centre, as in Rempel et al.'s
   brightness-enhancement function), ``white`` is 1 where all three channels clip (sources clip
   white; sky often clips in one channel). ``lin · (1 + A_b · w)`` with ``A_b`` chosen so that
   ``Σ_b lin · (1 + A_b w) dω = R(Ω_b) · Σ_b lin dω`` exactly.
4. The soft saturation mask (``features.soft_mask``) blends the boost in from code 230, so there is no
   step at the blob edge; unsaturated pixels are exactly inverse sRGB.

Calibration: ``a``, ``k``, ``p`` by a small grid search of the median diffuse si-RMSE + shadow-share
error on the *training* maps of tools/train_itm.py (sRGB, median luminance → 0.18) — never on the
held-out maps. It is monotone in the input code within a blob and always finite.
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.geometry import row_solid_angles

from .features import linearise, soft_mask, white_mask

SAT_CODE = 250
# calibrated on the training maps (see the module doc; /tools/train_itm.py HOLDOUT excluded)
BLOB_A = 8.0          # R(Ω) = A · Ω^(−K): 1 sr → 8× the clip level (grid: 4–64)
BLOB_K = 0.25         # grid: 0.25–1.0
BLOB_P = 2.0          # grid: 1, 2; training-map medians: diffuse 0.355, shadow share 0.141
R_MAX = 2.0e4


def inverse_gamma(ldr: np.ndarray, gamma: float | None = None) -> np.ndarray:
    """Linear [0, 1] radiance: inverse sRGB (default) or ``(code/255)^gamma``."""
    if gamma is None:
        return linearise(ldr)
    return np.power(np.asarray(ldr, np.float32) / 255.0, np.float32(gamma))


def classical_itm(ldr: np.ndarray, a: float = BLOB_A, k: float = BLOB_K, p: float = BLOB_P,
                  gamma: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8 sRGB LDR → (H, W, 3) float32 linear HDR (clip level = 1)."""
    import cv2

    ldr = np.asarray(ldr, np.uint8)
    lin = inverse_gamma(ldr, gamma)
    h, w = ldr.shape[:2]
    sat = (ldr.max(axis=-1) >= SAT_CODE).astype(np.uint8)
    if not sat.any():
        return lin
    # wrap the seam: label a padded strip so blobs crossing u = 0 are one blob
    pad = min(w, 32)
    sat_p = np.concatenate([sat, sat[:, :pad]], axis=1)
    n, lab_p = cv2.connectedComponents(sat_p, connectivity=8)
    # merge labels of the padded copy into the originals
    lab = lab_p[:, :w].copy()
    right = lab_p[:, w:w + pad]
    left = lab_p[:, :pad]
    parent = np.arange(n)

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a_, b_ in set(zip(left[right > 0].tolist(), right[right > 0].tolist())):
        ra, rb = find(a_), find(b_)
        if ra != rb:
            parent[rb] = ra
    roots = np.array([find(i) for i in range(n)])
    lab = roots[lab]
    # blob-edge distance, seam-aware (pad both sides), in pixels
    wide = np.concatenate([sat[:, -pad:], sat, sat[:, :pad]], axis=1)
    dt = cv2.distanceTransform(wide, cv2.DIST_L2, 5)[:, pad:pad + w]
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    white = white_mask(ldr)
    soft = soft_mask(ldr)
    lum = lin.mean(axis=-1)
    flat = lab.ravel()
    ids = np.unique(flat[flat > 0])
    if len(ids) == 0:
        return lin
    om = np.bincount(flat, weights=sa.ravel(), minlength=n)
    dtmax = np.zeros(n)
    np.maximum.at(dtmax, flat, dt.ravel())
    shape = (0.25 + 0.75 * white) * np.power(dt / np.maximum(dtmax[lab], 1e-6), p) * soft
    shape = np.where(lab > 0, shape, 0.0)
    e_lin = np.bincount(flat, weights=(lum * sa).ravel(), minlength=n)
    e_shape = np.bincount(flat, weights=(lum * shape * sa).ravel(), minlength=n)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.clip(a * np.power(np.maximum(om, 1e-12), -k), 1.0, R_MAX)
        amp = np.where(e_shape > 0, (ratio - 1.0) * e_lin / e_shape, 0.0)
    amp[0] = 0.0
    amp = np.nan_to_num(amp, nan=0.0, posinf=0.0, neginf=0.0)
    gain = 1.0 + amp[lab] * shape
    out = lin * gain[..., None].astype(np.float32)
    return np.ascontiguousarray(np.nan_to_num(out, nan=0.0, posinf=0.0), dtype=np.float32)
