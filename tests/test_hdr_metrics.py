"""lighting/hdr_metrics.py: sphere renders, si-RMSE and shadow share on small synthetic maps."""
from __future__ import annotations

import numpy as np
import pytest

from panocomp.engine.geometry import bearing_to_pixel, pixel_grid_bearings
from panocomp.lighting.hdr_metrics import (downsample_env, lighting_errors, render_spheres, shadow_share,
                                  si_rmse)
from panocomp.engine.geometry import row_solid_angles


def _sky(w=128, seed=0):
    rng = np.random.default_rng(seed)
    h = w // 2
    d = pixel_grid_bearings(w, h)
    base = 0.5 + 0.5 * np.maximum(d[..., 1:2], 0.0)
    return (base * rng.uniform(0.5, 1.5, (h, w, 3))).astype(np.float32)


def test_solid_angle_weights_sum_to_4pi():
    for h, w in ((64, 128), (500, 1000), (7, 16)):
        assert np.isclose(row_solid_angles(w, h)[:, None].sum() * w, 4 * np.pi)


def test_downsample_keeps_energy():
    env = _sky(256)
    low = downsample_env(env, 64)
    e_hi = (env * row_solid_angles(256, 128)[:, None][..., None]).sum()
    e_lo = (low * row_solid_angles(64, 32)[:, None][..., None]).sum()
    assert np.isclose(e_hi, e_lo, rtol=1e-4)


def test_identical_and_scaled_maps_have_zero_error():
    env = _sky()
    err = lighting_errors(env, env)
    assert err["diffuse_si_rmse"] < 1e-6 and err["glossy_si_rmse"] < 1e-6
    assert err["shadow_share_error"] == 0.0
    err = lighting_errors(env * 7.5, env)
    assert err["diffuse_si_rmse"] < 1e-5 and err["glossy_si_rmse"] < 1e-5
    assert err["shadow_share_error"] < 1e-9


def test_uniform_sky_irradiance_is_pi_and_glossy_is_radiance():
    env = np.ones((64, 128, 3), np.float32)
    d, g = render_spheres(env, n=16, env_width=64)
    assert np.allclose(d, np.pi, rtol=0.01)
    assert np.allclose(g, 1.0, rtol=0.03)


def test_diffuse_sphere_follows_a_point_light():
    w, h = 256, 128
    env = np.full((h, w, 3), 1e-4, np.float32)
    u, v = bearing_to_pixel(np.array([0.0, 0.0, 1.0]), w, h)     # behind the camera, +z
    env[int(v), int(u)] = 1e4
    d, _ = render_spheres(env, n=16, views=(0.0,))
    # the view-0 sphere faces +z: the centre normal (0,0,1) is brightest
    c = (np.arange(16) + 0.5) / 16 * 2 - 1
    x, y = np.meshgrid(c, -c)
    inside = x * x + y * y < 1
    z = np.sqrt(np.clip(1 - x * x - y * y, 0, 1))[inside]
    lum = d.mean(1)
    assert np.corrcoef(lum, z)[0, 1] > 0.99


def test_si_rmse_is_relative_and_detects_shape_change():
    a = np.linspace(1, 2, 100)
    assert si_rmse(3 * a, a) < 1e-12
    assert si_rmse(a[::-1], a) > 0.1
    assert si_rmse(np.zeros(10), np.zeros(10)) == 0.0
    assert np.isfinite(si_rmse(np.zeros(10), np.ones(10)))


def test_shadow_share_point_light_and_uniform_sky():
    w, h = 256, 128
    env = np.full((h, w, 3), 1e-3, np.float32)
    env[10, 40] = 1e6
    assert shadow_share(env) > 0.99
    assert shadow_share(np.ones((h, w, 3), np.float32)) == pytest.approx(0.005, rel=1e-6)
    # a bright lower hemisphere does not count: ground irradiance is from the sky only
    low = np.ones((h, w, 3), np.float32)
    low[h // 2:] = 1e3
    assert shadow_share(low) == pytest.approx(0.005, rel=1e-6)
    assert shadow_share(np.zeros((h, w, 3), np.float32)) == 0.0


def test_shadow_share_of_an_overcast_sky_is_small():
    assert shadow_share(_sky(256)) < 0.05
