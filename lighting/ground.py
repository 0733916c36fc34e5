"""The ground plane in the SfM world: the floor below the camera path (RANSAC over the sparse points,
or the user's selection), the camera's height above it and the metric scale that follows from a
measured camera height. Whether up is taken from it: lighting.levelling."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.errors import InputError


@dataclass
class Ground:
    """The ground plane in the SfM world frame and what follows from it."""

    normal: np.ndarray                 # unit, pointing up (towards the cameras)
    offset: float                      # plane: normal·x + offset = 0
    camera_height: float               # median camera height above it, SfM units
    source: str                        # "auto" (RANSAC below the path) or "selection"
    inlier_points: np.ndarray          # (K, 3) the points on the plane
    camera_height_m: float | None = None     # the user's measured camera height
    metric: bool = False                     # the SfM result is in metres already

    @property
    def up(self) -> np.ndarray:
        return self.normal

    @property
    def inliers(self) -> int:
        return len(self.inlier_points)

    @property
    def metres_per_unit(self) -> float | None:
        return self.metres_per_unit_for(self.camera_height)

    def floor_height_along(self, up: np.ndarray) -> float:
        """The floor's height along ``up`` (SfM units): the median of its points' heights."""
        return float(np.median(self.inlier_points @ up))

    def metres_per_unit_for(self, camera_height: float) -> float | None:
        """Scale for a camera ``camera_height`` SfM units above the floor (None without one)."""
        if self.metric:
            return 1.0
        return None if self.camera_height_m is None else float(self.camera_height_m) / camera_height

    def to_dict(self) -> dict:
        return {"normal": [float(v) for v in self.normal], "offset": float(self.offset),
                "up": [float(v) for v in self.normal], "camera_height": float(self.camera_height),
                "camera_height_unit": "metres" if self.metres_per_unit == 1.0 else "SfM units",
                "metres_per_unit": self.metres_per_unit, "inliers": self.inliers,
                "source": self.source}


def fit_ground(points, camera_centres, camera_up=None, selection=None,
               camera_height_m: float | None = None, metric: bool = False) -> Ground:
    """Ground plane: RANSAC over the points below the path, or over the user's ``selection``.

    ``selection``: indices (or a boolean mask) of user-picked points (RANSAC among them from 6
    points on, a least-squares plane below); fewer than 3 or collinear points raise InputError
    (never a NaN plane). With ``camera_height_m`` the scale follows:
    ``metres_per_unit = camera_height_m / camera_height``. ``metric=True`` says the SfM result is
    already in metres (it was tracked with --camera-height).
    """
    from panocomp.sfm.ground_plane import fit_ground_plane, fit_plane

    p = np.asarray(points, np.float64).reshape(-1, 3)
    cams = np.asarray(camera_centres, np.float64).reshape(-1, 3)
    if selection is not None:
        sel = np.asarray(selection)
        if sel.dtype == bool:
            if sel.shape != (len(p),):
                raise InputError(f"the mask has {sel.size} entries for {len(p)} points")
            idx = np.flatnonzero(sel)
        else:
            idx = np.unique(sel.astype(np.int64).reshape(-1))
            if len(idx) and (idx.min() < 0 or idx.max() >= len(p)):
                raise InputError(f"point {int(idx.max()) if idx.max() >= len(p) else int(idx.min())} does "
                                 f"not exist: points.ply has {len(p)} points (0 … {len(p) - 1})")
        if len(idx) < 3:
            raise InputError(f"select at least 3 points for the ground plane (got {len(idx)})")
        normal, offset = fit_plane(p[idx])          # < 3 or (nearly) collinear points: InputError
        on_plane, source = p[idx], "selection"
        if len(idx) >= 6:                            # RANSAC within the selection (stray picks)
            try:
                plane = fit_ground_plane(p[idx], cams, None)
                if int(plane.inliers.sum()) >= 3:
                    normal, offset, on_plane = plane.normal, plane.offset, p[idx][plane.inliers]
            except InputError:
                pass
        if np.median(cams @ normal + offset) < 0:
            normal, offset = -normal, -offset
    else:
        plane = fit_ground_plane(p, cams, camera_up)
        normal, offset, on_plane, source = plane.normal, plane.offset, p[plane.inliers], "auto"
    normal = np.asarray(normal, np.float64)
    heights = cams @ normal + offset
    height = float(np.median(heights))
    if not np.isfinite(height) or height <= 0:
        raise InputError("the ground plane is not below the camera path; select points on the floor")
    if not metric and camera_height_m is not None and not (camera_height_m > 0 and np.isfinite(camera_height_m)):
        raise InputError(f"camera height must be a positive number of metres, got {camera_height_m}")
    return Ground(normal, float(offset), height, source, on_plane, camera_height_m, metric)


__all__ = ["Ground", "fit_ground"]
