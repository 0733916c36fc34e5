"""Shadows and differential rendering (Tarko et al. 2019, eq. 5): the ground plane, coloured by the
video under it, darkened where an object hides a key light or the sky and left exactly as it was
elsewhere; shadows where engine.geometry projects the object along the light, the same shadow seen
from two camera poses, and the passes the scene does not need skipped."""
import numpy as np
import pytest

from gl_skip import gl
from render_inputs import env_probe, mesh_asset, primitive, quad, translation, uv_sphere

from panocomp.engine.geometry import bearing_to_perspective, pixel_grid_bearings, quat_to_matrix
from panocomp.engine.gltf import Material

W, H = 256, 128
EYE = np.array([0.0, 1.5, 0.0])
SKY = 0.3                                           # uniform probe radiance: E_sky = π · 0.3 on the floor
SUN_DIR = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)  # 45° above the horizon, towards +x
SUN_E = 2.0
BALL_R = 0.2


@pytest.fixture(scope="module")
def ball(renderer):
    white = Material(base_color_factor=np.ones(4), metallic_factor=0.0, roughness_factor=1.0)
    return renderer.load_asset(mesh_asset([primitive(uv_sphere(BALL_R, 16, 32))], [white]))


@pytest.fixture(scope="module")
def probes():
    from panocomp.engine.render import ProbeSet

    return ProbeSet([env_probe(np.full((32, 64, 3), SKY, np.float32), EYE)])


def sun(direction=SUN_DIR, e=SUN_E):
    from panocomp.engine.render import DirectionalLight

    return DirectionalLight(np.asarray(direction, np.float64), np.full(3, e), specular=False)


def scene(objects, probes=None, lights=(), rotation=np.eye(3), centre=EYE, ground_y=0.0):
    from panocomp.engine.render import FrameScene, ObjectDraw, ObjectStyle

    draws = [o if isinstance(o, ObjectDraw) else ObjectDraw(o[0], o[1], ObjectStyle()) for o in objects]
    return FrameScene(draws, rotation=rotation, centre=centre, probes=probes, lights=list(lights),
                      ground_y=ground_y)


def background(seed=0):
    """A textured video frame: the plane's albedo then varies pixel by pixel."""
    return np.random.default_rng(seed).integers(60, 200, (H, W, 3), dtype=np.uint8)


def composite(renderer, sc, frame):
    from panocomp.engine.render import composite_over

    layers = renderer.equirect_layers(sc, W, H)
    return composite_over(layers.objects, frame, layers.plane_change), layers


def floor_points(rotation=np.eye(3), centre=EYE):
    """(H, W, 3) world point on the floor y = 0 each pixel looks at (NaN above the horizon)."""
    d = pixel_grid_bearings(W, H) @ np.asarray(rotation).T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[..., 1] < -1e-6, -centre[1] / d[..., 1], np.nan)
    return centre + t[..., None] * d


def darkened(out, frame, codes=3):
    return (out.astype(int) - frame.astype(int)).sum(axis=2) < -codes


@gl
def test_no_objects_leave_the_frame_exactly_as_it_was(renderer, probes):
    from panocomp.engine.render import composite_over

    frame = background()
    layers = renderer.equirect_layers(scene([], probes, [sun()]), W, H)
    assert layers.plane_change is None and not layers.objects.any()
    assert np.array_equal(composite_over(layers.objects, frame, layers.plane_change), frame)
    flat = renderer.perspective_layers(scene([], probes, [sun()]), 0.0, -0.5, 1.2, 64, 48)
    assert flat.plane_change is None and not flat.objects.any()


