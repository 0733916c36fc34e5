"""Ground-truth 3-D points: box corners plus random points on every exposed surface.

Surfaces are the room's floor, ceiling and walls (less the window) and the six faces of each
box; a sample is dropped where it is buried (inside or within ``TOUCH`` of another box, e.g. a
cabinet's back against a wall or a box's bottom on the floor). Colours are the renderer's own
albedo at the point (evaluated by the same GLSL function), sRGB-encoded to 8 bit.
"""
from __future__ import annotations

import numpy as np

from .scene import N_ROOM_SURFACES, Scene, _rng
from panocomp.engine.colour import srgb_oetf

TOUCH = 0.02        # m: box faces closer than this to another box are buried
ROOM_TOUCH = 0.04   # m: room points this close to a box (e.g. behind a shelf) are dropped


def _box_sdf(scene: Scene, p: np.ndarray, skip: int | None = None) -> np.ndarray:
    d = np.full(len(p), np.inf)
    for i, b in enumerate(scene.boxes):
        if i == skip:
            continue
        q = np.abs(b.to_local(p)) - b.size / 2
        d = np.minimum(d, np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))
    return d


def _room_gap(scene: Scene, p: np.ndarray) -> np.ndarray:
    return np.minimum(p - scene.room_min, scene.room_max - p).min(axis=1)


def sample_surface_points(scene: Scene, count: int = 6000, seed_stream: int = 7):
    """Points (N,3), surface ids (N,), face axes (N,) with corners first; about ``count`` samples."""
    rng = _rng(scene.seed, seed_stream)
    lo, hi = scene.room_min, scene.room_max
    size = hi - lo
    faces = []   # (sid, axis, kind, data)
    # room faces: (sid, normal axis, fixed coordinate)
    room_faces = [(0, 1, lo[1]), (1, 1, hi[1]), (2, 0, lo[0]), (3, 0, hi[0]), (4, 2, lo[2]), (5, 2, hi[2])]
    areas = []
    for sid, ax, val in room_faces:
        o = [a for a in range(3) if a != ax]
        areas.append(size[o[0]] * size[o[1]])
        faces.append(("room", sid, ax, val))
    for i, b in enumerate(scene.boxes):
        for ax in range(3):
            o = [a for a in range(3) if a != ax]
            for sgn in (-1.0, 1.0):
                areas.append(b.size[o[0]] * b.size[o[1]])
                faces.append(("box", N_ROOM_SURFACES + i, ax, sgn))
    areas = np.asarray(areas)
    density = count / areas.sum()
    pts, sids, axes = [], [], []
    for (kind, sid, ax, val), area in zip(faces, areas):
        n = rng.poisson(area * density)
        if n == 0:
            continue
        uv = rng.uniform(0, 1, (n, 2))
        o = [a for a in range(3) if a != ax]
        if kind == "room":
            p = np.empty((n, 3))
            p[:, ax] = val
            p[:, o[0]] = lo[o[0]] + uv[:, 0] * size[o[0]]
            p[:, o[1]] = lo[o[1]] + uv[:, 1] * size[o[1]]
            keep = _box_sdf(scene, p) > ROOM_TOUCH
            w = scene.window
            wax = 0 if w["axis"] == "x" else 2
            if sid == {(0, -1): 2, (0, 1): 3, (2, -1): 4, (2, 1): 5}[(wax, w["side"])]:
                a = p[:, 2 - wax]
                inside = ((a > w["h_range"][0]) & (a < w["h_range"][1])
                          & (p[:, 1] > w["y_range"][0]) & (p[:, 1] < w["y_range"][1]))
                keep &= ~inside
        else:
            b = scene.boxes[sid - N_ROOM_SURFACES]
            h = b.size / 2
            loc = np.empty((n, 3))
            loc[:, ax] = val * h[ax]
            loc[:, o[0]] = (uv[:, 0] * 2 - 1) * h[o[0]]
            loc[:, o[1]] = (uv[:, 1] * 2 - 1) * h[o[1]]
            p = b.to_world(loc)
            keep = (_box_sdf(scene, p, skip=sid - N_ROOM_SURFACES) > TOUCH) & (_room_gap(scene, p) > TOUCH)
        pts.append(p[keep])
        sids.append(np.full(keep.sum(), sid))
        axes.append(np.full(keep.sum(), ax))
    # box corners that are not buried in another box or outside the room
    corners, csid, cax = [], [], []
    for i, b in enumerate(scene.boxes):
        c = b.corners()
        ok = (_box_sdf(scene, c, skip=i) > 1e-3) & (_room_gap(scene, c) > -1e-6)
        corners.append(c[ok])
        csid.append(np.full(ok.sum(), N_ROOM_SURFACES + i))
        cax.append(np.full(ok.sum(), 1))
    P = np.concatenate(corners + pts)
    S = np.concatenate(csid + sids).astype(np.int32)
    A = np.concatenate(cax + axes).astype(np.int32)
    return P, S, A


def point_colours(renderer, points, sids, axes) -> np.ndarray:
    """sRGB-encoded uint8 albedo of each point, from the renderer's GLSL albedo function."""
    alb = renderer.albedo(points, sids, axes)
    return np.clip(np.round(255.0 * srgb_oetf(np.clip(alb, 0, 1))), 0, 255).astype(np.uint8)
