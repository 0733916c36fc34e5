"""Re-identifying features across time: loop closure and re-localisation after a break.

KLT follows a feature only while it stays in view; when the camera comes back to a place (a loop)
or tracking breaks (blur, an occluding hand, a dropped stretch) the same 3-D points are tracked
again under new track ids, and nothing ties the two stretches of the path. Here upright ORB
descriptors are computed at the tracked positions on every ``sample_every``-th frame (and around
each break), each sample frame's features are matched against those of the earlier samples that
look most alike (a yaw-invariant place signature, :func:`place_signature`) and of the frames
just before a break (mutual nearest neighbours, ratio test), and the matches of one frame pair are verified
geometrically: a relative pose (essential matrix or pure rotation, RANSAC on the bearings,
:func:`sfm.two_view.estimate_relative_pose`) must explain at least ``min_inliers`` of them and
``min_inlier_ratio`` of the pair's matches. The inlier pairs' tracks are merged into one track
(union-find; never two observations of one track in a frame), so the reconstruction's points
are re-observed where the place is seen again and the keyframe bundle adjustment, with its
robust loss, closes the loop; a piece after a break that shares merged tracks with earlier
keyframes is joined to them (:func:`sfm.reconstruct.select_keyframes`). (Short breaks are
bridged first by the tracker itself, :mod:`sfm.reacquire`, which finds the very features again;
this module is what is left for revisits and for breaks the tracker could not bridge.) A wrong
merge that slips through is cut again by the reconstruction's drifting-track split.
"""
from __future__ import annotations

import math
import time

import cv2
import numpy as np

from .params import LoopClosureParams, TwoViewParams
from .tracks import Tracks
from .two_view import estimate_relative_pose

MIN_CONTINUING = 8
"""A frame where fewer tracks continue from the previous one is a break (as for keyframes)."""
SEAM_PAD = 40
"""Columns wrapped onto each side of the image so that descriptors straddle the seam."""
MAX_PAIRS_PER_SAMPLE = 3
"""Earlier frames a sample frame is verified against (those most of its matches point to)."""


class _Merges:
    """Union-find over track ids that refuses a merge putting two observations in one frame."""

    def __init__(self, tracks: Tracks):
        self.parent = np.arange(tracks.n_tracks)
        order = np.lexsort((tracks.frame, tracks.track))
        self._frames = tracks.frame[order]
        self._starts = np.searchsorted(tracks.track[order], np.arange(tracks.n_tracks + 1))
        self._sets: dict[int, set] = {}

    def find(self, a: int) -> int:
        p = self.parent
        root = a
        while p[root] != root:
            root = p[root]
        while p[a] != root:
            p[a], a = root, p[a]
        return int(root)

    def frames_of(self, root: int) -> set:
        s = self._sets.get(root)
        if s is None:
            s = set(self._frames[self._starts[root]:self._starts[root + 1]].tolist())
            self._sets[root] = s
        return s

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        fa, fb = self.frames_of(ra), self.frames_of(rb)
        if not fa.isdisjoint(fb):
            return False
        if len(fa) < len(fb):
            ra, rb, fa, fb = rb, ra, fb, fa
        self.parent[rb] = ra
        fa |= fb
        self._sets.pop(rb, None)
        return True

    def roots(self) -> np.ndarray:
        return np.array([self.find(i) for i in range(len(self.parent))], np.int64)


def break_frames(tracks: Tracks) -> np.ndarray:
    """Frames f ≥ 1 with observations where fewer than ``MIN_CONTINUING`` tracks continue from f − 1."""
    n = tracks.n_frames
    if n < 2 or len(tracks) == 0:
        return np.zeros(0, np.int64)
    order = np.lexsort((tracks.frame, tracks.track))
    tr, fr = tracks.track[order], tracks.frame[order]
    cont = (tr[1:] == tr[:-1]) & (fr[1:] == fr[:-1] + 1)
    continuing = np.bincount(fr[1:][cont], minlength=n)
    seen = np.bincount(tracks.frame, minlength=n)
    f = np.arange(1, n)
    return f[(continuing[1:] < MIN_CONTINUING) & (seen[1:] >= MIN_CONTINUING)]


def sample_frames(tracks: Tracks, params: LoopClosureParams) -> np.ndarray:
    """Every ``sample_every``-th frame, the last one, and the two frames on each side of a break."""
    n = tracks.n_frames
    s = set(range(0, n, params.sample_every)) | {n - 1}
    for b in break_frames(tracks).tolist():
        s |= {b - 2, b - 1, b, b + 1}
    return np.array(sorted(f for f in s if 0 <= f < n), np.int64)