@gl
def test_a_sun_shadow_darkens_the_plane_away_from_the_light_and_nowhere_else(renderer, ball, probes):
    centre = np.array([0.3, 0.8, -2.2])
    frame = background()
    out, layers = composite(renderer, scene([(ball, translation(*centre))], probes, [sun()]), frame)
    covered = layers.objects[..., 3] > 0
    dark = darkened(out, frame) & ~covered
    pts = floor_points()
    # engine.geometry's bearing through the ball's centre along the sun, to the floor
    expected = centre - SUN_DIR * (centre[1] / SUN_DIR[1])
    assert dark.sum() > 20
    assert np.linalg.norm(np.nanmean(pts[dark], axis=0) - expected) < 0.05
    assert np.nanmax(np.linalg.norm(pts[dark] - expected, axis=1)) < BALL_R * np.sqrt(2) * 1.3
    # on the light's side of the ball's foot (and above the horizon) the video is untouched
    foot = centre * [1, 0, 1]
    light_side = ~((pts - foot) @ (SUN_DIR * [1, 0, 1]) < 0.0) & ~covered
    assert np.array_equal(out[light_side], frame[light_side])
    assert np.array_equal(out[~dark & ~covered & ~np.isfinite(pts[..., 0])], frame[~dark & ~covered
                                                                                   & ~np.isfinite(pts[..., 0])])
    # the umbra keeps the video's colour scaled by E_with / E_without (albedo from the video)
    from panocomp.engine.render import decode_footage, encode_like_footage

    e_sky, e_sun = np.pi * SKY, SUN_E * SUN_DIR[1]
    core = np.linalg.norm(pts - expected, axis=2) < 0.5 * BALL_R
    want = encode_like_footage(decode_footage(frame[core]) * e_sky / (e_sky + e_sun))
    assert core.sum() > 3 and np.abs(out[core].astype(int) - want).max() <= 2
    # the ball hides the video where it stands
    assert covered.sum() > 20 and np.all(layers.objects[covered.nonzero()][:, 3].max() > 0.99)


@gl
def test_a_lamp_shadow_falls_away_from_the_lamp(renderer, ball, probes):
    from panocomp.engine.render import PointLight

    centre, lamp = np.array([0.0, 0.9, -2.2]), np.array([0.9, 2.0, -2.0])   # too high for contact occlusion
    frame = background(1)
    light = PointLight(position=lamp, intensity=np.full(3, 6.0), specular=False)
    out, layers = composite(renderer, scene([(ball, translation(*centre))], probes, [light]), frame)
    dark = darkened(out, frame) & ~(layers.objects[..., 3] > 0)
    pts = floor_points()
    expected = centre + (centre - lamp) * (centre[1] / (lamp[1] - centre[1]))      # central projection
    assert dark.sum() > 10
    assert np.linalg.norm(np.nanmean(pts[dark], axis=0) - expected) < 0.06
    away = (expected - lamp) * [1, 0, 1]
    assert np.all((pts[dark] - centre * [1, 0, 1]) @ away > 0)


@gl
def test_a_lamp_among_its_casters_shadows_each_of_them_away_from_it(renderer, ball, probes):
    """A lamp hanging between objects on three sides (inside their bounds: one frustum cannot see
    them all) gets a cube shadow map: each ball's shadow lies at its central projection from the
    lamp onto the floor, on the far side of the ball from the lamp."""
    from panocomp.engine.render import PointLight
    from panocomp.engine.render.shadows import enclosing_sphere, light_frusta

    lamp = np.array([0.0, 1.2, -2.0])
    centres = [np.array([1.0, 0.5, -2.0]), np.array([-1.0, 0.5, -2.1]), np.array([0.1, 0.5, -1.0])]
    light = PointLight(position=lamp, intensity=np.full(3, 4.0), specular=False)
    assert len(light_frusta(light, *enclosing_sphere([(c, BALL_R) for c in centres]), 1024)) == 6   # a cube
    frame = background(4)
    out, layers = composite(renderer, scene([(ball, translation(*c)) for c in centres], probes, [light]), frame)
    dark = darkened(out, frame) & ~(layers.objects[..., 3] > 0)
    pts = floor_points()
    for c in centres:
        expected = c + (c - lamp) * (c[1] / (lamp[1] - c[1]))                          # central projection
        near = np.linalg.norm(pts - expected, axis=2) < 0.25
        assert dark[near].mean() > 0.5, c
        assert np.linalg.norm(np.nanmean(pts[dark & near], axis=0) - expected) < 0.08, c
    between = np.linalg.norm(pts - lamp * [1, 0, 1], axis=2) < 0.3                    # under the lamp: lit
    assert between.sum() > 3 and dark[between].mean() < 0.05


@gl
def test_an_object_on_the_floor_occludes_the_sky_around_its_foot_only(renderer, ball, probes):
    centre = np.array([-0.2, BALL_R, -2.0])
    frame = background(2)
    out, layers = composite(renderer, scene([(ball, translation(*centre))], probes), frame)
    covered = layers.objects[..., 3] > 0
    pts = floor_points()
    dist = np.linalg.norm(pts - centre * [1, 0, 1], axis=2)
    dark = darkened(out, frame, codes=2) & ~covered
    assert dark.any() and np.nanmax(dist[dark]) < 4 * BALL_R
    far = ~(dist < 4 * BALL_R) & ~covered
    assert np.array_equal(out[far], frame[far])
    ring = (dist > 1.05 * BALL_R) & (dist < 1.3 * BALL_R) & ~covered
    assert ring.sum() > 3 and np.mean(dark[ring]) > 0.9                 # contact shadow all round


