"""360° video stabilisation: every frame resampled into one levelled world frame (paper Sec. 4).

Frame ``i`` of a camera with camera-to-world rotation ``R_wc,i`` shows, at camera bearing ``b``, the
world direction ``R_wc,i · b``. The stabilised frame shows at pixel bearing ``d`` the *world*
direction ``d`` — it samples the raw frame at ``b = R_wc,iᵀ · d`` ("rotate the camera by Rᵀ", paper
Sec. 4), i.e. it is ``engine.geometry.rotate_equirect(frame_i, R_wc,iᵀ)`` (rotate_equirect's
output bearing d samples its input at ``rotation · d``).

The transpose: :func:`viewport_sampling_rotation` is ``M = Sᵀ`` (``S = R_wc`` without levelling),
and the shader samples the raw frame at ``M · d`` (``stab_sample_raw``: ``sample_rotation *
world_dir``; the matrix is uploaded transposed because GLSL's ``mat3`` is column-major, so in the
shader it is ``M`` itself). docs/conventions.md ("Images of the sphere rotated") gives the same
rule; tests/test_stabilise.py checks it against the synthetic renderer's ground truth (its sun
falls on scene.json's sun pixel only with ``R_wcᵀ``) and the GLSL snippet against
:func:`sample_raw_frame`.

Levelling: the SfM world frame is the first camera's (tilted as the camera was held). A fixed
rotation ``L`` maps the measured up direction (ground-plane normal, vertical vanishing direction, or
a given vector) to ``+y`` with the smallest turn, so the heading stays the SfM world's. The
stabilising rotation of frame i is ``S_i = L · R_wc,i`` (levelled-world-from-camera); positions in
the levelled world are ``L · c``.

Two ways to apply it:

- on the fly on the GPU (the viewport): a shader multiplies the world direction of a screen pixel by
  :func:`viewport_sampling_rotation` ``M_i = S_iᵀ`` and samples the raw frame there
  (``resources/shaders/stabilise_sample.glsl``; :func:`sample_raw_frame` is the numpy reference);
- as a file: :func:`stabilise_video` streams the video in chunks and writes an H.264 file with 360°
  metadata (``panocomp stabilise``).

Where up comes from: lighting.levelling (the policy), lighting.ground (the floor's plane),
lighting.vertical_lines (the vertical vanishing direction).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory, pixel_grid_bearings, pixel_to_bearing, rotate_equirect, sample_equirect
from panocomp.engine.progress import Progress, report

SHADER_FILE = "stabilise_sample.glsl"


# --------------------------------------------------------------------------------------------
# levelling


def unit_vector(v, what: str = "vector") -> np.ndarray:
    """``v`` as a unit 3-vector; InputError naming ``what`` when it is not 3 finite numbers or is zero."""
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what} must be 3 finite numbers, got {v!r}")
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise InputError(f"{what} must not be the zero vector")
    return a / n


def levelling_rotation(up) -> np.ndarray:
    """The smallest rotation L with ``L · up = +y`` (identity when up is already +y)."""
    u = unit_vector(up, "up direction")
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(u, y)
    s = float(np.linalg.norm(axis))
    c = float(np.clip(u @ y, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        return np.diag([1.0, -1.0, -1.0])            # upside down: half turn about x
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    angle = np.arctan2(s, c)
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def mean_camera_up(rotations) -> np.ndarray:
    """Unit mean of the cameras' y axes in world coordinates (the fallback up direction)."""
    r = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
    m = r[:, :, 1].mean(axis=0)
    n = np.linalg.norm(m)
    return m / n if n > 1e-9 else np.array([0.0, 1.0, 0.0])


