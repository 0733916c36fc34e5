"""The sun through a window from the patch of floor it lights (lighting.sun_patch): ray-cast probe
maps of a floor, a wall with a window and the sunlit parallelogram it casts; a lamp's pool of
light is not a sun; the light stage puts the patch's sun first when the sun is never in view."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from panocomp.engine.geometry import angular_distance, lonlat_to_bearing, pixel_grid_bearings
from panocomp.lighting.sun_patch import find_patch, floor_map, sun_through_window, vertical_edges

FLOOR_Y = -1.5
WALL_X = 3.0
WINDOW = dict(z=(-0.7, 0.9), y=(-0.3, 0.9))       # on the wall x = WALL_X, levelled world
PROBES = [np.array([0.6 * np.cos(a), 0.0, 0.6 * np.sin(a)]) for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]


def in_window(p):
    return ((p[..., 2] >= WINDOW["z"][0]) & (p[..., 2] <= WINDOW["z"][1])
            & (p[..., 1] >= WINDOW["y"][0]) & (p[..., 1] <= WINDOW["y"][1]))


SIDE_Z = 2.5                                       # a side wall z = SIDE_Z with a sunlit box face on it
BOX_FACE = dict(x=(0.5, 2.0), y=(-0.5, 0.3))


def room_probe(c, sun, w=512, h=256, lit=3.0, floor=0.12, wall=0.2, window=1.5, yaw_deg=0.0,
               box_face=None, blocked_z=None, blocked_below=None, rug=None):
    """Ray-cast probe at ``c``: a floor lit through the window by ``sun`` (parallel light), the
    window (sky), and plain walls; a lamp-free room. ``yaw_deg``: the probe's map turned about the
    vertical (the room seen in a world turned by −yaw); ``box_face``: the radiance of a sunlit box
    face on the side wall; ``blocked_z``, ``blocked_below``: the beam blocked where it left the
    window beyond that z, below that y; ``rug``: a white rug on the floor (centre x, z, half sizes, radiance)."""
    d = pixel_grid_bearings(w, h) @ yaw(yaw_deg)
    img = np.full((h, w), wall)
    if box_face is not None:
        t_side = np.where(d[..., 2] > 1e-9, (SIDE_Z - c[2]) / np.maximum(d[..., 2], 1e-9), np.inf)
        p = c + np.where(np.isfinite(t_side), t_side, 0.0)[..., None] * d
        img[np.isfinite(t_side) & (p[..., 0] >= BOX_FACE["x"][0]) & (p[..., 0] <= BOX_FACE["x"][1])
            & (p[..., 1] >= BOX_FACE["y"][0]) & (p[..., 1] <= BOX_FACE["y"][1])] = box_face
    t_wall = np.where(d[..., 0] > 1e-9, (WALL_X - c[0]) / np.maximum(d[..., 0], 1e-9), np.inf)
    hit_w = c + t_wall[..., None] * d
    t_floor = np.where(d[..., 1] < -1e-9, (FLOOR_Y - c[1]) / np.minimum(d[..., 1], -1e-9), np.inf)
    win = np.isfinite(t_wall) & in_window(hit_w) & (t_wall < t_floor)
    img[win] = window
    on_floor = np.isfinite(t_floor) & ~win & (t_floor < t_wall)
    x = c + np.where(np.isfinite(t_floor), t_floor, 0.0)[..., None] * d
    back = x + ((WALL_X - x[..., 0]) / sun[0])[..., None] * sun        # along the sun to the wall
    sunny = on_floor & in_window(back)
    if blocked_z is not None:
        sunny &= back[..., 2] <= blocked_z
    if blocked_below is not None:
        sunny &= back[..., 1] >= blocked_below
    img[on_floor] = floor
    img[sunny] = lit
    if rug is not None:
        img[on_floor & (np.abs(x[..., 0] - rug["x"]) < rug["half"][0])
            & (np.abs(x[..., 2] - rug["z"]) < rug["half"][1])] = rug["radiance"]
    return np.repeat(img[..., None], 3, axis=2).astype(np.float32)


def yaw(deg: float) -> np.ndarray:
    """Rotation about world up by ``deg``."""
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


@pytest.mark.parametrize("elev_deg, az_deg", [(30.0, 10.0), (45.0, -20.0), (20.0, 30.0)])
def test_sun_from_the_patch_and_the_window(elev_deg, az_deg):
    # lonlat_to_bearing: longitude 90° = +x (towards the window wall)
    sun = lonlat_to_bearing(np.deg2rad(90.0 - az_deg), np.deg2rad(elev_deg))
    maps = [room_probe(c, sun) for c in PROBES]
    fm = floor_map(maps, PROBES, FLOOR_Y)
    patch = find_patch(fm)
    assert patch is not None and patch.ratio > 10 and patch.in_highlights
    lt = sun_through_window(maps, PROBES, FLOOR_Y, image_size=(512, 256))
    assert lt is not None and lt.kind == "sun" and lt.frame == "world"
    assert np.degrees(angular_distance(lt.direction, sun)) < 5.0     # the window: its pixels' mean direction
    assert lt.saturated and "lower bound" in lt.intensity_source
    assert np.all(np.isfinite(lt.intensity)) and np.all(lt.intensity > 0)
    # the floor it lights: the window cast along the sun, kept (convex, ≤ 12 vertices) in lights.json
    import cv2

    from panocomp.lighting.light import Light

    def raster(poly, cell=0.025):     # the polygon's cells on a grid over x −2…6, z −4…4
        img = np.zeros((320, 320), np.uint8)
        cv2.fillPoly(img, [np.round((np.asarray(poly) - [-2.0, -4.0]) / cell).astype(np.int32)], 1)
        return img.astype(bool)

    corners = np.array([[WALL_X, y, z] for y, z in ((WINDOW["y"][0], WINDOW["z"][0]), (WINDOW["y"][0], WINDOW["z"][1]),
                                                     (WINDOW["y"][1], WINDOW["z"][1]), (WINDOW["y"][1], WINDOW["z"][0]))])
    cast = (corners - ((corners[:, 1] - FLOOR_Y) / sun[1])[:, None] * sun)[:, [0, 2]]
    outline = Light.from_dict(lt.to_dict()).sunlit_outline
    assert 3 <= len(outline) <= 12
    a, b = raster(outline), raster(cast)
    assert (a & b).sum() / (a | b).sum() > 0.7


def test_a_lamps_pool_of_light_is_not_a_sun():
    lamp = np.array([0.5, 1.2, -0.4])
    maps = []
    for c in PROBES:
        d = pixel_grid_bearings(512, 256)
        img = np.full((256, 512), 0.2)
        t = (FLOOR_Y - c[1]) / np.minimum(d[..., 1], -1e-9)
        x = c + t[..., None] * d
        r = np.linalg.norm(lamp - x, axis=-1)
        floor = d[..., 1] < 0
        img[floor] = (0.5 / np.pi * (0.3 + 25.0 * (lamp[1] - FLOOR_Y) / r ** 3))[floor]
        to_lamp = (lamp - c) / np.linalg.norm(lamp - c)
        img[d @ to_lamp > np.cos(np.deg2rad(2.0))] = 5.0
        maps.append(np.repeat(img[..., None], 3, axis=2).astype(np.float32))
    assert sun_through_window(maps, PROBES, FLOOR_Y) is None


def test_no_floor_no_window_no_sun():
    sun = lonlat_to_bearing(np.deg2rad(90.0), np.deg2rad(30.0))
    maps = [room_probe(c, sun) for c in PROBES]
    assert sun_through_window(maps, PROBES, None) is None
    assert sun_through_window(maps[:1], PROBES[:1], FLOOR_Y) is None          # one probe: no triangulation
    dark = [room_probe(c, sun, lit=0.12) for c in PROBES]                     # no patch on the floor
    assert sun_through_window(dark, PROBES, FLOOR_Y) is None


def test_a_bright_marking_under_an_open_sky_is_not_a_sun():
    """Outdoors, overcast: a white marking on dark ground is a sharp bright patch, and the
    brightest thing above the horizon is the sky itself, whose rays from the probes meet nowhere
    near (lighting.sun_patch also refuses a "window" beyond 6 camera heights)."""
    maps = []
    for c in PROBES:
        d = pixel_grid_bearings(512, 256)
        img = np.where(d[..., 1] > 0, 1.5 - 0.8 * d[..., 1], 0.12)
        t = (FLOOR_Y - c[1]) / np.minimum(d[..., 1], -1e-9)
        x = c + t[..., None] * d
        marking = (d[..., 1] < 0) & (np.abs(x[..., 0] - 1.0) < 0.4) & (np.abs(x[..., 2] + 0.5) < 1.0)
        img[marking] = 2.0
        maps.append(np.repeat(img[..., None], 3, axis=2).astype(np.float32))
    assert find_patch(floor_map(maps, PROBES, FLOOR_Y)) is not None      # the marking is patch-like
    assert sun_through_window(maps, PROBES, FLOOR_Y) is None


@pytest.mark.parametrize("yaw_deg", [-90.0, -80.0])
def test_a_window_across_the_seam(yaw_deg):
    """Turned a quarter turn, the window straddles the maps' seam in some probes: one window."""
    sun = lonlat_to_bearing(np.deg2rad(90.0 - 15.0), np.deg2rad(35.0))
    turn = yaw(yaw_deg)                            # room → the world the maps are in
    maps = [room_probe(c, sun, yaw_deg=yaw_deg) for c in PROBES]
    win = [m[..., 0] == 1.5 for m in maps]
    assert any(w[:, 0].any() and w[:, -1].any() for w in win)     # it is cut by the seam
    lt = sun_through_window(maps, [turn @ c for c in PROBES], FLOOR_Y)
    assert lt is not None and np.degrees(angular_distance(lt.direction, turn @ sun)) < 5.0


