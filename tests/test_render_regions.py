"""The GPU composite and its skips: what comes back equals the layers composited on the CPU over the
footage (resampled as engine.geometry does) to within one code, pixels outside the region the
objects and their plane change reach are the footage's own, and that region, the cube faces'
scissors and the perspective focus never cut anything off (seam, pole, the camera above the plane)."""
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gl_skip import gl
from render_inputs import env_probe, mesh_asset, primitive, translation, uv_sphere

from panocomp.engine.geometry import (lonlat_to_bearing, perspective_grid_bearings, quat_to_matrix,
                                      rotate_equirect, sample_equirect)
from panocomp.engine.gltf import Material

W, H = 256, 128
EYE = np.array([0.0, 1.5, 0.0])
TILT = quat_to_matrix([0.08, 0.6, -0.05, 0.79])      # a footage camera that is not level


@pytest.fixture(scope="module")
def ball(renderer):
    white = Material(base_color_factor=np.array([0.8, 0.7, 0.6, 1.0]), metallic_factor=0.0, roughness_factor=0.6)
    return renderer.load_asset(mesh_asset([primitive(uv_sphere(0.2, 12, 24))], [white]))


@pytest.fixture(scope="module")
def probes():
    from panocomp.engine.render import ProbeSet

    env = np.full((32, 64, 3), 0.3, np.float32)
    env[:8] = 1.5                                    # a brighter sky: the ball's shading varies
    return ProbeSet([env_probe(env, EYE)])


def frame(seed=0):
    return np.random.default_rng(seed).integers(30, 220, (H, W, 3), dtype=np.uint8)


def scene(ball, probes, points, rotation=np.eye(3), sun=True):
    from panocomp.engine.render import DirectionalLight, FrameScene, ObjectDraw

    lights = [DirectionalLight(np.array([0.6, 0.7, 0.2]) / np.linalg.norm([0.6, 0.7, 0.2]), np.full(3, 2.0),
                               specular=False)] if sun else []
    return FrameScene([ObjectDraw(ball, translation(*p)) for p in points], rotation=rotation, centre=EYE,
                      probes=probes, lights=lights, ground_y=0.0)


def ahead(lon, lat, distance, rotation=np.eye(3)):
    return EYE + distance * (rotation @ lonlat_to_bearing(lon, lat))


CASES = {
    "ahead": [ahead(0.3, -0.35, 2.5)],
    "seam": [ahead(np.pi - 0.02, -0.2, 2.0), ahead(-np.pi + 0.3, -0.5, 1.8)],
    "under the camera": [EYE + [0.1, -1.25, 0.05]],      # on the floor below: the plane holds the nadir
    "near the zenith": [ahead(1.0, 1.35, 1.2)],
}


@gl
@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_the_gpu_composite_is_the_cpu_composite_of_the_layers(renderer, ball, probes, case):
    from panocomp.engine.render import composite_over

    video = frame(1)
    for rotation, to_camera in ((np.eye(3), None), (TILT, TILT.T)):
        points = [EYE + rotation @ (p - EYE) for p in CASES[case]]
        sc = scene(ball, probes, points, rotation)
        layers = renderer.equirect_layers(sc, W, H)
        changed = (layers.objects[..., 3] > 0) | np.any(layers.plane_change != 0, axis=2)
        assert changed.any()
        if to_camera is None:                               # the footage's own grid: region only
            before = renderer.counters.pixels_composited
            out = renderer.composite_equirect(sc, video)
            assert renderer.counters.pixels_composited - before < W * H
            want = composite_over(layers.objects, video, layers.plane_change)
            assert np.array_equal(out[~changed], video[~changed])    # everything it cannot change, bit-exact
        else:                                               # stabilised: the background resampled
            out = renderer.composite_equirect(sc, video, to_camera=to_camera)
            want = composite_over(layers.objects, rotate_equirect(video, to_camera), layers.plane_change)
        assert np.abs(out.astype(int) - want).max() <= 1


@gl
def test_the_skips_cut_nothing_off(renderer, ball, probes):
    for case, points in CASES.items():
        sc = scene(ball, probes, points)
        renderer.skips = False
        try:
            whole = renderer.equirect_layers(sc, W, H)
            flat = renderer.perspective_layers(sc, 0.4, -0.6, 1.6, 96, 64)
        finally:
            renderer.skips = True
        skipped = renderer.equirect_layers(sc, W, H)
        assert np.abs(skipped.objects - whole.objects).max() < 1e-5, case
        assert (skipped.plane_change is None) == (whole.plane_change is None), case
        if whole.plane_change is not None:
            assert np.abs(skipped.plane_change - whole.plane_change).max() < 1e-5, case
        cut = renderer.perspective_layers(sc, 0.4, -0.6, 1.6, 96, 64)
        assert np.abs(cut.objects - flat.objects).max() < 1e-5, case
        if flat.plane_change is not None and np.any(flat.plane_change != 0):
            assert np.abs(cut.plane_change - flat.plane_change).max() < 1e-5, case


