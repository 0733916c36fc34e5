"""The sun through a window, from the patch of floor it lights.

Indoors the sun is often never in view: the camera would have to stand in the beam between the
window and the patch of floor it lights. The patch itself is plain to see, and sunlight is
parallel, so the patch is the window cast along the sun onto the floor: a parallelogram whose
sides along the sun's azimuth are cast by the window's vertical edges, and whose far side is
cast by the window's top edge. So the sun's azimuth is that of those sides, and its elevation
the window's top over its run from the far side:

1. a top-down map of the floor from the probes (each probe's floor pixels cast onto the plane;
   per cell the darkest of the probes that see it, so that walls and furniture — which land on
   different cells from different probes — drop out);
2. the patch: the region of bright cells (above the log-midpoint between the floor's median and
   its top) holding the most light above that level, accepted only if it is much brighter than
   the rest of the floor and sharp-edged (a lamp's pool of light fades out;
   lighting.floor_falloff measures that one); its sides are lines fitted to its boundary;
3. the window: in each probe the few brightest regions of the walls above the horizon (a sunlit
   wall or box face may outshine the window), triangulated over the probes (the crossing at
   least half of them agree on), then placed midway between its vertical edges, which are
   triangulated from the longitudes they lie at (the rays to the regions' mean directions meet
   behind the wall); its width, height and top measured on the wall's plane;
4. it is the window only if the patch is its cast: the direction from the patch to it runs along
   one of the patch's long sides, the patch is no wider across the azimuth than the window's
   cast, and its length along the azimuth asks for a window about as tall as the one seen.
   A shadow cut along the azimuth (a post or a box's vertical edge) or across the near half
   (a low wall outside) leaves the sides and the far side in place, so the answer holds; a
   patch that fails the checks gives no sun, rather than a wrong one;
5. the sun's irradiance from the patch's contrast, E_sun = E_amb · (ratio − 1) / sin(elevation),
   with E_amb the probes' upper-hemisphere irradiance — a lower bound when the patch lies in the
   camera's highlights, which its tone curve compresses or clips (in synthetic rooms, all of them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import bearing_to_pixel, pixel_grid_bearings, row_solid_angles, triangulate_point

from .floor_falloff import upward_irradiance
from .light import Light
from .sphere import sphere_components

CELL = 0.05                 # floor map cell, in camera heights
REACH = 3.0                 # floor seen up to this many camera heights away (horizontally)
MIN_DEPRESSION_DEG = 10.0
NADIR_MARGIN_DEG = 5.0
MIN_VIEWS = 2               # probes that must see a floor cell
BRIGHT_SPLIT = 0.5          # threshold: this far from the median to the top, in log luminance
MIN_PATCH_RATIO = 5.0       # patch / rest of the floor (median luminance)
MAX_EDGE_LEVEL = 0.25       # the floor just outside the patch, relative to the patch: sharp edges
MIN_PATCH_AREA = 0.05       # in camera heights²
MIN_LONG_SIDE_SHARE = 0.15  # of the patch outline's perimeter: its long sides
WINDOW_MIN_ELEV_DEG = -10.0
WINDOW_MAX_ELEV_DEG = 60.0
WINDOW_GROW = 0.5           # the window: the bright region grown to half its median level
WINDOW_CANDIDATES = 3       # bright wall regions per probe that may be the window
MIN_WINDOW_VIEWS = 0.5      # share of the probes whose rays must meet at the window
MAX_RAY_RESIDUAL_DEG = 8.0  # a window's pixels' mean direction is off its centroid by a few degrees
MAX_OUTLINE_VERTICES = 12   # the sunlit patch's outline as lights.json keeps it (the renderer's limit)
MAX_WINDOW_RUN = 6.0        # the window's horizontal distance from the patch, in camera heights
MAX_WINDOW_HEIGHT = 3.0     # its height above the floor, in camera heights
MIN_SUN_ELEV_DEG = 3.0
MAX_AZIMUTH_GAP_DEG = 10.0  # patch centroid → window against the nearest long side of the patch
MAX_SHAPE_RATIO = 1.35      # the patch's width against the window's (cast along the sun)
MIN_HEIGHT_SHARE = 0.35     # the window's measured height against the one the patch asks for: its
MAX_HEIGHT_RATIO = 2.0      # bottom may be too dim to count, its frame may count
GRAZING_COS = 0.25          # a window seen this obliquely is not measured
MIN_CORNER_DEG = 30.0       # the patch's sides along the wall meet those along the sun at least this
MIN_SIDE_SHARE = 0.05       # of the patch's perimeter: shorter sides of its outline are corners
HIGHLIGHT_LEVEL = 0.5       # map units: above it a camera's tone curve compresses (a shoulder) or clips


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
    outline: np.ndarray      # (m, 2) the hull's simplified outline, (x, z) world units
    hull: np.ndarray         # (n, 2) the hull of its cells' outer corners, (x, z) world units
    ratio: float             # patch / rest of the floor
    edge_level: float
    area: float              # in camera heights²
    in_highlights: bool      # mostly above HIGHLIGHT_LEVEL: its contrast is compressed or clipped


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


def _bright_components(values: np.ndarray, valid: np.ndarray, sphere: bool = False):
    """Labels (0 = none, 1..n−1), areas and count n of the regions above the log-midpoint between
    the median and the top (99.5 %); ``sphere``: an equirect map, whose regions wrap across the
    seam (a window straddling it is one window)."""
    import cv2

    lv = np.log(np.maximum(values[valid], 1e-12))
    med, top = np.median(lv), np.percentile(lv, 99.5)
    if not top > med:
        return None, 0.0
    thr = float(np.exp(med + BRIGHT_SPLIT * (top - med)))
    mask = valid & (np.nan_to_num(values, nan=0.0) >= thr)
    if sphere:
        lab, k = sphere_components(mask)
        return (lab, np.bincount(lab.ravel(), minlength=k + 1), k + 1), thr
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return (lab, stats[:, cv2.CC_STAT_AREA], n), thr


def find_patch(fm: FloorMap) -> Patch | None:
    """The sunlit patch of the floor map, or None when the floor shows none."""
    import cv2

    seen = np.isfinite(fm.lum)
    if seen.sum() < 100:
        return None
    comps, thr = _bright_components(fm.lum, seen)
    if comps is None or comps[2] < 2:
        return None
    lab, areas, n = comps
    # the bright region with the most light above the threshold (not the largest: a light-coloured
    # wall cast onto the floor plane rings the map, wide but barely above it), and the big pieces
    # next to it (a shadow cut through it)
    energy = np.bincount(lab.ravel(), weights=np.maximum(np.nan_to_num(fm.lum, nan=0.0) - thr, 0.0).ravel(),
                         minlength=n)[1:]
    best = int(np.argmax(energy))
    first = lab == 1 + best
    reach = max(3, int(0.5 * np.sqrt(areas[1 + best])))
    near = cv2.dilate(first.astype(np.uint8), np.ones((2 * reach + 1,) * 2, np.uint8)).astype(bool)
    pieces = [k for k in 1 + np.flatnonzero(energy >= 0.2 * energy[best]) if (near & (lab == k)).any()]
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
    in_highlights = bool(np.mean(fm.lum[patch] >= HIGHLIGHT_LEVEL) > 0.5)
    mom = cv2.moments(hull.astype(np.float32))
    outline = cv2.approxPolyDP(hull, 0.04 * cv2.arcLength(hull, True), True).reshape(-1, 2).astype(np.float64)
    edges = _long_side_directions(outline, patch)
    cx, cz = (mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]) if mom["m00"] > 0 else (xs.mean(), zs.mean())
    centroid = np.array([fm.origin[0] + (cx + 0.5) * fm.cell, fm.floor_y, fm.origin[1] + (cz + 0.5) * fm.cell])
    # its extents are those of its cells' outer corners, not of their centres
    corners = (np.c_[xs, zs][:, None, :] + np.array([[0, 0], [1, 0], [0, 1], [1, 1]])).reshape(-1, 2)
    hull_pts = cv2.convexHull(corners.astype(np.int32)).reshape(-1, 2)
    return Patch(centroid=centroid, edges=edges, outline=fm.origin + (outline + 0.5) * fm.cell,
                 hull=fm.origin + hull_pts * fm.cell, ratio=ratio, edge_level=edge, area=area,
                 in_highlights=in_highlights)


def _long_side_directions(outline: np.ndarray, patch: np.ndarray) -> np.ndarray:
    """Unit (x, z) directions of the outline's long sides, each refined by a line fitted to the
    patch's boundary cells along its middle (the simplified outline cuts corners by a cell or
    two, which turns a short side by degrees)."""
    import cv2

    contours, _ = cv2.findContours(patch.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    boundary = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64) if contours else np.zeros((0, 2))
    sides = np.roll(outline, -1, axis=0) - outline
    lengths = np.linalg.norm(sides, axis=1)
    out = []
    for p0, side, length in zip(outline, sides, lengths):
        if length < MIN_LONG_SIDE_SHARE * lengths.sum() or length <= 0:
            continue
        unit = side / length
        rel = boundary - p0
        t = rel @ unit / length
        off = np.abs(rel @ np.array([-unit[1], unit[0]]))
        near = boundary[(t > 0.15) & (t < 0.85) & (off <= 2.0)]
        if len(near) >= 5:
            vx, vz = cv2.fitLine(near.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()[:2]
            fit = np.array([vx, vz], np.float64)
            unit = fit if fit @ unit > 0 else -fit
        out.append(unit / np.linalg.norm(unit))
    return np.array(out).reshape(-1, 2)


def window_regions(hdr: np.ndarray, count: int = WINDOW_CANDIDATES) -> list[tuple[np.ndarray, np.ndarray]]:
    """The brightest regions of the walls (above the horizon, below the ceiling), brightest first,
    each as (mean direction, its pixels' directions): the window, or a sunlit wall or box beside it
    (the triangulation and the patch's shape tell them apart)."""
    lin = np.asarray(hdr, np.float64)[..., :3]
    h, w = lin.shape[:2]
    d = pixel_grid_bearings(w, h)
    band = (d[..., 1] > np.sin(np.deg2rad(WINDOW_MIN_ELEV_DEG))) & (d[..., 1] < np.sin(np.deg2rad(WINDOW_MAX_ELEV_DEG)))
    y = lin @ LUMA
    comps, thr = _bright_components(np.where(band, y, 0.0), band, sphere=True)
    if comps is None or comps[2] < 2:
        return []
    lab, _, n = comps
    omega = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    energy = np.bincount(lab.ravel(), weights=(np.maximum(y - thr, 0.0) * omega).ravel(), minlength=n)[1:]
    out = []
    for k in np.argsort(-energy)[:count]:
        if energy[k] <= 0:
            break
        sel = lab == 1 + int(k)
        # the window's top shows sky, its bottom the dimmer ground outside: grow into that part,
        # below the sky in the same columns (not into a light wall beside it or above it)
        cols = np.zeros(w, bool)
        cols[np.flatnonzero(sel.any(axis=0))] = True
        cols |= np.roll(cols, 1) | np.roll(cols, -1)
        below = np.arange(h) >= np.flatnonzero(sel.any(axis=1)).min()
        lab2, _ = sphere_components(band & below[:, None] & cols[None, :]
                                     & (y >= WINDOW_GROW * np.median(y[sel])))
        grown = np.unique(lab2[sel])
        sel = np.isin(lab2, grown[grown > 0])
        v = np.einsum("n,nc->c", omega[sel], d[sel])
        out.append((v / np.linalg.norm(v), d[sel]))
    return out


def _window_size(win: np.ndarray, along: np.ndarray, views) -> tuple[float, float, float] | None:
    """Width, height and top (y) of a window at ``win`` in a vertical wall running along
    ``along`` (unit x, z): each view's (centre, pixel directions) cast onto the wall's plane, the
    extent of the middle 96 % of them; the median over views not grazing the wall."""
    e = np.array([along[0], 0.0, along[1]])
    n = np.array([-along[1], 0.0, along[0]])
    sizes = []
    for c, dirs in views:
        to_w = win - c
        if abs(to_w @ n) < GRAZING_COS * np.linalg.norm(to_w):
            continue
        dn = dirs @ n
        t = (to_w @ n) / np.where(np.abs(dn) > 1e-9, dn, np.nan)
        x = c + t[:, None] * dirs - win
        ok = np.isfinite(t) & (t > 0)
        if ok.sum() < 4:
            continue
        lo, hi = np.percentile(np.c_[x[ok] @ e, x[ok, 1]], [2.0, 98.0], axis=0)
        size = (hi - lo) / 0.96
        sizes.append((size[0], size[1], win[1] + hi[1] + 0.02 * size[1]))
    return tuple(float(v) for v in np.median(sizes, axis=0)) if sizes else None


def vertical_edges(views) -> np.ndarray | None:
    """(2, 2): the (x, z) of a window's two vertical edges, triangulated from the views' (centre,
    pixel directions). A vertical edge lies at one longitude in every view, so each view gives
    two vertical planes, one through each edge; the edges are where those planes meet. (The
    rays to the pixels' mean direction meet behind the wall: from each side the window's near
    half fills more of the view.)"""
    if len(views) < 2:
        return None
    edges = []
    for c, dirs in views:
        flat = dirs[:, [0, 2]]
        mean = flat.sum(axis=0)
        if np.linalg.norm(mean) < 1e-9:
            return None
        mean /= np.linalg.norm(mean)
        ang = np.arctan2(flat[:, 0] * mean[1] - flat[:, 1] * mean[0], flat @ mean)
        lo, hi = np.percentile(ang, [1.0, 99.0])
        rot = lambda a: np.array([mean[0] * np.cos(a) + mean[1] * np.sin(a), -mean[0] * np.sin(a) + mean[1] * np.cos(a)])
        edges.append((c[[0, 2]], rot(lo), rot(hi)))
    out = []
    for side in (1, 2):
        a = np.zeros((2, 2))
        b = np.zeros(2)
        for e in edges:
            m = np.eye(2) - np.outer(e[side], e[side])
            a += m
            b += m @ e[0]
        if np.linalg.cond(a) > 1e6:
            return None
        out.append(np.linalg.solve(a, b))
    return np.array(out)


def _window_position(maps, cents, height: float, accept) -> tuple[np.ndarray, np.ndarray] | None:
    """The window triangulated from the probes' rays to their bright wall regions: of the
    crossings of two probes' rays that ``accept(point, views)`` takes (it returns the sun, or
    None; ``views``: the (centre, pixel directions) of the rays that agree), the one most probes
    have a ray within MAX_RAY_RESIDUAL_DEG of, refined over those rays. Returns (window, sun)."""
    rays = [(p, c, r) for p, (m, c) in enumerate(zip(maps, cents)) for r in window_regions(m)]
    if len(rays) < 2:
        return None
    probe = np.array([r[0] for r in rays])
    c = np.array([r[1] for r in rays])
    d = np.array([r[2][0] for r in rays])
    cos_gate = np.cos(np.deg2rad(MAX_RAY_RESIDUAL_DEG))

    def nearest_rays(w):
        """Per probe, its ray closest in angle to ``w``, if within the gate."""
        to_w = w[None, :] - c
        cos = np.sum(to_w * d, axis=1) / np.maximum(np.linalg.norm(to_w, axis=1), 1e-12)
        best = {}
        for k in np.flatnonzero(cos >= cos_gate):
            if probe[k] not in best or cos[k] > cos[best[probe[k]]]:
                best[probe[k]] = k
        return np.array(sorted(best.values()), int)

    def judged(w, inl):
        views = [(c[k], rays[k][2][1]) for k in inl]
        edges = vertical_edges(views)
        if edges is not None:
            mid = edges.mean(axis=0)
            w = np.array([mid[0], w[1], mid[1]])
        return accept(w, views), w

    found = None
    for a in range(len(rays)):
        for b in range(a + 1, len(rays)):
            if probe[a] == probe[b] or np.linalg.norm(c[a] - c[b]) < 0.05 * height:
                continue
            w = triangulate_point(c[[a, b]], d[[a, b]])
            if w is None or (w - c[a]) @ d[a] <= 0 or (w - c[b]) @ d[b] <= 0:
                continue
            inl = nearest_rays(w)
            if (found is None or len(inl) > len(found)) and judged(w, inl)[0] is not None:
                found = inl
    # a window in the room is seen from most probes; a bright thing two probes agree on may be
    # anything
    need = max(2, int(np.ceil(MIN_WINDOW_VIEWS * len(maps))))
    if found is None or len(found) < need:
        return None
    w = triangulate_point(c[found], d[found])
    inl = None if w is None else nearest_rays(w)
    if inl is None or len(inl) < need:
        return None
    sun, w = judged(w, inl)
    return None if sun is None else (w, sun)


def _wall_direction(patch: Patch, side: np.ndarray) -> np.ndarray:
    """The direction (x, z) of the window's wall: the patch's outline side most across the sun's
    azimuth ``side`` (the cast of the window's horizontal edges), or square on to it when no
    side crosses it by MIN_CORNER_DEG."""
    sides = np.roll(patch.outline, -1, axis=0) - patch.outline
    length = np.linalg.norm(sides, axis=1)
    keep = length >= MIN_SIDE_SHARE * length.sum()
    if keep.any():
        units = sides[keep] / length[keep, None]
        best = int(np.argmin(np.abs(units @ side)))
        if abs(units[best] @ side) < np.cos(np.deg2rad(MIN_CORNER_DEG)):
            return units[best]
    return np.array([-side[1], side[0]])


def _sun_from_window(win: np.ndarray, views, patch: Patch, fm: FloorMap, ceiling_y: float | None) -> np.ndarray | None:
    """The sun's direction from the patch to a window at ``win`` (``views``: see
    _window_position), or None when such a window cannot be the one: above the ceiling, not in
    the room's wall (outdoors the "window" triangulates far away), or not casting this patch."""
    if ceiling_y is not None and win[1] > ceiling_y:
        return None
    if (np.hypot(*(win - patch.centroid)[[0, 2]]) > MAX_WINDOW_RUN * fm.height
            or win[1] - fm.floor_y > MAX_WINDOW_HEIGHT * fm.height):
        return None
    s = win - patch.centroid
    s /= np.linalg.norm(s)
    if s[1] < np.sin(np.deg2rad(MIN_SUN_ELEV_DEG)):
        return None
    # a window in a wall casts a parallelogram, two of whose sides run along the sun's azimuth:
    # the direction to the window from the patch's centroid runs near one (a shadow cut through
    # the patch moves its centroid, hence the loose gap)
    horiz = np.array([s[0], s[2]]) / max(float(np.hypot(s[0], s[2])), 1e-12)
    if not len(patch.edges) or np.max(np.abs(patch.edges @ horiz)) < np.cos(np.deg2rad(MAX_AZIMUTH_GAP_DEG)):
        return None
    # that side gives the azimuth more precisely than the window's centroid
    k = int(np.argmax(np.abs(patch.edges @ horiz)))
    side = patch.edges[k] if patch.edges[k] @ horiz > 0 else -patch.edges[k]
    # the window's horizontal edges cast the patch's sides along the wall: its top the far side
    # (its bottom, the near side, may show ground too dim to tell it from the wall). A shadow cut
    # along the sun's azimuth (a box's vertical edge casts one) leaves that side where it is,
    # though it moves the patch's centroid; the window's top over the run from the far side is
    # the tangent of the sun's elevation
    wall = _wall_direction(patch, side)
    size = _window_size(win, wall, views)
    if size is None or min(size[:2]) <= 0:
        return None
    width, height, top = size
    across = np.array([-wall[1], wall[0]])
    if across @ side < 0:
        across = -across
    reach = patch.hull @ across
    run = (float(win[[0, 2]] @ across) - float(reach.min())) / float(side @ across)
    if run <= 0:
        return None
    elev = np.arctan2(top - fm.floor_y, run)
    if elev < np.deg2rad(MIN_SUN_ELEV_DEG):
        return None
    # the patch can be no wider across the azimuth than the window's cast (a wider one has run
    # into another bright thing), and its length along the azimuth asks for a window about as
    # tall as the one seen (its measured height is rough: its bottom may be too dim to count)
    normal = np.array([-side[1], side[0]])
    if np.ptp(patch.hull @ normal) > MAX_SHAPE_RATIO * width * abs(wall @ normal):
        return None
    cast = np.ptp(reach) / float(side @ across) * np.tan(elev)
    if not (MIN_HEIGHT_SHARE * cast <= height <= MAX_HEIGHT_RATIO * cast):
        return None
    return np.array([np.cos(elev) * side[0], np.sin(elev), np.cos(elev) * side[1]])


def simple_outline(hull: np.ndarray, most: int = MAX_OUTLINE_VERTICES) -> np.ndarray:
    """A convex hull (n, 2) with at most ``most`` vertices, simplified outwards only a little
    (Douglas–Peucker at a growing tolerance, then its convex hull again)."""
    import cv2

    pts = np.asarray(hull, np.float32).reshape(-1, 1, 2)
    span = float(np.ptp(pts.reshape(-1, 2), axis=0).max()) or 1.0
    eps = 0.0
    out = cv2.convexHull(pts)
    while len(out) > most:
        eps += 0.01 * span
        out = cv2.convexHull(cv2.approxPolyDP(pts, eps, True))
    return out.reshape(-1, 2).astype(np.float64)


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
    found = _window_position(maps, cents, fm.height, lambda w, views: _sun_from_window(w, views, patch, fm, ceiling_y))
    if found is None:
        return None
    win, s = found
    ambient = [e for e in (upward_irradiance(m) for m in maps) if e is not None]
    if not ambient:
        return None
    e_sun = np.median(ambient, axis=0) * (patch.ratio - 1.0) / s[1]
    iw, ih = int(image_size[0]), int(image_size[1])
    pixel = tuple(float(v) for v in bearing_to_pixel(s, iw, ih)) if iw > 0 and ih > 0 else (float("nan"),) * 2
    radius = np.deg2rad(0.27)
    return Light(kind="sun", direction=s, pixel=pixel, intensity=e_sun, angular_radius=radius,
                 solid_angle=2 * np.pi * (1 - np.cos(radius)), peak=float("nan"), background=float("nan"),
                 saturated=patch.in_highlights, resolved=False, frame="world", frames=0, image_size=(iw, ih),
                 found_by="the patch of floor it lights through a window",
                 patch_centroid=np.asarray(patch.centroid, np.float64), window_position=np.asarray(win, np.float64),
                 patch_ratio=float(patch.ratio), patch_edge_level=float(patch.edge_level),
                 sunlit_outline=simple_outline(patch.hull),
                 intensity_source="the sunlit patch's contrast with the floor"
                                  + (" (the patch is in the highlights, compressed or clipped: a lower bound)"
                                     if patch.in_highlights else ""),
                 intensity_measured=not patch.in_highlights)


__all__ = ["FloorMap", "Patch", "floor_map", "find_patch", "window_regions", "vertical_edges", "sun_through_window",
           "simple_outline"]
