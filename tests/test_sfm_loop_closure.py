"""Breaks and revisits (issue 18): tracks re-acquired after an occlusion, re-identified features
merged into one track, pieces joined into one trajectory — and a different scene left alone."""
import numpy as np

from panocomp.engine.geometry import angular_distance, umeyama
from panocomp.sfm.loop_closure import break_frames, relink_tracks
from panocomp.sfm.params import LoopClosureParams, TrackingParams
from panocomp.sfm.reconstruct import reconstruct
from panocomp.sfm.tracking import track_frames

from synthetic_inputs import synthetic_tracks
from test_tracking import W, H, render, rotations, world, world_bearings


def _occluded(n=36, a=14, b=18, step=1.5, other_world=None):
    """A yawing camera on the textured sphere; frames [a, b) are a hand over the lens (dark
    noise). With ``other_world`` the frames from b on show another scene (a real cut)."""
    rots = rotations(1, step, n)
    frames = render(world(1), rots)
    if other_world is not None:
        frames[b:] = render(world(other_world), rots[b:])
    rng = np.random.default_rng(0)
    frames[a:b] = (rng.random((b - a, H, W)) * 40 + 20).astype(np.uint8)
    return frames, rots


def test_tracks_are_reacquired_after_an_occlusion():
    frames, rots = _occluded()
    tracks = track_frames(frames, TrackingParams())
    first, last = tracks.first_frames(), tracks.last_frames()
    across = (first < 14) & (last >= 18)
    assert across.sum() >= 50, "the features live before the hand continue after it"
    # and they continue on the same world points (no jump to another feature)
    sel = np.isin(tracks.track, np.flatnonzero(across))
    wb = world_bearings(tracks, rots)[sel]
    tr = tracks.track[sel]
    ref = np.zeros((tracks.n_tracks, 3))
    ref[tr[::-1]] = wb[::-1]                      # each track's first observation
    err_px = angular_distance(wb, ref[tr]) * W / (2 * np.pi)
    assert np.percentile(err_px, 95) < 1.0
    assert tracks.breaks["reacquired"] and tracks.breaks["reacquired"][0]["from_frame"] == 13
    off = track_frames(frames, TrackingParams(reacquire=False))
    assert not np.any((off.first_frames() < 14) & (off.last_frames() >= 18))


def test_a_cut_to_another_scene_is_not_bridged():
    frames, _ = _occluded(other_world=7)
    tracks = track_frames(frames, TrackingParams())
    assert not np.any((tracks.first_frames() < 14) & (tracks.last_frames() >= 18))
    assert len(break_frames(tracks)) >= 1
    merged, report = relink_tracks(tracks, frames, LoopClosureParams())
    # nothing of the first scene is merged with the second
    assert not np.any((merged.first_frames() < 14) & (merged.last_frames() >= 18))
    assert report["loop_closures"] == []


def test_revisited_features_are_merged():
    """A full turn: the features of the first frames come back at the end under new track ids
    (tracks are cut in the middle here); merged tracks name one world direction."""
    n = 48
    rots = rotations(1, 360.0 / n, n)
    frames = render(world(1), rots)
    tracks = track_frames(frames, TrackingParams())
    # cut every track at frame n/2 into two (as if tracking had lost them)
    late = tracks.frame >= n // 2
    tid = tracks.track.astype(np.int64) + np.where(late, tracks.n_tracks, 0)
    used, tid = np.unique(tid, return_inverse=True)
    from panocomp.sfm.tracks import Tracks
    cut = Tracks(tracks.frame, tid, tracks.u, tracks.v, tracks.width, tracks.height, n, len(used))
    merged, report = relink_tracks(cut, frames, LoopClosureParams(sample_every=4))
    assert report["verified_pairs"] >= 1 and report["tracks_merged"] >= 30
    assert merged.n_tracks < cut.n_tracks
    wb = world_bearings(merged, rots)
    mean = np.zeros((merged.n_tracks, 3))
    np.add.at(mean, merged.track, wb)
    mean /= np.linalg.norm(mean, axis=1, keepdims=True)
    err_px = angular_distance(wb, mean[merged.track]) * W / (2 * np.pi)
    assert np.percentile(err_px, 99) < 2.0, "no wrong merge"


def test_pieces_sharing_tracks_are_joined_into_one_trajectory():
    fr, tr, b, rot, cen = synthetic_tracks("circle", n=40)
    gap = (fr >= 18) & (fr < 22)                    # nothing seen in frames 18–21
    fr, tr, b = fr[~gap], tr[~gap], b[~gap]
    rec = reconstruct(fr, tr, b, 40)                 # tracks continue after the gap: one piece
    assert rec.report["breaks"]["not_joined"] == []
    assert not any("tracking broke" in w for w in rec.report["warnings"])
    est = rec.trajectory.centres
    ok = rec.registered
    s, r, t = umeyama(est[ok], cen[ok])
    assert np.linalg.norm(s * est[ok] @ r.T + t - cen[ok], axis=1).mean() < 2e-3
    assert not rec.registered[18:22].any()
    # the gap shows garbage that is tracked for a frame or two (a hand, blur): a piece of its
    # own, bridged when the tracks come back
    rng = np.random.default_rng(0)
    g_fr = np.repeat(np.arange(18, 22), 30)
    g_tr = 20_000 + (g_fr - 18) // 2 * 30 + np.tile(np.arange(30), 4)
    g_b = rng.normal(size=(len(g_fr), 3))
    g_b /= np.linalg.norm(g_b, axis=1, keepdims=True)
    rec3 = reconstruct(np.concatenate([fr, g_fr]), np.concatenate([tr, g_tr]), np.concatenate([b, g_b]), 40)
    assert rec3.report["breaks"]["joined"] and rec3.report["breaks"]["not_joined"] == []
    est = rec3.trajectory.centres
    s, r, t = umeyama(est[ok], cen[ok])
    assert np.linalg.norm(s * est[ok] @ r.T + t - cen[ok], axis=1).mean() < 2e-3
    # new ids after the gap (nothing re-identified): a break that is reported as not joined
    tr2 = np.where(fr >= 22, tr + 10_000, tr)
    rec2 = reconstruct(fr, tr2, b, 40)
    assert rec2.report["breaks"]["not_joined"] and not rec2.report["breaks"]["joined"]
    assert any("not recognised" in w for w in rec2.report["warnings"])
