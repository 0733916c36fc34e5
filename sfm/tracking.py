"""360° KLT feature tracking on equirectangular video (the paper's Sec. 3.1, improved).

Per frame, all points at once (no Python loop over points; loops over frames, the two image
copies and anchor images only):

* **Detection** — Shi–Tomasi corners (``cv2.goodFeaturesToTrack``) with a minimum distance; new
  corners are only looked for outside discs around the live points, so replenishing keeps the
  count up without duplicates. Near the poles detection happens in the rotated copy (below).
* **Frame to frame** — pyramidal KLT (``cv2.calcOpticalFlowPyrLK``) from where the estimated
  camera rotation moves each point (constant angular velocity; the rotation is re-estimated every
  frame from the tracks by a robust Kabsch fit of bearings).
* **Templates** (the paper's change 2: no sliding) — the prediction is refined by KLT against the
  feature's template, the patch where it was (re-)anchored, so errors do not accumulate. The
  template is resampled through the local affine map that the estimated rotation predicts
  between the anchor and the current frame (rotating patches — at the poles, under pitch and
  roll — otherwise bias translation-only KLT by ~0.1 px per degree), optionally composed with an
  estimated residual affine deformation (``template_affine``: perspective change under camera
  translation), and its gain/bias is matched on exposure changes. All points are refined by one
  OpenCV KLT call on two tile mosaics (templates / current image). A template is re-anchored
  after ``max_template_age`` frames or when it no longer matches (error, disagreement with the
  frame-to-frame prediction); the point then continues from the prediction.
* **Seam** (change 1) — KLT runs on images padded left and right by
  ``margin = lk_win_size · 2^lk_levels`` wrapped columns; u is wrapped back into ``[0, W)``.
* **Forward–backward check** (change 4) — every step is tracked back to the previous frame
  (starting from the rotation prior, never from the forward result); a round trip missing by
  more than ``fb_max_error_px`` ends the track, as do KLT failures and errors above
  ``lk_max_error``. A step in which most tracks fail is a cut: all tracks end there.
* **Poles** — a second copy of every frame, rotated 90° about the camera x axis
  (``rotate_equirect(frame, R_x(90°))``, computed once per frame from fixed maps; zenith and nadir
  on its equator), is used for points with ``|latitude| > pole_latitude_deg`` (hysteresis
  ``pole_hysteresis_deg``): positions are converted through bearings, tracked there, converted
  back; templates carry over between the copies through the warp.
* **Backward pass** (change 3) — afterwards the frames are walked in reverse and every track is
  extended before the frame where it was detected, with the same checks, from its first
  appearance's template. An extension stops within ``duplicate_distance_px`` of another track's
  observation in the same frame (no duplicate tracks), and never crosses a cut.

Memory: the whole working-resolution video is held in memory as grey frames (``track_frames``
takes a sequence; RGB input is converted to one ``(N, H, W)`` uint8 array once): 750 frames of
1024×512 are 390 MB. The tracker keeps the padded images (both copies) of the live anchor frames:
at most ``2·max_template_age`` images of ``(W + 2·margin) × H`` bytes (40 MB at 1024×512).

Coordinates follow docs/conventions.md: our pixel centres are at ``i + 0.5``, OpenCV's at ``i``
(``x_cv = u − 0.5``, plus the padding margin). Pixel ↔ bearing goes through ``engine.geometry``.

Quick timing (not a test): ``python -m sfm.tracking --bench [--width 1024] [--frames 60]``.
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.spatial import cKDTree

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import (
    bearing_to_pixel,
    pixel_grid_bearings,
    pixel_to_bearing,
    rotation_from_rotvec,
)
from panocomp.engine.io import load_npz, save_npz
from panocomp.engine.progress import Progress, report

__all__ = ["TrackingParams", "Tracks", "track_frames", "POLE_ROTATION"]

TRACKS_SCHEMA_VERSION = 1

#: The rotation of the pole-tracking copy: ``rotate_equirect(frame, POLE_ROTATION)`` — 90° about
#: the camera x axis. Its output pixel with bearing d' shows the frame's bearing ``R d'``; the
#: zenith lands on its image centre, the nadir on its seam.
POLE_ROTATION = rotation_from_rotvec(np.array([0.5 * np.pi, 0.0, 0.0]))

_EQUIRECT = 0  # point tracked in the frame itself
_ROTATED = 1   # point tracked in the pole copy


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------

@dataclass
class TrackingParams:
    """Every threshold of the tracker. Pixel values are in working-resolution pixels."""

    # --- detection (Shi–Tomasi) ---
    max_features: int = 800
    """Target number of live features at ``reference_width`` × ``reference_width/2``; scaled with the
    image area when ``scale_features_with_area`` (3200 at 2048×1024, 200 at the default 512×256)."""
    reference_width: int = 1024
    scale_features_with_area: bool = True
    quality_level: float = 0.01
    """Shi–Tomasi: corners weaker than this fraction of the strongest one (per region) are ignored."""
    min_distance_px: float = 8.0
    """Minimum distance between detected corners, and radius of the disc around every live point
    in which no new corner is detected."""
    block_size: int = 7
    """Shi–Tomasi neighbourhood (pixels) of the gradient covariance."""
    replenish_every: int = 5
    """Detect new features every this many frames ..."""
    replenish_below: float = 0.8
    """... or at once when the live count falls below this fraction of ``max_features``."""
    min_new_features: int = 1
    """A region is only searched when it lacks at least this many features."""

    # --- KLT ---
    lk_win_size: int = 9
    """Frame-to-frame and forward–backward KLT window side (pixels, odd)."""
    lk_levels: int = 3
    """KLT pyramid levels above the base (OpenCV ``maxLevel``); the seam padding is
    ``lk_win_size · 2^lk_levels`` columns on each side."""
    lk_max_iterations: int = 30
    lk_epsilon: float = 0.01
    lk_min_eigen: float = 1e-4
    """OpenCV ``minEigThreshold``: textureless windows fail (status 0)."""
    lk_max_error: float = 25.0
    """End a track when KLT's mean absolute grey difference over the window exceeds this (0–255)."""
    fb_max_error_px: float = 2.0
    """Forward–backward check: end the track when tracking back to the previous frame misses the
    previous position by more than this (the paper's 2 px)."""
    cut_fraction: float = 0.7
    """When more than this fraction of (at least ``cut_min_tracks``) live tracks fails in one
    step, the step is a cut (new shot, corrupt frame): all tracks end there, and the backward pass
    does not extend across it. (On a cut a few percent of points find a coincidental match that
    passes the forward–backward check.)"""
    cut_min_tracks: int = 20

    # --- templates ---
    max_template_age: int = 30
    """Re-anchor a feature's template (to its current position) after this many frames."""
    anchor_every: int = 5
    """Templates are (re-)anchored only on every this-many-th frame (and on detection frames);
    points that need a new template continue frame to frame until then. Bounds the anchor
    images alive (≈ 2·max_template_age / anchor_every) and so the per-frame cost of resampling
    templates from them; accuracy is practically the same as re-anchoring at once."""
    warp_templates: bool = True
    """Resample each template through the local affine map predicted by the estimated camera
    rotation between its anchor frame and the current frame (rotating / distorting patches near
    the poles and under pitch/roll otherwise bias translation-only KLT by ~0.1 px per degree)."""
    rotation_prior: bool = True
    """Start KLT from where the estimated inter-frame camera rotation (constant angular velocity
    forward; the forward estimate in the backward pass) moves each point."""
    template_win_size: int = 13
    """KLT window side of the refinement against the template (pixels, odd)."""
    template_gain: bool = True
    """Compensate gain (contrast) and bias between template and current patch (exposure) ..."""
    template_gain_min: float = 0.1
    """... when contrast differs by more than this fraction or the mean by more than this
    fraction of 255 (matching the statistics of two windows that are not exactly aligned adds
    noise of its own)."""
    template_affine: bool = True
    """Also estimate each template's residual affine deformation, i.e. what the rotation does not
    predict: perspective change under camera translation (one vectorised inverse-compositional
    Gauss–Newton step per update, the estimate carried over between frames). On the engine.synth
    room with the camera walking 0.9 m/s it halves the tracks' triangulation residuals (median
    0.43 → 0.20 px, p90 1.6 → 1.0 px at 1024×512); off saves ~10 % time."""
    affine_every: int = 3
    """With ``template_affine``: update the deformation of each point every this many frames
    (round robin over the points), to spread the cost (every frame: +25 % time, hardly better)."""
    template_max_deform: float = 0.3
    """With ``template_affine``: re-anchor when the estimated deformation exceeds this (entries
    of A − I)."""
    template_max_shift_px: float = 1.5
    """When template refinement and frame-to-frame prediction disagree by more than this, the
    appearance changed too much: keep the prediction and re-anchor the template."""
    template_max_error: float = 25.0
    """Same, when the template's KLT error exceeds this (0–255 mean absolute difference)."""

    # --- poles ---
    pole_latitude_deg: float = 50.0
    """Points above this |latitude| are tracked (and detected) in the 90°-rotated copy."""
    pole_hysteresis_deg: float = 10.0
    """A point in the rotated copy returns to the frame only below ``pole_latitude_deg`` minus this."""

    # --- termination, output ---
    border_px: float = 2.0
    """End a track whose position comes this close to the top or bottom row of the image it is
    tracked in (left/right wrap; with the pole copy this practically never triggers)."""
    min_track_length: int = 2
    """Tracks with fewer observations are dropped from the result."""
    backward_pass: bool = True
    """Run the backward pass that extends tracks before the frame they were detected in."""
    duplicate_distance_px: float | None = None
    """Backward pass: stop extending a track within this distance (pixels at the equator, as an
    angle) of another track's observation; ``None`` = ``min_distance_px``."""

    def validate(self) -> "TrackingParams":
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise InputError(f"tracking parameters: {what}")

        need(self.max_features >= 1, "max_features must be ≥ 1")
        need(self.reference_width >= 1, "reference_width must be ≥ 1")
        need(0.0 < self.quality_level < 1.0, "quality_level must be in (0, 1)")
        need(self.min_distance_px >= 0, "min_distance_px must be ≥ 0")
        need(self.block_size >= 3, "block_size must be ≥ 3")
        need(self.replenish_every >= 1, "replenish_every must be ≥ 1")
        need(0.0 <= self.replenish_below <= 1.0, "replenish_below must be in [0, 1]")
        need(self.min_new_features >= 1, "min_new_features must be ≥ 1")
        need(self.lk_win_size >= 5 and self.lk_win_size % 2 == 1, "lk_win_size must be odd and ≥ 5")
        need(self.template_win_size >= 5 and self.template_win_size % 2 == 1,
             "template_win_size must be odd and ≥ 5")
        need(0 <= self.lk_levels <= 6, "lk_levels must be in 0…6")
        need(self.lk_max_iterations >= 1 and self.lk_epsilon > 0, "LK termination must be positive")
        need(self.fb_max_error_px > 0, "fb_max_error_px must be > 0")
        need(self.lk_max_error > 0 and self.template_max_error > 0, "LK error limits must be > 0")
        need(self.max_template_age >= 1 and self.anchor_every >= 1, "template ages must be ≥ 1")
        need(self.template_max_shift_px > 0, "template_max_shift_px must be > 0")
        need(self.affine_every >= 1, "affine_every must be ≥ 1")
        need(self.template_gain_min >= 0, "template_gain_min must be ≥ 0")
        need(self.template_max_deform > 0, "template_max_deform must be > 0")
        need(0.0 < self.pole_latitude_deg <= 90.0, "pole_latitude_deg must be in (0, 90]")
        need(0.0 <= self.pole_hysteresis_deg < self.pole_latitude_deg,
             "pole_hysteresis_deg must be in [0, pole_latitude_deg)")
        need(0.0 < self.cut_fraction <= 1.0, "cut_fraction must be in (0, 1]")
        need(self.cut_min_tracks >= 1, "cut_min_tracks must be ≥ 1")
        need(self.border_px >= 0, "border_px must be ≥ 0")
        need(self.min_track_length >= 1, "min_track_length must be ≥ 1")
        need(self.duplicate_distance_px is None or self.duplicate_distance_px >= 0,
             "duplicate_distance_px must be ≥ 0")
        return self

    @property
    def margin_px(self) -> int:
        """Seam padding on each side: the KLT window at the coarsest pyramid level."""
        return int(self.lk_win_size * 2 ** self.lk_levels)

    def features_for(self, width: int, height: int) -> int:
        """``max_features`` at this working size."""
        if not self.scale_features_with_area:
            return int(self.max_features)
        ref = float(self.reference_width) * (self.reference_width / 2.0)
        return max(1, int(round(self.max_features * width * height / ref)))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> "TrackingParams":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise InputError(f"tracking parameters: unknown field(s) {', '.join(unknown)}")
        return cls(**values).validate()


