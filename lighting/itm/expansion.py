"""The ``regions`` inverse tone mapper: the inverse camera response everywhere, and in each clipped
region the energy that region is likely to hide, decided by what the region is.

1. ``lin = srgb_eotf(code / 255)`` — the inverse camera response. Every pixel whose channels are
   all below the clip (``regions.CLIP_CODE``) keeps exactly this value: no expansion where the
   LDR does not clip (a frame without clipping comes back as its inverse response).
2. Each clipped region b (regions.py: 8-connected on the sphere) gets a mean radiance of ``R_b``
   times its clipped value, one rule for every region:

       log R_b = max(0, a + k · log(1 sr / Ω_b) − β · (1 − white_b) + g · log(δ_b / 1°))

   ``Ω_b`` its solid angle, ``white_b`` the share of it clipping in every channel and ``δ_b`` its
   depth (the largest angle from an unclipped pixel: how far the glare reaches — g > 0 is the
   glare-size model of a source's energy, measured and not kept: g = 0 below). A compact
   source (a lamp, the sun's glare: small, white) hides far more than its clip level; a broad
   bright sky or wall (large, often clipping in one channel) barely more — the same law decides
   both, so there is no separate sun or lamp case. Then, so that a wide clipped sky cannot be
   boosted as if it hid a sun, all regions together carry at most ``Γ`` times the energy of the
   unclipped pixels (an energy balance: what the light sources give, the scene reflects back in
   part; on the benchmark's real maps the clipped part holds 1–5× the rest's energy, median
   ≈ 2.5, a studio lit by one softbox far more); over the cap every region's excess is scaled
   down alike.
3. Inside a region the excess follows ``(δ / δ_max) · exp(−(δ_max − δ) / τ)`` — ``δ`` the angle
   to the nearest unclipped pixel: zero at the rim (a smooth ramp out of the unclipped
   surroundings, no step), largest where the region is deepest. ``τ`` is the angular size of a
   light source: a region shallower than τ (a lamp, a window) is the source itself and is lifted
   almost evenly; a deeper one (the glare around the sun, a bright sky holding it) keeps its
   excess within about τ of its deepest point, where the source is. (``per_channel``: only the
   channels that clip are expanded — measured, and not kept: it turns a wrongly sized boost into
   a wrong colour.)

4. The glare model (``p`` > 0): a compact source's energy extrapolated from the unclipped ring
   around it (regions.glare_fit): a profile ``L(θ) = C · max(θ, θ_c)^−p`` about the region's
   centre through the ring's mean (log θ, log Y), integrated over the region's equivalent disk
   (radius √(Ω/π)) gives ``R_fit``; the fit's R² ``q`` decides how much it counts —
   ``log R_b = (1 − q) · log R_rule + q · log R_fit`` — and shapes the excess the same way,
   ``(1 − q) · ramp + q · L/L(0)``, so a source in its own radial glare gets its energy at the
   fitted centre and a broad sky or wall (no radial falloff, q ≈ 0) keeps the rule. Measured
   leave-one-map-out and not kept (bench/results/itm_loo.md, "The glare model"): chosen in 0 of
   15 folds; p = 0 below. On the few sources with a radial ring (q > 0.3) it is nearer the
   truth than the size rule, but there the energy cap binds, and most suns of the real maps
   lie in broad clipped skies whose ring is not radial (q < 0.2).

``a, k, β, Γ, τ`` (and ``g``, ``per_channel``, ``p``, ``θ_c``) are chosen by leave-one-map-out
over the real HDR maps (bench/itm_loo.py: each map scored with the values chosen on the others);
the defaults are the choice on all of them (bench/results/itm_loo.md, 2026-12-17: a = 3.5,
k = 0.25, β = 4, Γ = 3, τ = ∞ — an even linear ramp from the rim; g = 0; one gain for all
channels; p = 0, no glare model). Output: linear
float32, clip level 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import row_solid_angles

from .features import linearise
from .regions import CLIP_CODE, ClippedRegions, find_regions, glare_fit

MAX_LOG_RATIO = 12.0          # R ≤ e^12 ≈ 1.6e5: finite whatever the region


@dataclass(frozen=True)
class ExpansionParams:
    log_ratio: float = 3.5        # a: log R of a white region of 1 sr
    size_exponent: float = 0.25   # k: R ∝ Ω^−k
    colour_weight: float = 4.0    # β: log R lower by β for a region that clips in one channel only
    energy_cap: float = 3.0       # Γ: clipped energy ≤ Γ × the unclipped pixels' (inf: no cap)
    source_deg: float = float("inf")   # τ: the excess within about τ of a region's deepest point
    glare_exponent: float = 0.0   # g: log R higher by g · log(depth_max / 1°)
    per_channel: bool = False     # True: only the clipped channels are expanded
    glare_slope: float = 0.0      # p: the glare profile's fall-off θ^−p (0: no glare model)
    core_deg: float = 0.27        # θ_c: the profile is flat inside θ_c (the sun's radius)

    def to_dict(self) -> dict:
        cap = self.energy_cap if np.isfinite(self.energy_cap) else None      # None: no cap
        return {"a": self.log_ratio, "k": self.size_exponent, "beta": self.colour_weight,
                "gamma_cap": cap, "tau_deg": self.source_deg if np.isfinite(self.source_deg) else None,
                "g": self.glare_exponent,
                "per_channel": self.per_channel, "p": self.glare_slope, "core_deg": self.core_deg}


DEFAULT_PARAMS = ExpansionParams()


def region_ratios(regions: ClippedRegions, unclipped_energy: float,
                  params: ExpansionParams = DEFAULT_PARAMS) -> np.ndarray:
    """(n + 1,) R_b ≥ 1 of every region (index 0, the unclipped pixels: 1)."""
    om = np.maximum(regions.omega, 1e-12)
    log_r = (params.log_ratio + params.size_exponent * np.log(1.0 / om)
             - params.colour_weight * (1.0 - regions.white)
             + params.glare_exponent * np.log(np.maximum(regions.depth_max, 1e-9) / np.deg2rad(1.0)))
    log_r = np.clip(log_r, 0.0, MAX_LOG_RATIO)
    if params.glare_slope > 0 and regions.ring_q is not None:
        q = regions.ring_q
        log_r = (1.0 - q) * log_r + q * np.clip(np.log(glare_ratio(regions, params)), 0.0, MAX_LOG_RATIO)
    ratio = np.exp(log_r)
    ratio[0] = 1.0
    energy = regions.clip_energy.copy()
    energy[0] = 0.0
    excess = float(((ratio - 1.0) * energy).sum())
    cap = max(0.0, params.energy_cap * unclipped_energy - float(energy.sum()))
    if excess > cap and excess > 0.0:
        ratio = 1.0 + (ratio - 1.0) * (cap / excess)
    return ratio


def glare_ratio(regions: ClippedRegions, params: ExpansionParams) -> np.ndarray:
    """(n + 1,) R_fit ≥ 1: ∫ C · max(θ, θ_c)^−p dω over each region's equivalent disk (flat-sky
    approximation) over its clipped energy, C through the ring's mean (regions.glare_fit)."""
    p, tc = params.glare_slope, np.deg2rad(params.core_deg)
    c = np.exp(np.minimum(regions.ring_y + p * regions.ring_x, 50.0))
    r0 = np.maximum(np.sqrt(np.maximum(regions.omega, 0.0) / np.pi), tc)
    if abs(p - 2.0) < 1e-9:
        outer = 2.0 * np.pi * np.log(r0 / tc)
    else:
        outer = 2.0 * np.pi * (r0 ** (2.0 - p) - tc ** (2.0 - p)) / (2.0 - p)
    energy = c * (outer + np.pi * tc ** (2.0 - p))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(regions.clip_energy > 0, energy / regions.clip_energy, 1.0)
    return np.maximum(np.nan_to_num(ratio, nan=1.0, posinf=np.exp(MAX_LOG_RATIO)), 1.0)


