"""Issue 18: more points at no per-frame cost, and the full-resolution refinement of tracks."""
import cv2
import numpy as np

from panocomp.engine.geometry import rotate_equirect, rotation_from_rotvec
from panocomp.sfm.densify import keyframe_pair_points
from panocomp.sfm.full_resolution import full_every, refine_full_resolution
from panocomp.sfm.params import TrackingParams
from panocomp.sfm.tracking import track_frames

from test_tracking import BASE, ROOM, W, _room_video, errors_px, world


def test_keyframe_pairs_add_points_on_the_surfaces():
    frames, rots, centres = _room_video()
    n = len(frames)
    small = np.repeat(frames[:, ::4, ::4, None], 3, axis=3)
    kf = np.arange(0, n, 5)
    pts, col = keyframe_pair_points(frames, kf, rots, centres, np.ones(n, bool), small, 200, 4)
    assert len(pts) > 800 and col.shape == (len(pts), 3) and col.dtype == np.uint8
    # on walls 3–4 m away, seen from 0.27 m apart at 512 px: a few cm (the structure of tracks
    # over many frames is finer; these are for the overlay, the ground plane and the probes)
    wall = np.abs(np.min(ROOM[None] - np.abs(pts), axis=1))   # distance to the nearest wall (m)
    assert np.median(wall) < 0.05 and np.percentile(wall, 90) < 0.15
    # a static pair (no baseline) gives nothing
    none, _ = keyframe_pair_points(frames, kf, rots, np.zeros_like(centres), np.ones(n, bool), small, 200, 4)
    assert len(none) == 0


def test_keyframe_pairs_matched_beside_the_solve_from_the_first_poses():
    """The track stage matches keyframe pairs in a thread from the keyframes' first poses
    (sfm.pipeline._PairMatching) and triangulates from the final ones: the same points as
    keyframe_pair_points to within a few; a pair whose rotation moved by more than the
    tolerance is matched again from the final poses."""
    from panocomp.sfm import pipeline

    frames, rots, centres = _room_video()
    n = len(frames)
    small = np.repeat(frames[:, ::4, ::4, None], 3, axis=3)
    kf = np.arange(0, n, 5)
    ref, _ = keyframe_pair_points(frames, kf, rots, centres, np.ones(n, bool), small, 200, 4)
    off = rotation_from_rotvec(np.radians([0.0, 0.1, 0.05]))       # within the tolerance
    first = rots[kf] @ off
    first[2] = rots[kf[2]] @ rotation_from_rotvec(np.radians([0.0, 3.0, 0.0]))   # beyond it
    job = pipeline._PairMatching(frames, 200)
    job.start(kf, first)
    pts, col = job.points(kf, np.ones(n, bool), rots, centres, small)
    assert job.matched_again == 1            # pairs (0, 5), (10, 15), (20, 25): only the one with keyframe 10
    assert len(pts) == len(col) and abs(len(pts) - len(ref)) <= 0.02 * len(ref)
    wall = np.abs(np.min(ROOM[None] - np.abs(pts), axis=1))
    assert np.median(wall) < 0.05 and np.percentile(wall, 90) < 0.15


def test_full_resolution_refinement_under_rotation():
    """Tracked at 512 px, refined on the 1024-px frames: the error to the ground truth halves."""
    n = 24
    rots = np.stack([rotation_from_rotvec(np.radians([0.3 * i, 1.5 * i, 0.4 * i])) for i in range(n)])
    base = world(2)
    full = np.stack([np.clip(np.rint(rotate_equirect(base, r, BASE)), 0, 255).astype(np.uint8) for r in rots])
    small = np.stack([cv2.resize(f, (W, W // 2), interpolation=cv2.INTER_AREA) for f in full])
    params = TrackingParams()
    tracks = track_frames(small, params)
    refined, report = refine_full_resolution(tracks, list(full), params)
    assert report["frames"] == n and report["refined"] > 0.7 * len(tracks)
    assert np.array_equal(refined.track, tracks.track) and np.array_equal(refined.frame, tracks.frame)
    e0, e1 = errors_px(tracks, rots), errors_px(refined, rots)
    assert np.median(e1) < 0.7 * np.median(e0) and np.percentile(e1, 90) < np.percentile(e0, 90)
    # frames without a full-size image are left alone
    sparse = [f if i % 2 == 0 else None for i, f in enumerate(full)]
    half, rep2 = refine_full_resolution(tracks, sparse, params)
    odd = tracks.frame % 2 == 1
    assert rep2["frames"] == n // 2 and np.array_equal(half.u[odd], tracks.u[odd])
    assert full_every(300, 1920, 960, 1200) == 1 and full_every(3000, 1920, 960, 1200) == 5
