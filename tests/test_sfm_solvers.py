"""Two-view geometry, triangulation and bundle adjustment on synthetic bearings, degenerate cases too."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import angular_distance, rotation_angle, rotation_from_rotvec, triangulate_rays
from panocomp.sfm.bundle import bundle_adjust, robust_bundle_adjust, tangent_bases
from panocomp.sfm.params import BundleParams, SfmParams, TwoViewParams
from panocomp.sfm.triangulation import midpoint_two_view
from panocomp.sfm.two_view import (
    decompose_essential,
    essential_from_bearings,
    estimate_relative_pose,
    rotation_from_bearings,
)

from synthetic_inputs import bearings_of, room_points, two_views


@pytest.mark.parametrize("outliers", [0.0, 0.5])
def test_relative_pose_recovered(outliers):
    rng = np.random.default_rng(0)
    r = rotation_from_rotvec([0.1, 0.8, -0.05])
    t = np.array([0.3, 0.05, -0.2])
    x, b1, b2, bad = two_views(rng, r, t, noise=2e-4, outliers=outliers)
    res = estimate_relative_pose(b1, b2)
    assert not res.rotation_only
    assert np.rad2deg(rotation_angle(res.R.T @ r)) < 0.1
    assert np.rad2deg(angular_distance(res.t, t)) < 1.0
    assert (not bad.any() or res.inliers[bad].mean() < 0.05) and res.inliers[~bad].mean() > 0.9
    scale = np.linalg.norm(t)
    err = np.linalg.norm(res.points[res.point_ok] * scale - x[res.point_ok], axis=1)
    assert np.median(err) < 0.05 and np.all(np.isfinite(res.points[res.point_ok]))


def test_batched_rotation_fit_recovers_each_rotation():
    rng = np.random.default_rng(4)
    truth = np.stack([rotation_from_rotvec(v) for v in rng.normal(0.0, 1.5, (6, 3))])
    b2 = bearings_of(rng.normal(size=(6 * 30, 3))).reshape(6, 30, 3)
    b1 = np.einsum("kij,knj->kni", truth, b2)                   # b₁ = R b₂ per sample
    r = rotation_from_bearings(b1, b2)
    assert r.shape == (6, 3, 3) and np.allclose(r, truth, atol=1e-12)
    assert np.allclose(rotation_from_bearings(b1[2], b2[2]), truth[2], atol=1e-12)


def test_sfm_params_refuse_unknown_and_mistyped_fields():
    with pytest.raises(InputError, match="huber"):
        BundleParams(huber=0.2)                    # a misspelt huber_deg is not silently ignored
    with pytest.raises(InputError, match="seed"):
        TwoViewParams(seed="five")
    params = SfmParams()
    params.bundle.dense_step = 3
    assert params.to_dict()["bundle"]["dense_step"] == 3 and SfmParams().bundle.dense_step == 0


def test_ransac_is_seeded_and_reproducible():
    rng = np.random.default_rng(1)
    _, b1, b2, _ = two_views(rng, rotation_from_rotvec([0, 0.3, 0]), np.array([0.2, 0, 0]),
                             noise=1e-3, outliers=0.3)
    a = estimate_relative_pose(b1, b2, TwoViewParams(seed=5))
    b = estimate_relative_pose(b1, b2, TwoViewParams(seed=5))
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.R, b.R)


@pytest.mark.parametrize("motion", ["pure_rotation", "static"])
def test_degenerate_motion_gives_rotation_only(motion):
    rng = np.random.default_rng(2)
    r = rotation_from_rotvec([0.2, -0.4, 0.1]) if motion == "pure_rotation" else np.eye(3)
    _, b1, b2, _ = two_views(rng, r, np.zeros(3), noise=3e-4)
    res = estimate_relative_pose(b1, b2)
    assert res.rotation_only and np.all(res.t == 0)
    assert np.rad2deg(rotation_angle(res.R.T @ r)) < 0.05
    assert not np.any(res.point_ok) and "rotation only" in res.message


def test_tiny_baseline_is_finite():
    rng = np.random.default_rng(3)
    _, b1, b2, _ = two_views(rng, rotation_from_rotvec([0, 0.1, 0]), np.array([1e-5, 0, 0]), noise=1e-4)
    res = estimate_relative_pose(b1, b2)
    assert res.rotation_only  # 10 µm against metres of depth: no measurable translation
    assert np.all(np.isfinite(res.R))


def test_too_few_and_nan_input():
    rng = np.random.default_rng(4)
    b = bearings_of(rng.normal(size=(5, 3)))
    res = estimate_relative_pose(b, b)
    assert res.rotation_only and "too few" in res.message
    _, b1, b2, _ = two_views(rng, np.eye(3), np.array([0.3, 0, 0]), n=300)
    b2[:10] = np.nan
    res = estimate_relative_pose(b1, b2)
    assert not res.inliers[:10].any() and np.all(np.isfinite(res.R)) and np.all(np.isfinite(res.t))


def test_points_at_infinity_and_antipodal():
    rng = np.random.default_rng(5)
    r, t = rotation_from_rotvec([0, 0.2, 0]), np.array([0.3, 0, 0])
    x, b1, b2, _ = two_views(rng, r, t, n=400)
    far = bearings_of(rng.normal(size=(200, 3)))            # points at infinity: only rotation moves them
    b1 = np.vstack([b1, far])
    b2 = np.vstack([b2, far @ r])
    res = estimate_relative_pose(b1, b2)
    assert np.rad2deg(angular_distance(res.t, t)) < 1.0
    assert np.all(np.isfinite(res.points[res.point_ok]))
    pts, valid = midpoint_two_view(far, far @ r, r, t)  # parallel rays → invalid, never inf
    assert not valid.any() and np.all(np.isfinite(pts))


def test_essential_rank_two_and_decomposition():
    rng = np.random.default_rng(6)
    r, t = rotation_from_rotvec([0.3, 0.1, 0.2]), np.array([0.0, 0.6, 0.8])
    _, b1, b2, _ = two_views(rng, r, t, n=50)
    e = essential_from_bearings(b1, b2)
    s = np.linalg.svd(e, compute_uv=False)
    assert np.allclose(s, [1, 1, 0], atol=1e-9)
    assert np.max(np.abs(np.einsum("ni,ij,nj->n", b1, e, b2))) < 1e-9
    assert any(rotation_angle(rc.T @ r) < 1e-6 and np.allclose(tc, t, atol=1e-6)
               for rc, tc in decompose_essential(e))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10**6))
def test_relative_pose_property(seed):
    rng = np.random.default_rng(seed)
    r = rotation_from_rotvec(rng.normal(0, 0.5, 3))
    t = rng.normal(size=3)
    t *= rng.uniform(0.1, 0.5) / np.linalg.norm(t)
    _, b1, b2, _ = two_views(rng, r, t, noise=1e-4, outliers=0.2)
    res = estimate_relative_pose(b1, b2, TwoViewParams(seed=seed))
    assert np.all(np.isfinite(res.R)) and np.all(np.isfinite(res.t))
    assert np.rad2deg(rotation_angle(res.R.T @ r)) < 0.2
    assert np.rad2deg(angular_distance(res.t, t)) < 2.0


def test_triangulate_rays_multi_view():
    rng = np.random.default_rng(7)
    x = room_points(50, rng)
    centres = rng.normal(0, 0.5, (4, 3)) + [0, 1.5, 0]
    cam = np.repeat(np.arange(4), 50)
    pt = np.tile(np.arange(50), 4)
    dirs = x[pt] - centres[cam]
    est, w = triangulate_rays(centres[cam], dirs, pt, 50)
    assert np.allclose(est, x, atol=1e-9) and np.all(w > 0)
    one, w1 = triangulate_rays(centres[:1], dirs[:1], np.array([0]), 1)  # a single ray: no depth
    assert w1[0] < 1e-12 and np.all(np.isnan(one))


def test_tangent_bases_orthonormal_at_poles():
    b = np.array([[0, 1.0, 0], [0, -1.0, 0], [1.0, 0, 0], [0, 0, -1.0]])
    e = tangent_bases(b)
    assert np.allclose(np.einsum("mik,mi->mk", e, b), 0)
    assert np.allclose(np.einsum("mik,mil->mkl", e, e), np.eye(2))


def synthetic_ba(rng, n_cam=12, n_pt=400, noise=2e-4, outliers=0.0):
    rot = rotation_from_rotvec(rng.normal(0, 0.5, (n_cam, 3)))
    cen = np.c_[np.linspace(0, 1.5, n_cam), np.full(n_cam, 1.6), 0.2 * np.sin(np.arange(n_cam))]
    x = room_points(4 * n_pt, rng)
    clearance = np.min(np.linalg.norm(x[:, None] - cen[None], axis=2), axis=1)
    x = x[clearance > 0.5][:n_pt]  # a real room keeps its surfaces away from the lens
    cam = np.repeat(np.arange(n_cam), n_pt)
    pt = np.tile(np.arange(n_pt), n_cam)
    pc = np.einsum("mji,mj->mi", rot[cam], x[pt] - cen[cam])
    b = bearings_of(bearings_of(pc) + rng.normal(0, noise, pc.shape))
    bad = rng.random(len(b)) < outliers
    b[bad] = bearings_of(rng.normal(size=(bad.sum(), 3)))
    return rot, cen, x, cam, pt, b


@pytest.mark.parametrize("outliers", [0.0, 0.1])
def test_bundle_adjustment_converges(outliers):
    rng = np.random.default_rng(8)
    rot, cen, x, cam, pt, b = synthetic_ba(rng, outliers=outliers)
    rot_n = rot @ rotation_from_rotvec(rng.normal(0, 0.01, rot.shape[:1] + (3,)))
    cen_n = cen + rng.normal(0, 0.03, cen.shape)
    x_n = x + rng.normal(0, 0.05, x.shape)
    rot_n[0], cen_n[0], cen_n[1] = rot[0], cen[0], cen[1]
    res = robust_bundle_adjust(rot_n, cen_n, x_n, cam, pt, b, scale_pair=(0, 1))
    assert res.final_cost < res.initial_cost
    assert res.inliers.mean() > 0.85
    assert np.abs(res.centres - cen).max() < 2e-3
    assert np.rad2deg(rotation_angle(np.swapaxes(res.rotations, 1, 2) @ rot)).max() < 0.02
    assert np.allclose(res.rotations[0], rot[0]) and np.allclose(res.centres[0], cen[0])  # gauge held
    assert np.isclose(np.linalg.norm(res.centres[1] - res.centres[0]), np.linalg.norm(cen[1] - cen[0]),
                      rtol=1e-4)  # scale held
    assert np.all(np.isfinite(res.errors_rad))


def test_robust_rounds_stop_once_few_are_left_out():
    """A robust round that leaves out fewer than robust_min_dropped of the observations is the last:
    with 10 % gross outliers the first round drops them, the next one drops almost nothing and the
    solution equals the one of rounds until nothing changes."""
    rng = np.random.default_rng(8)
    rot, cen, x, cam, pt, b = synthetic_ba(rng, outliers=0.1)
    rot_n = rot @ rotation_from_rotvec(rng.normal(0, 0.01, rot.shape[:1] + (3,)))
    cen_n, x_n = cen + rng.normal(0, 0.03, cen.shape), x + rng.normal(0, 0.05, x.shape)
    rot_n[0], cen_n[0], cen_n[1] = rot[0], cen[0], cen[1]
    quick = robust_bundle_adjust(rot_n, cen_n, x_n, cam, pt, b, BundleParams(robust_min_dropped=0.01), rounds=4,
                                 scale_pair=(0, 1))
    full = robust_bundle_adjust(rot_n, cen_n, x_n, cam, pt, b, BundleParams(robust_min_dropped=0.0), rounds=4,
                                scale_pair=(0, 1))
    assert quick.inliers.mean() > 0.85 and np.mean(quick.inliers != full.inliers) < 0.01
    assert np.abs(quick.centres - full.centres).max() < 2e-4


def test_bundle_pose_only_and_quaternion_sign_free():
    rng = np.random.default_rng(9)
    rot, cen, x, cam, pt, b = synthetic_ba(rng, n_cam=5)
    cen_n = cen + rng.normal(0, 0.05, cen.shape)
    res = bundle_adjust(rot, cen_n, x, cam, pt, b, fixed_cameras=np.array([], int),
                        optimise_points=False, params=BundleParams(max_iterations=20))
    assert np.abs(res.centres - cen).max() < 1e-3 and np.array_equal(res.points, x)


def test_bundle_adjustment_without_observations_leaves_the_poses():
    """A pose-only refinement whose cameras lost every observation (a tiny clip) is a no-op, not a crash."""
    rot = np.tile(np.eye(3), (3, 1, 1))
    cen = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    none = np.zeros(0, np.int64)
    res = bundle_adjust(rot, cen, np.zeros((0, 3)), none, none, np.zeros((0, 3)), optimise_points=False)
    assert np.array_equal(res.rotations, rot) and np.array_equal(res.centres, cen)


def test_schur_layout_matches_the_dense_reduced_system():
    """The reduced camera system built from the precomputed layout (several point groups, by
    the cameras that see them and by size) is S = U − W V⁻¹ Wᵀ and −g_c + W V⁻¹ g_p of the
    dense matrices, and its Wᵀ·dc is the dense one."""
    import panocomp.sfm.bundle as bundle

    rng = np.random.default_rng(4)
    n_free, n_pt = 5, 40
    # most points seen by a few neighbouring cameras (a band), some by all of them
    pairs = np.array([(c, p) for c in range(n_free) for p in range(n_pt)
                      if (p < 10 or abs(c - p % n_free) <= 1) and rng.random() < 0.8])
    cam, pt = pairs[:, 0], pairs[:, 1]
    wblk = rng.normal(size=(len(pairs), 6, 3))
    vinv = rng.normal(size=(n_pt, 3, 3))
    vinv = vinv @ np.swapaxes(vinv, 1, 2) + np.eye(3)
    u, gc, gp = rng.normal(size=(30, 30)), rng.normal(size=30), rng.normal(size=3 * n_pt)
    w = np.zeros((6 * n_free, 3 * n_pt))
    for k, (c, p) in enumerate(pairs):
        w[6 * c: 6 * c + 6, 3 * p: 3 * p + 3] = wblk[k]
    v_inv = np.zeros((3 * n_pt, 3 * n_pt))
    for p in range(n_pt):
        v_inv[3 * p: 3 * p + 3, 3 * p: 3 * p + 3] = vinv[p]
    old_chunk = bundle.SCHUR_CHUNK_BYTES
    bundle.SCHUR_CHUNK_BYTES = 8 * 30 * 3 * 2 * 7      # at most 7 full-width points a chunk
    try:
        layout = bundle._SchurLayout(cam, pt, n_free, n_pt)
    finally:
        bundle.SCHUR_CHUNK_BYTES = old_chunk
    assert len(layout.chunks) >= 6
    assert any(r1 - r0 < 30 for r0, r1, *_ in layout.chunks)      # some span only part of the cameras
    assert sorted(layout.order.tolist()) == list(range(len(pairs)))
    s, rhs, w_t = layout.reduce(u, gc, gp, vinv, wblk[layout.order])
    np.testing.assert_allclose(s, u - w @ v_inv @ w.T, atol=1e-10)
    np.testing.assert_allclose(rhs, -gc + w @ v_inv @ gp, atol=1e-10)
    dc = rng.normal(size=30)
    np.testing.assert_allclose(w_t(dc).ravel(), w.T @ dc, atol=1e-10)


def test_the_track_stage_runs_blas_on_one_thread_and_restores_it(monkeypatch):
    """The track stage runs numpy's BLAS on one thread (sfm.pipeline.track_video) and gives back
    what was set."""
    from threadpoolctl import threadpool_info

    from panocomp.sfm import pipeline

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before, inside = blas(), []
    monkeypatch.setattr(pipeline, "_track_video", lambda *a: inside.append(blas()))
    pipeline.track_video("unused.mp4", "unused")
    assert inside == [[1] * len(before)] and blas() == before