def glare_shape(regions: ClippedRegions, params: ExpansionParams) -> np.ndarray:
    """(H, W) the glare profile ``max(θ, θ_c)^−p / θ_c^−p`` about each region's centre (0 outside)."""
    from panocomp.engine.geometry import pixel_grid_bearings

    h, w = regions.labels.shape
    inside = regions.labels > 0
    dirs = pixel_grid_bearings(w, h)[inside]
    th = np.arccos(np.clip(np.einsum("ij,ij->i", dirs, regions.centre[regions.labels[inside]]), -1.0, 1.0))
    tc = np.deg2rad(params.core_deg)
    out = np.zeros((h, w))
    out[inside] = (np.maximum(th, tc) / tc) ** (-params.glare_slope)
    return out


def expansion_terms(ldr: np.ndarray, params: ExpansionParams = DEFAULT_PARAMS,
                    regions: ClippedRegions | None = None):
    """What the expansion is made of: (lin, regions, per-pixel weight ``shape · r_c`` (H, W, 3),
    per-region normaliser ``S_b = Σ Y(lin · weight) dω``, unclipped energy). The map is then
    ``lin · (1 + A_b · weight)`` with ``A_b = (R_b − 1) · E_b / S_b`` (bench/itm_loo.py builds its
    fast evaluator from the same terms; ``regions``: the frame's, when already found)."""
    ldr = np.asarray(ldr, np.uint8)
    lin = linearise(ldr).astype(np.float64)
    h, w = ldr.shape[:2]
    if regions is None:
        regions = find_regions(ldr, lin, glare=params.glare_slope > 0)
    elif params.glare_slope > 0 and regions.ring_q is None:
        regions = glare_fit(regions, lin)
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    y = lin @ LUMA
    unclipped = float((y * sa).sum() - regions.clip_energy[1:].sum())
    inside = regions.labels > 0
    dmax = np.maximum(regions.depth_max[regions.labels], 1e-12)
    shape = regions.depth / dmax
    if np.isfinite(params.source_deg):
        shape = shape * np.exp(-(dmax - regions.depth) / np.deg2rad(params.source_deg))
    shape = np.where(inside, shape, 0.0)
    if params.glare_slope > 0 and regions.ring_q is not None:
        q = regions.ring_q[regions.labels]
        shape = np.where(inside, (1.0 - q) * shape + q * glare_shape(regions, params), 0.0)
    if params.per_channel:
        chan = (ldr >= CLIP_CODE).astype(np.float64)
    else:
        chan = np.ones(ldr.shape, np.float64)
    weight = shape[..., None] * chan
    norm = np.bincount(regions.labels.ravel(), ((lin * weight) @ LUMA * sa).ravel(), regions.n + 1)
    return lin, regions, weight, norm, unclipped


def expand_regions(ldr: np.ndarray, params: ExpansionParams = DEFAULT_PARAMS) -> np.ndarray:
    """(H, W, 3) uint8 sRGB → (H, W, 3) float32 linear HDR (clip level 1)."""
    ldr = np.asarray(ldr, np.uint8)
    if not (ldr.max(axis=-1) >= CLIP_CODE).any():
        return linearise(ldr)
    lin, regions, weight, norm, unclipped = expansion_terms(ldr, params)
    ratio = region_ratios(regions, unclipped, params)
    with np.errstate(divide="ignore", invalid="ignore"):
        amp = np.where(norm > 0, (ratio - 1.0) * regions.clip_energy / norm, 0.0)
    amp[0] = 0.0
    amp = np.nan_to_num(amp, nan=0.0, posinf=0.0, neginf=0.0)
    out = lin * (1.0 + amp[regions.labels][..., None] * weight)
    return np.ascontiguousarray(np.nan_to_num(out, nan=0.0, posinf=0.0), dtype=np.float32)