class _Describer:
    def __init__(self, params: LoopClosureParams, width: int, height: int):
        p = params.patch_px
        if params.descriptor == "orb":
            self.extractor = cv2.ORB_create(edgeThreshold=p // 2 + 2, patchSize=p)
            self.norm = cv2.NORM_HAMMING
        else:
            self.extractor = cv2.SIFT_create()
            self.norm = cv2.NORM_L2
        self.size = float(p)
        self.width, self.dtype = (32, np.uint8) if params.descriptor == "orb" else (128, np.float32)
        self.w, self.h = width, height
        self.max_v = height * (0.5 + params.max_latitude_deg / 180.0)
        self.min_v = height * (0.5 - params.max_latitude_deg / 180.0)

    def __call__(self, img: np.ndarray, track: np.ndarray, u: np.ndarray, v: np.ndarray):
        """(track ids, observation indices, descriptors) of the describable observations."""
        keep = np.flatnonzero((v > self.min_v) & (v < self.max_v))
        if keep.size == 0:
            return np.zeros(0, np.int64), np.zeros((0, self.width), self.dtype)
        padded = np.concatenate([img[:, -SEAM_PAD:], img, img[:, :SEAM_PAD]], axis=1)
        kps = [cv2.KeyPoint(float(x), float(y), self.size, 0.0, 0.0, 0, int(i))
               for i, x, y in zip(keep, u[keep] - 0.5 + SEAM_PAD, v[keep] - 0.5)]
        kps, desc = self.extractor.compute(padded, kps)
        if desc is None or not kps:
            return np.zeros(0, np.int64), np.zeros((0, self.width), self.dtype)
        return np.array([k.class_id for k in kps], np.int64), desc


def relink_tracks(tracks: Tracks, grey, params: LoopClosureParams | None = None,
                  two_view: TwoViewParams | None = None, progress=None) -> tuple[Tracks, dict]:
    """``tracks`` with re-identified features merged into one track each, and a report.

    ``grey``: the (N, H, W) uint8 frames the tracks were made on (indexable by frame)."""
    params = params or LoopClosureParams()
    t0 = time.perf_counter()
    report = {"enabled": bool(params.enabled), "samples": 0, "verified_pairs": 0, "rejected_pairs": 0,
              "tracks_merged": 0, "loop_closures": [], "breaks": break_frames(tracks).tolist()}
    if not params.enabled or len(tracks) == 0 or tracks.n_frames < 3:
        report["time_s"] = round(time.perf_counter() - t0, 4)
        return tracks, report
    tv = (two_view or TwoViewParams()).model_copy(update={"min_inliers": params.min_inliers})
    rng = np.random.default_rng(tv.seed)
    frames = sample_frames(tracks, params)
    describe = _Describer(params, tracks.width, tracks.height)
    bearings = tracks.bearings()
    starts = np.searchsorted(tracks.frame, np.arange(tracks.n_frames + 1))
    merges = _Merges(tracks)
    breaks = np.array(report["breaks"], np.int64)
    max_dist = params.max_distance if params.descriptor == "orb" else params.max_distance_sift
    store: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}   # frame → (tracks, obs, desc)
    signatures: dict[int, np.ndarray] = {}
    loops = []
    for qi, f in enumerate(frames.tolist()):
        s = slice(starts[f], starts[f + 1])
        idx, desc = describe(np.asarray(grey[f]), tracks.track[s], tracks.u[s], tracks.v[s])
        if len(idx) == 0:
            continue
        q_track = tracks.track[s][idx].astype(np.int64)
        q_obs = starts[f] + idx
        signature = place_signature(grey[f])
        for j in _candidate_frames(signature, signatures, f, _before_breaks(f, breaks, store), params):
            d_track, d_obs, d_desc = store[j]
            qa, da = _pair_matches(describe.norm, desc, d_desc, q_track, d_track, merges, params, max_dist)
            if len(qa) < params.min_inliers:
                continue
            ok = _verify(bearings[q_obs[qa]], bearings[d_obs[da]], tv, rng, params)
            if ok is None:
                report["rejected_pairs"] += 1
                continue
            report["verified_pairs"] += 1
            merged = sum(merges.union(int(x), int(y)) for x, y in zip(q_track[qa][ok], d_track[da][ok]))
            report["tracks_merged"] += int(merged)
            if f - j >= params.loop_gap_frames and merged:
                loops.append({"frame": int(f), "earlier_frame": int(j), "inliers": int(ok.sum()),
                              "tracks_merged": int(merged)})
        store[f] = (q_track, q_obs, desc)
        signatures[f] = signature
        if progress is not None and qi % 10 == 0:
            from panocomp.engine.progress import report as progress_report
            progress_report(progress, qi, len(frames), "loop closure")
    report["samples"] = int(len(frames))
    report["loop_closures"] = loops
    roots = merges.roots()
    uniq, new_id = np.unique(roots, return_inverse=True)
    if len(uniq) < tracks.n_tracks:
        det = np.full(len(uniq), np.iinfo(np.int64).max)
        np.minimum.at(det, new_id, tracks.detected_frame.astype(np.int64))
        tracks = Tracks(tracks.frame, new_id[tracks.track], tracks.u, tracks.v, tracks.width, tracks.height,
                        tracks.n_frames, len(uniq), det, tracks.breaks)
    report["time_s"] = round(time.perf_counter() - t0, 4)
    return tracks, report


