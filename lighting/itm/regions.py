"""The clipped regions of an 8-bit equirect frame: how large and deep each is and what clips in it.

A region is an 8-connected set of clipped pixels (largest channel ≥ ``CLIP_CODE``), connected
across the seam and the poles (lighting.sphere). For each region:

- ``omega``: its solid angle (sr);
- ``depth`` per pixel: the angle (rad) to the nearest unclipped pixel, measured on the sphere
  (chord distances of unit bearings in a k-d tree of the region's rim, so the poles and the seam
  need no special case); ``depth_max`` its largest value;
- ``white``: the share of its solid angle where every channel clips (a source brighter than the
  clip in all channels — the sun, a lamp — rather than a coloured sky or wall over it in one);
- ``clip_energy``: ∫ Y dω of its inverse-response (clipped) luminance.

- the glare around it (``glare_fit``): the region's centre (its deepest pixel) and a line fitted
  to log Y against log θ on the unclipped ring ``δ_max < θ < RING_FACTOR · δ_max + RING_DEG``
  around that centre (solid-angle weighted): ``ring_x``, ``ring_y`` the ring's mean log θ and
  log Y (a profile ``C θ^−p`` of any fixed slope p passes through them), ``ring_q`` the fit's R²
  (0 where the ring does not fall off away from the centre): how radial the surroundings are —
  high for a compact source in its own glare, low for a broad sky or wall.

These are what the expansion (expansion.py) decides a region's radiance from. (The brightness of
the unclipped ring around a region, a sign of glare, was measured too while developing them: it
told the real maps' sources apart no better than size and colour, and was left out.) The depth of a frame
wider than ``WORK_WIDTH`` is measured on a copy that wide and resized back.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles

CLIP_CODE = 250
WHITE_CODE = 250
WORK_WIDTH = 1024
RING_FACTOR = 3.0            # the glare ring reaches RING_FACTOR · δ_max + RING_DEG from the centre
RING_DEG = 2.0
RING_MIN_PX = 8              # fewer unclipped ring pixels: no fit (ring_q = 0)
COARSE_WIDTH = 256           # the depth deeper than FINE_PX pixels of this grid comes from it
FINE_PX = 4


@dataclass
class ClippedRegions:
    labels: np.ndarray        # (H, W) int32, 0 = unclipped, 1..n
    depth: np.ndarray         # (H, W) float64 rad, 0 outside the regions
    omega: np.ndarray         # (n + 1,) sr; index 0 unused
    depth_max: np.ndarray     # (n + 1,) rad
    white: np.ndarray         # (n + 1,) share of the region's solid angle that clips in every channel
    clip_energy: np.ndarray   # (n + 1,) ∫ Y_lin dω over the region
    centre: np.ndarray | None = None   # (n + 1, 3) unit bearing of each region's deepest pixel
    ring_x: np.ndarray | None = None   # (n + 1,) mean log θ (rad) of the unclipped ring
    ring_y: np.ndarray | None = None   # (n + 1,) mean log Y there
    ring_q: np.ndarray | None = None   # (n + 1,) R² of log Y ~ log θ there, 0 without a falloff

    @property
    def n(self) -> int:
        return len(self.omega) - 1


def _rim_mask(mask: np.ndarray, radius: int) -> np.ndarray:
    from panocomp.lighting.sphere import dilate_seam

    return dilate_seam(mask, radius) & ~mask


def sphere_depth(clipped: np.ndarray) -> np.ndarray:
    """Angle (rad) from each clipped pixel to the nearest unclipped pixel centre, less half a pixel
    (an edge pixel's centre is half a pixel inside); 0 outside, π where everything clips. Exact
    within ``FINE_PX`` pixels of the rim (a k-d tree of the rim's bearings, searched no further),
    from a ``COARSE_WIDTH``-wide copy deeper in (so a sky of 10⁵ pixels costs no more than a lamp)."""
    import cv2

    h, w = clipped.shape
    out = np.zeros((h, w))
    if not clipped.any():
        return out
    if clipped.all():
        return np.full((h, w), np.pi)
    half_px = 0.5 * np.pi / h
    if w <= COARSE_WIDTH:
        return _tree_depth(clipped, np.inf)
    cw, ch = COARSE_WIDTH, max(2, int(round(COARSE_WIDTH * h / w)))
    # a coarse cell is clipped only where all of it is: its depth is then low by at most a cell
    small = cv2.resize(clipped.astype(np.float32), (cw, ch), interpolation=cv2.INTER_AREA) >= 1.0 - 1e-6
    coarse = _tree_depth(small, np.inf) if small.any() and not small.all() else np.full((ch, cw), np.pi * small)
    coarse = cv2.resize(coarse.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float64)
    bound = FINE_PX * np.pi / ch
    fine = _tree_depth(clipped, bound)
    deep = clipped & ~np.isfinite(fine)
    out = np.where(clipped, fine, 0.0)
    out[deep] = np.maximum(coarse[deep], bound - half_px)
    return out


def _tree_depth(clipped: np.ndarray, bound: float) -> np.ndarray:
    """:func:`sphere_depth` by a k-d tree of the rim, inf beyond ``bound`` rad."""
    from scipy.spatial import cKDTree

    h, w = clipped.shape
    rim = _rim_mask(clipped, 1)
    dirs = pixel_grid_bearings(w, h)
    tree = cKDTree(dirs[rim])
    ub = 2.0 * np.sin(min(bound, np.pi) / 2.0) if np.isfinite(bound) else np.inf
    chord, _ = tree.query(dirs[clipped], k=1, distance_upper_bound=ub)
    ang = np.where(np.isfinite(chord), 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)), np.inf)
    out = np.zeros((h, w))
    out[clipped] = np.maximum(ang - 0.5 * np.pi / h, 0.25 * np.pi / h)
    return out


def find_regions(ldr: np.ndarray, lin: np.ndarray, glare: bool = False) -> ClippedRegions:
    """The clipped regions of ``ldr`` (uint8 RGB) with ``lin`` its inverse-response image
    (``glare``: with the glare ring fitted, :func:`glare_fit`)."""
    import cv2

    from panocomp.lighting.sphere import sphere_components

    h, w = ldr.shape[:2]
    codes = np.asarray(ldr, np.uint8)
    if w > WORK_WIDTH:
        sw, sh = WORK_WIDTH, max(2, int(round(WORK_WIDTH * h / w)))
        clipped_s = cv2.resize((codes.max(-1) >= CLIP_CODE).astype(np.float32), (sw, sh),
                               interpolation=cv2.INTER_AREA) >= 0.5
    else:
        sw, sh, clipped_s = w, h, None
    clipped = codes.max(axis=-1) >= CLIP_CODE
    labels, n = sphere_components(clipped)
    labels = labels.astype(np.int32)
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    flat = labels.ravel()
    omega = np.bincount(flat, sa.ravel(), n + 1)
    white_px = (codes.min(axis=-1) >= WHITE_CODE).ravel()
    white = np.bincount(flat, (sa.ravel() * white_px), n + 1) / np.maximum(omega, 1e-30)
    y = np.asarray(lin, np.float64) @ LUMA
    clip_energy = np.bincount(flat, (y * sa).ravel(), n + 1)
    if clipped_s is None:
        depth = sphere_depth(clipped)
    else:
        depth = cv2.resize(sphere_depth(clipped_s).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        depth = np.where(clipped, np.maximum(depth.astype(np.float64), 0.25 * np.pi / h), 0.0)
    depth_max = np.zeros(n + 1)
    np.maximum.at(depth_max, flat, depth.ravel())
    regions = ClippedRegions(labels, depth, omega, depth_max, white, clip_energy)
    return glare_fit(regions, lin) if glare else regions


def glare_fit(regions: ClippedRegions, lin: np.ndarray) -> ClippedRegions:
    """``regions`` with ``centre``, ``ring_x``, ``ring_y``, ``ring_q`` filled in (see the module
    docstring): one k-d tree of the unclipped pixels' bearings, one ball query per region."""
    from scipy.spatial import cKDTree

    h, w = regions.labels.shape
    n = regions.n
    dirs = pixel_grid_bearings(w, h).reshape(-1, 3)
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w)).ravel()
    lab = regions.labels.ravel()
    logy = np.log(np.maximum(np.asarray(lin, np.float64) @ LUMA, 1e-4)).ravel()
    deep = np.full(n + 1, -1.0)
    arg = np.zeros(n + 1, np.int64)
    order = np.lexsort((regions.depth.ravel(), lab))          # the last pixel of each label is its deepest
    last = np.r_[np.flatnonzero(np.diff(lab[order])), len(order) - 1]
    arg[lab[order[last]]] = order[last]
    deep[lab[order[last]]] = regions.depth.ravel()[order[last]]
    centre = dirs[arg]
    rx, ry, rq = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
    un = np.flatnonzero(lab == 0)
    if n == 0 or len(un) < RING_MIN_PX:
        return _with_ring(regions, centre, rx, ry, rq)
    tree = cKDTree(dirs[un])
    outer = RING_FACTOR * regions.depth_max + np.deg2rad(RING_DEG)
    chord = 2.0 * np.sin(np.minimum(outer, np.pi) / 2.0)
    balls = tree.query_ball_point(centre[1:], chord[1:])
    half_px = 0.5 * np.pi / h
    for b, idx in enumerate(balls, start=1):
        if len(idx) < RING_MIN_PX:
            continue
        px = un[np.asarray(idx)]
        th = np.arccos(np.clip(dirs[px] @ centre[b], -1.0, 1.0))
        keep = th > regions.depth_max[b] + half_px
        if keep.sum() < RING_MIN_PX:
            continue
        x, y, wt = np.log(th[keep]), logy[px[keep]], sa[px[keep]]
        wt = wt / wt.sum()
        mx, my = float(wt @ x), float(wt @ y)
        vx, vy = float(wt @ (x - mx) ** 2), float(wt @ (y - my) ** 2)
        rx[b], ry[b] = mx, my
        if vx > 0 and vy > 0:
            cov = float(wt @ ((x - mx) * (y - my)))
            rq[b] = cov * cov / (vx * vy) if cov < 0 else 0.0     # R² of a falling line, else 0
    return _with_ring(regions, centre, rx, ry, rq)


def _with_ring(regions, centre, rx, ry, rq) -> ClippedRegions:
    from dataclasses import replace

    return replace(regions, centre=centre, ring_x=rx, ring_y=ry, ring_q=rq)
