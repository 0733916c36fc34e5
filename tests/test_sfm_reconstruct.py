"""End-to-end SfM on synthetic bearing tracks (no images): accuracy, poles, degenerate motion."""
import numpy as np
import pytest

from panocomp.engine.geometry import rotation_angle, umeyama
from panocomp.sfm.reconstruct import reconstruct

from synthetic_inputs import synthetic_tracks


@pytest.mark.parametrize("kind", ["circle", "tumble"])
def test_reconstruct_accuracy(kind):
    fr, tr, b, rot, cen = synthetic_tracks(kind)
    rec = reconstruct(fr, tr, b, len(rot))
    assert rec.registered.all() and not rec.rotation_only
    est = rec.trajectory.centres
    s, r, t = umeyama(est, cen)
    err = np.linalg.norm(s * est @ r.T + t - cen, axis=1)
    assert err.mean() < 1e-3          # ≤ 1 mm on a room-scale path, through the poles too
    align = rot[0] @ rec.trajectory.rotations[0].T
    rerr = np.rad2deg(rotation_angle(np.swapaxes(align @ rec.trajectory.rotations, 1, 2) @ rot))
    assert rerr.max() < 0.05
    assert rec.report["reprojection_error_deg"]["median"] < 0.05
    assert np.all(np.isfinite(rec.points)) and len(rec.points) > 500


@pytest.mark.parametrize("kind", ["rotation", "static"])
def test_reconstruct_rotation_only(kind):
    fr, tr, b, rot, cen = synthetic_tracks(kind, n=40)
    rec = reconstruct(fr, tr, b, len(rot))
    assert rec.rotation_only and rec.scale_kind == "none"
    assert np.all(rec.trajectory.centres == 0) and len(rec.points) == 0
    align = rot[0] @ rec.trajectory.rotations[0].T
    rerr = np.rad2deg(rotation_angle(np.swapaxes(align @ rec.trajectory.rotations, 1, 2) @ rot))
    assert rerr.max() < 0.05
    assert any("rotation only" in w for w in rec.report["warnings"])


def test_reconstruct_cut_and_empty():
    fr, tr, b, rot, cen = synthetic_tracks("circle", n=40)
    keep = fr < 20                                    # nothing tracked after frame 20: a cut
    fr2 = np.concatenate([fr[keep], fr[~keep]])
    tr2 = np.concatenate([tr[keep], tr[~keep] + 10_000])
    rec = reconstruct(fr2, tr2, np.concatenate([b[keep], b[~keep]]), 40)
    assert np.all(np.isfinite(rec.trajectory.centres))
    assert any("tracking broke" in w for w in rec.report["warnings"])
    empty = reconstruct(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), 5)
    assert empty.rotation_only and np.all(np.isfinite(empty.trajectory.rotations))
    single = reconstruct(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), 1)
    assert len(single.trajectory) == 1


def test_drifting_tracks_are_cut_into_consistent_pieces():
    """Features that slide over their objects (T-junctions, highlights) are cut into consistent
    pieces, which makes the path and the fit better; clean tracks are left alone."""
    from panocomp.sfm.params import SfmParams

    def path_error(rec, cen):
        est = rec.trajectory.centres
        s, r, t = umeyama(est, cen)
        return np.linalg.norm(s * est @ r.T + t - cen, axis=1).mean()

    fr, tr, b, rot, cen = synthetic_tracks("circle", noise_px=0.2, seed=3)
    assert reconstruct(fr, tr, b, len(rot)).report["track_splitting"] == []   # nothing to cut
    fr, tr, b, rot, cen = synthetic_tracks("circle", noise_px=0.2, seed=3, sliding=0.2)
    no_split = SfmParams()
    no_split.bundle.split_rounds = 0
    plain = reconstruct(fr, tr, b, len(rot), params=no_split)
    rounds = SfmParams()
    rounds.bundle.split_rounds = 3     # the mechanism over several rounds (the default is one)
    split = reconstruct(fr, tr, b, len(rot), params=rounds)
    assert split.report["track_splitting"], "drifting tracks must be cut"
    assert split.registered.all() and np.all(np.isfinite(split.trajectory.centres))
    assert path_error(split, cen) < 0.85 * path_error(plain, cen)
    assert split.report["reprojection_error_deg"]["p90"] < 0.7 * plain.report["reprojection_error_deg"]["p90"]
    assert set(split.point_tracks.tolist()) <= set(tr.tolist())   # points still name their tracks