# --------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# input
# --------------------------------------------------------------------------------------------

def _grey_frames(frames) -> tuple[Sequence[np.ndarray] | np.ndarray, int, int, int]:
    """(N, H, W) uint8 frames (a view when already grey), and N, H, W. RGB is converted once.

    A frame source that is not an array but has an (N, H, W) ``shape``, a uint8 ``dtype`` and
    ``frames[i]`` (e.g. :class:`sfm.decoding.DecodingFrames`, still being decoded) is used as is:
    the forward pass only asks for frames it has reached."""
    if not isinstance(frames, np.ndarray) and len(getattr(frames, "shape", ())) == 3 \
            and getattr(frames, "dtype", None) == np.uint8:
        return frames, *frames.shape
    if isinstance(frames, np.ndarray):
        arr = frames
        if arr.dtype != np.uint8:
            raise InputError(f"frames must be uint8, got {arr.dtype}")
        if arr.ndim == 4 and arr.shape[3] == 1:
            arr = arr[..., 0]
        if arr.ndim == 3:
            return arr, arr.shape[0], arr.shape[1], arr.shape[2]
        if arr.ndim == 4 and arr.shape[3] == 3:
            n, h, w = arr.shape[:3]
            grey = np.empty((n, h, w), np.uint8)
            for i in range(n):
                cv2.cvtColor(np.ascontiguousarray(arr[i]), cv2.COLOR_RGB2GRAY, dst=grey[i])
            return grey, n, h, w
        raise InputError(f"frames must be (N, H, W) grey or (N, H, W, 3) RGB, got shape {arr.shape}")
    frames = list(frames)
    n = len(frames)
    if n == 0:
        return np.zeros((0, 0, 0), np.uint8), 0, 0, 0
    first = np.asarray(frames[0])
    if first.ndim not in (2, 3):
        raise InputError(f"frame 0 must be (H, W) or (H, W, 3), got shape {first.shape}")
    h, w = first.shape[:2]
    grey = np.empty((n, h, w), np.uint8)
    for i, f in enumerate(frames):
        f = np.asarray(f)
        if f.dtype != np.uint8:
            raise InputError(f"frame {i} must be uint8, got {f.dtype}")
        if f.shape[:2] != (h, w):
            raise InputError(f"frame {i} has size {f.shape[1]}×{f.shape[0]}, frame 0 {w}×{h}")
        if f.ndim == 3 and f.shape[2] == 1:
            f = f[..., 0]
        if f.ndim == 2:
            grey[i] = f
        elif f.ndim == 3 and f.shape[2] == 3:
            cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY, dst=grey[i])
        else:
            raise InputError(f"frame {i} must be (H, W) or (H, W, 3), got shape {f.shape}")
    return grey, n, h, w


