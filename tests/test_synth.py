"""The synthetic ground-truth renderer (engine.synth): outputs, projection, handedness, points,
camera paths and HDR environment maps. Small sizes only (the whole file runs in well under 60 s).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from panocomp.engine.errors import Cancelled, InputError
from panocomp.engine.geometry import (angular_distance, bearing_to_pixel, lonlat_to_bearing, pixel_grid_bearings,
                             read_tum, rotation_angle, rotation_from_rotvec)
from panocomp.engine.progress import Progress
from panocomp.engine.synth import (PATH_NAMES, SynthRenderer, make_path, make_path_info, make_scene,
                          render_frame_hdr, render_synthetic)
from panocomp.engine.gl_context import gl_unavailable_reason

_GL_REASON = gl_unavailable_reason()
gl = pytest.mark.skipif(_GL_REASON is not None, reason=f"no headless OpenGL 3.3 context: {_GL_REASON}")

REPO = Path(__file__).resolve().parents[1]
TUM_FILE = next((p for p in (REPO.parent / "shared/assets/trajectories/tum_fr1_xyz_groundtruth.txt",
                             REPO / "shared/assets/trajectories/tum_fr1_xyz_groundtruth.txt",
                             Path("/work/shared/assets/trajectories/tum_fr1_xyz_groundtruth.txt"))
                 if p.is_file()), None)


def _cam(scene):
    return np.array([scene.free_centre[0], scene.camera_height, scene.free_centre[1]])


def _lum(img):
    return np.asarray(img, np.float64)[..., :3] @ np.array([0.2126, 0.7152, 0.0722])


# ---------------------------------------------------------------------------------------------
# 1. outputs and determinism

@pytest.fixture(scope="module")
def small_render(tmp_path_factory):
    base = tmp_path_factory.mktemp("synth")
    res = render_synthetic(base / "a", path="circle", frames=4, width=128, seed=3, samples=1,
                           env_width=64)
    return base, res


@gl
@pytest.mark.gl
def test_outputs_exist_and_are_consistent(small_render):
    from panocomp.engine.video import VideoReader

    base, res = small_render
    out = res.out_dir
    for name in ("video.mp4", "groundtruth.tum", "points.ply", "scene.json"):
        assert (out / name).is_file(), name
    with VideoReader(out / "video.mp4") as vr:
        assert vr.frame_count == 4
        assert (vr.width, vr.height) == (128, 64)
        assert abs(vr.fps - 30.0) < 1e-6
        assert vr.read(0).shape == (64, 128, 3)
    tum = read_tum(out / "groundtruth.tum")
    assert len(tum) == 4 == len(res.trajectory)
    np.testing.assert_allclose(tum.timestamps, np.arange(4) / 30.0, atol=1e-9)
    np.testing.assert_allclose(tum.centres, res.trajectory.centres, atol=1e-8)
    envs = sorted((out / "env").glob("frame_*.exr"))
    assert [p.name for p in envs] == [f"frame_{k:06d}.exr" for k in range(4)]
    doc = json.loads((out / "scene.json").read_text())
    assert list(doc)[0] == "schema_version"
    for key in ("seed", "path", "fps", "width", "height", "camera_height", "light", "scene", "tone"):
        assert key in doc, key
    assert doc["seed"] == 3 and doc["path"] == "circle" and doc["width"] == 128 and doc["height"] == 64
    assert 1.5 <= doc["camera_height"] <= 1.7
    sd = doc["scene"]
    assert 6 <= sd["room"]["size"][0] <= 9 and 2.7 <= sd["room"]["size"][1] <= 3.2
    assert 5 <= sd["room"]["size"][2] <= 8
    assert len({b["object"] for b in sd["boxes"]}) >= 6
    assert all({"centre", "size", "yaw_rad"} <= set(b) for b in sd["boxes"])
    assert {"h_range", "y_range", "wall"} <= set(sd["window"])
    lt = doc["light"]
    s = np.array(lt["sun_direction"])
    assert lt["type"] == "sun" and abs(np.linalg.norm(s) - 1) < 1e-9
    assert 20 <= math.degrees(math.asin(s[1])) <= 50
    assert lt["sun_angular_radius_rad"] > 0 and min(lt["sun_radiance"]) > 1e5
    assert doc["tone"]["exposure"] > 0 and doc["tone"]["curve"] == "reinhard_extended"
    assert res.points == doc["points"]["count"] > 2000
    # no temp folders left next to the output
    assert sorted(p.name for p in base.iterdir()) == ["a"]


@gl
@pytest.mark.gl
def test_determinism(small_render, tmp_path):
    from panocomp.engine.video import VideoReader

    _, res = small_render
    again = render_synthetic(tmp_path / "b", path="circle", frames=4, width=128, seed=3, samples=1,
                             env_width=64)
    with VideoReader(res.video) as a, VideoReader(again.video) as b:
        fa, fb = a.read(0).astype(int), b.read(0).astype(int)
    assert np.max(np.abs(fa - fb)) <= 1
    lines_a = (res.out_dir / "groundtruth.tum").read_text().splitlines()
    lines_b = (again.out_dir / "groundtruth.tum").read_text().splitlines()
    body_a = [ln for ln in lines_a if not ln.startswith("#")]
    body_b = [ln for ln in lines_b if not ln.startswith("#")]
    assert body_a == body_b
    # the same seed gives the same scene; another seed another one
    assert make_scene(3).to_dict() == make_scene(3).to_dict()
    assert make_scene(4).to_dict()["boxes"] != make_scene(3).to_dict()["boxes"]
    assert make_scene(4).to_dict()["room"] != make_scene(3).to_dict()["room"]


@gl
@pytest.mark.gl
def test_cancel_leaves_nothing(tmp_path):
    prog = Progress(lambda stage, done, total, text: prog.cancel() if done >= 1 else None)
    with pytest.raises(Cancelled):
        render_synthetic(tmp_path / "c", frames=3, width=64, samples=1, env_width=32, progress=prog)
    assert list(tmp_path.iterdir()) == []


@gl
@pytest.mark.gl
def test_lamp_video_with_env_larger_than_video(tmp_path):
    from panocomp.engine.io import read_hdr_image

    res = render_synthetic(tmp_path / "lamp", path="tumble", frames=1, width=64, seed=6, light="lamp",
                           samples=1, env_width=128)
    env = read_hdr_image(res.out_dir / "env" / "frame_000000.exr")
    assert env.shape == (64, 128, 3) and np.all(np.isfinite(env))
    lum = _lum(env)
    assert lum.max() / np.median(lum) > 100
    assert res.scene["light"]["type"] == "lamp" and len(res.scene["light"]["lamp_position"]) == 3
    assert (res.out_dir.stat().st_mode & 0o777) != 0o700     # results are not private temp files


def test_bad_arguments(tmp_path):
    for kw in ({"width": 129}, {"width": 32}, {"frames": 0}, {"path": "spiral"}, {"light": "moon"}):
        with pytest.raises(InputError):
            render_synthetic(tmp_path / "x", **kw)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "keep.txt").write_text("mine")
    with pytest.raises(InputError):
        render_synthetic(tmp_path / "busy", frames=1, width=64)
    assert (tmp_path / "busy" / "keep.txt").read_text() == "mine"


# ---------------------------------------------------------------------------------------------
# 2./3. projection accuracy and the mirror guard

def _marker_centroid(diff, u, v, half=6):
    """Intensity-weighted centroid of the blob near (u, v), columns wrapped at the seam."""
    h, w = diff.shape
    iu, iv = int(math.floor(u)), int(math.floor(v))
    cols = np.arange(iu - half, iu + half + 1)
    rows = np.arange(max(iv - half, 0), min(iv + half + 1, h))
    win = np.maximum(diff[rows][:, np.mod(cols, w)], 0.0)
    assert win.sum() > 0, "marker not found near its predicted position"
    cu = (win.sum(0) @ (cols + 0.5)) / win.sum()
    cv = (win.sum(1) @ (rows + 0.5)) / win.sum()
    return cu, cv


@gl
@pytest.mark.gl
def test_projection_matches_geometry_module():
    scene = make_scene(0)
    c = _cam(scene)
    R = rotation_from_rotvec([0.12, 0.6, -0.09])
    W, H = 256, 128
    lon = np.array([0.0, np.pi / 2, -np.pi / 2, 2.0, -2.3, np.pi - 0.03, -np.pi + 0.06, 1.0])
    lat = np.array([0.0, 0.3, -0.4, 0.6, -0.25, 0.1, -0.5, -0.7])
    X = c + 0.3 * lonlat_to_bearing(lon, lat) @ R.T
    poles = c + 0.3 * lonlat_to_bearing(np.array([0.7, -1.1]), np.array([1.53, -1.52])) @ R.T
    r = SynthRenderer(scene, W, samples=4)
    try:
        base = _lum(r.render(R, c))
        r.set_markers([(x, 0.01) for x in X])
        diff = _lum(r.render(R, c)) - base
        r.set_markers([(x, 0.01) for x in poles])
        diff_p = _lum(r.render(R, c)) - base
    finally:
        r.release()
    for x in X:
        u, v = bearing_to_pixel(R.T @ (x - c), W, H)
        cu, cv = _marker_centroid(diff, float(u), float(v))
        du = (cu - u + W / 2) % W - W / 2
        assert math.hypot(du, cv - v) <= 1.0, (x, u, v, cu, cv)
    # at the poles: angular distance of the solid-angle-weighted centroid bearing, ≤ one pixel
    grid = pixel_grid_bearings(W, H)
    solid = np.cos(np.pi / 2 - np.pi * (np.arange(H) + 0.5) / H)[:, None]
    for x in poles:
        b = R.T @ (x - c)
        u, v = bearing_to_pixel(b, W, H)
        rows = slice(0, 12) if v < H / 2 else slice(H - 12, H)
        wgt = np.maximum(diff_p[rows], 0) * solid[rows]
        mean = np.tensordot(wgt, grid[rows], axes=([0, 1], [0, 1]))
        assert angular_distance(mean, b) <= np.pi / H


@gl
@pytest.mark.gl
def test_mirror_guard():
    """Right is right and up is up: catches a left-handed mix-up shared by renderer and tracker."""
    scene = make_scene(1)
    c = _cam(scene)
    R = rotation_from_rotvec([0.0, 2.2, 0.0]) @ rotation_from_rotvec([0.2, 0.0, 0.0])
    W, H = 192, 96
    targets = {"right_up": np.array([1.0, 0.5, 0.0]), "ahead": np.array([0.0, 0.0, -1.0]),
               "behind": np.array([0.0, 0.0, 1.0])}
    r = SynthRenderer(scene, W, samples=2)
    try:
        base = _lum(r.render(R, c))
        found = {}
        for name, dcam in targets.items():
            x = c + 0.3 * R @ (dcam / np.linalg.norm(dcam))
            r.set_markers([(x, 0.012)])
            diff = np.maximum(_lum(r.render(R, c)) - base, 0)
            rows, cols = np.nonzero(diff > 0.5 * diff.max())
            ang = 2 * np.pi * (cols + 0.5) / W            # circular mean column, seam-safe
            u = (np.angle(np.mean(np.exp(1j * ang))) % (2 * np.pi)) * W / (2 * np.pi)
            found[name] = (u, rows.mean() + 0.5)
    finally:
        r.release()
    u, v = found["right_up"]
    assert 0.5 < u / W < 1.0 and abs(u - 0.75 * W) < 3 and v < H / 2
    u, v = found["ahead"]
    assert abs(u - W / 2) < 1.5 and abs(v - H / 2) < 1.5
    u, v = found["behind"]
    assert min(u, W - u) < 1.5 and abs(v - H / 2) < 1.5


# ---------------------------------------------------------------------------------------------
# 4. ground-truth points

@gl
@pytest.mark.gl
def test_points_on_surfaces_and_coloured(small_render):
    from panocomp.engine.io import read_ply
    from panocomp.engine.video import VideoReader

    _, res = small_render
    scene = make_scene(3)
    pts, cols = read_ply(res.out_dir / "points.ply")
    assert len(pts) == res.points > 2000
    lo, hi = scene.room_min - 1e-6, scene.room_max + 1e-6
    assert np.all((pts >= lo) & (pts <= hi))
    assert np.max(np.abs(scene.distance_to_obstacles(pts))) < 1e-6   # on a wall or a box face
    # every box contributes its visible corners
    corners = np.concatenate([b.corners() for b in scene.boxes])
    d = np.linalg.norm(corners[:, None] - pts[None, : len(corners) + 200], axis=2).min(axis=1)
    assert np.mean(d < 1e-9) > 0.5
    # project into frame 0: the video's colour correlates with the stored albedo where visible
    R, c = res.trajectory.rotations[0], res.trajectory.centres[0]
    W, H = 128, 64
    depth = render_frame_hdr(scene, R, c, W, samples=1, with_depth=True)[..., 3]
    pc = (pts - c) @ R
    dist = np.linalg.norm(pc, axis=1)
    u, v = bearing_to_pixel(pc, W, H)
    iu, iv = np.clip(u.astype(int), 0, W - 1), np.clip(v.astype(int), 0, H - 1)
    visible = np.abs(depth[iv, iu] - dist) < 0.02 + 0.03 * dist
    assert visible.sum() > 300
    with VideoReader(res.video) as vr:
        frame = vr.read(0)
    seen = _lum(frame[iv[visible], iu[visible]])
    stored = _lum(cols[visible])
    assert np.corrcoef(seen, stored)[0, 1] > 0.35


@gl
@pytest.mark.gl
def test_texture_gives_trackable_corners_at_low_resolution():
    import cv2

    from panocomp.engine.synth import ToneCurve

    scene = make_scene(2)
    tr = make_path("line", 300, 30.0, 2)
    r = SynthRenderer(scene, 256, samples=2)
    try:
        h0 = r.render(tr.rotations[0], tr.centres[0])[..., :3].copy()
        h1 = r.render(tr.rotations[1], tr.centres[1])[..., :3].copy()
    finally:
        r.release()
    tone = ToneCurve.from_frame(h0)
    g0 = cv2.cvtColor(tone.apply(h0), cv2.COLOR_RGB2GRAY)
    g1 = cv2.cvtColor(tone.apply(h1), cv2.COLOR_RGB2GRAY)
    pts = cv2.goodFeaturesToTrack(g0, maxCorners=2000, qualityLevel=0.01, minDistance=3)
    assert pts is not None and len(pts) > 150
    cells = {(int(x * 8 / 256), int(y * 8 / 256)) for x, y in pts[:, 0]}
    assert len(cells) >= 24                                   # spread over the sphere
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(g0, g1, pts, None, winSize=(15, 15), maxLevel=2)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(g1, g0, nxt, None, winSize=(15, 15), maxLevel=2)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=2)[:, 0] < 0.5)
    assert ok.mean() > 0.9


def test_tone_curve():
    from panocomp.engine.synth import ToneCurve

    rng = np.random.default_rng(1)
    hdr = np.exp(rng.normal(-1.0, 2.0, (64, 128, 3))).astype(np.float32)
    tone = ToneCurve.from_frame(hdr)
    lum = _lum(hdr)
    assert abs(tone.exposure * np.median(lum) - 0.18) < 1e-3 * 0.18 + 1e-6
    a, b = tone.apply(hdr).astype(int), tone.apply_exact(hdr).astype(int)
    assert np.abs(a - b).max() <= 1
    codes = np.arange(8, 250, dtype=np.uint8)[:, None].repeat(3, 1)[None]
    lin = tone.invert(codes)
    assert np.all(np.diff(lin[0, :, 0]) > 0)
    np.testing.assert_array_equal(tone.apply_exact(lin), codes)
    assert tone.apply(np.array([[[1e9, 0.0, np.inf]]], np.float32)).tolist() == [[[255, 0, 255]]]


# ---------------------------------------------------------------------------------------------
# 5. camera paths

@pytest.mark.parametrize("name", ["line", "line_jitter", "circle", "circle_jitter", "tumble"])
@pytest.mark.parametrize("seed", [0, 7])
def test_paths_stay_in_free_space(name, seed):
    tr = make_path(name, 90, 30.0, seed)
    scene = make_scene(seed)
    assert len(tr) == 90
    np.testing.assert_allclose(tr.timestamps, np.arange(90) / 30.0)
    assert np.all((tr.centres > scene.room_min) & (tr.centres < scene.room_max))
    assert scene.distance_to_obstacles(tr.centres).min() >= 0.4
    assert np.all((tr.centres[:, 1] > 1.45) & (tr.centres[:, 1] < 1.75))
    np.testing.assert_allclose(tr.rotations @ np.swapaxes(tr.rotations, 1, 2),
                               np.broadcast_to(np.eye(3), (90, 3, 3)), atol=1e-9)
    assert tr.path_length() > 1.5


def test_line_and_circle_shapes():
    line = make_path("line", 61, 30.0, 2)
    steps = np.linalg.norm(np.diff(line.centres, axis=0), axis=1)
    assert np.ptp(steps) < 1e-9 and 2.0 <= line.path_length() <= 3.0 + 1e-9
    fwd = line.rotations[:, :, 2] * -1                      # camera −z in world
    motion = (line.centres[-1] - line.centres[0]) / np.linalg.norm(line.centres[-1] - line.centres[0])
    np.testing.assert_allclose(fwd, np.broadcast_to(motion, fwd.shape), atol=1e-9)
    circ, info = make_path_info("circle", 120, 30.0, 2)
    r = np.linalg.norm((circ.centres - circ.centres.mean(axis=0))[:, [0, 2]], axis=1)
    assert 1.0 <= info["radius_m"] <= 1.5 and np.ptp(r) < 1e-6
    tang = np.gradient(circ.centres, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    fwd = -circ.rotations[:, :, 2]
    assert np.min(np.sum(tang[1:-1] * fwd[1:-1], axis=1)) > 0.99   # faces along the tangent
    up = circ.rotations[:, :, 1]
    np.testing.assert_allclose(up, np.broadcast_to([0, 1, 0], up.shape), atol=1e-9)


def test_tumble_passes_the_poles():
    tr = make_path("tumble", 120, 30.0, 5)
    tilt = np.degrees(np.arccos(np.clip(tr.rotations[:, 1, 1], -1, 1)))   # camera up vs world up
    assert tilt.max() > 80 and tilt.max() > 170
    # and the rotation is smooth: no pose jumps by more than a few degrees
    rel = np.swapaxes(tr.rotations[:-1], 1, 2) @ tr.rotations[1:]
    assert rotation_angle(rel).max() < math.radians(8)


def test_jitter_is_small_and_smooth():
    base = make_path("line", 150, 30.0, 4)
    jit = make_path("line_jitter", 150, 30.0, 4)
    dp = jit.centres - base.centres
    mag = np.linalg.norm(dp, axis=1)
    assert 0.003 < mag.mean() and mag.max() < 0.05
    rel = np.swapaxes(base.rotations, 1, 2) @ jit.rotations
    ang = np.degrees(rotation_angle(rel))
    assert 0.3 < ang.mean() and ang.max() < 5.0
    # smooth: frame-to-frame change of the jitter is a small fraction of its size
    assert np.abs(np.diff(dp, 2, axis=0)).max() < 0.1 * np.abs(dp).max()
    assert not np.allclose(make_path("line_jitter", 150, 30.0, 5).centres - make_path("line", 150, 30.0, 5).centres, dp[:150])


@pytest.mark.skipif(TUM_FILE is None, reason="shared/assets/trajectories/tum_fr1_xyz_groundtruth.txt absent")
def test_tum_path():
    tr, info = make_path_info(f"tum:{TUM_FILE}", 45, 30.0, 0)
    scene = make_scene(0)
    assert len(tr) == 45
    np.testing.assert_allclose(tr.centres.mean(axis=0),
                               [scene.free_centre[0], scene.camera_height, scene.free_centre[1]], atol=1e-9)
    assert tr.path_length() > 0.01
    assert rotation_angle(tr.rotations[0].T @ tr.rotations[-1]) > math.radians(0.5)
    assert scene.distance_to_obstacles(tr.centres).min() >= 0.4
    # levelled: the camera is roughly upright on average
    assert np.mean(tr.rotations[:, 1, 1]) > 0.9
    # relative motion is that of the file (a rigid change of world frame, no rescaling here)
    src = read_tum(TUM_FILE, camera_frame="optical")
    src = src.interpolate(src.timestamps[0] + np.arange(45) / 30.0)
    assert info["position_scale"] == 1.0
    np.testing.assert_allclose(np.linalg.norm(np.diff(tr.centres, axis=0), axis=1),
                               np.linalg.norm(np.diff(src.centres, axis=0), axis=1), atol=1e-9)
    rel_a = np.swapaxes(tr.rotations[:-1], 1, 2) @ tr.rotations[1:]
    rel_b = np.swapaxes(src.rotations[:-1], 1, 2) @ src.rotations[1:]
    np.testing.assert_allclose(rel_a, rel_b, atol=1e-9)


def test_path_errors():
    with pytest.raises(InputError) as err:
        make_path("zigzag", 10, 30.0, 0)
    for name in PATH_NAMES:
        assert name in str(err.value)
    with pytest.raises(InputError):
        make_path("line", 0, 30.0, 0)
    with pytest.raises(InputError):
        make_path("tum:/nonexistent/file.txt", 10, 30.0, 0)
    one = make_path("circle", 1, 30.0, 0)
    assert len(one) == 1


# ---------------------------------------------------------------------------------------------
# 6. HDR environment maps

@gl
@pytest.mark.gl
def test_env_maps_finite(small_render):
    from panocomp.engine.io import read_hdr_image

    _, res = small_render
    for p in sorted((res.out_dir / "env").glob("*.exr")):
        env = read_hdr_image(p)
        assert env.shape == (32, 64, 3)
        assert np.all(np.isfinite(env)) and env.min() >= 0


@gl
@pytest.mark.gl
def test_sun_visible_with_high_dynamic_range_and_right_energy():
    scene = make_scene(2)
    s = np.asarray(scene.light["sun_direction"])
    c = np.asarray(scene.window["centre"]) - 0.8 * s          # looking out through the window
    W, H = 256, 128
    env = render_frame_hdr(scene, np.eye(3), c, W, samples=2)
    assert np.all(np.isfinite(env))
    lum = _lum(env)
    assert lum.max() / np.median(lum) > 1000
    j, i = np.unravel_index(np.argmax(lum), lum.shape)
    u, v = bearing_to_pixel(s, W, H)
    assert abs((i + 0.5 - u + W / 2) % W - W / 2) < 1.5 and abs(j + 0.5 - v) < 1.5
    # ∫ L dω over the sun region minus the sky behind it ≈ the sun's irradiance
    grid = pixel_grid_bearings(W, H)
    solid = (2 * np.pi / W) * (np.pi / H) * np.cos(np.pi / 2 - np.pi * (np.arange(H) + 0.5) / H)
    ang = angular_distance(grid, s)
    near, ring = ang < math.radians(4), (ang >= math.radians(4)) & (ang < math.radians(7))
    sky = np.median(lum[ring])
    e = np.sum((lum[near] - sky) * np.broadcast_to(solid[:, None], lum.shape)[near])
    e_true = float(np.asarray(scene.light["sun_irradiance"]) @ np.array([0.2126, 0.7152, 0.0722]))
    assert abs(e / e_true - 1) < 0.1


@gl
@pytest.mark.gl
def test_lamp_light():
    scene = make_scene(4, light="lamp")
    env = render_frame_hdr(scene, np.eye(3), _cam(scene), 128, samples=2)
    lum = _lum(env)
    assert np.all(np.isfinite(env)) and lum.min() > 0
    assert lum.max() / np.median(lum) > 100
    d = np.asarray(scene.light["lamp_position"]) - _cam(scene)
    u, v = bearing_to_pixel(d, 128, 64)
    j, i = np.unravel_index(np.argmax(lum), lum.shape)
    assert abs((i + 0.5 - u + 64) % 128 - 64) < 2 and abs(j + 0.5 - v) < 2


@gl
def test_the_floor_is_lit_by_what_it_sees():
    """A floor point's irradiance (its radiance over albedo, × π) equals the cosine integral of the
    room it sees from there, the lamp included: the indirect light is consistent with the radiance
    the room shows (it was 2.3× off), so a white card lit by a probe of the room can match the
    floor. One indirect map serves the whole room: within 15 % here; in a sunlit room the sky seen
    through the window changes more from place to place (up to 40 % in blue)."""
    from panocomp.engine.synth.indirect import cosine_integral

    scene = make_scene(4, light="lamp")
    with SynthRenderer(scene, 256, samples=2) as r:
        lo, hi = scene.room_min, scene.room_max
        centre = 0.5 * (lo + hi)
        cand = centre + np.array([[dx, 0.0, dz] for dx in (-0.6, 0.0, 0.6) for dz in (-0.6, 0.0, 0.6)])
        cand[:, 1] = 0.3
        spot = cand[np.argmax(scene.distance_to_obstacles(cand))] * [1, 0, 1]
        seen = cosine_integral(r.render(np.eye(3), spot + [0.0, 0.02, 0.0])[..., :3], np.array([0.0, 1.0, 0.0]))
        eye = spot + [0.0, 0.8, 0.0]
        img = r.render(np.eye(3), eye)[..., :3]
        rays = pixel_grid_bearings(256, 128)[-6:]                         # around the nadir
        points = eye + rays * (-0.8 / rays[..., 1:2])
        albedo = r.albedo(points.reshape(-1, 3), np.zeros(rays[..., 0].size), np.ones(rays[..., 0].size),
                          footprint=0.0)
    floor = np.median(np.pi * img[-6:].reshape(-1, 3) / albedo, axis=0)
    np.testing.assert_allclose(floor, seen, rtol=0.15)
