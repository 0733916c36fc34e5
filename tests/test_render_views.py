"""The renderer's views land objects where engine.geometry says (equirect: centre, seam, pole;
perspective: centre, off-centre), anti-aliased, and draw nothing without objects."""
import numpy as np
import pytest

from gl_skip import gl
from render_inputs import emissive_material, mesh_asset, primitive, translation, uv_sphere

from panocomp.engine.geometry import (angular_distance, bearing_to_perspective, lonlat_to_bearing,
                                      pixel_grid_bearings, quat_to_matrix, row_solid_angles)

W, H = 128, 64


@pytest.fixture(scope="module")
def ball(renderer):
    return renderer.load_asset(mesh_asset([primitive(uv_sphere(1.0, 12, 24))], [emissive_material()]))


POSE_R = quat_to_matrix([0.1, -0.3, 0.05, 0.95])
POSE_C = np.array([0.4, 1.5, -0.2])


def scene_with(ball, bearing_cam, distance=3.0, radius=0.06):
    """A ball whose centre lies at ``bearing_cam`` (camera frame) from the posed camera."""
    from panocomp.engine.render import FrameScene, ObjectDraw

    x = POSE_C + distance * (POSE_R @ bearing_cam)
    return FrameScene([ObjectDraw(ball, translation(*x, scale=radius))], rotation=POSE_R, centre=POSE_C)


def mean_bearing(img):
    """Coverage- and solid-angle-weighted mean bearing of an equirect image's alpha."""
    w = img[..., 3] * row_solid_angles(W, H)[:, None]
    d = (pixel_grid_bearings(W, H) * w[..., None]).sum(axis=(0, 1))
    return d / np.linalg.norm(d)


@gl
@pytest.mark.parametrize("lon, lat", [(0.0, 0.0), (0.7, -0.3), (np.pi - 0.01, 0.1), (-2.0, 1.45)],
                         ids=["centre", "off-centre", "seam", "near-pole"])
def test_equirect_object_lands_where_geometry_says(renderer, ball, lon, lat):
    d = lonlat_to_bearing(lon, lat)
    img = renderer.render_equirect(scene_with(ball, d, radius=0.3), W, H)
    assert img.shape == (H, W, 4) and img.dtype == np.float32
    assert 0.99 < img[..., 3].max() <= 1.0 + 1e-6
    # within a fifth of a pixel (π / H per pixel)
    assert float(angular_distance(mean_bearing(img), d)) < 0.2 * np.pi / H


@gl
def test_equirect_no_seam_behind_the_camera_and_nothing_odd_at_the_pole(renderer, ball):
    # a large ball straddling the seam (λ = ±π): both edge columns fully covered, no gap between
    img = renderer.render_equirect(scene_with(ball, lonlat_to_bearing(np.pi, 0.0), radius=1.0), W, H)
    rows = slice(H // 2 - 4, H // 2 + 4)
    assert np.all(img[rows, 0, 3] > 0.999) and np.all(img[rows, -1, 3] > 0.999)
    assert np.all(img[rows, :3, :3] > 0.99)          # the glow: radiance 1, premultiplied by coverage 1
    # a ball over the zenith covers every column of the top rows, evenly
    img = renderer.render_equirect(scene_with(ball, np.array([0.0, 1.0, 0.0]), radius=1.0), W, H)
    assert np.all(img[:4, :, 3] > 0.999)
    assert np.ptp(img[:4, :, 0]) < 1e-3


@gl
def test_equirect_edges_are_anti_aliased(renderer, ball):
    img = renderer.render_equirect(scene_with(ball, lonlat_to_bearing(0.3, 0.2), radius=0.4), W, H)
    a = img[..., 3]
    assert np.count_nonzero((a > 0.05) & (a < 0.95)) >= 8       # partial coverage along the outline
    assert np.allclose(img[..., :3], a[..., None], atol=1e-4)    # premultiplied white glow


@gl
@pytest.mark.parametrize("yaw, pitch, lon, lat", [(0.4, 0.2, 0.4, 0.2), (0.4, 0.2, 0.75, -0.05),
                                                  (-2.5, -0.6, -2.9, -0.4)],
                         ids=["centre", "off-centre", "behind-looking-down"])
def test_perspective_object_lands_where_geometry_says(renderer, ball, yaw, pitch, lon, lat):
    d = lonlat_to_bearing(lon, lat)
    fov, w, h = 1.3, 96, 64
    img = renderer.render_perspective(scene_with(ball, d, radius=0.1), yaw, pitch, fov, w, h)
    a = img[..., 3]
    assert img.shape == (h, w, 4) and a.max() > 0.99
    ys, xs = np.nonzero(a)
    u, v, front = bearing_to_perspective(d, yaw, pitch, fov, w, h)
    assert front
    assert abs(np.average(xs + 0.5, weights=a[ys, xs]) - u) < 0.25
    assert abs(np.average(ys + 0.5, weights=a[ys, xs]) - v) < 0.25


@gl
def test_nothing_to_draw_is_transparent(renderer, ball):
    from panocomp.engine.render import FrameScene

    empty = FrameScene([], rotation=POSE_R, centre=POSE_C)
    assert not renderer.render_equirect(empty, W, H).any()
    assert not renderer.render_perspective(empty, 0.0, 0.0, 1.2, 64, 48).any()
    # an object behind a perspective view
    behind = scene_with(ball, lonlat_to_bearing(np.pi, 0.0))
    assert not renderer.render_perspective(behind, 0.0, 0.0, 1.2, 64, 48).any()


def test_perspective_pixels_and_bearings_round_trip():
    from panocomp.engine.geometry import perspective_grid_bearings, perspective_to_bearing

    yaw, pitch, fov = 0.8, -0.4, 1.1
    b = perspective_grid_bearings(yaw, pitch, fov, 40, 30)
    u, v, front = bearing_to_perspective(b, yaw, pitch, fov, 40, 30)
    assert np.all(front)
    assert np.allclose(u, np.arange(40) + 0.5) and np.allclose(v, (np.arange(30) + 0.5)[:, None])
    # the view centre is the bearing at (yaw, pitch); the right edge at fov / 2 to its right
    assert np.allclose(perspective_to_bearing(20, 15, yaw, pitch, fov, 40, 30), lonlat_to_bearing(yaw, pitch))
    edge = perspective_to_bearing(40, 15, 0.0, 0.0, fov, 40, 30)
    assert np.isclose(np.arctan2(edge[0], -edge[2]), fov / 2)