def checked_rotations(trajectory) -> np.ndarray:
    """The (N, 3, 3) camera-to-world rotations of a Trajectory or an array, checked (InputError)."""
    r = trajectory.rotations if isinstance(trajectory, Trajectory) else trajectory
    r = np.asarray(r, np.float64)
    if r.ndim != 3 or r.shape[1:] != (3, 3) or len(r) == 0:
        raise InputError(f"expected camera rotations (N, 3, 3), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise InputError("the camera rotations contain NaN or inf")
    return r


def stabilising_rotations(trajectory, up=None) -> np.ndarray:
    """(N, 3, 3) levelled-world-from-camera rotations ``S_i = L · R_wc,i``.

    ``up`` is the world's up direction in the trajectory's world frame (the ground-plane normal,
    a vertical vanishing direction …); None uses the mean camera up axis (the camera held upright
    on average) — pass a measured up whenever there is one.
    """
    r = checked_rotations(trajectory)
    lev = levelling_rotation(mean_camera_up(r) if up is None else up)
    return np.einsum("ij,njk->nik", lev, r)


def viewport_sampling_rotation(stabilising_rotation) -> np.ndarray:
    """The matrix ``M = Sᵀ`` a shader multiplies a (levelled) world direction by to get the raw
    frame's camera bearing to sample: ``b = M · d``. Batched over leading axes.

    GLSL's ``mat3`` is column-major: upload ``M`` transposed (``M.T.astype('f4').tobytes()``, i.e.
    ``S`` itself) or with ``transpose=GL_TRUE``; see ``resources/shaders/stabilise_sample.glsl``.
    """
    s = np.asarray(stabilising_rotation, np.float64)
    return np.swapaxes(s, -1, -2).copy()


def sample_raw_frame(frame: np.ndarray, sampling_rotation: np.ndarray, world_dirs: np.ndarray) -> np.ndarray:
    """Numpy reference of the shader: the raw frame sampled at ``M · d`` for world dirs (…, 3)."""
    m = np.asarray(sampling_rotation, np.float64)
    return sample_equirect(frame, np.asarray(world_dirs, np.float64) @ m.T)


def stabilise_frame(frame: np.ndarray, stabilising_rotation: np.ndarray,
                    out_size: tuple[int, int] | None = None) -> np.ndarray:
    """The frame resampled into the world frame: pixel bearing d shows world direction d.

    ``stabilising_rotation`` is ``S = L · R_wc`` (or plain ``R_wc`` without levelling).
    Bilinear, seam-wrapped (engine.geometry.rotate_equirect with ``Sᵀ``).
    """
    return rotate_equirect(frame, viewport_sampling_rotation(stabilising_rotation), out_size)


# --------------------------------------------------------------------------------------------
# trajectory ↔ video frames


def frame_rotations(trajectory: Trajectory, frame_count: int, fps: float, first_frame: int = 0,
                    path: str | os.PathLike | None = None) -> np.ndarray:
    """Camera-to-world rotation of every video frame (N = frame_count).

    A trajectory with one pose per frame is used as is; otherwise poses are interpolated at
    ``frame / fps`` (slerp). Frames outside the tracked range are refused with a clear message.
    """
    n = int(frame_count)
    if len(trajectory) == n and first_frame == 0:
        return checked_rotations(trajectory)
    t = np.arange(n) / float(fps)
    lo, hi = trajectory.timestamps[0], trajectory.timestamps[-1]
    half = 0.5 / float(fps)
    if t[0] < lo - half or t[-1] > hi + half:
        raise InputError(f"the trajectory covers {lo:.3f}–{hi:.3f} s but the video runs "
                         f"0–{t[-1]:.3f} s; track the whole video (panocomp process) or pass a "
                         "trajectory with one pose per frame", path)
    return trajectory.interpolate(t).rotations


# --------------------------------------------------------------------------------------------
# the video


def stabilise_video(video: str | os.PathLike, trajectory: Trajectory | np.ndarray,
                    out_mp4: str | os.PathLike, up=None, progress: Progress | None = None,
                    crf: int = 18, chunk: int = 8, size: tuple[int, int] | None = None,
                    rotations: np.ndarray | None = None) -> Path:
    """Write the stabilised video (H.264, 360° metadata) to ``out_mp4``; returns its path.

    ``trajectory``: camera-to-world poses (a Trajectory, timestamps = frame/fps) or (N, 3, 3)
    rotations, one per frame. ``rotations`` (N, 3, 3) overrides both with precomputed stabilising
    rotations ``S_i``. Streams ``chunk`` frames at a time (never the whole video in memory); the
    output appears atomically when complete.
    """
    from panocomp.engine.video import VideoReader, VideoWriter

    with VideoReader(video, size=size) as reader:
        n = reader.frame_count
        w, h = reader.width, reader.height
        if rotations is not None:
            s = checked_rotations(rotations)
            if len(s) != n:
                raise InputError(f"{len(s)} stabilising rotations for a video of {n} frames", video)
        else:
            if isinstance(trajectory, Trajectory):
                r = frame_rotations(trajectory, n, reader.fps, path=video)
            else:
                r = checked_rotations(trajectory)
                if len(r) != n:
                    raise InputError(f"{len(r)} camera rotations for a video of {n} frames", video)
            s = stabilising_rotations(r, up)
        ow, oh = w - w % 2, h - h % 2
        grid = pixel_grid_bearings(ow, oh)
        done = 0
        with VideoWriter(out_mp4, ow, oh, reader.fps, crf=crf, spherical=True) as vw:
            for first, block in reader.chunks(chunk):
                for k, frame in enumerate(block):
                    i = first + k
                    # == rotate_equirect(frame, S_iᵀ) with the pixel grid computed once
                    vw.write(sample_equirect(frame, grid @ s[i]))
                    done += 1
                report(progress, done, n, f"frame {done}/{n}")
    return Path(out_mp4)


# --------------------------------------------------------------------------------------------
# verification


def measure_rotation(reference: np.ndarray, image: np.ndarray, max_lat_deg: float = 65.0,
                     max_features: int = 1500, fb_px: float = 0.1) -> tuple[np.ndarray, int]:
    """The rotation Q with ``image(d) ≈ reference(Q · d)`` between two equirect views from one
    centre, and the number of feature matches it rests on (a verification tool).

    Shi–Tomasi corners of ``reference`` below ``max_lat_deg`` tracked into ``image`` by pyramidal
    KLT with a forward–backward check (< 0.1 px), bearings per docs/conventions.md, then Kabsch
    (``sfm.two_view.rotation_from_bearings``) refitted twice without outliers. With ``reference`` a
    render of the world-aligned camera and ``image`` a stabilised frame, the angle of Q is the
    residual rotation of the stabilisation (≈ 0.02° noise at 256×128 on textured frames).
    """
    import cv2

    from panocomp.sfm.two_view import rotation_from_bearings

    def grey(x):
        x = np.asarray(x)
        if x.dtype != np.uint8:
            raise ValueError("measure_rotation expects uint8 images")
        return x if x.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(x[..., :3]), cv2.COLOR_RGB2GRAY)

    g1, g2 = grey(reference), grey(image)
    if g1.shape != g2.shape:
        raise ValueError(f"images differ in size: {g1.shape} vs {g2.shape}")
    h, w = g1.shape
    pts = cv2.goodFeaturesToTrack(g1, max_features, 0.003, 3, blockSize=5)
    if pts is None or len(pts) < 10:
        raise InputError("too few features to measure a rotation")
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-4)
    fwd, st1, _ = cv2.calcOpticalFlowPyrLK(g1, g2, pts, None, winSize=(15, 15), maxLevel=2, criteria=crit)
    bwd, st2, _ = cv2.calcOpticalFlowPyrLK(g2, g1, fwd, None, winSize=(15, 15), maxLevel=2, criteria=crit)
    pts, fwd, bwd = pts.reshape(-1, 2), fwd.reshape(-1, 2), bwd.reshape(-1, 2)
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm(bwd - pts, axis=1) < fb_px)
    b1 = pixel_to_bearing(pts[ok, 0] + 0.5, pts[ok, 1] + 0.5, w, h)
    b2 = pixel_to_bearing(fwd[ok, 0] + 0.5, fwd[ok, 1] + 0.5, w, h)
    keep = np.abs(b1[:, 1]) < np.sin(np.deg2rad(max_lat_deg))
    b1, b2 = b1[keep], b2[keep]
    if len(b1) < 10:
        raise InputError(f"only {len(b1)} features matched: cannot measure a rotation")
    # image(d) = reference(Q d): a corner at bearing b1 in the reference appears at b2 = Qᵀ b1
    q = rotation_from_bearings(b1, b2)
    inl = np.ones(len(b1), bool)
    for _ in range(2):
        ang = np.arccos(np.clip(np.sum(b1 * (b2 @ q.T), axis=1), -1.0, 1.0))
        inl = ang < max(3.0 * np.median(ang), np.deg2rad(0.2))
        q = rotation_from_bearings(b1[inl], b2[inl])
    return q, int(inl.sum())


__all__ = [
    "unit_vector", "levelling_rotation", "mean_camera_up", "checked_rotations", "stabilising_rotations",
    "viewport_sampling_rotation", "sample_raw_frame", "stabilise_frame", "frame_rotations", "stabilise_video",
    "measure_rotation", "SHADER_FILE",
]
