"""From feature tracks to a camera path and sparse points (paper Sec. 3.2–3.4, improved).

1. Keyframes by rotation-compensated parallax (not a fixed step), so slow and fast motion both get
   a usable baseline and a static or purely rotating camera is recognised.
2. Relative pose per keyframe pair; global poses by chaining (Sec. 3.3). The scale of each new
   pair is carried through the points it shares with earlier pairs: the new keyframe's centre is
   resected from those points (its rotation from the chain), so the path is consistent before BA.
3. Bundle adjustment over keyframes (first pass), repeated as the path grows to stop drift.
4. Second pass: every frame initialised by slerp/lerp between keyframes, then refined against the
   fixed structure (optionally a joint adjustment over every few frames).
5. Tracks that drift (a feature sliding on its object) are cut into consistent pieces and the
   keyframe BA and second pass run again from the poses found, until little changes.
6. Where tracking broke, a frame that shares re-identified tracks (sfm.reacquire, sfm.loop_closure)
   with an earlier keyframe is placed from that keyframe: the pieces are one trajectory; a break
   that nothing bridges is reported (``breaks.not_joined`` and a warning).
7. Tracks left without a point are triangulated from every frame's final pose (sfm.densify).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from panocomp.engine.geometry import (Trajectory, angular_distance, matrix_to_quat, quat_to_matrix, rotation_angle,
                             slerp, triangulate_rays)
from panocomp.engine.progress import Progress, report

from .densify import densify
from .bundle import bundle_adjust, observation_errors, robust_bundle_adjust
from .params import SfmParams
from .two_view import estimate_relative_pose, rotation_from_bearings

MIN_TRIANGULATION_ANGLE_DEG = 1.0
"""Rays of a new point must diverge by at least this much between its keyframes."""
BA_EVERY_KEYFRAMES = 16
"""Global keyframe BA after this many new keyframes while the path is built."""
MIN_RESECTION_POINTS = 12
RESECTION_MIN_CONDITION = 1e-4
"""Smallest/largest eigenvalue of the resection's normal matrix below which it is refused."""
MAX_STEP_RATIO = 8.0
"""A keyframe step (or a refined frame's move) this many times the typical step is implausible."""
MAX_REFINE_ROTATION_DEG = 10.0
POSE_OBSERVATIONS_CAP = 800
"""A frame's pose is refined from at most this many of its observations (more add time, not accuracy)."""
MIN_POSE_OBSERVATIONS = 6
SPLIT_POSE_OBSERVATIONS = 300
"""Per-frame observations of the pose refinements whose only use is deciding the next split."""
SPLIT_MIN_RUN = 3
"""Fewer consecutive frames of a track above the split threshold are outliers, not a new piece."""
SPLIT_MIN_FRACTION = 0.01
"""Track splitting stops once a round would change fewer than this share of the observations."""
"""A frame with fewer point observations keeps its interpolated pose (reported unregistered)."""


@dataclass
class Reconstruction:
    trajectory: Trajectory
    points: np.ndarray
    point_tracks: np.ndarray
    """Track id of each point (a track cut into consistent pieces gives several points)."""
    keyframes: np.ndarray
    registered: np.ndarray
    """(N,) bool: frames whose pose was estimated (others are interpolated)."""
    errors_deg: np.ndarray
    """Final angular error of every observation used."""
    scale_kind: str
    """'first_baseline' (unit = first keyframe baseline) or 'none' (rotation only)."""
    rotation_only: bool
    report: dict = field(default_factory=dict)


