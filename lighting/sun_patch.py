"""The sun through a window, from the patch of floor it lights.

Indoors the sun is often never in view: the camera would have to stand in the beam between the
window and the patch of floor it lights. The patch itself is plain to see, and sunlight is
parallel, so the patch is the window projected along the sun: an affine map, which carries the
window's centroid onto the patch's. The sun's direction is therefore the direction from the
patch's centroid ``P`` (on the floor plane) to the window's ``W`` (triangulated from the probes):

1. a top-down map of the floor from the probes (each probe's floor pixels cast onto the plane;
   per cell the darkest of the probes that see it, so that walls and furniture — which land on
   different cells from different probes — drop out);
2. the patch: the bright cells (above the log-midpoint between the floor's median and its top),
   accepted only if it is much brighter than the rest of the floor and sharp-edged (a lamp's pool
   of light fades out; lighting.floor_falloff measures that one); its centroid is that of its
   convex hull, which bridges the shadows of furniture standing in it;
3. the window: in each probe the brightest region of the walls above the horizon, its direction
   triangulated over the probes; the answer is kept only if the sun's azimuth runs along one of
   the patch's long sides, as it does for a window in a wall (a check independent of the window);
4. the sun's irradiance from the patch's contrast, E_sun = E_amb · (ratio − 1) / sin(elevation),
   with E_amb the probes' upper-hemisphere irradiance — a lower bound when the patch clips.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.geometry import bearing_to_pixel, pixel_grid_bearings

from .floor_falloff import upward_irradiance
from .key_light import LUMA, Light, triangulate_rays
from .sh import solid_angles

CELL = 0.05                 # floor map cell, in camera heights
REACH = 3.0                 # floor seen up to this many camera heights away (horizontally)
MIN_DEPRESSION_DEG = 10.0
NADIR_MARGIN_DEG = 5.0
MIN_VIEWS = 2               # probes that must see a floor cell
BRIGHT_SPLIT = 0.5          # threshold: this far from the median to the top, in log luminance
MIN_PATCH_RATIO = 5.0       # patch / rest of the floor (median luminance)
MAX_EDGE_LEVEL = 0.25       # the floor just outside the patch, relative to the patch: sharp edges
MIN_PATCH_AREA = 0.05       # in camera heights²
WINDOW_MIN_ELEV_DEG = -10.0
WINDOW_MAX_ELEV_DEG = 60.0
WINDOW_TOP_SHARE = 0.5      # the window: at least half as bright as the brightest of the walls
WINDOW_GROW = 0.5           # the window: the bright region grown to half its median level
MAX_RAY_RESIDUAL_DEG = 8.0   # a window's pixels' mean direction is off its centroid by a few degrees
MAX_WINDOW_RUN = 6.0        # the window's horizontal distance from the patch, in camera heights
MAX_WINDOW_HEIGHT = 3.0     # its height above the floor, in camera heights
MIN_SUN_ELEV_DEG = 3.0
MAX_AZIMUTH_GAP_DEG = 7.0  # the sun's azimuth against the nearest long side of the patch
CLIP_LEVEL = 0.95           # map units: a patch mostly above it clipped in the LDR frames


@dataclass
class FloorMap:
    lum: np.ndarray          # (nz, nx) luminance, NaN where fewer than MIN_VIEWS probes see it
    origin: np.ndarray       # (x, z) of cell (0, 0)'s corner
    cell: float
    floor_y: float
    height: float            # median camera height above the floor


@dataclass
class Patch:
    centroid: np.ndarray     # levelled world, on the floor
    edges: np.ndarray        # (k, 2) unit (x, z) directions of the hull's long edges
    ratio: float             # patch / rest of the floor
    edge_level: float
    area: float              # in camera heights²
    clipped: bool


def floor_map(maps, positions, floor_y: float, nadir_mask_deg: float = 20.0) -> FloorMap | None:
    cents = np.asarray(positions, np.float64).reshape(-1, 3)
    heights = cents[:, 1] - floor_y
    if len(maps) < MIN_VIEWS or not np.all(heights > 0):
        return None
    h0 = float(np.median(heights))
    cell = CELL * h0
    lo = cents[:, [0, 2]].min(axis=0) - REACH * h0
    nx, nz = np.ceil((cents[:, [0, 2]].max(axis=0) + REACH * h0 - lo) / cell).astype(int)
    darkest = np.full(nx * nz, np.inf)
    views = np.zeros(nx * nz, int)
    for m, c in zip(maps, cents):
        lin = np.asarray(m, np.float64)[..., :3]
        h, w = lin.shape[:2]
        d = pixel_grid_bearings(w, h)
        ok = (d[..., 1] < -np.sin(np.deg2rad(MIN_DEPRESSION_DEG))) & (
            d[..., 1] > -np.cos(np.deg2rad(nadir_mask_deg + NADIR_MARGIN_DEG)))
        x = c + ((c[1] - floor_y) / np.maximum(-d[..., 1], 1e-9))[..., None] * d
        ix = np.floor((x[..., 0] - lo[0]) / cell).astype(int)
        iz = np.floor((x[..., 2] - lo[1]) / cell).astype(int)
        ok &= (np.hypot(x[..., 0] - c[0], x[..., 2] - c[2]) <= REACH * (c[1] - floor_y))
        ok &= (ix >= 0) & (ix < nx) & (iz >= 0) & (iz < nz)
        idx = (iz * nx + ix)[ok]
        total = np.bincount(idx, weights=(lin @ LUMA)[ok], minlength=nx * nz)
        count = np.bincount(idx, minlength=nx * nz)
        seen = count > 0
        darkest[seen] = np.minimum(darkest[seen], total[seen] / count[seen])
        views += seen
    lum = np.where(views >= MIN_VIEWS, darkest, np.nan).reshape(nz, nx)
    return FloorMap(lum=lum, origin=lo, cell=cell, floor_y=float(floor_y), height=h0)


def _bright_components(values: np.ndarray, valid: np.ndarray, top_share: float = 0.0):
    """Labels of the regions above the log-midpoint between the median and the top (99.5 %) and
    above ``top_share`` of the top itself."""
    import cv2

    lv = np.log(np.maximum(values[valid], 1e-12))
    med, top = np.median(lv), np.percentile(lv, 99.5)
    if not top > med:
        return None, 0.0
    thr = float(max(np.exp(med + BRIGHT_SPLIT * (top - med)), top_share * np.exp(top)))
    mask = valid & (np.nan_to_num(values, nan=0.0) >= thr)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return (lab, stats, n), thr


def find_patch(fm: FloorMap) -> Patch | None:
    """The sunlit patch of the floor map, or None when the floor shows none."""
    import cv2

    seen = np.isfinite(fm.lum)
    if seen.sum() < 100:
        return None
    comps, _ = _bright_components(fm.lum, seen)
    if comps is None or comps[2] < 2:
        return None
    lab, stats, n = comps
    # the largest bright region, and the big pieces next to it (a shadow cut through it)
    areas = stats[1:, cv2.CC_STAT_AREA]
    first = lab == 1 + int(np.argmax(areas))
    reach = max(3, int(0.5 * np.sqrt(areas.max())))
    near = cv2.dilate(first.astype(np.uint8), np.ones((2 * reach + 1,) * 2, np.uint8)).astype(bool)
    pieces = [k for k in 1 + np.flatnonzero(areas >= 0.2 * areas.max()) if (near & (lab == k)).any()]
    patch = np.isin(lab, pieces)
    rest = seen & ~patch
    if rest.sum() < patch.sum() * 0.2:
        return None
    level = float(np.median(fm.lum[patch]))
    ratio = level / max(float(np.median(fm.lum[rest])), 1e-12)
    zs, xs = np.nonzero(patch)
    hull = cv2.convexHull(np.c_[xs, zs].astype(np.int32))
    inside = np.zeros(patch.shape, np.uint8)
    cv2.fillConvexPoly(inside, hull, 1)
    # the floor just outside the hull (shadows of furniture inside the patch do not count)
    ring = cv2.dilate(inside, np.ones((5, 5), np.uint8)).astype(bool) & ~inside.astype(bool) & seen
    edge = float(np.median(fm.lum[ring])) / level if ring.any() else 1.0
    area = float(patch.sum()) * CELL ** 2
    if ratio < MIN_PATCH_RATIO or edge > MAX_EDGE_LEVEL or area < MIN_PATCH_AREA:
        return None
    clipped = bool(np.mean(fm.lum[patch] >= CLIP_LEVEL) > 0.5)
    mom = cv2.moments(hull.astype(np.float32))
    outline = cv2.approxPolyDP(hull, 0.04 * cv2.arcLength(hull, True), True).reshape(-1, 2).astype(np.float64)
    sides = np.roll(outline, -1, axis=0) - outline
    lengths = np.linalg.norm(sides, axis=1)
    long_sides = sides[lengths >= 0.15 * lengths.sum()] if lengths.sum() > 0 else sides[:0]
    edges = long_sides / np.linalg.norm(long_sides, axis=1, keepdims=True) if len(long_sides) else long_sides
    cx, cz = (mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]) if mom["m00"] > 0 else (xs.mean(), zs.mean())
    centroid = np.array([fm.origin[0] + (cx + 0.5) * fm.cell, fm.floor_y, fm.origin[1] + (cz + 0.5) * fm.cell])
    return Patch(centroid=centroid, edges=edges, ratio=ratio, edge_level=edge, area=area, clipped=clipped)


def window_direction(hdr: np.ndarray) -> np.ndarray | None:
    """Direction of the brightest region of the walls (above the horizon, below the ceiling)."""
    import cv2

    lin = np.asarray(hdr, np.float64)[..., :3]
    h, w = lin.shape[:2]
    d = pixel_grid_bearings(w, h)
    band = (d[..., 1] > np.sin(np.deg2rad(WINDOW_MIN_ELEV_DEG))) & (d[..., 1] < np.sin(np.deg2rad(WINDOW_MAX_ELEV_DEG)))
    y = lin @ LUMA
    comps, thr = _bright_components(np.where(band, y, 0.0), band, WINDOW_TOP_SHARE)
    if comps is None or comps[2] < 2:
        return None
    lab, _, n = comps
    omega = np.broadcast_to(solid_angles(w, h)[:, None], (h, w))
    energy = np.bincount(lab.ravel(), weights=(np.maximum(y - thr, 0.0) * omega).ravel(), minlength=n)[1:]
    sel = lab == 1 + int(np.argmax(energy))
    # the window's top shows sky, its bottom the dimmer ground outside: grow into that part
    n2, lab2 = cv2.connectedComponents((band & (y >= WINDOW_GROW * np.median(y[sel]))).astype(np.uint8),
                                       connectivity=8)
    grown = np.unique(lab2[sel])
    sel = np.isin(lab2, grown[grown > 0])
    v = np.einsum("n,nc->c", omega[sel], d[sel])
    return v / np.linalg.norm(v)


def _window_position(maps, cents, height: float) -> np.ndarray | None:
    """The window triangulated from the probes' rays to it: the pair of rays whose crossing most
    other rays pass within MAX_RAY_RESIDUAL_DEG of (a probe may have picked another bright
    thing), refined over those rays."""
    rays = [(c, window_direction(m)) for m, c in zip(maps, cents)]
    rays = [(c, r) for c, r in rays if r is not None]
    if len(rays) < 2:
        return None
    c = np.array([r[0] for r in rays])
    d = np.array([r[1] for r in rays])

    def support(w):
        to_w = w[None, :] - c
        dist = np.linalg.norm(to_w, axis=1)
        cos = np.sum(to_w * d, axis=1) / np.maximum(dist, 1e-12)
        return cos >= np.cos(np.deg2rad(MAX_RAY_RESIDUAL_DEG))

    best = None
    for a in range(len(rays)):
        for b in range(a + 1, len(rays)):
            if np.linalg.norm(c[a] - c[b]) < 0.05 * height:
                continue
            w = triangulate_rays(c[[a, b]], d[[a, b]])
            if w is None or (w - c[a]) @ d[a] <= 0 or (w - c[b]) @ d[b] <= 0:
                continue
            inl = support(w)
            if best is None or inl.sum() > best.sum():
                best = inl
    if best is None or best.sum() < 2:
        return None
    w = triangulate_rays(c[best], d[best])
    return w if w is not None and support(w).sum() >= 2 else None


def sun_through_window(maps, positions, floor_y: float | None, nadir_mask_deg: float = 20.0,
                       image_size: tuple[int, int] = (0, 0), ceiling_y: float | None = None) -> Light | None:
    """The sun (levelled world) from the sunlit patch on the floor and the window it comes
    through, or None when the probes show no such patch (or no window behind it).
    ``ceiling_y``: the top of the room (from its sparse points); a "window" above it is a bright
    patch of ceiling."""
    if floor_y is None or len(maps) < MIN_VIEWS:
        return None
    cents = np.asarray(positions, np.float64).reshape(-1, 3)
    fm = floor_map(maps, cents, floor_y, nadir_mask_deg)
    patch = None if fm is None else find_patch(fm)
    if patch is None:
        return None
    win = _window_position(maps, cents, fm.height)
    if win is None or (ceiling_y is not None and win[1] > ceiling_y):
        return None
    # a window in the room's wall, not the sky (outdoors the "window" triangulates far away)
    if (np.hypot(*(win - patch.centroid)[[0, 2]]) > MAX_WINDOW_RUN * fm.height
            or win[1] - fm.floor_y > MAX_WINDOW_HEIGHT * fm.height):
        return None
    s = win - patch.centroid
    s /= np.linalg.norm(s)
    if s[1] < np.sin(np.deg2rad(MIN_SUN_ELEV_DEG)):
        return None
    # a window in a wall casts a parallelogram, two of whose sides run along the sun's azimuth
    horiz = np.array([s[0], s[2]]) / max(float(np.hypot(s[0], s[2])), 1e-12)
    if not len(patch.edges) or np.max(np.abs(patch.edges @ horiz)) < np.cos(np.deg2rad(MAX_AZIMUTH_GAP_DEG)):
        return None
    # that side gives the azimuth more precisely than the window's centroid; the window's height
    # over its distance along it, the elevation
    side = patch.edges[int(np.argmax(np.abs(patch.edges @ horiz)))]
    side = side if side @ horiz > 0 else -side
    run = float((win - patch.centroid)[[0, 2]] @ side)
    elev = np.arctan2(float(win[1] - patch.centroid[1]), run)
    s = np.array([np.cos(elev) * side[0], np.sin(elev), np.cos(elev) * side[1]])
    ambient = [e for e in (upward_irradiance(m) for m in maps) if e is not None]
    if not ambient:
        return None
    e_sun = np.median(ambient, axis=0) * (patch.ratio - 1.0) / s[1]
    iw, ih = int(image_size[0]), int(image_size[1])
    pixel = tuple(float(v) for v in bearing_to_pixel(s, iw, ih)) if iw > 0 and ih > 0 else (float("nan"),) * 2
    radius = np.deg2rad(0.27)
    return Light(kind="sun", direction=s, pixel=pixel, intensity=e_sun, angular_radius=radius,
                 solid_angle=2 * np.pi * (1 - np.cos(radius)), peak=float("nan"), background=float("nan"),
                 saturated=patch.clipped, resolved=False, frame="world", frames=0, image_size=(iw, ih),
                 extra={"found_by": "the patch of floor it lights through a window",
                        "patch_centroid": [float(v) for v in patch.centroid],
                        "window_position": [float(v) for v in win],
                        "patch_ratio": float(patch.ratio), "patch_edge_level": float(patch.edge_level),
                        "intensity_source": "the sunlit patch's contrast with the floor"
                                            + (" (the patch clips: a lower bound)" if patch.clipped else ""),
                        "intensity_measured": not patch.clipped})


__all__ = ["FloorMap", "Patch", "floor_map", "find_patch", "window_direction", "sun_through_window"]
