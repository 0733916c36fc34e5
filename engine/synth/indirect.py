"""The synthetic room's indirect light, consistent with the radiance the room itself shows.

A surface's irradiance is its direct light (the sun through the window, or the lamp, with hard
shadows) plus the indirect light of everything else it sees: the other surfaces and the sky
through the window. That second term is solved here once per scene as a fixed point,
``E = G(E)``: render the room (emitters hidden: they are the direct term) from a grid of free
points with the current indirect irradiance, average the maps, cosine-integrate them into an
irradiance map by surface normal, repeat. Each round adds one bounce, so it converges like ρ̄ⁿ
(ρ̄ ≈ 0.3 here). Visibility and position are ignored (one map for the room), but a Lambertian
card lit by what a probe in the room sees now gets what the floor beside it gets — the check
the compositing engine is held to.
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles

AMBIENT_SIZE = (32, 16)     # the irradiance map by normal (equirect, world frame)
GATHER_WIDTH = 64           # the room seen from each gather point
ROUNDS, TOLERANCE = 24, 1e-3


def gather_points(scene) -> np.ndarray:
    """A 3 × 3 × 2 grid over the room's inner part, less the points within 15 cm of a box or wall."""
    lo, hi = scene.room_min, scene.room_max
    f = np.array([0.25, 0.5, 0.75])
    grid = np.stack(np.meshgrid(f, [0.3, 0.6], f, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = lo + grid * (hi - lo)
    free = pts[scene.distance_to_obstacles(pts) > 0.15]
    return free if len(free) else (0.5 * (lo + hi))[None]


def cosine_integral(radiance: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Irradiance E(n) = ∫ L(ω) max(0, n·ω) dω (…, 3) at unit ``normals`` (…, 3) of an equirect
    radiance map (its frame)."""
    h, w = radiance.shape[:2]
    dirs = pixel_grid_bearings(w, h).reshape(-1, 3)
    omega = np.repeat(row_solid_angles(w, h), w)
    n = np.asarray(normals, np.float64)
    weights = np.maximum(n.reshape(-1, 3) @ dirs.T, 0.0) * omega
    return (weights @ np.asarray(radiance, np.float64).reshape(-1, 3)).reshape(n.shape)


def solve_indirect(scene, ctx=None) -> np.ndarray:
    """(16, 32, 3) float32: the room's indirect irradiance by surface normal (see the module doc)."""
    from .renderer import SynthRenderer

    points = gather_points(scene)
    normals = pixel_grid_bearings(*AMBIENT_SIZE)
    E = np.zeros((AMBIENT_SIZE[1], AMBIENT_SIZE[0], 3))
    with SynthRenderer(scene, GATHER_WIDTH, 1, ctx=ctx, ambient=E, hide_emitters=True) as gather:
        for _ in range(ROUNDS):
            seen = np.mean([gather.render(np.eye(3), p)[..., :3] for p in points], axis=0)
            new = cosine_integral(seen, normals)
            done = np.max(np.abs(new - E)) <= TOLERANCE * max(float(np.max(new)), 1e-12)
            E = new
            if done:
                break
            gather.set_ambient(E)
    if not np.all(np.isfinite(E)):
        raise RuntimeError("the synthetic room's indirect light did not converge (NaN or inf)")
    return E.astype(np.float32)


__all__ = ["solve_indirect", "cosine_integral", "gather_points", "AMBIENT_SIZE"]
