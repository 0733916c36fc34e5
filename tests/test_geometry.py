"""Property tests for engine.geometry: the mapping, rotations and poses every stage relies on."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from panocomp.engine.geometry import (
    Trajectory, angular_distance, bearing_to_lonlat, bearing_to_pixel, chord_error, lonlat_to_bearing,
    matrix_to_quat, pixel_grid_bearings, pixel_to_bearing, quat_canonical, quat_multiply, quat_to_matrix,
    read_tum, rotate_equirect, rotation_angle, rotation_from_rotvec, rotation_to_rotvec, sample_equirect,
    slerp, tangential_error, triangulate_point, triangulate_rays, umeyama, write_tum,
)
from panocomp.engine.errors import InputError

sizes = st.sampled_from([(8, 4), (64, 32), (640, 322), (1920, 960), (7, 5)])
unit_floats = st.floats(0.0, 1.0, allow_nan=False, exclude_max=True)


def random_rotations(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return quat_to_matrix(q)


quats = arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(
    lambda q: np.linalg.norm(q) > 1e-3)


# --- mapping -------------------------------------------------------------------------------------

def test_named_directions():
    w, h = 1920, 960
    assert np.allclose(pixel_to_bearing(w / 2, h / 2, w, h), [0, 0, -1])       # centre: forward
    assert np.allclose(pixel_to_bearing(3 * w / 4, h / 2, w, h), [1, 0, 0])    # right
    assert np.allclose(pixel_to_bearing(w / 4, h / 2, w, h), [-1, 0, 0])       # left
    assert np.allclose(pixel_to_bearing(0, h / 2, w, h), [0, 0, 1])            # seam: behind
    assert np.allclose(pixel_to_bearing(123, 0, w, h), [0, 1, 0])              # zenith
    assert np.allclose(pixel_to_bearing(5, h, w, h), [0, -1, 0])               # nadir


def test_right_and_up_is_upper_right_of_centre():
    """The mirror guard at the mapping level: right+up of forward lands right of and above centre."""
    w, h = 256, 128
    u, v = bearing_to_pixel(np.array([1.0, 0.5, -1.0]), w, h)
    assert w / 2 < u < w and v < h / 2


@settings(max_examples=300, deadline=None)
@given(sizes, unit_floats, st.floats(0.001, 0.999))
def test_pixel_bearing_round_trip(size, fu, fv):
    w, h = size
    u, v = fu * w, fv * h
    d = pixel_to_bearing(u, v, w, h)
    assert abs(np.linalg.norm(d) - 1) < 1e-12
    u2, v2 = bearing_to_pixel(d, w, h)
    du = (u2 - u + w / 2) % w - w / 2  # seam: u = 0 ≡ u = W
    assert abs(du) < 1e-9 * w and abs(v2 - v) < 1e-9 * h


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, 3, elements=st.floats(-1e3, 1e3, allow_nan=False)).filter(
    lambda d: np.linalg.norm(d) > 1e-6), sizes)
def test_bearing_pixel_round_trip(d, size):
    w, h = size
    d = d / np.linalg.norm(d)
    u, v = bearing_to_pixel(d, w, h)
    assert 0 <= u < w and 0 <= v <= h
    d2 = pixel_to_bearing(u, v, w, h)
    assert angular_distance(d, d2) < 1e-12 + 1e-15 * 0


def test_seam_and_pole_pixels():
    w, h = 64, 32
    grid = pixel_grid_bearings(w, h)
    u, v = bearing_to_pixel(grid, w, h)
    assert np.allclose(u, np.arange(w) + 0.5) and np.allclose(v.T, np.arange(h) + 0.5)
    # seam columns are neighbours on the sphere
    assert np.all(angular_distance(grid[:, 0], grid[:, -1]) < 2 * np.pi / w + 1e-12)
    # exact poles and the seam itself map into range
    for d in ([0, 1, 0], [0, -1, 0], [0, 0, 1], [1e-300, 0, 1], [-1e-300, 0, 1]):
        uu, vv = bearing_to_pixel(np.array(d, float), w, h)
        assert 0 <= uu < w and 0 <= vv <= h


def test_lonlat_inverse_range():
    lon, lat = bearing_to_lonlat(lonlat_to_bearing(np.pi, 0.3))
    assert -np.pi <= lon < np.pi and np.isclose(lat, 0.3)


# --- rotations -----------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(quats)
def test_quat_matrix_round_trip(q):
    r = quat_to_matrix(q)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1)
    q2, qc = matrix_to_quat(r), quat_canonical(q)
    assert min(np.abs(q2 - qc).max(), np.abs(q2 + qc).max()) < 1e-12  # sign is free only at w ≈ 0
    assert np.allclose(quat_to_matrix(-q), r, atol=1e-12)  # sign flip is the same rotation


@settings(max_examples=200, deadline=None)
@given(quats, quats)
def test_composition(qa, qb):
    assert np.allclose(quat_to_matrix(quat_multiply(qa, qb)), quat_to_matrix(qa) @ quat_to_matrix(qb),
                       atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 3, elements=st.floats(-3.14, 3.14, allow_nan=False)).filter(
    lambda v: np.linalg.norm(v) < np.pi - 1e-6))
def test_rotvec_round_trip(v):
    r = rotation_from_rotvec(v)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.allclose(rotation_from_rotvec(rotation_to_rotvec(r)), r, atol=1e-10)
    assert np.isclose(rotation_angle(r), np.linalg.norm(v), atol=1e-9)


def test_rotation_near_pi_and_zero():
    for angle in (np.pi, np.pi - 1e-9, 1e-12, 0.0):
        axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
        r = rotation_from_rotvec(axis * angle)
        assert np.isclose(rotation_angle(r), angle, atol=1e-7)
        assert np.all(np.isfinite(matrix_to_quat(r)))


def test_slerp_endpoints_midpoint_and_antipodal():
    qa = matrix_to_quat(rotation_from_rotvec([0, 0.2, 0]))
    qb = matrix_to_quat(rotation_from_rotvec([0, 1.0, 0]))
    assert np.allclose(slerp(qa, qb, 0.0), qa) and np.allclose(slerp(qa, qb, 1.0), qb)
    mid = quat_to_matrix(slerp(qa, qb, 0.5))
    assert np.allclose(mid, rotation_from_rotvec([0, 0.6, 0]), atol=1e-12)
    # sign-flipped endpoint: still the short arc
    assert np.allclose(quat_to_matrix(slerp(qa, -qb, 0.5)), mid, atol=1e-12)
    # near 180°: finite, unit, and the angle splits evenly
    qc = matrix_to_quat(rotation_from_rotvec([0, np.pi - 1e-7, 0]))
    q = slerp(matrix_to_quat(np.eye(3)), qc, 0.5)
    assert np.all(np.isfinite(q)) and np.isclose(rotation_angle(quat_to_matrix(q)), (np.pi - 1e-7) / 2)
    # identical quaternions
    assert np.allclose(slerp(qa, qa, 0.3), qa)


def test_zero_quaternion_rejected():
    with pytest.raises(ValueError):
        quat_to_matrix([0, 0, 0, 0])


def test_angular_errors():
    a = np.array([0, 0, -1.0])
    assert angular_distance(a, a) == 0
    assert np.isclose(angular_distance(a, -a), np.pi)
    tiny = np.array([1e-9, 0, -1.0])
    assert np.isclose(angular_distance(a, tiny), 1e-9, rtol=1e-6)
    p = np.array([[0.0, 0.0, -5.0], [1.0, 0.0, 0.0]])
    assert np.allclose(chord_error(p, [[0, 0, -1], [0, 0, -1]]), [0, np.sqrt(2)])
    assert np.allclose(tangential_error(p, [[0, 0, -1], [0, 0, -1]]), [0, 2.0])


# --- resampling ----------------------------------------------------------------------------------

def smooth_sphere_image(w, h):
    d = pixel_grid_bearings(w, h)
    return (0.5 + 0.5 * np.stack([d[..., 0], d[..., 1] * d[..., 2], d[..., 2] ** 2], -1)).astype(np.float32)


def test_rotate_identity_and_inverse():
    img = smooth_sphere_image(256, 128)
    assert np.abs(rotate_equirect(img, np.eye(3)) - img).max() < 1e-6
    r = random_rotations(1, 3)[0]
    back = rotate_equirect(rotate_equirect(img, r), r.T)
    assert np.median(np.abs(back - img)) < 0.01  # two bilinear passes blur, nothing else


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rotate_matches_analytic_function(seed):
    """Rotating samples the same smooth function at R·d, seam and pole rows included."""
    w, h = 512, 256
    img = smooth_sphere_image(w, h)
    r = random_rotations(1, seed)[0]
    out = rotate_equirect(img, r)
    d = pixel_grid_bearings(w, h) @ r.T
    expect = 0.5 + 0.5 * np.stack([d[..., 0], d[..., 1] * d[..., 2], d[..., 2] ** 2], -1)
    err = np.abs(out - expect)
    assert err.max() < 0.02
    assert err[[0, -1]].max() < 0.02 and err[:, [0, -1]].max() < 0.02


def test_rotate_about_y_is_a_column_shift():
    """Yaw by a whole number of pixels is an exact roll of columns (a seam-wrap check)."""
    w, h = 64, 32
    img = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    k = 5
    # R_y(a)·d has longitude λ − a: output column j samples input column j + k
    r = rotation_from_rotvec([0, -2 * np.pi * k / w, 0])
    out = rotate_equirect(img, r)
    assert np.abs(out.astype(int) - np.roll(img, -k, axis=1)).max() <= 1


def test_sample_pole_is_row_average_consistent():
    w, h = 64, 32
    img = np.random.default_rng(1).random((h, w)).astype(np.float32)
    north = sample_equirect(img, np.array([[0.0, 1.0, 0.0]]))
    # the exact pole lies half a pixel above the top row, between a column and its antipode
    assert img[0].min() <= north[0] <= img[0].max()


def test_rotate_rejects_bad_matrix():
    with pytest.raises(ValueError):
        rotate_equirect(np.zeros((4, 8, 3), np.uint8), np.full((3, 3), np.nan))


# --- poses ---------------------------------------------------------------------------------------

def make_traj(n=20, seed=0):
    rng = np.random.default_rng(seed)
    return Trajectory(np.arange(n) / 30.0, random_rotations(n, seed), rng.normal(size=(n, 3)))


def test_world_camera_round_trip():
    t = make_traj()
    x = np.random.default_rng(5).normal(size=(100, 3))
    assert np.allclose(t.camera_to_world(t.world_to_camera(x, 3), 3), x, atol=1e-12)
    # forward axis of the camera is −z: a point at c − R[:,2] is straight ahead
    ahead = t.centres[4] - t.rotations[4][:, 2]
    assert np.allclose(t.world_to_camera(ahead, 4), [0, 0, -1])


def test_tum_round_trip(tmp_path):
    t = make_traj()
    write_tum(tmp_path / "a.tum", t)
    back = read_tum(tmp_path / "a.tum")
    assert np.allclose(back.timestamps, t.timestamps) and np.allclose(back.centres, t.centres, atol=1e-9)
    assert np.allclose(back.rotations, t.rotations, atol=1e-10)


def test_tum_optical_frame(tmp_path):
    (tmp_path / "o.txt").write_text("# optical\n0.0 1 2 3 0 0 0 1\n")
    t = read_tum(tmp_path / "o.txt", camera_frame="optical")
    # an optical camera with identity rotation looks along world +z: ours looks along −z_cam
    assert np.allclose(-t.rotations[0][:, 2], [0, 0, 1])


@pytest.mark.parametrize("text", ["", "# only comments\n", "0 1 2 3 0 0 0\n", "0 a b c 0 0 0 1\n",
                                  "0 1 2 3 0 0 0 0\n", "0 nan 2 3 0 0 0 1\n"])
def test_tum_bad_files(tmp_path, text):
    p = tmp_path / "bad.tum"
    p.write_text(text)
    with pytest.raises(InputError, match="bad.tum"):
        read_tum(p)


def test_interpolate_hits_samples_and_clamps():
    t = make_traj(10)
    mid = t.interpolate(t.timestamps)
    assert np.allclose(mid.rotations, t.rotations, atol=1e-10) and np.allclose(mid.centres, t.centres)
    ends = t.interpolate([-1.0, 100.0])
    assert np.allclose(ends.centres, t.centres[[0, -1]])


def test_trajectory_rejects_nan():
    with pytest.raises(ValueError):
        Trajectory([0.0], np.eye(3)[None], [[np.nan, 0, 0]])


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.01, 100))
def test_umeyama_recovers_similarity(seed, scale):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(30, 3))
    r = random_rotations(1, seed)[0]
    t = rng.normal(size=3)
    dst = scale * src @ r.T + t
    s2, r2, t2 = umeyama(src, dst)
    assert np.isclose(s2, scale, rtol=1e-9) and np.allclose(r2, r, atol=1e-9)
    assert np.allclose(t2, t, atol=1e-8 * max(1, scale))


def test_umeyama_degenerate():
    with pytest.raises(ValueError):
        umeyama(np.zeros((5, 3)), np.ones((5, 3)))


# --- ray intersection ------------------------------------------------------------------------------

@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_rays_through_a_point_meet_there(seed):
    rng = np.random.default_rng(seed)
    point = rng.normal(size=3)
    centres = rng.normal(size=(5, 3)) * 3
    dirs = (point - centres) / np.linalg.norm(point - centres, axis=1, keepdims=True)
    np.testing.assert_allclose(triangulate_point(centres, dirs), point, atol=1e-9)
    batch, smallest = triangulate_rays(centres, 2.0 * dirs, np.zeros(5, int), 1)   # any length
    np.testing.assert_allclose(batch[0], point, atol=1e-9)
    assert smallest[0] > 1e-6


def test_parallel_rays_meet_nowhere():
    parallel = np.tile([0.0, 0.0, 1.0], (3, 1))
    assert triangulate_point(np.zeros((3, 3)), parallel) is None
    assert triangulate_point(np.eye(3), parallel) is None            # apart but parallel: no depth along z
    pts, smallest = triangulate_rays(np.eye(3), parallel, np.zeros(3, int), 1)
    assert np.all(np.isnan(pts)) and smallest[0] < 1e-12
