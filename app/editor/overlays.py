"""What the viewport can draw over the shot besides the objects (Qt-free): the SfM's sparse points,
the camera path, the ground plane as a grid and the light probes, all in the levelled world, read
once per document / results change from the stage outputs (never per repaint), and drawn through
the viewport's :class:`~.view_camera.Projector` onto its :class:`~.viewport_gl.Canvas2D`.

The light entry holds the levelled camera path, the floor and the probes; the sparse points are
the track entry's ``points.ply`` (SfM world) turned by the light entry's levelling rotation
(``stabilisation.npz`` ``levelling``), as the light stage levels the trajectory.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

OVERLAYS = ("points", "path", "grid", "probes")
OVERLAY_LABELS = {"points": "Points", "path": "Path", "grid": "Grid", "probes": "Probes"}
OVERLAY_TIPS = {"points": "the sparse points of the camera tracking", "path": "the camera path",
                "grid": "the ground plane as a grid (1 m squares with a scale)", "probes": "the light probes"}
MAX_POINTS = 20000                # drawn at most (an even subsample)
GRID_HALF_EXTENT_M = 10.0         # the grid reaches this far around the camera's foot
GRID_STEP_M = 1.0

POINT_COLOUR = (0.45, 0.85, 1.0, 0.75)
PATH_COLOUR = (1.0, 0.85, 0.2, 0.9)
GRID_COLOUR = (1.0, 1.0, 1.0, 0.28)
GRID_AXIS_COLOUR = (1.0, 1.0, 1.0, 0.5)
PROBE_COLOUR = (1.0, 0.35, 0.9, 0.95)
PICKED_COLOUR = (1.0, 0.3, 0.2, 1.0)


@dataclass
class OverlayData:
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # levelled world
    point_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))   # their rows of points.ply
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))     # camera centres per frame
    floor_y: float | None = None
    metres_per_unit: float | None = None
    probes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def unit(self) -> float:
        """One metre in scene units (one scene unit without a scale)."""
        return 1.0 / (self.metres_per_unit or 1.0)


def load_overlay_data(project, entry=None) -> OverlayData:
    """The overlays of the project's current light entry (``entry``: looked up already); empty
    ones where a file is missing."""
    from panocomp.app.pipeline.light_stage import light_result
    from panocomp.engine.errors import PanocompError
    from panocomp.engine.geometry import read_tum

    data = OverlayData()
    try:
        entry = light_result(project) if entry is None else entry
    except (PanocompError, OSError, ValueError):
        entry = None
    if entry is None:
        return data
    try:
        ground = json.loads((entry / "ground.json").read_text("utf-8"))
        floor = ground.get("floor_y_levelled")
        data.floor_y = None if floor is None else float(floor)
        data.metres_per_unit = float(ground["metres_per_unit"]) if ground.get("metres_per_unit") else None
    except (OSError, ValueError, TypeError):
        pass
    try:
        data.path = read_tum(entry / "trajectory_levelled.tum").centres
    except (PanocompError, OSError, ValueError):
        pass
    try:
        doc = json.loads((entry / "probes" / "probes.json").read_text("utf-8"))
        data.probes = np.array([p["position"] for p in doc.get("probes", [])], np.float64).reshape(-1, 3)
    except (OSError, ValueError, TypeError, KeyError):
        pass
    data.points, data.point_index = _levelled_points(project, entry)
    return data


def _levelled_points(project, entry) -> tuple[np.ndarray, np.ndarray]:
    from panocomp.app.pipeline.track_stage import find_track_result
    from panocomp.engine.errors import PanocompError
    from panocomp.engine.io import read_ply

    try:
        with np.load(entry / "stabilisation.npz", allow_pickle=False) as z:
            levelling = np.asarray(z["levelling"], np.float64).reshape(3, 3)
        _, track = find_track_result(project)
        points, _ = read_ply(track / "points.ply")
    except (PanocompError, OSError, ValueError, KeyError):
        return np.zeros((0, 3)), np.zeros(0, int)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    index = np.nonzero(np.all(np.isfinite(points), axis=1))[0]
    if len(index) > MAX_POINTS:
        index = index[np.linspace(0, len(index) - 1, MAX_POINTS).astype(int)]
    return points[index] @ levelling.T, index


def nearest_point(projector, data: OverlayData, x: float, y: float, within_px: float = 6.0) -> int | None:
    """The points.ply row of the sparse point drawn nearest to (x, y), if within ``within_px``."""
    if not len(data.points):
        return None
    uv, ok = projector.project(data.points)
    d = np.where(ok, np.hypot(uv[:, 0] - x, uv[:, 1] - y), np.inf)
    k = int(np.argmin(d))
    return int(data.point_index[k]) if d[k] <= within_px else None


def grid_segments(data: OverlayData, around) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) world segments of the ground grid around the point ``around`` (the camera)."""
    if data.floor_y is None:
        return np.zeros((0, 3)), np.zeros((0, 3))
    step, half = GRID_STEP_M * data.unit, GRID_HALF_EXTENT_M * data.unit
    c = np.asarray(around, np.float64).reshape(3)
    x0, z0 = np.round(c[0] / step) * step, np.round(c[2] / step) * step
    ticks = np.arange(-half, half + 0.5 * step, step)
    y = data.floor_y
    a = [[x0 + t, y, z0 - half] for t in ticks] + [[x0 - half, y, z0 + t] for t in ticks]
    b = [[x0 + t, y, z0 + half] for t in ticks] + [[x0 + half, y, z0 + t] for t in ticks]
    return np.array(a), np.array(b)


def draw_overlays(canvas, projector, data: OverlayData, shown: set[str], frame: int, picked=()) -> None:
    """The overlays named in ``shown`` for ``frame``; ``picked``: points.ply rows picked (floor points)."""
    if "grid" in shown and data.floor_y is not None:
        a, b = grid_segments(data, projector.centre)
        canvas.segments(projector.segments(a, b), GRID_COLOUR, 1.0)
        foot = np.array([projector.centre[0], data.floor_y, projector.centre[2]])
        cross = 0.3 * data.unit
        canvas.segments(projector.segments([foot - [cross, 0, 0], foot - [0, 0, cross]],
                                           [foot + [cross, 0, 0], foot + [0, 0, cross]]), GRID_AXIS_COLOUR, 2.0)
    if "points" in shown and len(data.points):
        uv, ok = projector.project(data.points)
        canvas.points(uv[ok], POINT_COLOUR, 2.5)
        chosen = np.isin(data.point_index, np.asarray(list(picked), int)) & ok
        canvas.points(uv[chosen], PICKED_COLOUR, 6.0)
    if "path" in shown and len(data.path) > 1:
        canvas.segments(projector.polyline(data.path), PATH_COLOUR, 2.0)
        keys = data.path[:: max(1, len(data.path) // 50)]
        uv, ok = projector.project(keys)
        canvas.points(uv[ok], PATH_COLOUR, 4.0)
    if "probes" in shown and len(data.probes):
        uv, ok = projector.project(data.probes)
        for p in uv[ok]:
            r = 6.0
            canvas.polygon(p + np.array([[0, -r], [r, 0], [0, r], [-r, 0]]), PROBE_COLOUR)


__all__ = ["OverlayData", "load_overlay_data", "nearest_point", "grid_segments", "draw_overlays", "OVERLAYS", "OVERLAY_LABELS",
           "OVERLAY_TIPS"]