def _before_breaks(f: int, breaks: np.ndarray, store: dict) -> list[int]:
    """Just after a break (≤ 2 frames): the last described frame before it and before the
    break before it (a stretch of useless frames between two breaks)."""
    recent = breaks[(breaks <= f) & (breaks >= f - 2)]
    if recent.size == 0 or not store:
        return []
    earlier = breaks[breaks <= int(recent.max())][-2:]
    done = np.array(sorted(store), np.int64)
    out = []
    for b in earlier.tolist():
        k = int(np.searchsorted(done, b)) - 1
        if k >= 0:
            out.append(int(done[k]))
    return out


def place_signature(img: np.ndarray) -> np.ndarray:
    """A small yaw-invariant description of a frame: the magnitudes of the first harmonics of
    each row of a 64×32 thumbnail (a turn of the camera only shifts the rows), normalised."""
    th = cv2.resize(np.asarray(img), (64, 32), interpolation=cv2.INTER_AREA).astype(np.float64)[5:27]
    mag = np.abs(np.fft.rfft(th - th.mean(axis=1, keepdims=True), axis=1))[:, 1:17]
    v = mag.ravel()
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _candidate_frames(signature: np.ndarray, earlier: dict, f: int, after_break: list, params) -> list[int]:
    """Earlier sample frames that look most like frame f (place signatures; the previous sample
    is KLT's neighbourhood), and the frames just before a break (the place tracking lost)."""
    frames = [j for j in earlier if j < f - params.sample_every]
    order = []
    if frames:
        sim = np.array([float(earlier[j] @ signature) for j in frames])
        order = [frames[i] for i in np.argsort(-sim, kind="stable")[:MAX_PAIRS_PER_SAMPLE]]
    return order + [j for j in after_break if j not in order]


def _pair_matches(norm: int, desc_q, desc_d, q_track, d_track, merges: _Merges, params, max_distance: float):
    """Mutual nearest neighbours between two frames' features that pass the ratio test and are
    not already one track: (query rows, earlier rows).

    ``cv2.batchDistance`` gives the two nearest neighbours as arrays (what ``BFMatcher.knnMatch``
    computes, without one DMatch object per feature); ``norm``: the descriptors' OpenCV norm."""
    if len(desc_d) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dtype = cv2.CV_32S if norm == cv2.NORM_HAMMING else cv2.CV_32F
    dist, nn = cv2.batchDistance(desc_q, desc_d, dtype, normType=norm, K=2, update=0, crosscheck=False)
    _, back = cv2.batchDistance(desc_d, desc_q, dtype, normType=norm, K=1, update=0, crosscheck=False)
    dist = dist.astype(np.float64)
    best = nn[:, 0]
    ok = (best >= 0) & (dist[:, 0] <= max_distance)
    ok[ok] = back[best[ok], 0] == np.flatnonzero(ok)                 # mutual
    ok &= ~((nn[:, 1] >= 0) & (dist[:, 0] >= params.ratio * dist[:, 1]))
    qa = np.array([i for i in np.flatnonzero(ok).tolist()
                   if merges.find(int(q_track[i])) != merges.find(int(d_track[best[i]]))], np.int64)
    return qa, best[qa].astype(np.int64)


def _verify(b_f, b_j, tv, rng, params):
    """Inlier mask of the matched bearings (frame f ↔ frame j) under one relative pose, or None."""
    res = estimate_relative_pose(b_f, b_j, tv, rng)
    inl = np.asarray(res.inliers, bool)
    n_inl = int(inl.sum())
    if n_inl < params.min_inliers or n_inl < params.min_inlier_ratio * len(b_f):
        return None
    # a rotation-only fit at a place seen from far apart is no verification of a translation
    if res.rotation_only and math.isfinite(res.parallax_deg) and res.parallax_deg > 2 * tv.ransac_threshold_deg:
        return None
    return inl