@gl
@pytest.mark.parametrize("samples", [None, 0])
def test_a_perspective_view_is_the_cpu_composite_over_the_resampled_footage(renderer, ball, probes, samples):
    from panocomp.engine.render import composite_over

    video = frame(2)
    sc = scene(ball, probes, [EYE + TILT @ (p - EYE) for p in CASES["seam"]], TILT)
    yaw, pitch, fov = np.pi - 0.3, -0.4, 1.7                # looking across the seam at the balls
    out = renderer.composite_perspective(sc, video, yaw, pitch, fov, 96, 64, to_camera=TILT.T, samples=samples)
    layers = renderer.perspective_layers(sc, yaw, pitch, fov, 96, 64, samples=samples)
    background = sample_equirect(video, perspective_grid_bearings(yaw, pitch, fov, 96, 64) @ TILT)
    assert (layers.objects[..., 3] > 0).sum() > 30
    if samples == 0:                                         # no MSAA: coverage is all or nothing
        assert set(np.unique(layers.objects[..., 3])) <= {0.0, 1.0}
    assert np.abs(out.astype(int) - composite_over(layers.objects, background, layers.plane_change)).max() <= 1
    empty = renderer.composite_perspective(scene(ball, probes, []), video, yaw, pitch, fov, 96, 64, TILT.T)
    assert np.abs(empty.astype(int) - background).max() <= 1


@gl
def test_the_shadow_lookups_run_only_where_a_shadow_can_fall(renderer, ball, probes):
    """The plane's parts: the composite leaves the shadow lookups out of most of a view that
    looks at an object, its occlusion of the sky and its shadow, and what comes back is what
    evaluating everything everywhere gives."""
    from panocomp.engine.render.regions import equirect_regions

    sc = scene(ball, probes, [ahead(0.3, -0.5, 1.6)])
    yaw, pitch, fov, w, h = 0.3, -0.5, 1.2, 160, 96
    renderer.skips = False
    try:
        whole_view = renderer.perspective_layers(sc, yaw, pitch, fov, w, h)
        whole_frame = renderer.equirect_layers(sc, W, H)
    finally:
        renderer.skips = True
    view = renderer.perspective_layers(sc, yaw, pitch, fov, w, h)
    kinds = {f.shadows: sum(g.pixels for g in renderer._focus if g.shadows == f.shadows) for f in renderer._focus}
    assert kinds.get(False, 0) > 0 and 0 < kinds.get(True, 0) < 0.5 * w * h
    frame = renderer.equirect_layers(sc, W, H)
    prep = renderer._prepare(sc)
    from panocomp.engine.render.local_scene import plane_patch

    patch = plane_patch(sc.ground_y, prep.casters, list(sc.lights))
    regions = equirect_regions(sc.rotation, sc.centre, prep.spheres, patch, W, H)
    assert any(r.shadows for r in regions) and not all(r.shadows for r in regions)
    assert [r.shadows for r in regions] == sorted(r.shadows for r in regions)    # shadowed last
    for got, want in ((view, whole_view), (frame, whole_frame)):
        assert np.any(want.plane_change < -0.05)                                 # a shadow is there
        assert np.abs(got.plane_change - want.plane_change).max() < 1e-5
        assert np.abs(got.objects - want.objects).max() < 1e-5


@settings(max_examples=150, deadline=None)
@example(yaw=2.0, pitch=-1.5, fov=0.375, q=(0.0, 0.0, 0.09375, -0.875))   # the last row, padded half a turn away
@given(yaw=st.floats(-np.pi, np.pi), pitch=st.floats(-1.5707, 1.5707), fov=st.floats(0.3, 2.6),
       q=st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_a_perspective_view_reads_only_the_footage_it_uploads(yaw, pitch, fov, q):
    """Every texel a perspective view's bilinear lookups read (engine.geometry's sample_equirect,
    with its padding across the poles) lies in the footage region uploaded for it (seen_region):
    at the seam, at the poles, from a tilted footage camera."""
    from panocomp.engine.geometry import bearing_to_pixel, view_rotation
    from panocomp.engine.render.regions import seen_region

    w, h, fw, fh = 48, 30, 256, 128
    to_camera = quat_to_matrix(np.asarray(q) / np.linalg.norm(q))
    region = seen_region(w, h, view_rotation(yaw, pitch), np.tan(0.5 * fov), to_camera, fw, fh)
    u, v = bearing_to_pixel(perspective_grid_bearings(yaw, pitch, fov, w, h).reshape(-1, 3) @ to_camera.T, fw, fh)
    u0, v0 = np.floor(u - 0.5).astype(int), np.floor(v - 0.5).astype(int)
    for du in (0, 1):
        for dv in (0, 1):
            col, row = u0 + du, v0 + dv
            across = (row < 0) | (row >= fh)                   # the same row half a turn away
            col, row = np.where(across, col - fw // 2, col) % fw, np.clip(row, 0, fh - 1)
            assert np.all((row >= region.top) & (row < region.bottom))
            assert np.all((col - region.first) % fw < region.count)


@gl
def test_a_perspective_view_of_another_frame_shows_that_frame(renderer, ball, probes):
    """Only part of the footage is uploaded for a view: the next frame's view shows the next
    frame, nothing of the one before (turned towards the seam and then the nadir)."""
    sc = scene(ball, probes, [], TILT)
    for k, (yaw, pitch) in enumerate([(np.pi - 0.2, 0.1), (np.pi - 0.2, 0.1), (0.5, -1.45)]):
        video = frame(10 + k)
        out = renderer.composite_perspective(sc, video, yaw, pitch, 1.4, 80, 48, to_camera=TILT.T)
        want = sample_equirect(video, perspective_grid_bearings(yaw, pitch, 1.4, 80, 48) @ TILT)
        assert np.abs(out.astype(int) - want).max() <= 1
