"""Feature tracks as flat observation arrays, and their NPZ file (``tracks.npz``)."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import pixel_to_bearing
from panocomp.engine.io import load_npz, save_npz

__all__ = ["Tracks", "TRACKS_SCHEMA_VERSION"]

TRACKS_SCHEMA_VERSION = 1


def _i32(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a).astype(np.int32, copy=False).ravel())


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).ravel())


@dataclass
class Tracks:
    """Feature tracks as flat observation arrays (one entry per observation).

    Observations are sorted by ``(frame, track)``; a track has at most one observation per frame.
    ``u, v`` are continuous pixel coordinates in our convention (centre of pixel i at i + 0.5),
    u wrapped into ``[0, width)``. Track ids are ``0 … n_tracks−1``. ``detected_frame[t]`` is the
    frame in which track t's feature was detected in the forward pass (its template's origin);
    the track may start earlier thanks to the backward pass.
    """

    frame: np.ndarray
    track: np.ndarray
    u: np.ndarray
    v: np.ndarray
    width: int
    height: int
    n_frames: int
    n_tracks: int
    detected_frame: np.ndarray | None = None
    breaks: dict | None = None
    """What the tracker did at cuts (not saved): ``{"cuts": [frames], "reacquired": [{"frame",
    "from_frame", "tracks", "of"}]}`` (sfm.reacquire); None when not tracked here."""

    def __post_init__(self) -> None:
        self.frame, self.track = _i32(self.frame), _i32(self.track)
        self.u, self.v = _f64(self.u), _f64(self.v)
        self.width, self.height = int(self.width), int(self.height)
        self.n_frames, self.n_tracks = int(self.n_frames), int(self.n_tracks)
        n = self.frame.size
        if not (self.track.size == self.u.size == self.v.size == n):
            raise ValueError("Tracks: frame, track, u, v must have the same length")
        if n:
            if self.frame.min() < 0 or self.frame.max() >= self.n_frames:
                raise ValueError("Tracks: frame index out of range")
            if self.track.min() < 0 or self.track.max() >= self.n_tracks:
                raise ValueError("Tracks: track id out of range")
            if not (np.all(np.isfinite(self.u)) and np.all(np.isfinite(self.v))):
                raise ValueError("Tracks: u, v must be finite")
            order = np.lexsort((self.track, self.frame))
            if np.any(order != np.arange(n)):
                self.frame, self.track = self.frame[order], self.track[order]
                self.u, self.v = self.u[order], self.v[order]
        if self.detected_frame is None:
            self.detected_frame = self.first_frames()
        self.detected_frame = _i32(self.detected_frame)
        if self.detected_frame.size != self.n_tracks:
            raise ValueError("Tracks: detected_frame must have n_tracks entries")

    # --- access ---
    def __len__(self) -> int:
        return int(self.frame.size)

    @classmethod
    def empty(cls, width: int = 0, height: int = 0, n_frames: int = 0) -> "Tracks":
        z = np.zeros(0)
        return cls(z, z, z, z, width, height, n_frames, 0, np.zeros(0, np.int32))

    def bearings(self) -> np.ndarray:
        """(N, 3) unit bearings of the observations (camera frame of their frame)."""
        if len(self) == 0:
            return np.zeros((0, 3))
        return pixel_to_bearing(self.u, self.v, self.width, self.height)

    def track_lengths(self) -> np.ndarray:
        """(n_tracks,) number of observations of each track."""
        return np.bincount(self.track, minlength=self.n_tracks).astype(np.int64)

    def first_frames(self) -> np.ndarray:
        """(n_tracks,) first frame of each track (−1 for a track without observations)."""
        first = np.full(self.n_tracks, np.iinfo(np.int32).max, np.int64)
        np.minimum.at(first, self.track, self.frame)
        first[first == np.iinfo(np.int32).max] = -1
        return first

    def last_frames(self) -> np.ndarray:
        last = np.full(self.n_tracks, -1, np.int64)
        np.maximum.at(last, self.track, self.frame)
        return last

    def in_frame(self, i: int) -> np.ndarray:
        """Indices of the observations in frame i (sorted by track id)."""
        lo, hi = np.searchsorted(self.frame, [i, i + 1])
        return np.arange(lo, hi)

    def of_track(self, t: int) -> np.ndarray:
        """Indices of track t's observations, in frame order."""
        return np.flatnonzero(self.track == t)

    def features_per_frame(self) -> np.ndarray:
        return np.bincount(self.frame, minlength=self.n_frames).astype(np.int64)

    def stats(self) -> dict:
        """Summary numbers for reports (no NaN: empty inputs give zeros)."""
        per_frame = self.features_per_frame()
        lengths = self.track_lengths()
        seam = 0
        if len(self) > 1:
            order = np.lexsort((self.frame, self.track))
            t, u = self.track[order], self.u[order]
            jump = (t[1:] == t[:-1]) & (np.abs(np.diff(u)) > 0.5 * self.width)
            seam = int(np.unique(t[1:][jump]).size)
        high = 0
        if len(self):
            lat = np.degrees(np.arcsin(np.clip(self.bearings()[:, 1], -1.0, 1.0)))
            high = int(np.unique(self.track[np.abs(lat) > 60.0]).size)
        extended = int(np.sum(self.first_frames() < self.detected_frame)) if self.n_tracks else 0
        return {
            "n_frames": self.n_frames,
            "n_tracks": self.n_tracks,
            "n_observations": len(self),
            "features_per_frame_mean": float(per_frame.mean()) if per_frame.size else 0.0,
            "features_per_frame_min": int(per_frame.min()) if per_frame.size else 0,
            "mean_track_length": float(lengths.mean()) if lengths.size else 0.0,
            "max_track_length": int(lengths.max()) if lengths.size else 0,
            "tracks_crossing_seam": seam,
            "tracks_above_60deg": high,
            "tracks_extended_backward": extended,
        }

    # --- files ---
    def save(self, path: str | os.PathLike) -> None:
        """NPZ without pickle (``engine.io.save_npz``, atomic)."""
        save_npz(path, schema_version=np.int64(TRACKS_SCHEMA_VERSION), frame=self.frame,
                 track=self.track, u=self.u, v=self.v, width=np.int64(self.width),
                 height=np.int64(self.height), n_frames=np.int64(self.n_frames),
                 n_tracks=np.int64(self.n_tracks), detected_frame=self.detected_frame,
                 first_frame=self.first_frames().astype(np.int32))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Tracks":
        z = load_npz(path)
        need = ("schema_version", "frame", "track", "u", "v", "width", "height", "n_frames", "n_tracks")
        missing = [k for k in need if k not in z]
        if missing:
            raise InputError(f"not a tracks file (missing {', '.join(missing)})", path)
        version = int(z["schema_version"])
        if version > TRACKS_SCHEMA_VERSION:
            raise InputError(f"tracks file schema {version} is newer than this program "
                             f"({TRACKS_SCHEMA_VERSION})", path)
        try:
            for k in ("frame", "track", "detected_frame"):
                if k in z and z[k].dtype.kind not in "iu":
                    raise ValueError(f"{k} must be integer")
            return cls(z["frame"], z["track"], z["u"], z["v"], int(z["width"]), int(z["height"]),
                       int(z["n_frames"]), int(z["n_tracks"]), z.get("detected_frame"))
        except (ValueError, TypeError) as exc:
            raise InputError(f"invalid tracks file ({exc})", path) from None
