"""Full-resolution refinement of tracked observations (sfm.full_resolution): tracked at 512 px,
refined on the 1024-px frames, checked against the true projections under camera rotation and
under translation through a room (where the perspective change of every patch is what the
fitted affine deformation is for)."""
import functools

import cv2
import numpy as np

from panocomp.engine.geometry import pixel_to_bearing, rotate_equirect, rotation_from_rotvec
from panocomp.sfm import full_resolution as fr
from panocomp.sfm.params import TrackingParams
from panocomp.sfm.tracking import track_frames
from panocomp.sfm.tracks import Tracks

from test_tracking import BASE, W, H, _room_errors, errors_px, room_video, world

FULL = (2 * W, 2 * H)


def _working(full: np.ndarray) -> np.ndarray:
    return np.stack([cv2.resize(f, (W, H), interpolation=cv2.INTER_AREA) for f in full])


@functools.lru_cache(maxsize=None)
def _room_video_full(n: int = 10):
    """A camera walking (0.9 m/s with a sideways drift) and turning inside a box room, ray cast at
    1024×512 (walls carry a finer 3-D band-limited texture than test_tracking's, 0.12–0.5 m, so
    that the full-size frames have detail the working ones lack)."""
    return room_video(n, FULL, waves=24, wavelengths=(0.12, 0.5), seed=7, step=(0.03, 0.005, -0.06), gain=None)