class _Observations:
    """Observations sorted by frame, for fast per-frame lookups and pairwise intersections."""

    def __init__(self, frame: np.ndarray, track: np.ndarray, bearings: np.ndarray, n_frames: int):
        order = np.lexsort((track, frame))
        self.frame = frame[order].astype(np.int64)
        self.track = track[order].astype(np.int64)
        self.bearing = bearings[order]
        self.starts = np.searchsorted(self.frame, np.arange(n_frames + 1))

    def in_frame(self, f: int):
        s = slice(self.starts[f], self.starts[f + 1])
        return self.track[s], self.bearing[s]

    def shared(self, a: int, b: int):
        ta, ba = self.in_frame(a)
        tb, bb = self.in_frame(b)
        common, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        return common, ba[ia], bb[ib]

    def select(self, frames: np.ndarray, tracks_mask: np.ndarray):
        """Observation indices in ``frames`` of tracks where ``tracks_mask`` is True."""
        idx = np.concatenate([np.arange(self.starts[f], self.starts[f + 1]) for f in frames]) \
            if len(frames) else np.zeros(0, np.int64)
        return idx[tracks_mask[self.track[idx]]]


def _robust_rotation(b1, b2):
    r = rotation_from_bearings(b1, b2)
    for _ in range(2):
        err = angular_distance(b1, b2 @ r.T)
        keep = err <= max(3 * np.median(err), 1e-4)
        if keep.sum() < 3:
            break
        r = rotation_from_bearings(b1[keep], b2[keep])
    return r, angular_distance(b1, b2 @ r.T)


def _best_earlier_keyframe(obs: _Observations, keyframes: list[int], j: int, n_tracks: int):
    """The earlier keyframe sharing most tracks with frame j (tracks re-identified by loop
    closure), and how many it shares."""
    tj, _ = obs.in_frame(j)
    if len(tj) == 0 or not keyframes:
        return None, 0
    mask = np.zeros(n_tracks, bool)
    mask[tj] = True
    counts = np.array([int(mask[obs.in_frame(k)[0]].sum()) for k in keyframes])
    best = int(len(counts) - 1 - np.argmax(counts[::-1]))     # the latest of the best
    return keyframes[best], counts[best]


@dataclass
class KeyframeSelection:
    keyframes: np.ndarray
    parents: dict
    """Keyframe → the earlier keyframe its pose is estimated from (default: the previous one)."""
    breaks: list
    """Frames where tracking broke and no earlier keyframe shares enough tracks: not joined."""
    joined: list
    """``(frame, earlier keyframe, shared tracks)`` of breaks joined to an earlier piece."""


def select_keyframes(obs: _Observations, n_frames: int, params: SfmParams, progress=None) -> KeyframeSelection:
    """Greedy keyframes: next one when parallax, track loss or the step limit says so.

    Where tracking broke (fewer than 8 tracks shared with the last keyframe), the frame is joined
    to the earlier keyframe that shares the most (re-identified) tracks with it, if at least
    ``loop.min_join_tracks``; otherwise it starts a piece that is not connected (``breaks``).
    Frames with fewer than 8 observations are no keyframes (they stay unregistered).
    """
    kp = params.keyframes
    n_tracks = int(obs.track.max()) + 1 if len(obs.track) else 0
    keyframes = [0]
    parents: dict[int, int] = {}
    breaks, joined = [], []
    last_count = len(obs.in_frame(0)[0])
    for j in range(1, n_frames):
        k = keyframes[-1]
        count_j = int(obs.starts[j + 1] - obs.starts[j])
        common, b1, b2 = obs.shared(k, j)
        if len(common) < 8:
            if count_j < 8:
                continue
            if j - 1 > k and obs.starts[j] - obs.starts[j - 1] >= 8:
                keyframes.append(j - 1)
                common, b1, b2 = obs.shared(j - 1, j)
            if len(common) < 8:
                best, shared = _best_earlier_keyframe(obs, keyframes, j, n_tracks)
                if best is not None and shared >= params.loop.min_join_tracks:
                    # a piece between an unjoined break and this one that the join bridges (the
                    # frames of an occlusion): no keyframes, its frames stay unregistered
                    bridged = [b for b in breaks if best < b <= j]
                    if bridged:
                        keyframes = [k for k in keyframes if k < bridged[0]]
                        breaks = [b for b in breaks if b not in bridged]
                    parents[j] = best
                    joined.append((j, best, shared))
                else:
                    breaks.append(j)
                keyframes.append(j)
                last_count = count_j
                continue
        _, err = _robust_rotation(b1, b2)
        parallax = np.rad2deg(np.median(err))
        if (parallax >= kp.min_parallax_deg or j - k >= kp.max_step
                or len(common) < max(kp.min_shared_tracks, kp.min_shared_fraction * last_count)):
            keyframes.append(j)
            last_count = count_j
        if j % 50 == 0:
            report(progress, j, n_frames, "keyframes")
    if keyframes[-1] != n_frames - 1:
        keyframes.append(n_frames - 1)
    return KeyframeSelection(np.unique(np.array(keyframes, np.int64)), parents, breaks, joined)


