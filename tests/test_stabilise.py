"""Stabilisation (lighting.stabilise): levelling, the R_wcᵀ resampling, the GPU sampling rule,
the streamed video, the residual rotation on a synthetic tumble render, up from the ground plane
and from vertical lines. Small sizes (≤ 256 px, ≤ 30 frames)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from panocomp.engine.errors import InputError
from panocomp.engine.io import write_ply
from panocomp.engine.geometry import (Trajectory, bearing_to_pixel, pixel_grid_bearings, read_tum, rotate_equirect, rotation_angle,
                             rotation_from_rotvec, write_tum)
from panocomp.lighting.ground import fit_ground
from panocomp.lighting.stabilise import (frame_rotations, levelling_rotation, mean_camera_up, measure_rotation,
                                         sample_raw_frame, stabilise_frame, stabilise_video, stabilising_rotations,
                                         viewport_sampling_rotation)
from panocomp.lighting.vertical_lines import up_from_vertical_lines

ROOT = Path(__file__).resolve().parents[1]


from gl_skip import GL_REASON as _GL_REASON, gl  # noqa: E402,F401


def world_texture(w=256, h=128, seed=0):
    """A smooth, seamless colour function of the bearing (sum of random plane waves)."""
    rng = np.random.default_rng(seed)
    d = pixel_grid_bearings(w, h)
    out = np.zeros((h, w, 3))
    for c in range(3):
        for _ in range(6):
            k = rng.normal(size=3) * 4.0
            out[..., c] += np.cos(d @ k + rng.uniform(0, 2 * np.pi))
    out = 0.5 + 0.08 * out
    return np.clip(out, 0, 1).astype(np.float32)


def random_rotations(n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    return np.stack([rotation_from_rotvec(rng.normal(size=3) * scale) for _ in range(n)])


# ---------------------------------------------------------------------------------------------
# levelling and the rotation algebra


@settings(max_examples=50, deadline=None)
@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: np.linalg.norm(v) > 1e-3))
def test_levelling_maps_up_to_plus_y(v):
    lev = levelling_rotation(v)
    u = np.asarray(v) / np.linalg.norm(v)
    np.testing.assert_allclose(lev @ u, [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(lev @ lev.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(lev) == pytest.approx(1.0, abs=1e-9)


def test_levelling_is_minimal_and_handles_the_antipode():
    np.testing.assert_allclose(levelling_rotation([0, 2, 0]), np.eye(3))
    flip = levelling_rotation([0, -1, 0])
    np.testing.assert_allclose(flip @ [0, -1, 0], [0, 1, 0], atol=1e-12)
    # a small tilt is corrected by a rotation of exactly the tilt angle (no heading change)
    tilt = rotation_from_rotvec([0.05, 0, 0.02])
    lev = levelling_rotation(tilt @ [0, 1, 0])
    assert rotation_angle(lev) == pytest.approx(np.arccos((tilt @ [0, 1, 0])[1]), abs=1e-9)
    for bad in ([0, 0, 0], [np.nan, 1, 0], [1, 2]):
        with pytest.raises(InputError):
            levelling_rotation(bad)


def test_stabilising_rotations_compose_levelling_and_pose():
    r = random_rotations(5, 1, 0.3)
    up = np.array([0.1, 1.0, -0.05])
    s = stabilising_rotations(r, up)
    lev = levelling_rotation(up)
    np.testing.assert_allclose(s, lev @ r, atol=1e-12)
    # default up: the cameras' mean y axis becomes +y
    s0 = stabilising_rotations(r)
    np.testing.assert_allclose(mean_camera_up(s0), [0, 1, 0], atol=1e-9)
    with pytest.raises(InputError):
        stabilising_rotations(np.full((2, 3, 3), np.nan))


def test_stabilising_undoes_the_camera_rotation():
    """A camera with pose R_wc sees world direction R_wc·b at bearing b; stabilising gives back the world."""
    world = world_texture()
    for r in random_rotations(3, 2):
        raw = rotate_equirect(world, r)            # pixel b shows world(R_wc b)
        back = stabilise_frame(raw, r)
        err = np.abs(back - world)[10:-10]
        assert np.median(err) < 0.01 and err.max() < 0.06
        # without the transpose it does not
        wrong = rotate_equirect(raw, r)
        assert np.median(np.abs(wrong - world)[10:-10]) > 0.03


def test_viewport_rule_matches_stabilise_frame_exactly():
    world = (world_texture(128, 64) * 255).astype(np.uint8)
    s = random_rotations(1, 3)[0]
    m = viewport_sampling_rotation(s)
    np.testing.assert_allclose(m, s.T)
    np.testing.assert_array_equal(sample_raw_frame(world, m, pixel_grid_bearings(128, 64)),
                                  stabilise_frame(world, s))
    batched = viewport_sampling_rotation(random_rotations(4, 4))
    assert batched.shape == (4, 3, 3)


def test_frame_rotations_interpolates_and_refuses_a_short_trajectory():
    r = random_rotations(10, 5, 0.2)
    traj = Trajectory(np.arange(10) / 10.0, r, np.zeros((10, 3)))
    np.testing.assert_allclose(frame_rotations(traj, 10, 10.0), r)
    half = Trajectory(np.arange(0, 10, 2) / 10.0, r[::2], np.zeros((5, 3)))
    got = frame_rotations(half, 9, 10.0)
    assert got.shape == (9, 3, 3)
    np.testing.assert_allclose(got[::2], r[:9:2], atol=1e-9)
    with pytest.raises(InputError) as err:
        frame_rotations(half, 20, 10.0, path="v.mp4")
    assert err.value.path == "v.mp4" and "\n" not in str(err.value)


# ---------------------------------------------------------------------------------------------
# the video (streamed, 360° metadata)


def _write_rotated_video(path, world_u8, rots, fps=10.0):
    from panocomp.engine.video import VideoWriter

    h, w = world_u8.shape[:2]
    with VideoWriter(path, w, h, fps, crf=12) as vw:
        for r in rots:
            vw.write(rotate_equirect(world_u8, r))


def test_stabilise_video_streams_and_tags_360(tmp_path):
    from panocomp.engine.video import VideoReader, read_spherical_metadata

    world = (world_texture(128, 64, 7) * 255).astype(np.uint8)
    rots = random_rotations(6, 8, 0.5)
    src = tmp_path / "in.mp4"
    _write_rotated_video(src, world, rots)
    traj = Trajectory(np.arange(6) / 10.0, rots, np.zeros((6, 3)))
    out = stabilise_video(src, traj, tmp_path / "out.mp4", up=[0, 1, 0], chunk=4)
    assert read_spherical_metadata(out)
    with VideoReader(out) as vr:
        assert vr.frame_count == 6 and (vr.width, vr.height) == (128, 64)
        for _, frame in vr.frames():
            err = np.abs(frame.astype(int) - world.astype(int))[8:-8]
            assert np.median(err) <= 3
    with pytest.raises(InputError):
        stabilise_video(src, rots[:3], tmp_path / "bad.mp4")
    assert not (tmp_path / "bad.mp4").exists()


def test_cli_stabilise_bare_video(tmp_path):
    world = (world_texture(128, 64, 9) * 255).astype(np.uint8)
    rots = random_rotations(4, 10, 0.4)
    src = tmp_path / "in.mp4"
    _write_rotated_video(src, world, rots)
    tum = tmp_path / "t.tum"
    write_tum(tum, Trajectory(np.arange(4) / 10.0, rots, np.zeros((4, 3))))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = lambda *a: subprocess.run([sys.executable, "-m", "panocomp.app", *map(str, a)],  # noqa: E731
                                    capture_output=True, text=True, env=env, timeout=120)
    r = run("stabilise", src, tmp_path / "o.mp4")
    assert r.returncode == 2 and "--trajectory" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("stabilise", src, tmp_path / "o.mp4", "--trajectory", tum, "--up", "0,1,0", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o.mp4").is_file()
    # a ground plane on 3 points never levels the video: the policy of projects applies
    write_ply(tmp_path / "p.ply", np.array([[0, -1.5, 0], [1, -1.4, 0], [0, -1.5, 1.0]]))
    r = run("stabilise", src, tmp_path / "o2.mp4", "--trajectory", tum, "--points", tmp_path / "p.ply", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "ground plane" in r.stdout and "warning" in r.stdout and "levelled: ground plane" not in r.stdout
    assert (tmp_path / "o2.mp4").is_file()


# ---------------------------------------------------------------------------------------------
# residual rotation on a synthetic render (ground-truth trajectory)


@pytest.fixture(scope="module")
def tumble_render(tmp_path_factory):
    if _GL_REASON is not None:
        pytest.skip(f"no headless OpenGL 3.3 context: {_GL_REASON}")
    from panocomp.engine.synth import render_synthetic

    out = tmp_path_factory.mktemp("stab") / "tumble"
    render_synthetic(out, path="tumble", frames=24, width=256, seed=1, samples=2, env_width=64)
    return out


def _reference_frames(out, indices):
    """Renders of the world-aligned camera (R = I) at the same centres, tone-mapped like the video."""
    from panocomp.engine.synth import SynthRenderer, ToneCurve, make_scene

    doc = json.loads((out / "scene.json").read_text())
    traj = read_tum(out / "groundtruth.tum")
    tone = ToneCurve(**{k: doc["tone"][k] for k in ("exposure", "white", "key", "curve", "oetf")})
    ren = SynthRenderer(make_scene(doc["seed"], doc["light"]["type"]), doc["width"], 2)
    try:
        return [tone.apply(np.array(ren.render(np.eye(3), traj.centres[i])[..., :3])) for i in indices]
    finally:
        ren.release()


@gl
@pytest.mark.gl
def test_residual_rotation_after_stabilising_a_tumble(tumble_render, tmp_path):
    from panocomp.engine.video import VideoReader

    out = tumble_render
    traj = read_tum(out / "groundtruth.tum")
    stab = stabilise_video(out / "video.mp4", traj, tmp_path / "stab.mp4", up=[0, 1, 0])
    idx = list(range(0, len(traj), 2))
    refs = _reference_frames(out, idx)
    residual, recovered = [], []
    rng = np.random.default_rng(0)
    with VideoReader(stab) as vs:
        frames = {i: f for i, f in vs.frames()}
    for i, ref in zip(idx, refs):
        q, n = measure_rotation(ref, frames[i])
        assert n >= 60
        residual.append(np.degrees(rotation_angle(q)))
        # the measurement itself: a known 0.5° turn is seen as 0.5°
        axis = rng.normal(size=3)
        t = rotation_from_rotvec(np.deg2rad(0.5) * axis / np.linalg.norm(axis))
        q2, _ = measure_rotation(ref, rotate_equirect(frames[i], t))
        recovered.append(np.degrees(rotation_angle(q2)))
    residual = np.array(residual)
    print(f"residual rotation: median {np.median(residual):.3f}°, max {residual.max():.3f}°")
    assert np.median(residual) < 0.06
    assert residual.max() < 0.15          # the 256-px measurement floor (see the report)
    assert abs(np.median(recovered) - 0.5) < 0.1
    # the camera really tumbles (the video is not trivially aligned)
    assert np.degrees(rotation_angle(traj.rotations[len(traj) // 2])) > 45


@gl
@pytest.mark.gl
def test_up_from_vertical_lines_of_a_tilted_world(tumble_render):
    from panocomp.engine.video import VideoReader

    traj = read_tum(tumble_render / "groundtruth.tum")
    tilt = rotation_from_rotvec([0.12, 0.0, -0.08])          # ≈ 8° tilt of the "SfM world"
    idx = [0, 6, 12, 18]
    with VideoReader(tumble_render / "video.mp4") as vr:
        frames = [vr.read(i) for i in idx]
    true_up = tilt @ np.array([0.0, 1.0, 0.0])
    guess = rotation_from_rotvec([0.1, 0.0, 0.1]) @ true_up  # a guess ≈ 8° off
    up, info = up_from_vertical_lines(frames, tilt @ traj.rotations[idx], up_guess=guess)
    err = np.degrees(np.arccos(np.clip(up @ true_up, -1, 1)))
    print(f"up from vertical lines: {err:.2f}° off ({info})")
    # from 8° off to within 2.5°: over seeds 0–5 of this 256-px tumble the estimate lands 0.7–3.7° off
    # (5.5° on seed 4), here 2.4° (1.0° before the generator's indirect light was made consistent)
    assert err < 2.5
    with pytest.raises(InputError):
        up_from_vertical_lines([np.full((64, 128, 3), 128, np.uint8)], np.eye(3)[None])


# ---------------------------------------------------------------------------------------------
# the GPU rule: the GLSL snippet against the numpy reference


@gl
@pytest.mark.gl
def test_glsl_snippet_matches_numpy_reference():
    from panocomp.engine.gl_context import create_context

    snippet = (ROOT / "resources" / "shaders" / "stabilise_sample.glsl").read_text(encoding="utf-8")
    vert = """#version 330 core
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}"""
    frag = "#version 330 core\n" + snippet + """