def test_affine_fit_recovers_a_known_patch_warp():
    """The fit on the tangent planes finds a point whose patch was scaled, sheared and moved by
    a sub-pixel amount to 0.05 px (median), and the deformation; without the deformation it
    cannot (on a smooth texture, where a 21-px window holds less than a wavelength)."""
    img = np.clip(np.rint(world(3)), 0, 255).astype(np.uint8)            # 1024×512
    fh, fw = img.shape
    rng = np.random.default_rng(0)
    n, win, margin = 200, 21, 40
    u0, v0 = rng.uniform(100, fw - 100, n), rng.uniform(0.42 * fh, 0.58 * fh, n)   # |latitude| < 15°
    d = pixel_to_bearing(u0, v0, fw, fh)
    e1, e2 = fr._tangent_basis(d)
    ref = cv2.copyMakeBorder(img, 0, 0, margin, margin, cv2.BORDER_WRAP).astype(np.float32)
    tiles = fr._templates(ref, d, e1, e2, win, fw, fh, margin)
    # the current image: the reference stretched 6 % sideways, sheared 4 % and moved (0.37, −0.21)
    # px; each point is looked for from 0.3–0.5 px off its true position
    a_true = np.array([[1.06, 0.04], [0.0, 0.98]])
    c = np.array([fw / 2, fh / 2])
    m = np.hstack([a_true, (c + np.array([0.37, -0.21]) - a_true @ c)[:, None]])
    cur = cv2.warpAffine(img, m, (fw, fh), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP)
    true_x = (m[:, :2] @ np.stack([u0 - 0.5, v0 - 0.5]) + m[:, 2:]).T        # OpenCV coordinates
    keep = (true_x[:, 0] > 60) & (true_x[:, 0] < fw - 60)
    angle = rng.uniform(0, 2 * np.pi, n)
    start = true_x + rng.uniform(0.3, 0.5, n)[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    dc = pixel_to_bearing(np.mod(start[:, 0] + 0.5, fw), start[:, 1] + 0.5, fw, fh)
    c1, c2 = fr._tangent_basis(dc)
    cur_p = cv2.copyMakeBorder(cur, 0, 0, margin, margin, cv2.BORDER_WRAP).astype(np.float32)
    eye = np.broadcast_to(np.eye(2), (n, 2, 2))
    errs = {}
    for name, damping, tol in (("affine", 1e-3, 0.0), ("affine, stopping early", 1e-3, 0.02),
                               ("rotation only", 1e9, 0.0)):
        prep = fr._prepare(tiles, damping)
        q, b, ncc = fr._affine_lk(cur_p, prep, np.arange(n), (dc, c1, c2, fw, fh, margin), eye, 12,
                                  tol_px=tol)
        x, y = fr._tangent_pixels(dc, c1, c2, q[:, :1], q[:, 1:], fw, fh, margin)
        pos = np.stack([x[:, 0] - margin, y[:, 0]], axis=1)
        pos[:, 0] = true_x[:, 0] + np.mod(pos[:, 0] - true_x[:, 0] + fw / 2, fw) - fw / 2
        errs[name] = np.hypot(*(pos - true_x).T)[keep]
        if name.startswith("affine"):
            assert np.median(ncc[keep]) > 0.99
            # the deformation (tangent plane ≈ pixel grid here): within 0.02 of the true one
            a_fit = np.median(b[keep].reshape(-1, 4), axis=0)
            assert np.abs(a_fit - a_true.ravel()).max() < 0.02
    assert np.median(errs["affine, stopping early"]) < 0.05
    assert np.median(errs["affine"]) < 0.05 and np.percentile(errs["affine"], 90) < 0.15
    assert np.median(errs["rotation only"]) > 2.0 * np.median(errs["affine"])


def test_refined_observations_closer_to_the_truth_under_rotation():
    n = 16
    rots = np.stack([rotation_from_rotvec(np.radians([0.3 * i, 1.5 * i, 0.4 * i])) for i in range(n)])
    base = world(2)
    full = np.stack([np.clip(np.rint(rotate_equirect(base, r, BASE)), 0, 255).astype(np.uint8) for r in rots])
    params = TrackingParams()
    tracks = track_frames(_working(full), params)
    refined, report = fr.refine_full_resolution(tracks, list(full), params)
    assert report["frames"] == n and report["refined"] > 0.8 * len(tracks)
    assert np.array_equal(refined.track, tracks.track) and np.array_equal(refined.frame, tracks.frame)
    e0, e1 = errors_px(tracks, rots), errors_px(refined, rots)
    assert np.median(e1) < 0.6 * np.median(e0) and np.percentile(e1, 90) < 0.7 * np.percentile(e0, 90)
    # frames without a full-size image are left as the tracker put them
    sparse = [f if i % 2 == 0 else None for i, f in enumerate(full)]
    half, rep2 = fr.refine_full_resolution(tracks, sparse, params)
    odd = tracks.frame % 2 == 1
    assert rep2["frames"] == n // 2 and np.array_equal(half.u[odd], tracks.u[odd])
    assert not np.array_equal(half.u[~odd], tracks.u[~odd])


def test_refined_observations_closer_to_the_truth_under_translation():
    """In a room, with the tracker's positions to start from: closer to the true projections,
    because each reference patch is matched through the deformation fitted with it (the
    rotation-predicted warp alone makes it worse than the tracker)."""
    full, rots, centres = _room_video_full()
    params = TrackingParams()
    tracks = track_frames(_working(full), params)
    refined, report = fr.refine_full_resolution(tracks, list(full), params)
    assert report["refined"] > 0.8 * len(tracks)
    e0, e1 = _room_errors(tracks, rots, centres), _room_errors(refined, rots, centres)
    assert np.median(e1) < 0.6 * np.median(e0) and np.percentile(e1, 90) < np.percentile(e0, 90)
    rigid, _ = fr.refine_full_resolution(tracks, list(full), TrackingParams(full_res_deform_damping=1e9))
    assert np.median(_room_errors(rigid, rots, centres)) > 2.0 * np.median(e1)


def test_unrefined_observations_follow_their_track_offsets():
    """An observation that is not refined (refused, near a pole) is the tracker's position plus
    its track's offset interpolated between the refined observations around it; a track with
    none keeps the tracker's positions."""
    frame = np.array([0, 0, 1, 1, 2, 3, 4])
    track = np.array([0, 1, 0, 1, 0, 0, 0])
    tracks = Tracks(frame, track, np.full(7, 10.0), np.full(7, 5.0), 64, 32, 5, 2)
    offset = np.zeros((7, 2))
    known = np.zeros(7, bool)
    offset[0], known[0] = (1.0, -1.0), True        # track 0, frame 0
    offset[5], known[5] = (3.0, 1.0), True         # track 0, frame 3
    out = fr._interpolated_offsets(tracks, offset, known)
    np.testing.assert_allclose(out[[0, 2, 4, 5, 6]], [[1, -1], [1 + 2 / 3, -1 / 3], [1 + 4 / 3, 1 / 3], [3, 1], [3, 1]])
    np.testing.assert_array_equal(out[[1, 3]], 0.0)
    assert fr.full_every(300, 1920, 960, 1200) == 1 and fr.full_every(3000, 1920, 960, 1200) == 5


def test_window_map_interpolated_from_nodes_matches_the_exact_map():
    """The window's tangent-plane → pixel map, evaluated exactly at 4 × 4 nodes and interpolated,
    stays within 0.01 px of the exact map at every pixel up to 75° latitude (shifted by up to 1
    px and deformed by 10 %), across the seam too."""
    fw, fh, margin, r = 1920, 960, 60, 10
    rng = np.random.default_rng(3)
    geom = fr._window(r, 0)
    gx, gy = geom[0], geom[1]
    for lat in (0.0, 40.0, 60.0, 75.0, -75.0):
        n = 100
        u = rng.uniform(0, fw, n)
        u[:3] = (0.2, fw - 0.2, fw / 2)
        d = pixel_to_bearing(u, np.full(n, (0.5 - lat / 180.0) * fh), fw, fh)
        e1, e2 = fr._tangent_basis(d)
        p = rng.uniform(-1, 1, (n, 2))
        b = np.eye(2) + rng.uniform(-0.1, 0.1, (n, 2, 2))
        x, y = fr._window_pixels(d, e1, e2, p, b, geom, fw, fh, margin)
        qx = p[:, :1] + b[:, 0, :1] * gx + b[:, 0, 1:] * gy
        qy = p[:, 1:] + b[:, 1, :1] * gx + b[:, 1, 1:] * gy
        ex, ey = fr._tangent_pixels(d, e1, e2, qx, qy, fw, fh, margin)
        assert np.hypot(x - ex, y - ey).max() < 0.01, lat
        # and the exact map is the gnomonic projection's: the bearings of the pixels found
        # lie on the rays through the tangent-plane points
        bx = pixel_to_bearing(np.mod(ex - margin + 0.5, fw), ey + 0.5, fw, fh)
        ray = d[:, None] + (2 * np.pi / fw) * (qx[..., None] * e1[:, None] + qy[..., None] * e2[:, None])
        ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
        assert np.abs(bx - ray).max() < 1e-9


def test_template_pool_keeps_rows_compact():
    pool = fr._Pool(10)
    mk = lambda t, v: {"g": np.full((len(t), 2), v, np.float32), "ok": np.ones(len(t), bool)}
    pool.put(np.array([3, 5, 7]), mk([3, 5, 7], 1.0))
    pool.put(np.array([5, 8]), mk([5, 8], 2.0))          # 5 re-anchored: its row overwritten
    assert pool.size == 4 and pool.slot[5] >= 0 and pool.view()["g"][pool.slot[5], 0] == 2.0
    alive = np.zeros(10, bool)
    alive[[5, 8]] = True
    pool.keep(alive)
    assert pool.size == 2 and set(pool.track[:2]) == {5, 8}
    assert pool.slot[3] == -1 and pool.slot[7] == -1
    assert (pool.view()["g"][pool.slot[[5, 8]], 0] == 2.0).all()
    assert np.array_equal(pool.track[pool.slot[[5, 8]]], [5, 8])