def _resect_centre(rot_wc, bearings, points):
    """Camera centre from known points and a known rotation (linear, then one reweighting)."""
    d = bearings @ rot_wc.T
    a = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    w = np.ones(len(d))
    c = None
    for _ in range(3):
        m = np.einsum("n,nij->ij", w, a)
        ev = np.linalg.eigvalsh(m)
        if ev[0] < RESECTION_MIN_CONDITION * max(ev[-1], 1e-300):
            return None   # rays nearly parallel (points far away): no reliable centre
        c = np.linalg.solve(m, np.einsum("n,nij,nj->i", w, a, points))
        err = angular_distance(points - c, d)
        w = (err <= max(3 * np.median(err), np.deg2rad(0.2))).astype(float)
    return c


class _Builder:
    """Incremental keyframe reconstruction state."""

    def __init__(self, obs, n_tracks, keyframes, params, parents: dict | None = None):
        self.obs, self.params = obs, params
        self.kf = keyframes
        slot = {int(f): i for i, f in enumerate(keyframes)}
        self.parent_slot = {slot[int(f)]: slot[int(p)] for f, p in (parents or {}).items()
                            if int(f) in slot and int(p) in slot}
        n = len(keyframes)
        self.rot = np.repeat(np.eye(3)[None], n, 0)
        self.cen = np.zeros((n, 3))
        self.points = np.full((n_tracks, 3), np.nan)
        self.has_point = np.zeros(n_tracks, bool)
        self.rng = np.random.default_rng(params.two_view.seed)
        self.scale_pair = None
        self.baseline = 1.0
        self.rotation_only_pairs = 0
        self.inlier_ratios = []
        self.steps: list[float] = []

    def with_tracks(self, obs, n_tracks: int) -> "_Builder":
        """The same keyframe poses and gauge over new (split) tracks, which have no points yet."""
        other = _Builder(obs, n_tracks, self.kf, self.params)
        other.parent_slot = self.parent_slot
        other.rot, other.cen, other.scale_pair = self.rot, self.cen, self.scale_pair
        other.rotation_only_pairs, other.inlier_ratios = self.rotation_only_pairs, self.inlier_ratios
        return other

    def add(self, k: int):
        """Place keyframe k (k ≥ 1) relative to its parent (k−1, or the earlier keyframe a break
        was joined to), then triangulate what it newly sees."""
        pk = self.parent_slot.get(k, k - 1)
        joined = pk != k - 1
        a, b = self.kf[pk], self.kf[k]
        common, b1, b2 = self.obs.shared(a, b)
        res = estimate_relative_pose(b1, b2, self.params.two_view, self.rng)
        self.inlier_ratios.append(res.inlier_ratio)
        rot_k = self.rot[pk] @ res.R
        known = self.has_point[common] & res.inliers
        centre = None
        if res.rotation_only:
            self.rotation_only_pairs += 1
            centre = self.cen[pk]
        elif known.sum() >= MIN_RESECTION_POINTS:
            centre = _resect_centre(rot_k, b2[known], self.points[common[known]])
        chained = self.cen[pk] + (self.baseline if self.scale_pair is not None else 1.0) * (
            self.rot[pk] @ res.t)
        if centre is None or not np.all(np.isfinite(centre)):
            centre = chained
        elif (not joined and self.steps
              and np.linalg.norm(centre - self.cen[pk]) > MAX_STEP_RATIO * np.median(self.steps)):
            centre = chained   # an implausible jump: trust the chained direction and last baseline
        self.rot[k], self.cen[k] = rot_k, centre
        if not res.rotation_only and not joined:
            self.baseline = max(np.linalg.norm(self.cen[k] - self.cen[pk]), 1e-9)
            self.steps.append(self.baseline)
            if self.scale_pair is None:
                self.scale_pair = (pk, k)
        self.triangulate(k)

    def triangulate(self, upto: int):
        """Points for tracks seen in ≥ 2 placed keyframes with enough ray divergence."""
        frames = self.kf[: upto + 1]
        sel = self.obs.select(frames, ~self.has_point)
        if len(sel) == 0:
            return
        kf_slot = np.searchsorted(self.kf, self.obs.frame[sel])
        trk = self.obs.track[sel]
        uniq, inv, counts = np.unique(trk, return_inverse=True, return_counts=True)
        multi = counts[inv] >= 2
        sel, kf_slot, inv = sel[multi], kf_slot[multi], inv[multi]
        if len(sel) == 0:
            return
        uniq2, inv2 = np.unique(inv, return_inverse=True)
        tracks = uniq[uniq2]
        dirs = np.einsum("nij,nj->ni", self.rot[kf_slot], self.obs.bearing[sel])
        centres = self.cen[kf_slot]
        pts, _ = triangulate_rays(centres, dirs, inv2, len(tracks))
        ok = np.all(np.isfinite(pts), axis=1)
        # every ray must see its point in front, within the error bound, and the rays must diverge
        v = pts[inv2] - centres
        err = angular_distance(v, dirs)
        bad_obs = ~np.isfinite(err) | (err > np.deg2rad(self.params.bundle.max_point_error_deg))
        bad = np.bincount(inv2, weights=bad_obs.astype(float), minlength=len(tracks)) > 0
        vn = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
        spread = np.zeros(len(tracks))
        mean_dir = np.zeros((len(tracks), 3))
        np.add.at(mean_dir, inv2, vn)
        mean_dir /= np.maximum(np.linalg.norm(mean_dir, axis=1, keepdims=True), 1e-300)
        ang = angular_distance(vn, mean_dir[inv2])
        np.maximum.at(spread, inv2, np.where(ok[inv2], ang, 0.0))   # unsolved points: no spread
        good = ok & ~bad & (2 * spread >= np.deg2rad(MIN_TRIANGULATION_ANGLE_DEG))
        self.points[tracks[good]] = pts[good]
        self.has_point[tracks[good]] = True

    def bundle(self, upto: int, final: bool = False, iterations: int | None = None):
        frames = self.kf[: upto + 1]
        sel = self.obs.select(frames, self.has_point)
        if len(sel) < 20 or self.scale_pair is None or self.scale_pair[1] > upto:
            return None
        slot = np.searchsorted(self.kf, self.obs.frame[sel])
        trk = self.obs.track[sel]
        uniq, inv = np.unique(trk, return_inverse=True)
        bp = self.params.bundle
        if not final:
            bp = bp.model_copy(update={"max_iterations": iterations or bp.incremental_iterations})
        res = robust_bundle_adjust(self.rot[: upto + 1], self.cen[: upto + 1], self.points[uniq], slot,
                                   inv, self.obs.bearing[sel], bp, scale_pair=self.scale_pair,
                                   rounds=3 if final else 2)
        self.rot[: upto + 1], self.cen[: upto + 1] = res.rotations, res.centres
        # points whose observations were all rejected are dropped, the rest updated
        kept = np.bincount(inv, weights=res.inliers.astype(float), minlength=len(uniq)) >= 2
        self.points[uniq[kept]] = res.points[kept]
        self.has_point[uniq[~kept]] = False
        self.points[uniq[~kept]] = np.nan
        return res


