"""The sun through a window from the patch of floor it lights (lighting.sun_patch): ray-cast probe
maps of a floor, a wall with a window and the sunlit parallelogram it casts; a lamp's pool of
light is not a sun; the light stage puts the patch's sun first when the sun is never in view."""
from __future__ import annotations

import numpy as np
import pytest

from engine.geometry import angular_distance, lonlat_to_bearing, pixel_grid_bearings
from lighting.sun_patch import find_patch, floor_map, sun_through_window

FLOOR_Y = -1.5
WALL_X = 3.0
WINDOW = dict(z=(-0.7, 0.9), y=(-0.3, 0.9))       # on the wall x = WALL_X, levelled world
PROBES = [np.array([0.6 * np.cos(a), 0.0, 0.6 * np.sin(a)]) for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]


def in_window(p):
    return ((p[..., 2] >= WINDOW["z"][0]) & (p[..., 2] <= WINDOW["z"][1])
            & (p[..., 1] >= WINDOW["y"][0]) & (p[..., 1] <= WINDOW["y"][1]))


def room_probe(c, sun, w=512, h=256, lit=3.0, floor=0.12, wall=0.2, window=1.5):
    """Ray-cast probe at ``c``: a floor lit through the window by ``sun`` (parallel light), the
    window (sky), and plain walls; a lamp-free room."""
    d = pixel_grid_bearings(w, h)
    img = np.full((h, w), wall)
    t_wall = np.where(d[..., 0] > 1e-9, (WALL_X - c[0]) / np.maximum(d[..., 0], 1e-9), np.inf)
    hit_w = c + t_wall[..., None] * d
    t_floor = np.where(d[..., 1] < -1e-9, (FLOOR_Y - c[1]) / np.minimum(d[..., 1], -1e-9), np.inf)
    win = np.isfinite(t_wall) & in_window(hit_w) & (t_wall < t_floor)
    img[win] = window
    on_floor = np.isfinite(t_floor) & ~win & (t_floor < t_wall)
    x = c + np.where(np.isfinite(t_floor), t_floor, 0.0)[..., None] * d
    back = x + ((WALL_X - x[..., 0]) / sun[0])[..., None] * sun        # along the sun to the wall
    sunny = on_floor & in_window(back)
    img[on_floor] = floor
    img[sunny] = lit
    return np.repeat(img[..., None], 3, axis=2).astype(np.float32)


@pytest.mark.parametrize("elev_deg, az_deg", [(30.0, 10.0), (45.0, -20.0), (20.0, 30.0)])
def test_sun_from_the_patch_and_the_window(elev_deg, az_deg):
    # lonlat_to_bearing: longitude 90° = +x (towards the window wall)
    sun = lonlat_to_bearing(np.deg2rad(90.0 - az_deg), np.deg2rad(elev_deg))
    maps = [room_probe(c, sun) for c in PROBES]
    fm = floor_map(maps, PROBES, FLOOR_Y)
    patch = find_patch(fm)
    assert patch is not None and patch.ratio > 10 and patch.clipped
    lt = sun_through_window(maps, PROBES, FLOOR_Y, image_size=(512, 256))
    assert lt is not None and lt.kind == "sun" and lt.frame == "world"
    assert np.degrees(angular_distance(lt.direction, sun)) < 5.0     # the window: its pixels' mean direction
    assert lt.saturated and "lower bound" in lt.extra["intensity_source"]
    assert np.all(np.isfinite(lt.intensity)) and np.all(lt.intensity > 0)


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