uniform sampler2D u_raw_frame;
uniform mat3 u_sample_rotation;
uniform vec2 u_size;
out vec4 colour;
void main() {
    // output pixel (i, j) of the stabilised map: fbo row j is numpy row j (v = j + 0.5)
    vec3 d = stab_st_to_bearing(gl_FragCoord.xy / u_size);
    colour = stab_sample_raw(u_raw_frame, u_sample_rotation, d);
}"""
    w, h = 128, 64
    raw = world_texture(w, h, 11)
    s = random_rotations(1, 12)[0]
    m = viewport_sampling_rotation(s)
    ctx = create_context()
    try:
        prog = ctx.program(vertex_shader=vert, fragment_shader=frag)
        tex = ctx.texture((w, h), 3, np.ascontiguousarray(raw, np.float32).tobytes(), dtype="f4")
        tex.filter = (ctx.LINEAR, ctx.LINEAR)
        tex.repeat_x, tex.repeat_y = True, False
        tex.use(0)
        prog["u_raw_frame"].value = 0
        prog["u_sample_rotation"].write(np.ascontiguousarray(m.T, np.float32).tobytes())
        prog["u_size"].value = (float(w), float(h))
        fbo = ctx.simple_framebuffer((w, h), components=4, dtype="f4")
        fbo.use()
        ctx.vertex_array(prog, []).render(vertices=3)
        gpu = np.frombuffer(fbo.read(components=3, dtype="f4"), np.float32).reshape(h, w, 3)
    finally:
        ctx.release()
    dirs = pixel_grid_bearings(w, h)
    ref = sample_raw_frame(raw, m, dirs)
    err = np.abs(gpu - ref).max(axis=-1)
    # within half a row of the raw frame's poles GL clamps the row, numpy crosses the pole
    _, v = bearing_to_pixel(dirs @ m.T, w, h)
    inner = (v > 1.0) & (v < h - 1.0)
    assert np.median(err) < 1e-3
    assert err[inner].max() < 5e-3, err[inner].max()


# ---------------------------------------------------------------------------------------------
# the ground plane


def test_ground_from_points_selection_and_bad_selections():
    rng = np.random.default_rng(3)
    tilt = rotation_from_rotvec([0.1, 0.3, -0.05])
    floor = np.c_[rng.uniform(-3, 3, 300), np.zeros(300), rng.uniform(-3, 3, 300)]
    walls = np.c_[rng.uniform(-3, 3, 100), rng.uniform(0, 2.5, 100), np.full(100, -3.0)]
    pts = np.r_[floor, walls] @ tilt.T
    cams = np.c_[np.linspace(-1, 1, 10), np.full(10, 1.5), np.zeros(10)] @ tilt.T
    g = fit_ground(pts, cams, camera_up=tilt @ [0, 1, 0], camera_height_m=1.5)
    assert np.degrees(np.arccos(g.normal @ (tilt @ [0, 1, 0]))) < 0.5
    assert g.camera_height == pytest.approx(1.5, rel=0.02)
    assert g.metres_per_unit == pytest.approx(1.0, rel=0.02)
    # a user selection of floor points
    gs = fit_ground(pts, cams, selection=[0, 5, 9, 17, 44])
    assert gs.source == "selection" and gs.normal @ (tilt @ [0, 1, 0]) > 0.999
    # a selection with two stray wall points: RANSAC within it keeps the floor
    gr = fit_ground(pts, cams, selection=list(range(0, 40, 3)) + [310, 350])
    assert gr.normal @ (tilt @ [0, 1, 0]) > 0.9999 and gr.inliers == 14
    json.dumps(gs.to_dict())
    line = np.c_[np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)]
    for bad_points, selection in ((pts, [1, 2]), (np.r_[line, pts], [0, 1, 2, 3]), (pts, [0, 1, 10_000])):
        with pytest.raises(InputError) as err:          # never a NaN plane
            fit_ground(bad_points, cams, selection=selection)
        assert "\n" not in str(err.value)
    assert "10000" in err.value.message and "points.ply" in err.value.message     # the point and the file
