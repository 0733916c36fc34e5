"""A lamp's intensity from the floor's falloff (lighting.floor_falloff): analytic probe maps of a
Lambertian floor under a point light, the cases where the floor says nothing, and the light
stage choosing it over the clipped blob's lower bound."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from panocomp.engine.geometry import pixel_grid_bearings
from panocomp.lighting.light_intensity import measure_intensities
from panocomp.lighting.floor_falloff import fit_floor_falloff
from panocomp.lighting.light import Light

FLOOR_Y = -1.5


def probe_map(c, lamp, intensity, ambient=0.5, albedo=(0.5, 0.4, 0.3), w=512, h=256, floor_y=FLOOR_Y):
    """World-aligned probe at ``c``: a floor of ``albedo`` lit by ``ambient`` and a point lamp of
    radiant ``intensity`` (RGB), under an upper hemisphere of radiance ambient/π (so the floor's
    ambient irradiance is what the probe sees above), plus the lamp's clipped disc."""
    c, lamp = np.asarray(c, float), np.asarray(lamp, float)
    d = pixel_grid_bearings(w, h)
    img = np.full((h, w, 3), ambient / np.pi)
    down = d[..., 1] < -1e-6
    t = (c[1] - floor_y) / np.maximum(-d[..., 1], 1e-6)
    x = c + t[..., None] * d
    r = np.linalg.norm(lamp - x, axis=-1)
    g = (lamp[1] - floor_y) / r ** 3
    floor = np.asarray(albedo) / np.pi * (ambient + np.asarray(intensity)[None, None, :] * g[..., None])
    img[down] = floor[down]
    to_lamp = (lamp - c) / np.linalg.norm(lamp - c)
    img[d @ to_lamp > np.cos(np.deg2rad(1.5))] = 3.0       # what an ITM makes of the clipped bulb
    return img.astype(np.float32)


def test_recovers_a_coloured_lamp_over_a_coloured_floor():
    lamp, c, inten = np.array([0.4, 1.3, -0.8]), np.zeros(3), np.array([20.0, 16.0, 11.0])
    fit = fit_floor_falloff(probe_map(c, lamp, inten), c, lamp, FLOOR_Y)
    assert fit is not None and fit.inliers > 0.9
    np.testing.assert_allclose(fit.radiant_intensity, inten, rtol=0.08)


@settings(max_examples=8, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.8, 1.6), st.floats(5.0, 30.0))
def test_any_lamp_position_and_strength(x, z, above, strength):
    lamp, c = np.array([x, above, z]), np.zeros(3)
    inten = np.array([1.0, 0.9, 0.8]) * strength
    fit = fit_floor_falloff(probe_map(c, lamp, inten), c, lamp, FLOOR_Y)
    assert fit is not None
    assert np.all(np.isfinite(fit.radiant_intensity))
    np.testing.assert_allclose(fit.radiant_intensity, inten, rtol=0.12)


def test_no_answer_when_the_floor_says_nothing():
    lamp, c = np.array([0.4, 1.3, -0.8]), np.zeros(3)
    unlit = probe_map(c, lamp, np.zeros(3))
    assert fit_floor_falloff(unlit, c, lamp, FLOOR_Y) is None              # no falloff at all
    lit = probe_map(c, lamp, np.full(3, 20.0))
    assert fit_floor_falloff(lit, c, lamp, floor_y=0.5) is None            # "floor" above the camera
    assert fit_floor_falloff(lit, c, np.array([0.0, -2.0, 0.0]), FLOOR_Y) is None   # lamp under it
    assert fit_floor_falloff(np.ones_like(lit), c, lamp, FLOOR_Y) is None  # all clipped
    far = np.array([0.0, 80.0, 0.0])                                       # the sun, not a lamp
    assert fit_floor_falloff(probe_map(c, far, np.full(3, 1e5)), c, far, FLOOR_Y) is None


