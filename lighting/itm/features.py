"""Shared LDR preprocessing for every ITM method (the trainer imports this too, so the learned model
sees at run time exactly what it saw in training).

- ``linearise``: 8-bit sRGB codes → linear [0, 1] (the inverse sRGB EOTF, a 256-entry table).
- ``soft_mask``: how saturated a pixel is, from its largest channel code c:
  ``m = clip((c − 230) / 25, 0, 1)`` (0 below 230, 1 at 255), a smooth ramp as in Eilertsen et al.
- ``white_mask``: 1 where every channel is ≥ 250 (light sources and the sun clip white; sky often
  clips in one channel only).
- ``model_inputs``: the learned model's (1, 6, 64, 128) input: solid-angle-weighted area averages of
  linear RGB (encoded with a 1/2.2 power), of the soft and white masks, and sin(latitude).
- ``expand``: full-resolution HDR = linear + the extra energy of each low-resolution cell,
  ``m_low · (y − 1)`` (``y ≥ 1`` is the predicted radiance of the cell's saturated part in units of the
  clip level), spread smoothly over the cell's saturated pixels ∝ soft_mask. The spread keeps each
  cell's energy; a plain upsample of y does not (a barely saturated cell has a large y, and bilinear
  interpolation smears it onto its neighbours' saturated pixels). Unsaturated pixels keep their
  inverse-sRGB value.
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.colour import srgb_eotf
from panocomp.engine.geometry import row_solid_angles
from panocomp.lighting.hdr_metrics import downsample_env

MODEL_W, MODEL_H = 128, 64
N_IN = 6
SAT_LO, SAT_HI = 230.0, 255.0
WHITE_CODE = 250
MAX_LOG_GAIN = 16.0          # y ≤ e^16 ≈ 8.9e6 × the clip level: finite whatever the model says

_LUT = srgb_eotf(np.arange(256) / 255.0).astype(np.float32)


def linearise(ldr: np.ndarray) -> np.ndarray:
    return _LUT[np.asarray(ldr, np.uint8)]


def soft_mask(ldr: np.ndarray) -> np.ndarray:
    c = np.asarray(ldr, np.uint8).max(axis=-1).astype(np.float32)
    return np.clip((c - SAT_LO) / (SAT_HI - SAT_LO), 0.0, 1.0)


def white_mask(ldr: np.ndarray) -> np.ndarray:
    return (np.asarray(ldr, np.uint8).min(axis=-1) >= WHITE_CODE).astype(np.float32)


def _latitude_channel(h: int, w: int) -> np.ndarray:
    lat = 0.5 * np.pi - np.pi * (np.arange(h) + 0.5) / h
    return np.repeat(np.sin(lat)[:, None], w, axis=1).astype(np.float32)


def lowres_stack(ldr: np.ndarray, lin: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lin_low (h,w,3), m_low (h,w), white_low (h,w)) at the model resolution."""
    lin = linearise(ldr) if lin is None else lin
    m = soft_mask(ldr)
    wm = white_mask(ldr)
    stack = np.concatenate([lin, m[..., None], wm[..., None]], axis=-1)
    low = _downsample(stack)
    return low[..., :3], low[..., 3], low[..., 4]


def _downsample(img: np.ndarray) -> np.ndarray:
    out = []
    for k in range(0, img.shape[-1], 3):
        chunk = img[..., k:k + 3]
        pad = 3 - chunk.shape[-1]
        if pad:
            chunk = np.concatenate([chunk, np.zeros(chunk.shape[:2] + (pad,), np.float32)], axis=-1)
        out.append(downsample_env(chunk, MODEL_W)[..., :3 - pad])
    return np.concatenate(out, axis=-1)


def inputs_from_low(lin_low: np.ndarray, m_low: np.ndarray, white_low: np.ndarray) -> np.ndarray:
    """(6, h, w) float32 model input from the low-resolution stack."""
    enc = np.power(np.clip(lin_low, 0.0, 1.0), 1.0 / 2.2)
    lat = _latitude_channel(*m_low.shape)
    x = np.concatenate([enc.transpose(2, 0, 1), m_low[None], white_low[None], lat[None]], axis=0)
    return np.ascontiguousarray(x, dtype=np.float32)


SPREAD_ITERATIONS = 4        # smooth-and-renormalise rounds of ``expand``


def _cells_of_rows_cols(h: int, w: int, ch: int, cw: int) -> tuple[np.ndarray, np.ndarray]:
    """The model cell row of each pixel row and cell column of each pixel column (by floor)."""
    return np.minimum((np.arange(h) * ch) // h, ch - 1), np.minimum((np.arange(w) * cw) // w, cw - 1)


def _cell_sums(values: np.ndarray, h: int, w: int, ch: int, cw: int) -> np.ndarray:
    """(ch·cw, C) sums of (h·w, C) per-pixel values over the model cells."""
    c = values.shape[1]
    if h % ch == 0 and w % cw == 0:          # the usual case: whole blocks (an area resize is their mean)
        import cv2

        mean = cv2.resize(values.reshape(h, w, c).astype(np.float32), (cw, ch), interpolation=cv2.INTER_AREA)
        return mean.reshape(ch * cw, c).astype(np.float64) * ((h // ch) * (w // cw))
    rows, cols = _cells_of_rows_cols(h, w, ch, cw)
    cell = (rows[:, None] * cw + cols[None, :]).ravel()
    return np.stack([np.bincount(cell, values[:, k], ch * cw) for k in range(c)], axis=1)


def _per_pixel(cells: np.ndarray, h: int, w: int, ch: int, cw: int) -> np.ndarray:
    """(h·w, C): each pixel's cell value (the inverse of ``_cell_sums``' binning)."""
    rows, cols = _cells_of_rows_cols(h, w, ch, cw)
    return cells.reshape(ch, cw, -1)[rows[:, None], cols[None, :]].reshape(h * w, -1)


def expand(lin: np.ndarray, mask: np.ndarray, y_low: np.ndarray) -> np.ndarray:
    """lin + the cells' extra energy m_low · (y − 1), spread smoothly over their saturated pixels; ≥ 0."""
    import cv2

    h, w = lin.shape[:2]
    ch, cw = y_low.shape[:2]
    extra = np.clip(np.nan_to_num(np.asarray(y_low, np.float64) - 1.0, nan=0.0, posinf=0.0, neginf=0.0),
                    0.0, float(np.exp(MAX_LOG_GAIN)))
    if not mask.any() or not extra.any():
        return np.ascontiguousarray(lin, dtype=np.float32)
    c = extra.shape[-1]
    sa_m = (np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w)) * mask).reshape(-1, 1).astype(np.float32)
    # the energy each cell must receive: (y − 1) over its saturated solid angle
    target = extra.reshape(-1, c) * _cell_sums(sa_m, h, w, ch, cw)
    gain = extra
    for k in range(SPREAD_ITERATIONS + 1):
        up = np.maximum(cv2.resize(gain.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR), 0.0)
        up = up.reshape(-1, c)
        got = _cell_sums(sa_m * up, h, w, ch, cw)
        ratio = np.where(got > 0.0, target / np.where(got > 0.0, got, 1.0), 0.0)
        if k < SPREAD_ITERATIONS:       # smooth rounds, then one exact per-cell correction
            gain = gain * ratio.reshape(gain.shape)
    spread = mask.reshape(-1, 1) * up * _per_pixel(ratio, h, w, ch, cw)
    out = lin + spread.reshape(h, w, c).astype(np.float32)
    return np.ascontiguousarray(np.nan_to_num(out, nan=0.0, posinf=0.0), dtype=np.float32)
