import numpy as np
import pytest

from panocomp.engine.errors import InputError
from panocomp.sfm.ground_plane import fit_ground_plane, fit_plane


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
    with pytest.raises(InputError, match="one line"):
        fit_plane(np.c_[np.arange(5.0), np.arange(5.0), np.arange(5.0)])
    with pytest.raises(InputError, match="one line"):          # 5 cm off a 30 m line: no tilt info
        fit_plane([[0.0, 0.0, 0.0], [15.0, 0.0, 0.0], [30.0, 0.0, 0.05]])
    with pytest.raises(InputError):
        fit_ground_plane(np.zeros((2, 3)), np.zeros((1, 3)))


def test_floor_that_is_a_small_share_of_the_points():
    """A room whose walls and ceiling hold 90 % of the points and whose floor points are noisy:
    the triples come from below the cameras and MSAC + local optimisation find the floor itself,
    not a plane grazing the floor-wall corners (an inlier count over 500 triples picked one 16° off)."""
    rng = np.random.default_rng(2)
    floor = np.c_[rng.uniform(-3, 3, 60), rng.normal(0.0, 0.02, 60), rng.uniform(-3, 3, 60)]
    walls = np.vstack([np.c_[np.full(200, s * 3.0), rng.uniform(0, 3, 200), rng.uniform(-3, 3, 200)]
                       for s in (-1, 1)] + [np.c_[rng.uniform(-3, 3, 200), rng.uniform(0, 3, 200),
                                                 np.full(200, s * 3.0)] for s in (-1, 1)])
    ceiling = np.c_[rng.uniform(-3, 3, 100), np.full(100, 3.0), rng.uniform(-3, 3, 100)]
    pts = np.vstack([floor, walls + rng.normal(0, 0.02, walls.shape), ceiling])
    cams = np.c_[np.linspace(-1, 1, 20), np.full(20, 1.5), np.zeros(20)]
    g = fit_ground_plane(pts, cams, camera_up=[0.02, 1.0, 0.0], threshold=0.04)
    assert np.degrees(np.arccos(g.normal[1])) < 0.5
    assert abs(g.camera_height - 1.5) < 0.02 and g.inliers.sum() >= 55
    assert g.rms < 0.03 and g.spread > 1.0
