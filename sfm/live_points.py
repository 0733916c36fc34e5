"""The points the tracker is following, as a structure of arrays (one entry per point)."""
from __future__ import annotations

import numpy as np


class LivePoints:
    """Positions are in the view (``sphere_views.EQUIRECT`` / ``ROTATED``) given by ``view``; the
    template is at ``(anchor_u, anchor_v)`` in view ``anchor_view`` of frame ``anchor_frame``."""

    _fields = ("track_id", "view", "u", "v", "anchor_u", "anchor_v", "anchor_frame", "anchor_view",
               "needs_anchor", "abs_latitude", "deformation")

    def __init__(self):
        self.track_id = np.zeros(0, np.int64)
        self.view = np.zeros(0, np.int8)
        self.u = np.zeros(0)
        self.v = np.zeros(0)
        self.anchor_u = np.zeros(0)
        self.anchor_v = np.zeros(0)
        self.anchor_frame = np.zeros(0, np.int64)
        self.anchor_view = np.zeros(0, np.int8)
        self.needs_anchor = np.zeros(0, bool)  # needs a new template at the next anchor frame
        self.abs_latitude = np.zeros(0)        # |frame latitude| (radians) of the current position
        self.deformation = np.zeros((0, 4))    # template deformation the rotation does not explain

    def __len__(self) -> int:
        return int(self.track_id.size)

    def copy(self) -> "LivePoints":
        out = LivePoints()
        for f in self._fields:
            setattr(out, f, getattr(self, f).copy())
        return out

    def keep(self, sel: np.ndarray) -> None:
        for f in self._fields:
            setattr(self, f, getattr(self, f)[sel])

    def add(self, track_id, view: int, u, v, frame: int, abs_latitude) -> None:
        """New points, anchored where they are."""
        n = np.size(track_id)
        if n == 0:
            return
        u = np.asarray(u, np.float64)
        v = np.asarray(v, np.float64)
        new = dict(track_id=np.asarray(track_id, np.int64), view=np.full(n, view, np.int8), u=u, v=v,
                   anchor_u=u.copy(), anchor_v=v.copy(), anchor_frame=np.full(n, frame, np.int64),
                   anchor_view=np.full(n, view, np.int8), needs_anchor=np.zeros(n, bool),
                   abs_latitude=np.asarray(abs_latitude, np.float64), deformation=np.zeros((n, 4)))
        for f in self._fields:
            setattr(self, f, np.concatenate([getattr(self, f), new[f]]))

    def reanchor(self, frame: int, max_age: int) -> None:
        """New templates in ``frame`` for the points that need one or whose template is too old."""
        sel = self.needs_anchor | (np.abs(frame - self.anchor_frame) >= max_age)
        self.anchor_frame[sel] = frame
        self.anchor_u[sel] = self.u[sel]
        self.anchor_v[sel] = self.v[sel]
        self.anchor_view[sel] = self.view[sel]
        self.needs_anchor[sel] = False
        self.deformation[sel] = 0.0
