import numpy as np
import pytest

from engine.errors import InputError
from sfm.ground_plane import fit_ground_plane, fit_plane


def scene(rng, tilt=0.0):
    floor = np.c_[rng.uniform(-3, 3, 400), np.zeros(400), rng.uniform(-3, 3, 400)]
    walls = np.c_[np.full(300, 3.0), rng.uniform(0, 3, 300), rng.uniform(-3, 3, 300)]
    ceiling = np.c_[rng.uniform(-3, 3, 200), np.full(200, 3.0), rng.uniform(-3, 3, 200)]
    pts = np.vstack([floor, walls, ceiling]) + rng.normal(0, 0.002, (900, 3))
    cams = np.c_[np.linspace(-1, 1, 20), np.full(20, 1.6), np.zeros(20)]
    c, s = np.cos(tilt), np.sin(tilt)
    r = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return pts @ r.T, cams @ r.T, r


@pytest.mark.parametrize("tilt", [0.0, 0.3])
def test_floor_found_below_cameras(tilt):
    rng = np.random.default_rng(0)
    pts, cams, r = scene(rng, tilt)
    g = fit_ground_plane(pts, cams, camera_up=r @ [0, 1, 0])
    assert np.rad2deg(np.arccos(np.clip(g.normal @ (r @ [0, 1, 0]), -1, 1))) < 0.5
    assert abs(g.camera_height - 1.6) < 0.01
    assert g.inliers.sum() >= 380


def test_degenerate_selections():
    with pytest.raises(InputError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))
    with pytest.raises(InputError, match="collinear"):
        fit_plane(np.c_[np.arange(5.0), np.arange(5.0), np.arange(5.0)])
    with pytest.raises(InputError):
        fit_ground_plane(np.zeros((2, 3)), np.zeros((1, 3)))
