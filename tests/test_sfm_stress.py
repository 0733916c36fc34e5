"""Stress cases of issue 3: float32 input, heavy noise, poles, long sequences — finite, sensible results."""
import numpy as np

from panocomp.engine.geometry import rotation_angle, rotation_from_rotvec, umeyama
from panocomp.sfm.reconstruct import reconstruct
from panocomp.sfm.two_view import estimate_relative_pose

from synthetic_inputs import synthetic_tracks, two_views


def test_float32_bearings():
    rng = np.random.default_rng(0)
    r, t = rotation_from_rotvec([0.1, 0.5, 0.0]), np.array([0.3, 0.0, 0.1])
    _, b1, b2, _ = two_views(rng, r, t, noise=1e-4)
    res = estimate_relative_pose(b1.astype(np.float32), b2.astype(np.float32))
    assert res.R.dtype == np.float64 and np.rad2deg(rotation_angle(res.R.T @ r)) < 0.1
    fr, tr, b, rot, cen = synthetic_tracks("circle", n=30)
    rec = reconstruct(fr, tr, b.astype(np.float32), len(rot))
    assert np.all(np.isfinite(rec.trajectory.centres)) and not rec.rotation_only


def test_heavy_noise_stays_finite():
    rng = np.random.default_rng(1)
    _, b1, b2, _ = two_views(rng, rotation_from_rotvec([0, 0.2, 0]), np.array([0.2, 0, 0]), noise=0.03)
    res = estimate_relative_pose(b1, b2)
    assert np.all(np.isfinite(res.R)) and np.all(np.isfinite(res.t))
    assert np.all(np.isfinite(res.points[res.point_ok]))
    fr, tr, b, rot, cen = synthetic_tracks("circle", n=30, noise_px=8.0)
    rec = reconstruct(fr, tr, b, len(rot))
    assert np.all(np.isfinite(rec.trajectory.centres)) and np.all(np.isfinite(rec.points))


def test_pole_and_antipodal_bearings():
    """Correspondences exactly at the zenith/nadir and at antipodes of each other do not break RANSAC."""
    rng = np.random.default_rng(2)
    r, t = rotation_from_rotvec([0.0, 0.3, 0.0]), np.array([0.25, 0.0, 0.0])
    x, b1, b2, _ = two_views(rng, r, t, n=400)
    poles = np.array([[0, 1.0, 0], [0, -1.0, 0]] * 10)
    b1 = np.vstack([b1, poles, -b2[:20]])
    b2 = np.vstack([b2, poles, b2[:20]])
    res = estimate_relative_pose(b1, b2)
    assert np.rad2deg(rotation_angle(res.R.T @ r)) < 0.2 and np.all(np.isfinite(res.points[res.point_ok]))
    # an antipode lies on the same epipolar great circle; cheirality (ε_e cull) must reject it
    assert not res.point_ok[-20:].any()


def test_long_sequence():
    """1000 frames of short tracks (median 46 frames) with the dense joint pass: no drift beyond 3 mm
    (2.6 mm; 2.9 mm without the dense pass)."""
    from panocomp.sfm.params import SfmParams

    fr, tr, b, rot, cen = synthetic_tracks("circle", n=1000, n_pts=2500, seed=3)
    params = SfmParams()
    params.bundle.dense_step = 3
    rec = reconstruct(fr, tr, b, len(rot), params=params)
    assert rec.registered.all() and len(rec.trajectory) == 1000
    s, r, t = umeyama(rec.trajectory.centres, cen)
    err = np.linalg.norm(s * rec.trajectory.centres @ r.T + t - cen, axis=1)
    assert err.mean() < 3e-3 and np.all(np.isfinite(rec.trajectory.rotations))
