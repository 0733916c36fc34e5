"""Where in an output image the objects and their change to the ground plane can show: an equirect
region (a band of rows and an arc of columns, wrapping at the seam) the composite pass covers, and
the scissor rectangle of each cube face the objects are drawn into. Outside them the frame is
copied through, so a 360° frame costs what its objects cover, not its size.

Both are conservative and exact in the conventions of engine.geometry: a bounding sphere covers a
spherical cap (its latitude band and, away from the poles, a longitude half-width
asin(sin a / cos φ)); a plane rectangle's image is bounded by its edges' great-circle arcs, whose
longitude is monotonic and whose latitude has at most one extremum inside (a closed form); a box in
front of a face projects inside its corners' hull.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .local_scene import rect_corners

MARGIN_PX = 2.0           # beyond the bounds: bilinear lookups and anti-aliased edges stay inside


@dataclass(frozen=True)
class Region:
    """Rows ``top`` ≤ r < ``bottom`` and columns (``first`` + i) mod ``width``, i < ``count``, of a
    ``width`` × ``height`` image; ``shadows``: whether a shadow can fall in it (else the composite
    pass leaves the shadow lookups out there)."""

    top: int
    bottom: int
    first: int
    count: int
    width: int
    height: int
    shadows: bool = True

    @property
    def rows(self) -> int:
        return self.bottom - self.top

    @property
    def pixels(self) -> int:
        return self.rows * self.count

    def parts(self) -> list["Region"]:
        """The region as one or two regions that do not cross the seam (the last column's edge)."""
        head = min(self.count, self.width - self.first)
        out = [Region(self.top, self.bottom, self.first, head, self.width, self.height, self.shadows)]
        if head < self.count:
            out.append(Region(self.top, self.bottom, 0, self.count - head, self.width, self.height, self.shadows))
        return out

    def paste(self, out: np.ndarray, block: np.ndarray) -> None:
        """Write ``block`` (rows, count, …) into ``out`` at the region (two slices across the seam)."""
        head = min(self.count, self.width - self.first)
        out[self.top:self.bottom, self.first:self.first + head] = block[:, :head]
        if head < self.count:
            out[self.top:self.bottom, :self.count - head] = block[:, head:]


def full_region(width: int, height: int) -> Region:
    return Region(0, int(height), 0, int(width), int(width), int(height))


class Cover:
    """Accumulates what a region must hold: a band of rows and a mask of columns."""

    def __init__(self, width: int, height: int, margin_px: float = MARGIN_PX):
        self.width, self.height, self.margin = int(width), int(height), float(margin_px)
        self.top, self.bottom = self.height, 0
        self.columns = np.zeros(self.width, bool)

    def latitudes(self, lo: float, hi: float) -> None:
        """Rows holding latitudes lo … hi (radians)."""
        scale = self.height / math.pi
        top = math.floor((0.5 * math.pi - hi) * scale - self.margin)
        bottom = math.ceil((0.5 * math.pi - lo) * scale + self.margin)
        self.top, self.bottom = min(self.top, max(0, top)), max(self.bottom, min(self.height, bottom))

    def longitudes(self, centre: float, half: float) -> None:
        """Columns holding longitudes centre ± half (radians; half ≥ π: all of them)."""
        if half >= math.pi:
            self.columns[:] = True
            return
        scale = self.width / (2.0 * math.pi)
        first = math.floor((centre - half + math.pi) * scale - self.margin)
        last = math.ceil((centre + half + math.pi) * scale + self.margin)
        if last - first >= self.width:
            self.columns[:] = True
        else:
            self.columns[np.arange(first, last) % self.width] = True

    def sphere(self, centre: np.ndarray, radius: float) -> None:
        """A sphere seen from the origin (``centre`` in the output's frame)."""
        d = float(np.linalg.norm(centre))
        if d <= radius:
            self.latitudes(-0.5 * math.pi, 0.5 * math.pi)
            self.longitudes(0.0, math.pi)
            return
        a = math.asin(radius / d)
        lat = math.asin(max(-1.0, min(1.0, centre[1] / d)))
        self.latitudes(lat - a, lat + a)
        lon = math.atan2(centre[0], -centre[2])
        if abs(lat) + a >= 0.5 * math.pi:
            self.longitudes(0.0, math.pi)          # the cap holds a pole
        else:
            self.longitudes(lon, math.asin(min(1.0, math.sin(a) / math.cos(lat))))

    def polygon(self, corners: np.ndarray, poles: tuple[bool, bool]) -> None:
        """A convex polygon (corners in the output's frame, relative to the eye, in order) whose
        image holds the (zenith, nadir) as ``poles`` says."""
        lats = []
        n = len(corners)
        for i in range(n):
            a, b = corners[i], corners[(i + 1) % n]
            lats.append(_latitude(a))
            t = _latitude_extremum(a, b - a)
            if t is not None:
                lats.append(_latitude(a + t * (b - a)))
            la, lb = math.atan2(a[0], -a[2]), math.atan2(b[0], -b[2])
            delta = (lb - la + math.pi) % (2.0 * math.pi) - math.pi       # the short way round
            if np.hypot(*_closest_xz(a, b)) < 1e-9 * (np.linalg.norm(a) + np.linalg.norm(b)):
                self.longitudes(0.0, math.pi)      # an edge passing under or over the eye
            else:
                self.longitudes(la + 0.5 * delta, 0.5 * abs(delta))
        hi = 0.5 * math.pi if poles[0] else max(lats)
        lo = -0.5 * math.pi if poles[1] else min(lats)
        self.latitudes(lo, hi)
        if poles[0] or poles[1]:
            self.longitudes(0.0, math.pi)

    def region(self) -> Region | None:
        """The smallest region holding everything added (one arc of columns), None: nothing; its
        first column and its rows counted from the bottom start even, so that a region drawn on
        its own pairs its pixels into the same 2 × 2 quads (the same derivatives: the shadow
        filter's footprint) as the whole image."""
        if self.top >= self.bottom or not self.columns.any():
            return None
        top = self.top - self.top % 2
        bottom = min(self.height, self.bottom + (self.height - self.bottom) % 2)
        if self.columns.all():
            return Region(top, bottom, 0, self.width, self.width, self.height)
        idx = np.flatnonzero(self.columns)
        gaps = np.diff(np.append(idx, idx[0] + self.width))
        k = int(np.argmax(gaps))                  # the columns after idx[k] up to the next are empty
        first = int(idx[(k + 1) % len(idx)])
        count = int((idx[k] - first) % self.width) + 1 + first % 2
        if count >= self.width:
            return Region(top, bottom, 0, self.width, self.width, self.height)
        return Region(top, bottom, first - first % 2, count, self.width, self.height)


def _latitude(p: np.ndarray) -> float:
    return math.atan2(p[1], math.hypot(p[0], p[2]))


def _latitude_extremum(a: np.ndarray, d: np.ndarray) -> float | None:
    """t in (0, 1) where the latitude of a + t·d is extreme (d/dt of y / |p| vanishes), or None."""
    den = d[1] * float(a @ d) - a[1] * float(d @ d)
    if abs(den) < 1e-300:
        return None
    t = (a[1] * float(a @ d) - d[1] * float(a @ a)) / den
    return t if 0.0 < t < 1.0 else None


def _closest_xz(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The point of the segment's xz projection closest to the origin."""
    a2, d2 = a[[0, 2]], (b - a)[[0, 2]]
    t = float(np.clip(-(a2 @ d2) / max(float(d2 @ d2), 1e-300), 0.0, 1.0))
    return a2 + t * d2


def merged(a: Region, b: Region) -> Region:
    """The smallest region holding two regions of one image (shadowed if either is)."""
    cover = Cover(a.width, a.height, 0.0)
    for r in (a, b):
        cover.top, cover.bottom = min(cover.top, r.top), max(cover.bottom, r.bottom)
        cover.columns[(r.first + np.arange(r.count)) % r.width] = True
    return replace(cover.region(), shadows=a.shadows or b.shadows)


def equirect_regions(rotation: np.ndarray, eye: np.ndarray, spheres, patch, width: int,
                     height: int) -> list[Region]:
    """The regions of an equirect frame (output-to-world ``rotation``, seen from ``eye``) that
    bounding spheres (world centre, radius) and a plane patch (``local_scene.PlanePatch`` or None)
    can reach: one per sphere and one per part of the patch (flagged where a shadow can fall),
    merged wherever one region holding two of a kind costs no more than both (an object in the sky
    and its shadow on the floor stay two bands). Shadowed regions come last: where regions overlap,
    the last one composited holds everything."""
    rot = np.asarray(rotation, np.float64).reshape(3, 3)
    eye = np.asarray(eye, np.float64).reshape(3)
    covers = []
    for c, r in spheres:
        covers.append((Cover(width, height), False))
        covers[-1][0].sphere((np.asarray(c, np.float64) - eye) @ rot, float(r))
    for rect, shadowed in (() if patch is None else patch.parts or ((patch.rect, True),)):
        x0, z0, x1, z1 = rect
        poles = []
        for up in (rot[:, 1], -rot[:, 1]):          # the output's zenith and nadir rays
            t = (patch.y - eye[1]) / up[1] if abs(up[1]) > 1e-12 else -1.0
            hit = eye + t * up
            poles.append(bool(t > 0 and x0 <= hit[0] <= x1 and z0 <= hit[2] <= z1))
        covers.append((Cover(width, height), shadowed))
        covers[-1][0].polygon((rect_corners(rect, patch.y) - eye) @ rot, (poles[0], poles[1]))
    regions = [replace(r, shadows=s) for r, s in ((c.region(), s) for c, s in covers) if r is not None]
    regions = join_while_no_dearer(regions, lambda a, b: merged(a, b) if a.shadows == b.shadows else None,
                                   lambda r: r.pixels)
    return sorted(regions, key=lambda r: r.shadows)


def join_while_no_dearer(items: list, join, size) -> list:
    """``items`` with any two replaced by ``join(a, b)`` (None: they do not join) wherever its
    ``size`` is no more than both's together, until no two do: fewer passes at no extra cost."""
    out = list(items)
    joined = True
    while joined and len(out) > 1:
        joined = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                m = join(out[i], out[j])
                if m is not None and size(m) <= size(out[i]) + size(out[j]):
                    out[i] = m
                    del out[j]
                    joined = True
                    break
            if joined:
                break
    return out


def seen_region(width: int, height: int, view_rot: np.ndarray, tan_half: float, to_camera: np.ndarray,
                frame_width: int, frame_height: int) -> Region:
    """The region of a frame_width × frame_height equirect footage frame that a perspective view
    (width × height, horizontal tan(fov/2) ``tan_half``, view → output ``view_rot``, output →
    footage camera ``to_camera``) resamples: its frustum's cross-section as a convex polygon,
    holding the footage's zenith or nadir when the view sees it, with the bilinear margin; every
    column when it reaches the first or last row (a lookup there pads with the row half a turn
    away, engine.geometry.sample_equirect)."""
    to_cam = np.asarray(to_camera, np.float64).reshape(3, 3) @ np.asarray(view_rot, np.float64).reshape(3, 3)
    tx, ty = float(tan_half), float(tan_half) * height / width
    corners = np.array([[-tx, ty, -1.0], [tx, ty, -1.0], [tx, -ty, -1.0], [-tx, -ty, -1.0]]) @ to_cam.T
    poles = []
    for up in (1.0, -1.0):                          # the footage's zenith and nadir in the view's frame
        v = to_cam.T @ np.array([0.0, up, 0.0])
        poles.append(bool(v[2] < 0 and abs(v[0]) <= -v[2] * tx and abs(v[1]) <= -v[2] * ty))
    cover = Cover(frame_width, frame_height, MARGIN_PX + 1.0)
    cover.polygon(corners, (poles[0], poles[1]))
    if cover.top <= 0 or cover.bottom >= frame_height:
        cover.longitudes(0.0, math.pi)
    return cover.region() or full_region(frame_width, frame_height)


def box_scissor(corners_eye: np.ndarray, tan_x: float, tan_y: float, width: int,
                height: int) -> tuple[int, int, int, int] | None:
    """(x, y, w, h) window rectangle (GL: y from the bottom) holding the projection of a box
    (eye-space corners, the eye looking along −z), with the margin; the whole view when the box
    reaches behind the eye; None when it projects outside the view."""
    z = -corners_eye[:, 2]
    if np.any(z <= 1e-9):
        return 0, 0, int(width), int(height)
    x = (0.5 + 0.5 * corners_eye[:, 0] / (z * tan_x)) * width
    y = (0.5 + 0.5 * corners_eye[:, 1] / (z * tan_y)) * height
    x0, x1 = max(0, math.floor(x.min() - MARGIN_PX)), min(int(width), math.ceil(x.max() + MARGIN_PX))
    y0, y1 = max(0, math.floor(y.min() - MARGIN_PX)), min(int(height), math.ceil(y.max() + MARGIN_PX))
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, y0, x1 - x0, y1 - y0


def merge_rects(rects) -> list[tuple[int, int, int, int]]:
    """The rectangles (x, y, w, h), any two joined into their bounding one wherever it holds no more
    pixels than both (overlapping or adjacent ones)."""
    return join_while_no_dearer([r for r in rects if r is not None and r[2] > 0 and r[3] > 0],
                                lambda a, b: union_rect([a, b]), lambda r: r[2] * r[3])


def union_rect(rects) -> tuple[int, int, int, int] | None:
    """The bounding (x, y, w, h) of the given rectangles (None entries skipped)."""
    rects = [r for r in rects if r is not None]
    if not rects:
        return None
    x0 = min(r[0] for r in rects)
    y0 = min(r[1] for r in rects)
    x1 = max(r[0] + r[2] for r in rects)
    y1 = max(r[1] + r[3] for r in rects)
    return x0, y0, x1 - x0, y1 - y0


__all__ = ["Region", "Cover", "full_region", "merged", "equirect_regions", "seen_region", "box_scissor", "merge_rects",
           "union_rect", "MARGIN_PX"]