def _spread_subset(fr: np.ndarray, cap: int) -> np.ndarray:
    """Indices keeping at most about ``cap`` observations per frame, evenly strided through each."""
    order = np.argsort(fr, kind="stable")
    counts = np.bincount(fr)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(fr)) - starts[fr[order]]
    stride = np.maximum(1, -(-counts // cap))[fr[order]]
    return np.sort(order[rank % stride == 0])


def _refine_poses(rot, cen, points, fr, inv, brg, fixed_frames, bp, cap=POSE_OBSERVATIONS_CAP):
    """Pose-only refinement of every frame not in ``fixed_frames`` against fixed points."""
    keep = _spread_subset(fr, cap)
    fr, inv, brg = fr[keep], inv[keep], brg[keep]
    pose_only = bp.model_copy(update={"max_iterations": bp.pose_iterations})
    res = bundle_adjust(rot, cen, points, fr, inv, brg, pose_only,
                        fixed_cameras=fixed_frames, optimise_points=False)
    enough = np.bincount(fr, minlength=len(rot)) >= MIN_POSE_OBSERVATIONS
    # a refinement that moves a frame far from its interpolated pose found a wrong minimum
    steps = np.linalg.norm(np.diff(cen, axis=0), axis=1)
    typical = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 0.0
    moved = np.linalg.norm(res.centres - cen, axis=1)
    turned = np.rad2deg(rotation_angle(np.swapaxes(rot, 1, 2) @ res.rotations))
    plausible = (moved <= MAX_STEP_RATIO * max(typical, 1e-12)) & (turned <= MAX_REFINE_ROTATION_DEG)
    ok = enough & plausible
    return (np.where(ok[:, None, None], res.rotations, rot), np.where(ok[:, None], res.centres, cen))


def _interpolate(keyframes, rot_kf, cen_kf, n_frames):
    frames = np.arange(n_frames)
    idx = np.clip(np.searchsorted(keyframes, frames, side="right") - 1, 0, max(len(keyframes) - 2, 0))
    if len(keyframes) == 1:
        return np.repeat(rot_kf, n_frames, 0), np.repeat(cen_kf, n_frames, 0)
    span = (keyframes[idx + 1] - keyframes[idx]).astype(float)
    a = np.clip((frames - keyframes[idx]) / np.where(span > 0, span, 1), 0, 1)
    q = matrix_to_quat(rot_kf)
    rot = quat_to_matrix(slerp(q[idx], q[idx + 1], a))
    cen = cen_kf[idx] * (1 - a)[:, None] + cen_kf[idx + 1] * a[:, None]
    return rot, cen


def _all_frames(obs, builder, keyframes, n_frames, params, rotation_only, warnings, cap=POSE_OBSERVATIONS_CAP):
    """Every frame's pose: slerp/lerp between keyframes, then refined against the points
    (optionally with a joint pass over every ``dense_step``-th frame), from at most ``cap``
    observations per frame. Updates the builder's points."""
    rot, cen = _interpolate(keyframes, builder.rot, builder.cen, n_frames)
    registered = np.zeros(n_frames, bool)
    registered[keyframes] = True
    has_point = builder.has_point
    sel = obs.select(np.arange(n_frames), has_point)
    errors = np.zeros(0)
    outlier_fraction = 0.0
    if len(sel) and not rotation_only:
        trk = obs.track[sel]
        uniq, inv = np.unique(trk, return_inverse=True)
        fr = obs.frame[sel]
        brg = obs.bearing[sel]
        bp = params.bundle
        pts = builder.points[uniq]
        rot, cen = _refine_poses(rot, cen, pts, fr, inv, brg, keyframes, bp, cap)
        if bp.dense_step > 0:
            dense = np.union1d(keyframes, np.arange(0, n_frames, bp.dense_step))
            in_dense = np.isin(fr, dense)
            slot = np.searchsorted(dense, fr[in_dense])
            full = robust_bundle_adjust(rot[dense], cen[dense], pts, slot, inv[in_dense], brg[in_dense], bp,
                                        fixed_cameras=np.array([0]),
                                        scale_pair=(int(np.searchsorted(dense, keyframes[builder.scale_pair[0]])),
                                                    int(np.searchsorted(dense, keyframes[builder.scale_pair[1]]))))
            rot[dense], cen[dense], pts = full.rotations, full.centres, full.points
            rot, cen = _refine_poses(rot, cen, pts, fr, inv, brg, dense, bp, cap)
        builder.points[uniq] = pts
        counts = np.bincount(fr, minlength=n_frames)
        registered |= counts >= MIN_POSE_OBSERVATIONS
        all_err = np.rad2deg(observation_errors(rot, cen, pts, fr, inv, brg))
        inlier = all_err <= bp.max_point_error_deg
        errors = all_err[inlier]
        outlier_fraction = float(1.0 - inlier.mean())
    elif rotation_only:
        # rotation only: chain every frame's rotation to its keyframe
        for j in range(n_frames):
            k = np.searchsorted(keyframes, j, side="right") - 1
            common, b1, b2 = obs.shared(keyframes[k], j)
            if len(common) >= 8:
                r, _ = _robust_rotation(b1, b2)
                rot[j] = builder.rot[k] @ r
                registered[j] = True
        cen[:] = 0.0
        warnings.append("a single frame: nothing to reconstruct (identity pose)" if n_frames == 1 else
                        "static or purely rotating camera: rotation only, no 3-D points")

    return rot, cen, registered, errors, outlier_fraction


def split_drifting_tracks(obs, builder, rot, cen, bp):
    """New track ids (per observation of ``obs``), their count, and how many observations changed.

    A feature that slides on its object (a T-junction between bars at different depths, a
    template that drifts, a highlight) is no single 3-D point: its observations agree with the
    point in one stretch of frames and drift away elsewhere. Observations whose error exceeds
    ``split_factor`` × the median error (at least ``split_floor_deg``) are cut out of their track
    as runs of their own, which the next solve triangulates as separate points; a run of fewer
    than ``SPLIT_MIN_RUN`` such frames is an outlier and is dropped instead, so the good parts
    on either side stay one track.
    """
    frame, track = obs.frame, obs.track
    pid = np.full(len(builder.has_point), -1)
    pid[builder.has_point] = np.arange(int(builder.has_point.sum()))
    with_point = pid[track] >= 0
    err = np.zeros(len(track))
    pts = builder.points[builder.has_point]
    err[with_point] = observation_errors(rot, cen, pts, frame[with_point], pid[track[with_point]],
                                         obs.bearing[with_point])
    inl = err[with_point]
    inl = inl[inl <= np.deg2rad(bp.max_point_error_deg)]
    if len(inl) == 0:
        return track, len(builder.has_point), 0
    tau = max(bp.split_factor * float(np.median(inl)), np.deg2rad(bp.split_floor_deg))
    order = np.lexsort((frame, track))
    t = track[order]
    bad = with_point[order] & (err[order] > tau)
    run_start = np.r_[True, (t[1:] != t[:-1]) | (bad[1:] != bad[:-1])]
    run = np.cumsum(run_start) - 1
    dropped = bad & (np.bincount(run)[run] < SPLIT_MIN_RUN)
    # segments of what remains: a new one where the track or its good/bad state changes
    rest = np.flatnonzero(~dropped)
    tr_, bad_ = t[rest], bad[rest]
    seg_start = np.r_[True, (tr_[1:] != tr_[:-1]) | (bad_[1:] != bad_[:-1])] if len(rest) else np.zeros(0, bool)
    new_sorted = np.empty(len(t), np.int64)
    new_sorted[rest] = np.cumsum(seg_start) - 1
    n_seg = int(seg_start.sum())
    new_sorted[dropped] = n_seg + np.arange(int(dropped.sum()))   # outliers: single observations
    new = np.empty_like(track)
    new[order] = new_sorted
    return new, n_seg + int(dropped.sum()), int(np.sum(bad))


def _original_ids(old_track: np.ndarray, new_track: np.ndarray, n_new: int) -> np.ndarray:
    """For every new track id, the old track id it was cut from."""
    out = np.zeros(n_new, np.int64)
    out[new_track] = old_track
    return out


def reconstruct(frame: np.ndarray, track: np.ndarray, bearings: np.ndarray, n_frames: int,
                fps: float = 30.0, params: SfmParams | None = None,
                progress: Progress | None = None, on_keyframe_poses=None) -> Reconstruction:
    """Camera path and points from observations (frame index, track id, unit bearing) of a video.

    ``on_keyframe_poses(keyframes, rotations)``, if given, is called once the keyframes' first
    poses are chained (before their bundle adjustment): what needs only keyframe rotations
    close to the final ones can start there (the track stage's keyframe-pair matching)."""
    params = params or SfmParams()
    timings = {}
    t0 = time.perf_counter()
    if n_frames < 1:
        raise ValueError("reconstruct needs at least one frame")
    frame = np.asarray(frame, np.int64)
    track = np.asarray(track, np.int64)
    bearings = np.asarray(bearings, np.float64)
    n_tracks = int(track.max()) + 1 if len(track) else 0
    obs = _Observations(frame, track, bearings, n_frames)
    warnings = []
    selection = select_keyframes(obs, n_frames, params, progress)
    keyframes, breaks = selection.keyframes, selection.breaks
    if breaks:
        warnings.append(f"tracking broke at frames {breaks[:10]}{' …' if len(breaks) > 10 else ''} and the "
                        "place was not recognised again: poses after such a break are not connected to "
                        "the ones before (an object placed before it jumps after it)")
    timings["keyframes_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    builder = _Builder(obs, n_tracks, keyframes, params, selection.parents)
    for k in range(1, len(keyframes)):
        builder.add(k)
        if k % BA_EVERY_KEYFRAMES == 0:
            builder.bundle(k)
        report(progress, k, len(keyframes), "keyframe poses")
    timings["initial_poses_s"] = time.perf_counter() - t1
    if on_keyframe_poses is not None:
        on_keyframe_poses(keyframes, builder.rot.copy())
    t2 = time.perf_counter()
    builder.triangulate(len(keyframes) - 1)
    # a split round follows: this solve only decides the split and warm-starts the full one
    quick_first = params.bundle.split_rounds > 0 and params.bundle.presplit_iterations > 0
    ba1 = builder.bundle(len(keyframes) - 1, final=not quick_first, iterations=params.bundle.presplit_iterations)
    timings["keyframe_ba_s"] = time.perf_counter() - t2
    rotation_only = builder.scale_pair is None

    # second pass: every frame (from fewer observations while track splitting may follow)
    t3 = time.perf_counter()
    splitting = params.bundle.split_rounds > 0 and not rotation_only
    quick = SPLIT_POSE_OBSERVATIONS if splitting else POSE_OBSERVATIONS_CAP
    rot, cen, registered, errors, outlier_fraction = _all_frames(obs, builder, keyframes, n_frames, params,
                                                                 rotation_only, warnings, quick)
    timings["all_frames_s"] = time.perf_counter() - t3

    # third: split tracks that drift into consistent pieces, and solve again from these poses
    t4 = time.perf_counter()
    track_of = np.arange(n_tracks)          # original track id of every (split) track
    splits = []
    rounds = params.bundle.split_rounds if splitting else 0
    for i in range(rounds):
        report(progress, len(keyframes), len(keyframes), f"splitting drifting tracks ({len(splits) + 1})")
        new_track, n_new, changed = split_drifting_tracks(obs, builder, rot, cen, params.bundle)
        if changed < SPLIT_MIN_FRACTION * len(obs.frame):
            break
        splits.append({"observations_changed": int(changed), "tracks": int(n_new)})
        track_of = track_of[_original_ids(obs.track, new_track, n_new)]
        obs = _Observations(obs.frame, new_track, obs.bearing, n_frames)
        builder = builder.with_tracks(obs, n_new)
        builder.triangulate(len(keyframes) - 1)
        ba1 = builder.bundle(len(keyframes) - 1, final=True) or ba1
        if i + 1 < rounds:   # the next round's cut is decided from these poses (the last one's: below)
            rot, cen, registered, errors, outlier_fraction = _all_frames(obs, builder, keyframes, n_frames,
                                                                         params, rotation_only, [], quick)
    if quick_first and not splits and not rotation_only:   # nothing was cut: the full solve here
        ba1 = builder.bundle(len(keyframes) - 1, final=True) or ba1
    if splitting:   # the final poses from the full observation budget
        rot, cen, registered, errors, outlier_fraction = _all_frames(obs, builder, keyframes, n_frames, params,
                                                                     rotation_only, [])
    timings["track_splitting_s"] = time.perf_counter() - t4

    pts_mask = builder.has_point & np.all(np.isfinite(builder.points), axis=1)
    points, point_ids = builder.points[pts_mask], np.flatnonzero(pts_mask)
    n_structure = len(points)
    if not rotation_only and len(errors):
        t5 = time.perf_counter()
        extra, extra_ids = densify(obs.frame, obs.track, obs.bearing, rot, cen, registered, pts_mask,
                                   float(np.median(errors)), params.bundle.max_point_error_deg)
        points, point_ids = np.vstack([points, extra]), np.concatenate([point_ids, extra_ids])
        timings["densify_s"] = time.perf_counter() - t5
    traj = Trajectory(np.arange(n_frames) / fps, rot, cen)
    rep = {
        "frames": n_frames,
        "keyframes": int(len(keyframes)),
        "registered_frames": int(registered.sum()),
        "points": int(len(points)),
        "points_structure": int(n_structure),
        "points_note": "points_structure: those of the keyframe bundle adjustment (they fix the poses); "
                       "the others are tracks without one, triangulated from every frame's final pose",
        "observations_used": int(len(errors)),
        "observations_tracked": int(len(frame)),
        "observations_note": "the reprojection error is over the observations used: those of tracks "
                             "(or pieces of tracks) with a point, within max_point_error_deg",
        "outlier_fraction": outlier_fraction,
        "rotation_only_pairs": builder.rotation_only_pairs,
        "inlier_ratio_mean": float(np.mean(builder.inlier_ratios)) if builder.inlier_ratios else 0.0,
        "reprojection_error_deg": {
            "median": float(np.median(errors)) if len(errors) else None,
            "mean": float(np.mean(errors)) if len(errors) else None,
            "p90": float(np.percentile(errors, 90)) if len(errors) else None,
        },
        "keyframe_ba": None if ba1 is None else {"iterations": ba1.iterations, "message": ba1.message},
        "track_splitting": splits,
        "breaks": {"joined": [{"frame": int(f), "joined_to_keyframe": int(p), "shared_tracks": int(c)}
                              for f, p, c in selection.joined],
                   "not_joined": [int(f) for f in breaks]},
        "scale": "none (rotation only)" if rotation_only else "unit = first keyframe baseline",
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
        "warnings": warnings,
    }
    return Reconstruction(traj, points, track_of[point_ids], keyframes, registered,
                          errors, "none" if rotation_only else "first_baseline", rotation_only, rep)