def test_a_sunlit_box_face_brighter_than_the_window_is_not_the_window():
    sun = lonlat_to_bearing(np.deg2rad(90.0 - 20.0), np.deg2rad(30.0))
    maps = [room_probe(c, sun, box_face=8.0) for c in PROBES]
    lt = sun_through_window(maps, PROBES, FLOOR_Y)
    assert lt is not None and np.degrees(angular_distance(lt.direction, sun)) < 5.0


@pytest.mark.parametrize("blocked", [dict(blocked_z=0.1), dict(blocked_below=0.2)])
def test_a_patch_cut_by_a_shadow(blocked):
    """Part of the beam blocked outside the window — a post beside it (a cut along the sun's
    azimuth) or a wall below it (the near half gone): the patch's centroid is no longer the
    window's cast, but its far side, cast by the window's top, still is."""
    sun = lonlat_to_bearing(np.deg2rad(90.0 - 25.0), np.deg2rad(30.0))
    maps = [room_probe(c, sun, **blocked) for c in PROBES]
    assert find_patch(floor_map(maps, PROBES, FLOOR_Y)) is not None
    lt = sun_through_window(maps, PROBES, FLOOR_Y)
    assert lt is not None and np.degrees(angular_distance(lt.direction, sun)) < 3.0


@settings(max_examples=40, deadline=None)
@given(st.floats(-60.0, 60.0), st.floats(0.5, 3.0), st.floats(1.5, 6.0), st.integers(0, 2 ** 31 - 1))
def test_a_windows_vertical_edges_from_the_longitudes_they_lie_at(wall_deg, width, dist, seed):
    """Views of a window from all over a room: its edges come back where they are, and their
    midpoint is the window's centre."""
    rng = np.random.default_rng(seed)
    along = np.array([np.cos(np.deg2rad(wall_deg)), np.sin(np.deg2rad(wall_deg))])     # (x, z)
    inward = np.array([-along[1], along[0]])
    centre = np.array([0.0, 1.0, 0.0])
    views = []
    for _ in range(4):
        c2 = rng.uniform(-1.5, 1.5) * along + rng.uniform(0.3, 1.0) * dist * inward
        c = np.array([c2[0], rng.uniform(-0.3, 0.3), c2[1]])
        u, v = np.meshgrid(np.linspace(-0.5, 0.5, 40) * width, np.linspace(-0.5, 0.5, 30))
        pts = centre + u.reshape(-1, 1) * np.array([along[0], 0.0, along[1]]) + v.reshape(-1, 1) * [0.0, 1.0, 0.0]
        d = pts - c
        views.append((c, d / np.linalg.norm(d, axis=1, keepdims=True)))
    edges = vertical_edges(views)
    assert edges is not None and np.all(np.isfinite(edges))
    truth = np.array([centre[[0, 2]] - 0.5 * width * along, centre[[0, 2]] + 0.5 * width * along])
    # the 1st/99th percentile longitudes sit just inside the edges
    err = np.min([np.abs(edges - truth).max(), np.abs(edges[::-1] - truth).max()])
    assert err < 0.05 * width
    assert np.linalg.norm(edges.mean(axis=0) - centre[[0, 2]]) < 0.03 * width


@pytest.mark.parametrize("rug", [dict(x=1.2, z=-0.4, half=(0.5, 0.8)), dict(x=0.2, z=1.0, half=(0.9, 0.3))])
def test_a_white_rug_and_a_window_without_sun_are_not_a_sun(rug):
    """Overcast: a white rug as bright as a sunlit patch, sharp-edged, and a window in the wall.
    The rug is not the window's cast: its width and length do not fit the window's."""
    sun = lonlat_to_bearing(np.deg2rad(90.0), np.deg2rad(30.0))          # behind clouds: lights nothing
    maps = [room_probe(c, sun, lit=0.12, rug={**rug, "radiance": 3.0}) for c in PROBES]
    assert find_patch(floor_map(maps, PROBES, FLOOR_Y)) is not None          # the rug is patch-like
    assert sun_through_window(maps, PROBES, FLOOR_Y) is None