def test_light_stage_prefers_the_floor_to_the_clipped_blob(tmp_path):
    from panocomp.engine.io import write_exr

    lamp, inten = np.array([0.4, 1.3, -0.8]), np.array([20.0, 16.0, 11.0])
    probes = []
    for k, c in enumerate([np.zeros(3), np.array([1.0, 0.0, 0.5])]):
        write_exr(tmp_path / f"p{k}.exr", probe_map(c, lamp, inten), half=False)
        probes.append({"exr": f"p{k}.exr", "position": c.tolist()})
    doc = {"probes": probes, "itm": ["lighting.itm:blend"], "nadir_mask_deg": 20.0}

    def lamp_light():
        return Light(kind="lamp", direction=lamp / np.linalg.norm(lamp), pixel=(0.0, 0.0),
                     intensity=np.full(3, 0.01), angular_radius=np.deg2rad(1.5), solid_angle=2e-3,
                     peak=1.0, background=0.2, saturated=True, position=lamp, frame="world")

    lt = lamp_light()
    measure_intensities([lt], tmp_path, doc, FLOOR_Y)
    truth = np.median([inten / np.sum((lamp - np.asarray(p["position"])) ** 2) for p in probes], axis=0)
    assert lt.intensity_source.startswith("the falloff of its light on the floor, 2 probe")
    np.testing.assert_allclose(lt.intensity, truth, rtol=0.1)
    np.testing.assert_allclose(lt.radiant_intensity, inten, rtol=0.1)
    assert "lower bound" not in lt.to_dict()["intensity_note"]
    # without a floor the probe maps' clipped disc is all there is
    lt = lamp_light()
    measure_intensities([lt], tmp_path, doc, None)
    assert not lt.intensity_source.startswith("the falloff")
    assert float(np.mean(lt.intensity)) < 0.2 * float(np.mean(truth))


def test_a_glossy_floors_highlight_does_not_bias_the_fit():
    """The lamp's mirror image in a semi-glossy floor lands in one or two bins of g: the per-bin
    medians and the Theil–Sen line keep it out."""
    lamp, c, inten = np.array([2.5, 1.0, -1.5]), np.zeros(3), np.array([20.0, 16.0, 11.0])
    img = probe_map(c, lamp, inten)
    d = pixel_grid_bearings(img.shape[1], img.shape[0])
    mirror = np.array([lamp[0], 2 * FLOOR_Y - lamp[1], lamp[2]]) - c
    lobe = d @ (mirror / np.linalg.norm(mirror))
    k = np.cos(np.deg2rad(15.0))
    img[lobe > k] += (0.5 * (lobe[lobe > k] - k) / (1 - k))[:, None].astype(np.float32)
    fit = fit_floor_falloff(img, c, lamp, FLOOR_Y)
    assert fit is not None
    np.testing.assert_allclose(fit.radiant_intensity, inten, rtol=0.05)


def test_two_lamps_on_one_floor_are_fitted_together(tmp_path):
    """A second lamp's light raises the floor's intercept: fitted alone, the first lamp comes out
    at a sixth of its intensity; fitted together, both within a few per cent."""
    from panocomp.engine.io import write_exr
    from panocomp.lighting.floor_falloff import fit_lamps_on_floor

    c = np.zeros(3)
    lamps = [np.array([0.4, 1.3, -0.8]), np.array([-1.2, 1.0, 1.0])]
    inten = [np.array([20.0, 16.0, 11.0]), np.full(3, 12.0)]
    img = probe_map(c, lamps[0], inten[0]) + probe_map(c, lamps[1], inten[1]) - probe_map(c, lamps[0], np.zeros(3))
    alone = fit_floor_falloff(img, c, lamps[0], FLOOR_Y)
    assert alone is None or np.mean(alone.radiant_intensity / inten[0]) < 0.5
    both = fit_lamps_on_floor(img, c, lamps, FLOOR_Y)
    for fit, truth in zip(both, inten):
        assert fit is not None
        np.testing.assert_allclose(fit.radiant_intensity, truth, rtol=0.05)
    # the light stage fits every triangulated lamp at once
    write_exr(tmp_path / "p0.exr", img, half=False)
    doc = {"probes": [{"exr": "p0.exr", "position": c.tolist()}], "itm": ["lighting.itm:blend"], "nadir_mask_deg": 20.0}
    lights = [Light(kind="lamp", direction=p / np.linalg.norm(p), pixel=(0.0, 0.0), intensity=np.full(3, 0.01),
                    angular_radius=np.deg2rad(1.5), solid_angle=2e-3, peak=1.0, background=0.2, saturated=True,
                    position=p, frame="world") for p in lamps]
    measure_intensities(lights, tmp_path, doc, FLOOR_Y)
    for lt, p, truth in zip(lights, lamps, inten):
        np.testing.assert_allclose(lt.intensity, truth / np.sum(p ** 2), rtol=0.05)
