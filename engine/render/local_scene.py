"""The local scene of differential rendering: the part of the ground plane the objects can change.

The composite pass evaluates the plane's change inside one rectangle of the plane y = ``ground_y``:
the casters' footprints, their shadows cast along each shadowing light onto the plane, and the reach
of their occlusion of the sky. Outside it the objects change nothing, so nothing is evaluated there;
with no caster near enough (and no shadow reaching the plane) there is no plane at all. Inside it,
the rectangle's parts say where each caster's shadow and each occluder's reach can be, so that a
view evaluates the shadow lookups (most of the plane's cost) only where a shadow can fall.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame_scene import DirectionalLight, Light

OCCLUSION_REACH = 4.0     # an object's occlusion of the sky ends 4 of its radii from its centre
MAX_OCCLUDERS = 8         # render_plane.frag
LAMP_SHADOW_REACH = 20.0  # a shadow of a point level with a lamp ends this many caster radii away


@dataclass(frozen=True)
class Caster:
    """An object that casts: its bounding sphere (shadow frusta) and world bounds (the plane)."""

    centre: np.ndarray
    radius: float
    lo: np.ndarray
    hi: np.ndarray

    @property
    def occluder(self) -> np.ndarray:
        """(x, y, z, r): the sphere the plane pass takes the object for (bounds' centre, the
        geometric mean of the half extents)."""
        half = np.maximum(0.5 * (self.hi - self.lo), 1e-6)
        return np.append(0.5 * (self.lo + self.hi), float(np.prod(half)) ** (1.0 / 3.0))


def rect_corners(rect, y: float) -> np.ndarray:
    """The four corners (in order) of a rectangle (x0, z0, x1, z1) of the plane at height y."""
    x0, z0, x1, z1 = rect
    return np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]], np.float64)


@dataclass(frozen=True)
class PlanePatch:
    """The rectangle of the plane to draw (x0, z0, x1, z1), its height and the occluders near it;
    ``parts``: (rectangle, whether a shadow can fall in it) for each caster's shadow from each
    shadowing light and each occluder's reach, together holding every point the objects change."""

    rect: tuple[float, float, float, float]
    y: float
    occluders: np.ndarray          # (k, 4)
    parts: tuple = ()

    def corners(self) -> np.ndarray:
        return rect_corners(self.rect, self.y)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1)
                     for k in (0, 1)])


def _shadow_points(corners: np.ndarray, light: Light, y: float, radius: float) -> np.ndarray | None:
    """Where a box's corners' shadows fall on the plane y (None: the light does not shade it)."""
    above = np.maximum(corners[:, 1] - y, 0.0)
    if isinstance(light, DirectionalLight):
        d = np.asarray(light.direction, np.float64)
        d = d / np.linalg.norm(d)
        if d[1] <= 1e-3:
            return None
        ground = corners - d[None, :] * (above / d[1])[:, None]
    else:
        p = np.asarray(light.position, np.float64)
        if p[1] <= y:
            return None
        away = corners - p[None, :]
        t = above / np.maximum(-away[:, 1], 1e-9)
        t = np.minimum(t, LAMP_SHADOW_REACH * radius / np.maximum(np.linalg.norm(away, axis=1), 1e-9))
        ground = corners + away * t[:, None]
    ground[:, 1] = y
    return ground


def plane_patch(ground_y: float | None, casters: list[Caster], shadowing: list[Light]) -> PlanePatch | None:
    """The rectangle of the plane the casters change (their shadows from the ``shadowing`` lights,
    their occlusion of the sky), or None when they change none of it."""
    if ground_y is None or not casters:
        return None
    y = float(ground_y)
    parts, occluders = [], []                         # (points on the plane, shadowed)
    for c in casters:
        occ = c.occluder
        if c.hi[1] <= y:
            continue                                  # under the floor
        height = occ[1] - y
        reach = OCCLUSION_REACH * occ[3]
        if 0.0 < height < reach:
            occluders.append(occ)
            r = np.sqrt(reach * reach - height * height)
            parts.append(([[occ[0] - r, y, occ[2] - r], [occ[0] + r, y, occ[2] + r]], False))
        corners = _box_corners(c.lo, c.hi)
        for light in shadowing:
            ground = _shadow_points(corners, light, y, c.radius)
            if ground is not None:
                parts.append((list(ground) + [[c.lo[0], y, c.lo[2]], [c.hi[0], y, c.hi[2]]], True))
    if not parts:
        return None
    pts = np.concatenate([np.asarray(p, np.float64) for p, _ in parts])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * float(np.max(hi - lo)) + 1e-6         # room for the soft edges
    boxes = []
    for p, shadowed in parts:
        plo, phi = np.min(p, axis=0), np.max(p, axis=0)
        boxes.append(((plo[0] - pad, plo[2] - pad, phi[0] + pad, phi[2] + pad), shadowed))
    occluders.sort(key=lambda o: -o[3])
    return PlanePatch((lo[0] - pad, lo[2] - pad, hi[0] + pad, hi[2] + pad), y,
                      np.asarray(occluders[:MAX_OCCLUDERS], np.float64).reshape(-1, 4), tuple(boxes))


__all__ = ["Caster", "PlanePatch", "plane_patch", "rect_corners", "OCCLUSION_REACH", "MAX_OCCLUDERS"]