@gl
def test_a_white_lambertian_plane_on_a_floor_renders_like_the_floor(renderer):
    """An analytic floor of albedo ρ under a uniform sky S: the video shows it as ρ·S; a Lambertian
    square of the same albedo laid on it, lit by the probe of that scene, renders the same colour."""
    from panocomp.engine.render import encode_like_footage

    sky, rho = 0.5, 0.6
    env = np.full((64, 128, 3), sky, np.float32)
    env[32:] = rho * sky
    from panocomp.engine.render import ProbeSet

    probes = ProbeSet([env_probe(env, EYE, base_width=128)])
    frame = np.empty((H, W, 3), np.uint8)
    frame[:H // 2], frame[H // 2:] = encode_like_footage(np.float32(sky)), encode_like_footage(np.float32(rho * sky))
    mat = Material(base_color_factor=np.array([rho, rho, rho, 1.0]), metallic_factor=0.0, roughness_factor=1.0)
    tile = renderer.load_asset(mesh_asset([primitive(quad(0.8))], [mat]))
    out, layers = composite(renderer, scene([(tile, translation(0.0, 0.005, -1.6))], probes), frame)
    inside = layers.objects[..., 3] > 0.999
    assert inside.sum() > 20
    assert np.allclose(out[inside].mean(axis=0), frame[-1, 0], rtol=0.10)


@gl
def test_the_shadow_stays_put_in_the_world_while_the_camera_moves(renderer, ball, probes):
    centre = np.array([0.3, 0.8, -2.2])
    frame = np.full((H, W, 3), 128, np.uint8)
    found = []
    for eye, rot in ((EYE, np.eye(3)), (EYE + [0.04, 0.02, -0.03], quat_to_matrix([0.03, 0.2, -0.02, 0.98]))):
        out, layers = composite(renderer, scene([(ball, translation(*centre))], probes, [sun()], rot, eye), frame)
        dark = darkened(out, frame) & ~(layers.objects[..., 3] > 0)
        pts = floor_points(rot, eye)[dark]
        found.append((pts.mean(axis=0), pts.min(axis=0), pts.max(axis=0)))
    pixel = 2.5 * 2 * np.pi / W                       # a pixel's footprint on the floor 2.5 m away
    for a, b in zip(*found):
        assert np.all(np.abs(a - b) < pixel)


def test_the_sun_shadow_map_moves_by_whole_texels():
    from panocomp.engine.render.shadows import sun_frustum

    tile = 256
    probe_point = np.array([0.1, 0.2, -0.3, 1.0])
    base = sun_frustum(SUN_DIR, np.array([0.0, 0.5, -2.0]), 0.3, tile)
    for shift in ([0.0004, 0.0, 0.0], [0.0, 0.001, 0.0007], [0.002, 0.0, -0.001]):
        moved = sun_frustum(SUN_DIR, np.array([0.0, 0.5, -2.0]) + shift, 0.3, tile)
        assert moved.span == base.span                               # the size moves in steps only
        a, b = ((0.5 * (f.matrix @ probe_point)[:2] + 0.5) * tile for f in (base, moved))
        assert np.allclose(b - a, np.round(b - a), atol=1e-6)        # texel grid fixed in the world


@gl
def test_passes_the_scene_does_not_need_are_skipped(renderer, ball, probes):
    from dataclasses import replace

    from panocomp.engine.render import ObjectDraw, ObjectStyle

    def delta(sc, **kw):
        before = replace(renderer.counters)
        renderer.equirect_layers(sc, W, H, **kw)
        after = renderer.counters
        return {k: getattr(after, k) - getattr(before, k) for k in vars(after)}

    ahead = translation(0.3, 0.9, -2.2)      # beyond the reach of its occlusion of the sky
    # no shadow-casting light, or no caster: no shadow pass
    assert delta(scene([(ball, ahead)], probes))["shadow_maps_drawn"] == 0
    no_cast = ObjectDraw(ball, ahead, ObjectStyle(cast_shadows=False))
    d = delta(scene([no_cast], probes, [sun()]))
    assert d["shadow_maps_drawn"] == 0 and d["plane_views"] == 0
    # the same light and objects: the shadow map is kept; a move redraws it
    delta(scene([(ball, ahead)], probes, [sun()]))
    d = delta(scene([(ball, ahead)], probes, [sun()]))
    assert d["shadow_maps_drawn"] == 0 and d["shadow_maps_reused"] == 1
    assert delta(scene([(ball, translation(0.3, 0.91, -2.2))], probes, [sun()]))["shadow_maps_drawn"] == 1
    # the object ahead and its shadow below it: the front face drawn, five copied through
    assert d["object_views"] == 1 and d["plane_views"] == 1 and d["views_skipped"] == 5
    # no ground plane, or an object too high to touch it without a light: no plane pass
    assert delta(scene([(ball, ahead)], probes, [sun()], ground_y=None))["plane_views"] == 0
    assert delta(scene([(ball, ahead)], probes))["plane_views"] == 0
    # the perspective view of the shadow shows it where engine.geometry projects it
    frame = np.full((48, 64, 3), 128, np.uint8)
    from panocomp.engine.render import composite_over

    expected = np.array([0.3, 0.9, -2.2]) - SUN_DIR * (0.9 / SUN_DIR[1])
    yaw, pitch, fov = -0.3, -0.5, 1.3
    flat = renderer.perspective_layers(scene([(ball, ahead)], probes, [sun()]), yaw, pitch, fov, 64, 48)
    out = composite_over(flat.objects, frame, flat.plane_change)
    ys, xs = np.nonzero(darkened(out, frame) & ~(flat.objects[..., 3] > 0))
    u, v, _ = bearing_to_perspective(expected - EYE, yaw, pitch, fov, 64, 48)
    assert len(xs) > 5 and abs(xs.mean() + 0.5 - u) < 2.0 and abs(ys.mean() + 0.5 - v) < 2.0


@gl
def test_a_sun_through_a_window_lights_only_what_its_floor_patch_casts(renderer, ball, probes):
    """The sun found by the patch of floor it lights (frame_scene.DirectionalLight.sunlit_outline):
    a ball whose ray towards the sun comes from the patch is sunlit, one beside it is lit by the
    probe alone, and the plane darkens only inside the patch, where the sun falls in the video."""
    from dataclasses import replace

    patch = np.array([[-2.5, -1.2], [-1.7, -1.2], [-1.7, -2.8], [-2.5, -2.8]])    # x, z on the floor
    window_sun = replace(sun(), sunlit_outline=patch, sunlit_floor_y=0.0, sunlit_soft=0.05)
    lit_at = np.array([0.3, 1.0, -2.0])        # its ray towards the sun meets the floor at x = -0.7: outside
    frame = background(3)

    def ball_value(centre, lights):
        sc = scene([(ball, translation(*centre))], probes, lights)
        layers = renderer.equirect_layers(sc, W, H)
        cover = layers.objects[..., 3] > 0.999
        return layers.objects[cover][:, :3].mean(axis=0), sc, layers

    in_shade, _, _ = ball_value(lit_at, [window_sun])
    no_sun, _, _ = ball_value(lit_at, [])
    np.testing.assert_allclose(in_shade, no_sun, rtol=1e-3)               # outside the sun's shaft: no sun
    sunlit_at = np.array([-1.2, 1.0, -2.0])       # its ray meets the floor at x = -2.2, its shadow -2.5 ± 0.3
    in_sun, sc, layers = ball_value(sunlit_at, [window_sun])
    everywhere, _, _ = ball_value(sunlit_at, [sun()])
    np.testing.assert_allclose(in_sun, everywhere, rtol=0.02)
    assert np.all(in_sun > 1.3 * ball_value(sunlit_at, [])[0])
    # its shadow falls towards -x, partly outside the patch: darkened only inside it
    out, layers = composite(renderer, sc, frame)
    dark = darkened(out, frame) & ~(layers.objects[..., 3] > 0)
    pts = floor_points()[dark]
    assert len(pts) > 20
    inside = (pts[:, 0] > -2.5 - 0.05) & (pts[:, 0] < -1.7 + 0.05) & (pts[:, 2] < -1.2 + 0.05) & (pts[:, 2] > -2.8 - 0.05)
    assert inside.all()
    everywhere_out, everywhere_layers = composite(renderer, scene([(ball, translation(*sunlit_at))], probes, [sun()]),
                                                  frame)
    assert (darkened(everywhere_out, frame) & ~(everywhere_layers.objects[..., 3] > 0)).sum() > len(pts)