# --------------------------------------------------------------------------------------------
# the sphere: padding, pole copy, coordinate conversion
# --------------------------------------------------------------------------------------------

def _wrap_cols(width: int, margin: int) -> np.ndarray:
    return np.arange(-margin, width + margin) % width


class _Sphere:
    """Padded images and point conversions for one working size."""

    def __init__(self, width: int, height: int, params: TrackingParams, mask: np.ndarray | None):
        self.w, self.h = width, height
        self.m = params.margin_px
        self.cols = _wrap_cols(width, self.m)
        self.r = POLE_ROTATION
        # The pole copy is rotate_equirect(frame, R) (engine.geometry): its maps are computed once
        # here exactly as rotate_equirect/sample_equirect compute them, then reused every frame;
        # the output is the padded copy directly (padding = wrapped columns).
        grid = pixel_grid_bearings(width, height)
        dirs = grid @ self.r.T
        u, v = bearing_to_pixel(dirs, width, height)
        self.map_x = np.ascontiguousarray((u + 0.5).astype(np.float32)[:, self.cols])
        self.map_y = np.ascontiguousarray((v + 0.5).astype(np.float32)[:, self.cols])
        # frame latitude of every pixel of both copies (for the detection regions)
        lat_rot = np.arcsin(np.clip(dirs[..., 1], -1.0, 1.0))
        lat_eq = np.arcsin(np.clip(grid[..., 1], -1.0, 1.0))
        del grid, dirs, u, v
        pole = math.radians(params.pole_latitude_deg)
        region_eq = np.abs(lat_eq) <= pole
        region_rot = np.abs(lat_rot) > pole
        if mask is not None:
            self.usable = mask
            region_eq &= mask
            mask_rot = self.rotate(mask.astype(np.uint8) * 255)[:, self.m:self.m + width] > 127
            region_rot &= mask_rot
        else:
            self.usable = None
        self.region = (region_eq, region_rot)
        # area (solid angle) share of each detection region, for splitting the feature budget
        # (a pixel of either copy covers a solid angle ∝ cos of its latitude in that copy's grid)
        area = np.cos(lat_eq)
        a_eq, a_rot = float(area[region_eq].sum()), float(area[region_rot].sum())
        tot = a_eq + a_rot
        self.area_share = (a_eq / tot, a_rot / tot) if tot > 0 else (0.0, 0.0)
        # rows containing each region (detection runs on that band only)
        self.rows = []
        for reg in self.region:
            rr = np.flatnonzero(reg.any(axis=1))
            if rr.size == 0:
                self.rows.append((0, 0))
            else:
                pad = params.block_size + 2
                self.rows.append((max(0, int(rr[0]) - pad), min(height, int(rr[-1]) + 1 + pad)))

    # --- images ---
    def pad(self, grey: np.ndarray) -> np.ndarray:
        m, w = self.m, self.w
        if m <= w:
            return np.concatenate([grey[:, w - m:], grey, grey[:, :m]], axis=1)
        return np.ascontiguousarray(grey[:, self.cols])

    def rotate(self, grey: np.ndarray) -> np.ndarray:
        """Padded pole copy: columns m … m+W−1 equal ``rotate_equirect(grey, POLE_ROTATION)``."""
        w = self.w
        # the sphere padding of engine.geometry.sample_equirect: one row across each pole (the
        # row rolled by half a turn) and one wrapped column on each side
        top = np.roll(grey[:1], w // 2, axis=1)
        bottom = np.roll(grey[-1:], w // 2, axis=1)
        tall = np.concatenate([top, grey, bottom], axis=0)
        src = np.concatenate([tall[:, -1:], tall, tall[:, :1]], axis=1)
        return cv2.remap(src, self.map_x, self.map_y, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    # --- points ---
    def convert(self, u, v, src: int, dst: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel position in copy ``src`` → copy ``dst`` (``_EQUIRECT`` / ``_ROTATED``)."""
        if src == dst or np.size(u) == 0:
            return np.asarray(u, np.float64), np.asarray(v, np.float64)
        d = pixel_to_bearing(u, v, self.w, self.h)
        # rotated copy: pixel with bearing d' shows frame bearing R d'  →  d' = Rᵀ d
        d = d @ self.r if dst == _ROTATED else d @ self.r.T
        return bearing_to_pixel(d, self.w, self.h)

    def to_frame(self, u, v, mode) -> tuple[np.ndarray, np.ndarray]:
        """Positions in their copies (``mode`` per point) → frame pixel positions."""
        u = np.array(u, np.float64)
        v = np.array(v, np.float64)
        rot = mode == _ROTATED
        if rot.any():
            u[rot], v[rot] = self.convert(u[rot], v[rot], _ROTATED, _EQUIRECT)
        return u, v

    def latitude(self, u_frame, v_frame) -> np.ndarray:
        d = pixel_to_bearing(u_frame, v_frame, self.w, self.h)
        return np.arcsin(np.clip(d[..., 1], -1.0, 1.0))

    def usable_at(self, u_frame, v_frame) -> np.ndarray:
        if self.usable is None:
            return np.ones(np.shape(u_frame), bool)
        c = np.clip(np.floor(u_frame).astype(np.int64), 0, self.w - 1)
        r = np.clip(np.floor(v_frame).astype(np.int64), 0, self.h - 1)
        return self.usable[r, c]


class _Images:
    """Padded images (both copies) of the frames in use, built lazily, dropped when unused."""

    def __init__(self, grey, sphere: _Sphere):
        self.grey = grey
        self.sphere = sphere
        self.cache: dict[tuple[int, int], np.ndarray] = {}

    def get(self, f: int, mode: int) -> np.ndarray:
        key = (f, mode)
        img = self.cache.get(key)
        if img is None:
            g = np.ascontiguousarray(self.grey[f])
            img = self.sphere.pad(g) if mode == _EQUIRECT else self.sphere.rotate(g)
            self.cache[key] = img
        return img

    def retain(self, keys: set) -> None:
        for k in [k for k in self.cache if k not in keys]:
            del self.cache[k]


# --------------------------------------------------------------------------------------------
# live points
# --------------------------------------------------------------------------------------------

def _wrap_half(du, width: int):
    """Horizontal pixel difference taken the short way round, in [−W/2, W/2)."""
    return np.mod(np.asarray(du, np.float64) + 0.5 * width, width) - 0.5 * width


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising Σ‖R a_i − b_i‖² (unit bearings, rows)."""
    hm = a.T @ b
    u, _, vt = np.linalg.svd(hm)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


class _Live:
    """Structure of arrays of the live points. Positions are in the copy given by ``mode``;
    the template is at ``(au, av)`` in copy ``amode`` of frame ``aframe``."""

    _fields = ("tid", "mode", "u", "v", "au", "av", "aframe", "amode", "pending", "lat", "deform")

    def __init__(self):
        self.tid = np.zeros(0, np.int64)
        self.mode = np.zeros(0, np.int8)
        self.u = np.zeros(0)
        self.v = np.zeros(0)
        self.au = np.zeros(0)
        self.av = np.zeros(0)
        self.aframe = np.zeros(0, np.int64)
        self.amode = np.zeros(0, np.int8)
        self.pending = np.zeros(0, bool)  # needs a new template at the next anchor frame
        self.lat = np.zeros(0)            # |frame latitude| (radians) of the current position
        self.deform = np.zeros((0, 4))    # template deformation the rotation does not explain

    def __len__(self) -> int:
        return int(self.tid.size)

    def keep(self, sel: np.ndarray) -> None:
        for f in self._fields:
            setattr(self, f, getattr(self, f)[sel])

    def add(self, tid, mode: int, u, v, frame: int, lat) -> None:
        n = np.size(tid)
        if n == 0:
            return
        u = np.asarray(u, np.float64)
        v = np.asarray(v, np.float64)
        new = dict(tid=np.asarray(tid, np.int64), mode=np.full(n, mode, np.int8), u=u, v=v,
                   au=u.copy(), av=v.copy(), aframe=np.full(n, frame, np.int64),
                   amode=np.full(n, mode, np.int8), pending=np.zeros(n, bool),
                   lat=np.asarray(lat, np.float64), deform=np.zeros((n, 4)))
        for f in self._fields:
            setattr(self, f, np.concatenate([getattr(self, f), new[f]]))

    def reanchor(self, frame: int, max_age: int) -> None:
        sel = self.pending | (np.abs(frame - self.aframe) >= max_age)
        self.aframe[sel] = frame
        self.au[sel] = self.u[sel]
        self.av[sel] = self.v[sel]
        self.amode[sel] = self.mode[sel]
        self.pending[sel] = False
        self.deform[sel] = 0.0


# --------------------------------------------------------------------------------------------
# the tracker
# --------------------------------------------------------------------------------------------

class _Tracker:
    def __init__(self, grey, n: int, h: int, w: int, params: TrackingParams, mask):
        self.p = params
        self.n, self.h, self.w = n, h, w
        self.sphere = _Sphere(w, h, params, mask)
        self.images = _Images(grey, self.sphere)
        self.m = self.sphere.m
        self.max_features = params.features_for(w, h)
        self.win = (params.lk_win_size, params.lk_win_size)
        self.crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, params.lk_max_iterations,
                     params.lk_epsilon)
        self.pole = math.radians(params.pole_latitude_deg)
        self.pole_back = math.radians(params.pole_latitude_deg - params.pole_hysteresis_deg)
        r = int(math.ceil(params.min_distance_px))
        self.disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)) if r > 0 else None
        dup = params.min_distance_px if params.duplicate_distance_px is None else params.duplicate_distance_px
        self.dup_chord = 2.0 * math.sin(0.5 * dup * 2.0 * math.pi / w)
        # a position may be at most this far outside [0, W) in the padded image
        self.reach = self.m - params.lk_win_size
        # template tiles: the KLT window plus room for the refinement to move
        self.twin = (params.template_win_size, params.template_win_size)
        self.tile = params.template_win_size + 2 * (int(math.ceil(params.template_max_shift_px)) + 1)
        # orientation of every frame relative to frame 0: frame-f bearing = G[f] · frame-0 bearing
        self.g = np.repeat(np.eye(3)[None], max(n, 1), axis=0)
        self.copy_rot = np.stack([np.eye(3), self.sphere.r])   # copy bearing → frame bearing
        # per-track bookkeeping (grows)
        self.next_tid = 0
        self.det_frame: list[np.ndarray] = []
        self.det_u: list[np.ndarray] = []
        self.det_v: list[np.ndarray] = []
        # observations per frame: (tid, u, v) in frame pixels
        self.fwd: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * n
        self.bwd: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * n
        self._frame_pos = (np.zeros(0), np.zeros(0))
        self.cuts: set[int] = set()   # frames c whose forward step (c−1 → c) was a cut

    # --- helpers ---------------------------------------------------------------------------
    def _klt(self, prev, nxt, pts, init, levels, win=None):
        out, st, err = cv2.calcOpticalFlowPyrLK(
            prev, nxt, np.ascontiguousarray(pts, np.float32),
            np.array(init, np.float32),  # a copy: OpenCV writes the result into it
            winSize=win or self.win, maxLevel=levels, criteria=self.crit,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, minEigThreshold=self.p.lk_min_eigen)
        return out.reshape(-1, 2), st.reshape(-1).astype(bool), err.reshape(-1)

    def _move(self, u, v, q):
        """Pixel positions moved by a bearing rotation ``q`` (3×3, or one per point)."""
        e = pixel_to_bearing(u, v, self.w, self.h)
        e = e @ q.T if q.ndim == 2 else np.einsum("nij,nj->ni", q, e)
        return bearing_to_pixel(e, self.w, self.h)

    def _predict(self, u, v, mode: int, r):
        """Where a frame rotation ``r`` moves points of copy ``mode`` (unwrapped near u)."""
        if not self.p.rotation_prior:
            return np.asarray(u, np.float64), np.asarray(v, np.float64)
        q = self.copy_rot[mode].T @ r @ self.copy_rot[mode]
        pu, pv = self._move(np.mod(u, self.w), v, q)
        return u + _wrap_half(pu - u, self.w), pv

    def _cv(self, u, v):
        return np.stack([np.asarray(u) - 0.5 + self.m, np.asarray(v) - 0.5], axis=1).astype(np.float32)

    def _frame_bearings(self, u, v, mode):
        e = pixel_to_bearing(np.mod(u, self.w), v, self.w, self.h)
        return np.einsum("nij,nj->ni", self.copy_rot[mode], e)

    def _estimate_rotation(self, live: _Live, x1, ok, fallback):
        """Robust rotation taking frame-p bearings to frame-c bearings from the KLT steps."""
        if ok.sum() < 8:
            return fallback
        dp = self._frame_bearings(live.u[ok], live.v[ok], live.mode[ok])
        dc = self._frame_bearings(x1[ok, 0] + 0.5 - self.m, x1[ok, 1] + 0.5, live.mode[ok])
        px = 2.0 * math.pi / self.w
        r = _kabsch(dp, dc)
        for _ in range(3):
            res = np.linalg.norm(dc - dp @ r.T, axis=1)
            inl = res <= max(3.0 * float(np.median(res)), 0.5 * px)
            if inl.sum() < 8:
                return fallback
            r = _kabsch(dp[inl], dc[inl])
        # a rotation most points disagree with (a cut, a glitch) is no estimate
        res = np.linalg.norm(dc - dp @ r.T, axis=1)
        if np.mean(res <= self.p.fb_max_error_px * px) < 0.5:
            return fallback
        return r

    # --- one step --------------------------------------------------------------------------
    def advance(self, live: _Live, p: int, c: int, r_pc: np.ndarray, estimate: bool) -> np.ndarray:
        """Track the live points from frame p to the adjacent frame c; drop those that fail.

        ``r_pc`` (frame-p bearing → frame-c bearing) is the prior; with ``estimate`` it is
        re-estimated from the tracks and ``G[c]`` set. Returns the rotation used.
        """
        prm, m, w, h = self.p, self.m, self.w, self.h
        if len(live) == 0:
            if estimate:
                self.g[c] = r_pc @ self.g[p]
            return r_pc
        n = len(live)
        ok = np.zeros(n, bool)
        x0 = self._cv(live.u, live.v)
        x1 = np.zeros((n, 2), np.float32)
        groups = [(mode, np.flatnonzero(live.mode == mode)) for mode in (_EQUIRECT, _ROTATED)]
        groups = [(mode, idx) for mode, idx in groups if idx.size]
        # 1. frame to frame (pyramidal), starting from the rotation prior
        for mode, idx in groups:
            gu, gv = self._predict(live.u[idx], live.v[idx], mode, r_pc)
            x, st, err = self._klt(self.images.get(p, mode), self.images.get(c, mode), x0[idx],
                                   self._cv(gu, gv), prm.lk_levels)
            ok[idx] = st & (err <= prm.lk_max_error)
            x1[idx] = x
        # 2. camera rotation between the frames (prior for the next step, template warps)
        prior = r_pc
        if estimate:
            r_pc = self._estimate_rotation(live, x1, ok, r_pc)
            self.g[c] = r_pc @ self.g[p]
        # 3. refinement against each feature's template (warped by the rotation), one KLT call
        sel = ok & ~live.pending
        if sel.any():
            self._refine(live, np.flatnonzero(sel), x1, c)
        # 4. forward–backward check, back to frame p from the rotation *prior* (not the estimate
        #    made from these very forward results: that would steer the way back to the start)
        r_cp = prior.T
        for mode, idx in groups:
            u1 = x1[idx, 0].astype(np.float64) + 0.5 - m
            v1 = x1[idx, 1].astype(np.float64) + 0.5
            gu, gv = self._predict(u1, v1, mode, r_cp)
            back, st, _ = self._klt(self.images.get(c, mode), self.images.get(p, mode), x1[idx],
                                    self._cv(gu, gv), prm.lk_levels)
            fb = np.hypot(back[:, 0] - x0[idx, 0], back[:, 1] - x0[idx, 1])
            ok[idx] &= st & (fb <= prm.fb_max_error_px)
        if estimate and n >= prm.cut_min_tracks and ok.mean() < 1.0 - prm.cut_fraction:
            ok[:] = False          # a cut: the few survivors are coincidences
            self.cuts.add(c)
        u = x1[:, 0].astype(np.float64) + 0.5 - m
        v = x1[:, 1].astype(np.float64) + 0.5
        ok &= np.isfinite(u) & np.isfinite(v)
        ok &= (v >= prm.border_px) & (v <= h - prm.border_px)
        ok &= (u > -self.reach) & (u < w + self.reach)
        u = np.mod(np.where(np.isfinite(u), u, 0.0), w)
        live.u = np.where(u >= w, 0.0, u)
        live.v = v
        live.keep(ok)
        if len(live) == 0:
            self._frame_pos = (np.zeros(0), np.zeros(0))
            return r_pc
        # 5. frame coordinates, pole switching (with hysteresis), mask
        uf, vf = self.sphere.to_frame(live.u, live.v, live.mode)
        lat = np.abs(self.sphere.latitude(uf, vf))
        live.lat = lat
        to_rot = (live.mode == _EQUIRECT) & (lat > self.pole)
        to_eq = (live.mode == _ROTATED) & (lat < self.pole_back)
        if to_rot.any():
            live.u[to_rot], live.v[to_rot] = self.sphere.convert(uf[to_rot], vf[to_rot], _EQUIRECT, _ROTATED)
            live.mode[to_rot] = _ROTATED
        if to_eq.any():
            live.u[to_eq], live.v[to_eq] = uf[to_eq], vf[to_eq]
            live.mode[to_eq] = _EQUIRECT
        if not prm.warp_templates:
            live.pending |= to_rot | to_eq   # an unwarped template is useless in the other copy
        keep = self.sphere.usable_at(uf, vf)
        live.keep(keep)
        self._frame_pos = (uf[keep], vf[keep])
        return r_pc

    def _refine(self, live: _Live, gi: np.ndarray, x1: np.ndarray, c: int) -> None:
        """Refine the predictions ``x1[gi]`` against each feature's template, all points at once.

        The template is the anchor patch resampled through the local affine map from the current
        frame to the anchor frame that the estimated camera rotation predicts (copy to copy, so
        rotating and distorting patches near the poles still match), composed with the point's
        residual deformation when ``template_affine``. The current image is cut into tiles around
        the predictions and one OpenCV KLT call (one level) on the two tile mosaics refines every
        position. Points whose template no longer matches keep their frame-to-frame prediction
        and are re-anchored.
        """
        prm, m = self.p, self.m
        f32 = np.float32
        n = gi.size
        cu = x1[gi, 0].astype(np.float64) + 0.5 - m
        cv_ = x1[gi, 1].astype(np.float64) + 0.5
        if prm.warp_templates:
            j00, j01, j10, j11 = self._template_map(live, gi, cu, cv_, c)
            det = j00 * j11 - j01 * j10
            sane = ((np.abs(det) > 0.25) & (np.abs(det) < 4.0) & (np.abs(j00) + np.abs(j01) < 3.0)
                    & (np.abs(j10) + np.abs(j11) < 3.0))
            if not sane.all():
                live.pending[gi[~sane]] = True
                keep = np.flatnonzero(sane)
                if keep.size == 0:
                    return
                gi = gi[keep]
                j00, j01, j10, j11 = j00[keep], j01[keep], j10[keep], j11[keep]
                n = gi.size
        else:
            j00 = j11 = np.ones(n)
            j01 = j10 = np.zeros(n)
        mc, ma, af = live.mode[gi], live.amode[gi], live.aframe[gi]
        # residual deformation A (current offsets = A · rotation-predicted offsets): the template
        # samples the anchor at  anchor + J · A⁻¹ · y
        d = live.deform[gi]
        a00, a01, a10, a11 = 1.0 + d[:, 0], d[:, 1], d[:, 2], 1.0 + d[:, 3]
        adet = a00 * a11 - a01 * a10
        i00, i01, i10, i11 = a11 / adet, -a01 / adet, -a10 / adet, a00 / adet
        k00, k01 = j00 * i00 + j01 * i10, j00 * i01 + j01 * i11
        k10, k11 = j10 * i00 + j11 * i10, j10 * i01 + j11 * i11
        # --- template tiles (one remap per anchor image)
        s = self.tile
        half = s // 2
        o = np.arange(s, dtype=f32) - half
        ax = (live.au[gi] - 0.5 + m).astype(f32)
        ay = (live.av[gi] - 0.5).astype(f32)
        tmx = ((ax[:, None] + k01.astype(f32)[:, None] * o)[:, :, None]
               + (k00.astype(f32)[:, None] * o)[:, None, :]).reshape(n, s * s)
        tmy = ((ay[:, None] + k11.astype(f32)[:, None] * o)[:, :, None]
               + (k10.astype(f32)[:, None] * o)[:, None, :]).reshape(n, s * s)
        tiles_t = np.empty((n, s * s), np.uint8)
        key = af * 2 + ma
        ukeys = np.unique(key)
        for k in ukeys:
            g = np.flatnonzero(key == k) if ukeys.size > 1 else slice(None)
            tiles_t[g] = cv2.remap(self.images.get(int(k // 2), int(k % 2)), tmx[g], tmy[g],
                                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        tiles_t = tiles_t.reshape(n, s, s)
        # --- current tiles: cut at whole pixels around the predictions (KLT gets the fraction)
        tiles_c = np.empty((n, s, s), np.uint8)
        ox0 = np.zeros(n, np.int64)
        oy0 = np.zeros(n, np.int64)
        for mode in (_EQUIRECT, _ROTATED):
            g = np.flatnonzero(mc == mode)
            if g.size:
                img = self.images.get(c, mode)
                ox0[g] = np.clip(np.rint(x1[gi[g], 0]).astype(np.int64) - half, 0, img.shape[1] - s)
                oy0[g] = np.clip(np.rint(x1[gi[g], 1]).astype(np.int64) - half, 0, img.shape[0] - s)
                tiles_c[g] = sliding_window_view(img, (s, s))[oy0[g], ox0[g]]
        lk_t = self._match_exposure(tiles_t, tiles_c) if prm.template_gain else tiles_t
        # --- one KLT call (single level) on the two tile mosaics
        cols = min(n, 64)
        rows = -(-n // cols)

        def mosaic(t):
            full = np.zeros((rows * cols, s, s), np.uint8)
            full[:n] = t
            return np.ascontiguousarray(full.reshape(rows, cols, s, s).transpose(0, 2, 1, 3)
                                        .reshape(rows * s, cols * s))

        slot = np.arange(n)
        tile_x, tile_y = (slot % cols) * s, (slot // cols) * s
        centre = np.stack([tile_x + half, tile_y + half], axis=1).astype(f32)
        start = np.stack([tile_x + (x1[gi, 0] - ox0), tile_y + (x1[gi, 1] - oy0)], axis=1).astype(f32)
        res, st, err = self._klt(mosaic(lk_t), mosaic(tiles_c), centre, start, 0, self.twin)
        pos = np.stack([res[:, 0] - tile_x + ox0, res[:, 1] - tile_y + oy0], axis=1).astype(f32)
        shift = pos - x1[gi]
        good = st & (err <= prm.template_max_error) & (np.hypot(shift[:, 0], shift[:, 1])
                                                         <= prm.template_max_shift_px)
        # --- residual deformation, re-estimated for a round-robin share of the points
        if prm.template_affine:
            sub = np.flatnonzero(good & ((live.tid[gi] + c) % prm.affine_every == 0))
            if sub.size:
                da, p2, ok2 = self._affine_step(lk_t[sub], pos[sub], mc[sub], c)
                na00 = da[:, 0, 0] * a00[sub] + da[:, 0, 1] * a10[sub]
                na01 = da[:, 0, 0] * a01[sub] + da[:, 0, 1] * a11[sub]
                na10 = da[:, 1, 0] * a00[sub] + da[:, 1, 1] * a10[sub]
                na11 = da[:, 1, 0] * a01[sub] + da[:, 1, 1] * a11[sub]
                nd = np.stack([na00 - 1.0, na01, na10, na11 - 1.0], axis=1)
                sh2 = p2 - x1[gi[sub]]
                ok2 &= ((np.abs(nd).max(axis=1) <= prm.template_max_deform)
                        & (np.hypot(sh2[:, 0], sh2[:, 1]) <= prm.template_max_shift_px))
                upd = sub[ok2]
                pos[upd] = p2[ok2]
                live.deform[gi[upd]] = nd[ok2]
        x1[gi[good]] = pos[good]
        live.pending[gi[~good]] = True

    def _affine_step(self, tiles: np.ndarray, pos: np.ndarray, modes: np.ndarray, c: int):
        """One inverse-compositional Gauss–Newton step of an affine warp (with gain and bias),
        vectorised: ``tiles`` (k, s, s) are the templates as used (already warped by the current
        estimate), ``pos`` the converged positions (padded coordinates of frame c). Returns ΔA
        (current = ΔA · template offsets), the corrected positions and a validity mask. The
        deformation changes slowly, so one step per frame keeps up with it."""
        prm = self.p
        f32 = np.float32
        k, s = tiles.shape[:2]
        r = prm.template_win_size // 2
        a, b = s // 2 - r, s // 2 + r + 1
        t = tiles.astype(f32)
        tpl = t[:, a:b, a:b].reshape(k, -1)
        tx = (0.5 * (t[:, a:b, a + 1:b + 1] - t[:, a:b, a - 1:b - 1])).reshape(k, -1)
        ty = (0.5 * (t[:, a + 1:b + 1, a:b] - t[:, a - 1:b - 1, a:b])).reshape(k, -1)
        o = np.arange(-r, r + 1, dtype=f32)
        gx = np.tile(o, o.size)            # column offset of every window pixel
        gy = np.repeat(o, o.size)          # row offset
        # current patch at the converged positions
        mx = pos[:, 0, None] + gx
        my = pos[:, 1, None] + gy
        iw = np.empty(mx.shape, f32)
        for mode in (_EQUIRECT, _ROTATED):
            g = np.flatnonzero(modes == mode)
            if g.size:
                g = slice(None) if g.size == k else g
                iw[g] = cv2.remap(self.images.get(c, mode), mx[g], my[g], cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE)
        tz = tpl - tpl.mean(axis=1, keepdims=True)
        iz = iw - iw.mean(axis=1, keepdims=True)
        if prm.template_gain:
            gn = np.clip(np.einsum("np,np->n", iz, tz) / np.maximum(np.einsum("np,np->n", tz, tz), 1e-6),
                         0.25, 4.0)
            e = iz / gn[:, None] - tz
        else:
            e = iz - tz
        sd = (tx * gx, tx * gy, ty * gx, ty * gy, tx, ty)
        hess = np.empty((k, 6, 6))
        for i in range(6):
            for j in range(i, 6):
                hess[:, i, j] = hess[:, j, i] = np.einsum("np,np->n", sd[i], sd[j])
        rhs = np.stack([np.einsum("np,np->n", sd[i], e) for i in range(6)], axis=1)
        diag = np.einsum("nii->ni", hess)
        hess[:, np.arange(4), np.arange(4)] += (1e-3 * diag[:, :4].mean(axis=1) + 1e-6)[:, None]
        ok = np.linalg.det(hess[:, 4:, 4:]) > 1e-9 * np.maximum(diag[:, 4:].prod(axis=1), 1e-30)
        hess[~ok] = np.eye(6)
        dp = np.linalg.solve(hess, rhs[:, :, None])[:, :, 0].astype(f32)
        # W ← W ∘ W(Δp)⁻¹:  ΔA = (I + ΔD)⁻¹,  p ← p − ΔA Δt
        m00, m01, m10, m11 = 1 + dp[:, 0], dp[:, 1], dp[:, 2], 1 + dp[:, 3]
        dd = m00 * m11 - m01 * m10
        ok &= np.abs(dd) > 0.5
        dd = np.where(ok, dd, f32(1.0))
        da = np.stack([m11, -m01, -m10, m00], axis=1).reshape(-1, 2, 2) / dd[:, None, None]
        p2 = pos - np.matmul(da, dp[:, 4:, None])[:, :, 0]
        ok &= np.isfinite(p2).all(axis=1)
        return da, p2, ok

    def _template_map(self, live: _Live, gi, cu, cv_, c: int):
        """Local affine map (2×2 per point) from current-copy pixels around ``(cu, cv_)`` in frame
        c to anchor-copy pixels of each point's anchor frame, under the rotation-only model."""
        w = self.w
        n = gi.size
        mc, ma, af = live.mode[gi], live.amode[gi], live.aframe[gi]
        # copy-c bearing → copy-a bearing: Mₐᵀ G_a G_cᵀ M_c
        q = (np.transpose(self.copy_rot[ma], (0, 2, 1)) @ self.g[af]
             @ self.g[c].T[None] @ self.copy_rot[mc])
        # central differences (±1 px)
        uu = np.concatenate([cu + 1.0, cu - 1.0, cu, cu])
        vv = np.concatenate([cv_, cv_, cv_ + 1.0, cv_ - 1.0])
        pu, pv = self._move(np.mod(uu, w), vv, np.concatenate([q, q, q, q]))
        pu, pv = pu.reshape(4, n), pv.reshape(4, n)
        return (0.5 * _wrap_half(pu[0] - pu[1], w), 0.5 * _wrap_half(pu[2] - pu[3], w),
                0.5 * (pv[0] - pv[1]), 0.5 * (pv[2] - pv[3]))

    def _match_exposure(self, tiles_t: np.ndarray, tiles_c: np.ndarray) -> np.ndarray:
        """Templates with the mean and contrast of their current tiles (over the KLT window)
        where these differ clearly (exposure, lighting); matching the statistics of two windows
        that are not exactly aligned adds noise of its own, hence the threshold."""
        n, s = tiles_t.shape[:2]
        r = self.p.template_win_size // 2
        a, b = s // 2 - r, s // 2 + r + 1
        tt = tiles_t[:, a:b, a:b].reshape(n, -1).astype(np.float32)
        ct = tiles_c[:, a:b, a:b].reshape(n, -1).astype(np.float32)
        mt, mc = tt.mean(axis=1), ct.mean(axis=1)
        st = np.sqrt(np.maximum(np.einsum("ij,ij->i", tt, tt) / tt.shape[1] - mt * mt, 0.0))
        sc = np.sqrt(np.maximum(np.einsum("ij,ij->i", ct, ct) / ct.shape[1] - mc * mc, 0.0))
        gain = np.clip(np.where(st > 1.0, sc / np.maximum(st, 1.0), 1.0), 0.25, 4.0)
        fix = np.abs(np.log(gain)) > math.log(1.0 + self.p.template_gain_min)
        fix |= np.abs(mc - mt) > 255.0 * self.p.template_gain_min
        if not fix.any():
            return tiles_t
        out = tiles_t.copy()
        t = tiles_t[fix].astype(np.float32)
        out[fix] = np.clip(np.rint((t - mt[fix, None, None]) * gain[fix][:, None, None]
                                   + mc[fix, None, None]), 0, 255).astype(np.uint8)
        return out

    # --- detection -------------------------------------------------------------------------
    def detect(self, live: _Live, c: int) -> None:
        prm, m, w = self.p, self.m, self.w
        for mode in (_EQUIRECT, _ROTATED):
            region_of = (live.lat > self.pole).astype(np.int8)
            target = int(round(self.max_features * self.sphere.area_share[mode]))
            need = target - int(np.sum(region_of == mode))
            r0, r1 = self.sphere.rows[mode]
            if need < prm.min_new_features or r1 <= r0:
                continue
            b = prm.block_size + 2
            img = np.ascontiguousarray(self.images.get(c, mode)[r0:r1, m - b:m + w + b])
            allowed = np.zeros(img.shape, np.uint8)
            allowed[:, b:b + w] = self.sphere.region[mode][r0:r1]
            if len(live) and self.disc is not None:
                uf, vf = self.sphere.to_frame(live.u, live.v, live.mode)
                pu, pv = self.sphere.convert(uf, vf, _EQUIRECT, mode)
                occ = np.zeros(img.shape, np.uint8)
                row = np.floor(pv).astype(np.int64) - r0
                col = np.floor(pu).astype(np.int64) + b
                for shift in (0, -w, w):   # discs wrap at the seam
                    cc = col + shift
                    sel = (row >= 0) & (row < occ.shape[0]) & (cc >= 0) & (cc < occ.shape[1])
                    occ[row[sel], cc[sel]] = 1
                occ = cv2.dilate(occ, self.disc)
                allowed[occ > 0] = 0
            if not allowed.any():
                continue
            pts = cv2.goodFeaturesToTrack(img, maxCorners=int(need), qualityLevel=prm.quality_level,
                                          minDistance=float(prm.min_distance_px), mask=allowed,
                                          blockSize=prm.block_size, useHarrisDetector=False)
            if pts is None or len(pts) == 0:
                continue
            pts = pts.reshape(-1, 2).astype(np.float64)
            u = np.mod(pts[:, 0] - b + 0.5, w)
            v = pts[:, 1] + r0 + 0.5
            u, v = self._drop_seam_pairs(u, v)
            fu, fv = self.sphere.convert(u, v, mode, _EQUIRECT)
            keep = self.sphere.usable_at(fu, fv)
            u, v, fu, fv = u[keep], v[keep], fu[keep], fv[keep]
            if u.size == 0:
                continue
            tid = np.arange(self.next_tid, self.next_tid + u.size, dtype=np.int64)
            self.next_tid += u.size
            live.add(tid, mode, u, v, c, np.abs(self.sphere.latitude(fu, fv)))
            self.det_frame.append(np.full(u.size, c, np.int64))
            self.det_u.append(fu)
            self.det_v.append(fv)
            self._record(self.fwd, c, tid, fu, fv)

    def _drop_seam_pairs(self, u, v):
        """goodFeaturesToTrack's min distance does not see across the seam: enforce it there.
        Corners come strongest first, so the later one of a close pair is dropped."""
        d = self.p.min_distance_px
        if d <= 0 or u.size < 2:
            return u, v
        near_l = np.flatnonzero(u < d)
        near_r = np.flatnonzero(u > self.w - d)
        if near_l.size == 0 or near_r.size == 0:
            return u, v
        du = u[near_l][:, None] + self.w - u[near_r][None, :]
        dv = v[near_l][:, None] - v[near_r][None, :]
        li, ri = np.nonzero(np.hypot(du, dv) < d)
        keep = np.ones(u.size, bool)
        keep[np.maximum(near_l[li], near_r[ri])] = False
        return u[keep], v[keep]

    @staticmethod
    def _record(store, f, tid, u, v) -> None:
        if np.size(tid) == 0:
            return
        old = store[f]
        new = (np.asarray(tid, np.int64), np.asarray(u, np.float64), np.asarray(v, np.float64))
        store[f] = new if old is None else tuple(np.concatenate([a, b]) for a, b in zip(old, new))

    def _retain(self, live: _Live, frames) -> None:
        keys = {(f, md) for f in frames for md in (_EQUIRECT, _ROTATED)}
        keys |= {(int(a), int(md)) for a, md in set(zip(live.aframe.tolist(), live.amode.tolist()))}
        self.images.retain(keys)

    # --- passes ----------------------------------------------------------------------------
    def forward(self, progress, total) -> None:
        prm = self.p
        live = _Live()
        last_detect = last_anchor = 0
        self.detect(live, 0)
        report(progress, 1, total, f"tracking forward: frame 1/{self.n}, {len(live)} features")
        r_pc = np.eye(3)
        for c in range(1, self.n):
            r_pc = self.advance(live, c - 1, c, r_pc, estimate=True)
            if len(live):
                self._record(self.fwd, c, live.tid, *self._frame_pos)
            low = len(live) < prm.replenish_below * self.max_features
            detect = (c - last_detect >= prm.replenish_every) or low
            if detect or c - last_anchor >= prm.anchor_every:
                live.reanchor(c, prm.max_template_age)
                last_anchor = c
            if detect:
                self.detect(live, c)
                last_detect = c
            self._retain(live, (c,))
            report(progress, c + 1, total, f"tracking forward: frame {c + 1}/{self.n}, "
                                           f"{len(live)} features")

    def backward(self, progress, done, total) -> None:
        if self.n < 2 or self.next_tid == 0:
            report(progress, total, total, "tracking backward: nothing to extend")
            return
        prm = self.p
        det_frame = np.concatenate(self.det_frame)
        det_u, det_v = np.concatenate(self.det_u), np.concatenate(self.det_v)
        order = np.argsort(det_frame, kind="stable")
        starts = np.searchsorted(det_frame[order], np.arange(self.n + 1))
        live = _Live()
        last_anchor = self.n
        for c in range(self.n - 2, -1, -1):
            p = c + 1
            if p in self.cuts:     # never extend across a cut the forward pass found
                live = _Live()
                done += 1
                report(progress, done, total, f"tracking backward: frame {c + 1}/{self.n}, cut")
                continue
            seeds = order[starts[p]:starts[p + 1]]
            if seeds.size:
                fu, fv = det_u[seeds], det_v[seeds]
                lat = np.abs(self.sphere.latitude(fu, fv))
                rot = lat > self.pole
                for mode, sel in ((_EQUIRECT, ~rot), (_ROTATED, rot)):
                    if sel.any():
                        u, v = self.sphere.convert(fu[sel], fv[sel], _EQUIRECT, mode)
                        live.add(seeds[sel], mode, u, v, p, lat[sel])
            self.advance(live, p, c, self.g[c] @ self.g[p].T, estimate=False)
            if len(live):
                uf, vf = self._frame_pos
                # no duplicates: stop near another track's observation in this frame
                d = pixel_to_bearing(uf, vf, self.w, self.h)
                keep = np.ones(len(live), bool)
                other = self.fwd[c]
                if other is not None and other[0].size:
                    tree = cKDTree(pixel_to_bearing(other[1], other[2], self.w, self.h))
                    dist, _ = tree.query(d, k=1, distance_upper_bound=self.dup_chord)
                    keep &= ~np.isfinite(dist)
                if keep.sum() > 1:
                    ki = np.flatnonzero(keep)
                    pairs = cKDTree(d[ki]).query_pairs(self.dup_chord, output_type="ndarray")
                    if len(pairs):
                        a, b = ki[pairs[:, 0]], ki[pairs[:, 1]]
                        keep[np.where(live.tid[a] > live.tid[b], a, b)] = False  # later one yields
                live.keep(keep)
                self._record(self.bwd, c, live.tid, uf[keep], vf[keep])
            if last_anchor - c >= prm.anchor_every:
                live.reanchor(c, prm.max_template_age)
                last_anchor = c
            self._retain(live, (c,))
            done += 1
            report(progress, done, total, f"tracking backward: frame {c + 1}/{self.n}, "
                                          f"{len(live)} extended")

    def result(self) -> Tracks:
        parts = [(f, o) for f, o in enumerate(self.fwd) if o is not None]
        parts += [(f, o) for f, o in enumerate(self.bwd) if o is not None]
        if not parts or self.next_tid == 0:
            return Tracks.empty(self.w, self.h, self.n)
        frame = np.concatenate([np.full(o[0].size, f, np.int64) for f, o in parts])
        tid = np.concatenate([o[0] for _, o in parts])
        u = np.concatenate([o[1] for _, o in parts])
        v = np.concatenate([o[2] for _, o in parts])
        lengths = np.bincount(tid, minlength=self.next_tid)
        keep_track = lengths >= self.p.min_track_length
        new_id = np.cumsum(keep_track) - 1
        sel = keep_track[tid]
        det_frame = np.concatenate(self.det_frame)
        return Tracks(frame[sel], new_id[tid[sel]], u[sel], v[sel], self.w, self.h, self.n,
                      int(keep_track.sum()), det_frame[keep_track])


def _check_mask(mask, h: int, w: int) -> np.ndarray | None:
    if mask is None:
        return None
    mask = np.asarray(mask)
    if mask.ndim == 3 and mask.shape[2] == 1:
        mask = mask[..., 0]
    if mask.shape != (h, w):
        raise InputError(f"mask must be {h}×{w} (H×W) like the frames, got shape {mask.shape}")
    if mask.dtype.kind not in "biuf":
        raise InputError(f"mask must be boolean or numeric, got {mask.dtype}")
    return np.ascontiguousarray(mask != 0)


def track_frames(frames, params: TrackingParams | None = None, mask=None,
                 progress: Progress | None = None) -> Tracks:
    """Track features through an equirectangular video held in memory.

    ``frames``: (N, H, W) grey or (N, H, W, 3) RGB uint8 (array, sequence of frames, or a frame
    source as :func:`_grey_frames` describes). The whole
    video is kept in memory as grey frames (750 × 1024×512 = 390 MB). ``mask``: optional (H, W)
    bool/uint8, True/non-zero = usable; no feature is detected outside it and a track that enters
    the unusable area ends. ``progress`` is updated once per frame and per pass (cancel raises
    ``Cancelled``). Returns :class:`Tracks` (empty for 0 frames, 1 frame or textureless video).
    """
    params = (params or TrackingParams()).validate()
    grey, n, h, w = _grey_frames(frames)
    if n == 0:
        report(progress, 1, 1, "tracking: no frames")
        return Tracks.empty(w, h, 0)
    mask = _check_mask(mask, h, w)
    min_w = 2 * params.lk_win_size
    if w < min_w or h < min_w // 2 or h < params.lk_win_size:
        raise InputError(f"frames of {w}×{h} are too small to track (need at least "
                         f"{min_w}×{max(min_w // 2, params.lk_win_size)} with lk_win_size "
                         f"{params.lk_win_size})")
    tracker = _Tracker(grey, n, h, w, params, mask)
    backward = params.backward_pass and n > 1
    total = n + (n - 1 if backward else 0)
    report(progress, 0, total, "tracking")
    tracker.forward(progress, total)
    if backward:
        tracker.backward(progress, n, total)
    return tracker.result()


# --------------------------------------------------------------------------------------------
# quick timing (not a test): python -m sfm.tracking --bench [--width 1024] [--frames 60]
# --------------------------------------------------------------------------------------------

def _bench_frames(width: int, height: int, n: int, seed: int = 0) -> np.ndarray:
    """A band-limited noise sphere seen by a camera that yaws and pitches (synthetic)."""
    from panocomp.engine.geometry import rotate_equirect

    rng = np.random.default_rng(seed)
    bw, bh = width, height
    d = pixel_grid_bearings(bw, bh)
    tex = np.zeros((bh, bw), np.float64)
    px = 2.0 * np.pi / width
    for _ in range(64):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        lam = rng.uniform(6, 40) * px
        tex += lam * np.cos(2.0 * np.pi / lam * (d @ k) + rng.uniform(0, 2 * np.pi))
    tex = np.tanh(1.5 * tex / tex.std())
    base = (127.5 + 120.0 * tex).astype(np.float32)
    out = np.empty((n, height, width), np.uint8)
    for i in range(n):
        r = rotation_from_rotvec([math.radians(0.8) * i, math.radians(1.5) * i, 0.0])
        out[i] = np.clip(np.rint(rotate_equirect(base, r)), 0, 255).astype(np.uint8)
    return out


def _main(argv=None) -> None:
    import argparse
    import time

    ap = argparse.ArgumentParser(description="time the feature tracker on synthetic frames")
    ap.add_argument("--bench", action="store_true")
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3, help="report the fastest of this many runs")
    ap.add_argument("--cache", help="optional .npy file to keep the synthetic frames in")
    ap.add_argument("--threads", type=int, default=0, help="OpenCV threads (0: OpenCV's default)")
    a = ap.parse_args(argv)
    if a.threads:
        cv2.setNumThreads(a.threads)
    h = a.width // 2
    if a.cache and os.path.exists(a.cache):
        frames = np.load(a.cache, allow_pickle=False)
    else:
        frames = _bench_frames(a.width, h, a.frames)
        if a.cache:
            np.save(a.cache, frames, allow_pickle=False)
    print(f"{a.width}×{h}, {len(frames)} frames (yaw 1.5°/frame + pitch 0.8°/frame), "
          f"{cv2.getNumThreads()} OpenCV threads, {os.cpu_count()} CPUs")
    for backward in (False, True):
        params = TrackingParams(backward_pass=backward)
        best = (math.inf, math.inf)
        for _ in range(a.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            tracks = track_frames(frames, params)
            best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
        print(f"  backward pass {'on ' if backward else 'off'}: {1e3 * best[0] / len(frames):6.1f} ms/frame"
              f" wall, {1e3 * best[1] / len(frames):6.1f} ms/frame CPU (all threads)")
    for k, v in tracks.stats().items():
        print(f"    {k}: {v}")


if __name__ == "__main__":
    _main()
