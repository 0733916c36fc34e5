"""A lamp's intensity from the light it casts on the floor.

A lamp clips in every frame, and no inverse tone mapper expands a 0.005 sr blob to the ~100× the
clip level a bulb has, so the probe HDR holds a fraction of its energy. The floor it lights does
not clip: a Lambertian floor of albedo ρ below a point light of radiant intensity ``I`` at ``P``
has radiance

    L(x) = ρ/π · (E_amb + I · g(x)),    g(x) = cos θ / r² = (P_y − y_floor) / |P − x|³,

so over the floor seen from a probe, L is a straight line in g whose slope over intercept,
β/α = I / E_amb, does not depend on ρ (nor, per channel, on the floor's colour). ``E_amb``, what
the floor receives from everything else, is the probe's upper-hemisphere irradiance with the lamp
cut out. The line is fitted to the medians of L in bins of g (furniture, shadows and texture are
outliers there) and only trusted when g spans a useful range and the fit explains the bins.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.geometry import pixel_grid_bearings

from .key_light import LUMA
from .sh import solid_angles

MIN_DEPRESSION_DEG = 15.0     # floor pixels at least this far below the horizon (grazing ones blur)
NADIR_MARGIN_DEG = 5.0        # beyond the filled tripod hole
MAX_REACH = 2.0               # floor points within this many camera heights (horizontally)
LAMP_CUT_DEG = 6.0            # the lamp's clipped blob and its bloom, left out of E_amb
BINS = 16
MIN_PIXELS_PER_BIN = 30
MIN_G_SPREAD = 1.5            # the floor must see g vary by this factor
MIN_INLIERS = 0.5             # share of the bins within INLIER_TOLERANCE of the line
INLIER_TOLERANCE = 0.1        # of the median floor level
MIN_CHANNEL_SHARE = 0.3       # a channel's floor level, relative to luminance, to fit it alone
MAX_CLIP_LEVEL = 0.9          # floor pixels this bright may be clipped (map units of the LDR)


@dataclass
class FloorFit:
    """What one probe's floor says about a lamp (RGB, map units)."""

    radiant_intensity: np.ndarray    # I: irradiance I / d² at distance d (SfM units)
    ambient: np.ndarray              # E_amb, the floor's irradiance from everything but the lamp
    ratio: np.ndarray                # β/α = I / E_amb per channel
    inliers: float                   # share of the g bins on the luminance line
    pixels: int
    g_spread: float


def _binned_line(g: np.ndarray, val: np.ndarray, edges: np.ndarray) -> tuple[float, float, float] | None:
    """(intercept α, slope β, inlier share) of a Theil–Sen line through the per-bin medians of
    ``val`` over ``g``: walls beyond the floor's edge and furniture bend a few bins, not the line."""
    from scipy.stats import theilslopes

    which = np.digitize(g, edges[1:-1])
    gs, vs = [], []
    for b in range(len(edges) - 1):
        sel = which == b
        if sel.sum() >= MIN_PIXELS_PER_BIN:
            gs.append(np.median(g[sel]))
            vs.append(np.median(val[sel]))
    if len(gs) < 4:
        return None
    gs, vs = np.asarray(gs), np.asarray(vs)
    slope, intercept, _, _ = theilslopes(vs, gs)
    resid = np.abs(vs - (intercept + slope * gs))
    share = float(np.mean(resid <= INLIER_TOLERANCE * max(float(np.median(vs)), 1e-12)))
    return float(intercept), float(slope), share


def fit_floor_falloff(hdr: np.ndarray, probe_position, lamp_position, floor_y: float,
                      nadir_mask_deg: float = 20.0) -> FloorFit | None:
    """The lamp's radiant intensity from one world-aligned (levelled, y up) probe map, or None
    when the floor seen from the probe does not show the lamp's falloff clearly enough."""
    lin = np.asarray(hdr, np.float64)[..., :3]
    h, w = lin.shape[:2]
    c = np.asarray(probe_position, np.float64).reshape(3)
    p = np.asarray(lamp_position, np.float64).reshape(3)
    height = float(c[1] - floor_y)
    lamp_height = float(p[1] - floor_y)
    if not (np.isfinite(height) and np.isfinite(lamp_height)) or height <= 0 or lamp_height <= 0:
        return None
    d = pixel_grid_bearings(w, h)
    omega = np.broadcast_to(solid_angles(w, h)[:, None], (h, w))
    down = (d[..., 1] < -np.sin(np.deg2rad(MIN_DEPRESSION_DEG))) & (
        d[..., 1] > -np.cos(np.deg2rad(nadir_mask_deg + NADIR_MARGIN_DEG)))
    t = np.where(down, height / np.maximum(-d[..., 1], 1e-9), 0.0)
    x = c + t[..., None] * d
    reach = np.hypot(x[..., 0] - c[0], x[..., 2] - c[2]) <= MAX_REACH * height
    val = lin[down & reach]
    xs = x[down & reach]
    keep = val.max(axis=1) < MAX_CLIP_LEVEL
    val, xs = val[keep], xs[keep]
    if len(val) < BINS * MIN_PIXELS_PER_BIN:
        return None
    r = np.linalg.norm(p[None, :] - xs, axis=1)
    g = lamp_height / np.maximum(r, 1e-9) ** 3
    lo, hi = np.percentile(g, [2, 98])
    if not (lo > 0 and hi / lo >= MIN_G_SPREAD):
        return None
    edges = np.quantile(g, np.linspace(0, 1, BINS + 1))
    lum = _binned_line(g, val @ LUMA, edges)
    if lum is None or lum[0] <= 0 or lum[1] <= 0 or lum[2] < MIN_INLIERS:
        return None
    # per channel the floor's colour cancels, but a channel the floor barely reflects is noise:
    # there the lamp is taken as coloured like the luminance ratio
    ratio = np.full(3, lum[1] / lum[0])
    for ch in range(3):
        fit = _binned_line(g, val[:, ch], edges)
        if fit is not None and fit[0] >= MIN_CHANNEL_SHARE * lum[0] and fit[1] > 0 and fit[2] >= MIN_INLIERS:
            ratio[ch] = fit[1] / fit[0]
    # E_amb: the probe's upper-hemisphere irradiance with the lamp (and its bloom) cut out
    to_lamp = (p - c) / np.linalg.norm(p - c)
    upper = (d[..., 1] > 0) & (d @ to_lamp < np.cos(np.deg2rad(LAMP_CUT_DEG)))
    ambient = np.einsum("n,nc->c", (omega * np.maximum(d[..., 1], 0.0))[upper], lin[upper])
    if not np.all(np.isfinite(ambient)) or np.any(ambient <= 0):
        return None
    return FloorFit(radiant_intensity=ratio * ambient, ambient=ambient, ratio=ratio, inliers=lum[2],
                    pixels=int(len(val)), g_spread=float(hi / lo))


__all__ = ["FloorFit", "fit_floor_falloff"]
