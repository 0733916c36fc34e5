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
Several lamps lighting the same floor are fitted together, L = α + Σ β_k g_k, each lamp's line
fitted to what the others leave, round after round (backfitting): fitted alone, a lamp would take
the other's light for ambient.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles


MIN_DEPRESSION_DEG = 15.0     # floor pixels at least this far below the horizon (grazing ones blur)
NADIR_MARGIN_DEG = 5.0        # beyond the filled tripod hole
MAX_REACH = 2.0               # floor points within this many camera heights (horizontally)
LAMP_CUT_DEG = 6.0            # the lamp's clipped blob and its bloom, left out of E_amb
BINS = 16
BACKFIT_ROUNDS = 4           # several lamps on one floor: rounds of fitting each to the others' rest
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


def _backfit(gs: list[np.ndarray], y: np.ndarray, edges: list[np.ndarray], rounds: int):
    """Per lamp (α, β, inlier share) of y = α + Σ β_k g_k: each lamp's line is fitted to what
    the others leave (backfitting an additive model); None for a lamp whose line fails."""
    slopes = np.zeros(len(gs))
    fits: list[tuple[float, float, float] | None] = [None] * len(gs)
    for _ in range(rounds):
        for k, g in enumerate(gs):
            others = sum(slopes[j] * gs[j] for j in range(len(gs)) if j != k) if len(gs) > 1 else 0.0
            fits[k] = _binned_line(g, y - others, edges[k])
            slopes[k] = fits[k][1] if fits[k] is not None and fits[k][1] > 0 else 0.0
    return fits


def upward_irradiance(hdr: np.ndarray, cut_directions=(), cut_deg: float = LAMP_CUT_DEG) -> np.ndarray | None:
    """RGB irradiance on an upward-facing surface from a world-aligned map's upper hemisphere,
    with cones of ``cut_deg`` around ``cut_directions`` left out; None if not positive."""
    lin = np.asarray(hdr, np.float64)[..., :3]
    h, w = lin.shape[:2]
    d = pixel_grid_bearings(w, h)
    upper = d[..., 1] > 0
    for u in cut_directions:
        upper &= d @ np.asarray(u, np.float64) < np.cos(np.deg2rad(cut_deg))
    weight = np.maximum(d[..., 1], 0.0) * row_solid_angles(w, h)[:, None]
    e = np.einsum("n,nc->c", weight[upper], lin[upper])
    return e if np.all(np.isfinite(e)) and np.all(e > 0) else None


def fit_lamps_on_floor(hdr: np.ndarray, probe_position, lamp_positions, floor_y: float,
                       nadir_mask_deg: float = 20.0) -> list[FloorFit | None]:
    """Each lamp's radiant intensity from one world-aligned (levelled, y up) probe map — None for
    a lamp whose falloff the floor seen from the probe does not show clearly enough. Lamps that
    light the same floor are fitted together (each one's line to what the others leave)."""
    lin = np.asarray(hdr, np.float64)[..., :3]
    h, w = lin.shape[:2]
    c = np.asarray(probe_position, np.float64).reshape(3)
    lamps = np.asarray(lamp_positions, np.float64).reshape(-1, 3)
    out: list[FloorFit | None] = [None] * len(lamps)
    height = float(c[1] - floor_y)
    if not np.isfinite(height) or height <= 0:
        return out
    d = pixel_grid_bearings(w, h)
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
        return out
    # the lamps the floor can tell anything about: above it, their g spanning a useful range
    usable, gs, spreads = [], [], []
    for k, p in enumerate(lamps):
        lamp_height = float(p[1] - floor_y)
        if not np.isfinite(lamp_height) or lamp_height <= 0:
            continue
        g = lamp_height / np.maximum(np.linalg.norm(p[None, :] - xs, axis=1), 1e-9) ** 3
        lo, hi = np.percentile(g, [2, 98])
        if lo > 0 and hi / lo >= MIN_G_SPREAD:
            usable.append(k)
            gs.append(g)
            spreads.append(float(hi / lo))
    if not usable:
        return out
    edges = [np.quantile(g, np.linspace(0, 1, BINS + 1)) for g in gs]
    # E_amb: the probe's upper-hemisphere irradiance with the lamps (and their bloom) cut out
    ambient = upward_irradiance(lin, [(p - c) / np.linalg.norm(p - c) for p in lamps])
    rounds = 1 if len(gs) == 1 else BACKFIT_ROUNDS
    lum = _backfit(gs, val @ LUMA, edges, rounds)
    chans = [_backfit(gs, val[:, ch], edges, rounds) for ch in range(3)]
    for i, k in enumerate(usable):
        fl = lum[i]
        if fl is None or fl[0] <= 0 or fl[1] <= 0 or fl[2] < MIN_INLIERS:
            continue
        # per channel the floor's colour cancels, but a channel the floor barely reflects is
        # noise: there the lamp is taken as coloured like the luminance ratio
        ratio = np.full(3, fl[1] / fl[0])
        for ch in range(3):
            fc = chans[ch][i]
            if fc is not None and fc[0] >= MIN_CHANNEL_SHARE * fl[0] and fc[1] > 0 and fc[2] >= MIN_INLIERS:
                ratio[ch] = fc[1] / fc[0]
        if ambient is None:
            continue
        out[k] = FloorFit(radiant_intensity=ratio * ambient, ambient=ambient, ratio=ratio, inliers=fl[2],
                          pixels=int(len(val)), g_spread=spreads[i])
    return out


def fit_floor_falloff(hdr: np.ndarray, probe_position, lamp_position, floor_y: float,
                      nadir_mask_deg: float = 20.0) -> FloorFit | None:
    """One lamp's radiant intensity from one probe map (:func:`fit_lamps_on_floor`)."""
    return fit_lamps_on_floor(hdr, probe_position, [lamp_position], floor_y, nadir_mask_deg)[0]


__all__ = ["FloorFit", "fit_floor_falloff", "fit_lamps_on_floor", "upward_irradiance"]
