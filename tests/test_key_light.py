"""Key light (lighting.key_light, lighting.key_light_video, lighting.light): analytic suns (seam,
zenith, LDR clipping), lamps, bad input, user lights, the real HDR maps of ../shared/assets/hdr, the
synthetic renderer's sun in world coordinates, and ``panocomp sun``."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import (angular_distance, bearing_to_lonlat, bearing_to_pixel, lonlat_to_bearing, pixel_grid_bearings,
                             pixel_to_bearing, read_tum, rotate_equirect, rotation_from_rotvec)
from panocomp.lighting.key_light import estimate_key_light
from panocomp.lighting.key_light_video import estimate_key_light_video
from panocomp.lighting.light import Light
from panocomp.lighting.sphere import median_direction
from panocomp.engine.geometry import row_solid_angles
from panocomp.lighting.stabilise import stabilise_frame

ROOT = Path(__file__).resolve().parents[1]
HDR_DIR = next((p for p in (ROOT.parent / "shared/assets/hdr", Path("/work/shared/assets/hdr"))
                if p.is_dir()), None)


from gl_skip import GL_REASON as _GL_REASON, gl  # noqa: E402,F401


def deg(a, b):
    return float(np.degrees(angular_distance(np.asarray(a, float), np.asarray(b, float))))


def sky_map(w=512, h=256, suns=(), ss=4):
    """Linear HDR: a blue-ish gradient sky over a darker ground, plus discs (direction, radius_rad,
    radiance) integrated with ss×ss samples per pixel. Returns (map, exact ∫L dω of each disc)."""
    d = pixel_grid_bearings(w, h)
    y = d[..., 1:2]
    img = np.where(y > 0, 0.6 + 0.6 * y * np.array([0.6, 0.8, 1.4]), 0.25 * np.array([1.0, 0.9, 0.7]))
    img = img.astype(np.float64)
    energies = []
    if suns:
        o = (np.arange(ss) + 0.5) / ss
        for sd, radius, radiance in suns:
            sd = np.asarray(sd, float) / np.linalg.norm(sd)
            near = (d @ sd) > np.cos(radius + 2 * np.pi / w * 2)
            jj, ii = np.nonzero(near)
            frac = np.zeros(len(jj))
            for a in o:
                for b in o:
                    bb = pixel_to_bearing(ii + a, jj + b, w, h)
                    frac += (bb @ sd) > np.cos(radius)
            frac /= ss * ss
            img[jj, ii] += frac[:, None] * np.asarray(radiance, float)
            # as drawn (≈ 2π(1 − cos r)·L; exact for the supersampled disc)
            energies.append((frac * row_solid_angles(w, h)[jj]).sum() * np.asarray(radiance, float))
    return img.astype(np.float32), energies


def to_ldr(img, exposure=1.0):
    x = np.clip(img * exposure, 0, 1)
    return np.round(255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)).astype(np.uint8)


# ---------------------------------------------------------------------------------------------
# analytic maps


@pytest.mark.parametrize("lon,lat", [(0.3, 0.6), (np.pi - 1e-3, 0.4), (-np.pi + 0.01, 0.2),
                                     (1.0, 1.55), (-2.0, 0.02)])
def test_sun_direction_pixel_intensity_radius(lon, lat):
    """Anywhere: across the seam (λ = ±π), at the zenith, at the horizon."""
    sd = lonlat_to_bearing(lon, lat)
    img, (energy,) = sky_map(suns=[(sd, np.deg2rad(1.5), [4000.0, 3800.0, 3500.0])])
    lights = estimate_key_light(img)
    assert len(lights) == 1
    lt = lights[0]
    assert lt.kind == "sun" and lt.frame == "camera"
    assert deg(lt.direction, sd) < 0.3
    u, v = bearing_to_pixel(sd, 512, 256)
    du = (lt.pixel[0] - u + 256) % 512 - 256
    assert abs(du) < 1.0 or lat > 1.5                # at the zenith every column is the sun's
    assert abs(lt.pixel[1] - v) < 1.0
    np.testing.assert_allclose(lt.intensity, energy, rtol=0.05)
    assert np.degrees(lt.angular_radius) == pytest.approx(1.5, abs=0.3)
    assert lt.resolved and not lt.saturated
    json.dumps(lt.to_dict(), allow_nan=False)


def test_unresolved_sun_and_ldr_clipping():
    sd = lonlat_to_bearing(-0.7, 0.5)
    img, (energy,) = sky_map(suns=[(sd, np.deg2rad(0.27), [2e5, 1.9e5, 1.8e5])])
    lt = estimate_key_light(img)[0]
    assert deg(lt.direction, sd) < 0.5 and not lt.resolved
    np.testing.assert_allclose(lt.intensity, energy, rtol=0.1)
    # LDR: the sun is a clipped blob (with bloom); the sky is not clipped
    ldr = to_ldr(img, exposure=0.5)
    lt2 = estimate_key_light(ldr)[0]
    assert lt2.saturated and deg(lt2.direction, sd) < 1.0 and lt2.kind == "sun"


def test_ldr_sunlit_coloured_surface_is_no_light():
    """A sunlit wall clips in its strong channels only; a light clips white (synthetic seeds 3, 9)."""
    img, _ = sky_map()
    wall = lonlat_to_bearing(0.8, 0.15)
    d = pixel_grid_bearings(512, 256)
    patch = (d @ wall) > np.cos(np.deg2rad(2.0))
    img[patch] = [3.0, 1.6, 0.5]                        # orange: red clips, blue does not
    ldr = to_ldr(img, exposure=0.5)
    assert (ldr[patch].max(-1) >= 250).all() and ldr[patch].min() < 200
    assert estimate_key_light(ldr) == []
    sd = lonlat_to_bearing(-0.5, 0.6)
    img[(d @ sd) > np.cos(np.deg2rad(0.8))] = 500.0     # a real light as well
    (lt,) = estimate_key_light(to_ldr(img, exposure=0.5), max_lights=3)
    assert deg(lt.direction, sd) < 1.0 and lt.saturated


def test_ldr_sun_glare_with_a_lit_cloud_streak():
    """Auto exposure blows the sun's aureole into a white glare degrees wide; a sunlit cloud streak
    clips white too and hangs off one side. The sun is the glare's deepest point; the centroid of
    the white blob is dragged along the streak."""
    img, _ = sky_map(w=1024, h=512)
    d = pixel_grid_bearings(1024, 512)
    sd = lonlat_to_bearing(0.5, 0.35)
    theta = np.degrees(angular_distance(d, sd[None, None, :]))
    img += (40.0 * np.maximum(theta, 0.3) ** -1.5)[..., None].astype(np.float32)   # aureole
    lon, lat = bearing_to_lonlat(d)
    streak = (np.abs(lat - 0.33) < 0.03) & (lon > 0.5) & (lon < 1.3)              # 45° long, 3° thick
    img[streak] = np.maximum(img[streak], 4.0)
    ldr = to_ldr(img, exposure=0.35)
    glare = (ldr.min(-1) >= 250) & (d[..., 1] > 0)
    assert np.degrees(angular_distance(d[glare & ~streak], sd[None, :])).max() > 6.0
    centroid = (d[glare] * row_solid_angles(1024, 512)[np.nonzero(glare)[0]][:, None]).sum(0)
    (lt,) = estimate_key_light(ldr)
    print(f"glare + streak: centroid {deg(centroid, sd):.2f}°, estimate {deg(lt.direction, sd):.2f}° off")
    assert deg(centroid, sd) > 3.0
    assert deg(lt.direction, sd) < 1.0 and lt.saturated
    assert lt.kind == "sun" and not lt.resolved       # the glare's size is only an upper bound


def test_a_sun_hidden_in_a_wide_glare_comes_with_a_note():
    """Overexposed far enough, the aureole clips white over tens of degrees: the direction is the
    glare's deepest point, and the user is told it may be off (and how to set it by hand)."""
    sd = lonlat_to_bearing(0.5, 0.5)
    img, _ = sky_map(w=1024, h=512)
    d = pixel_grid_bearings(1024, 512)
    theta = np.degrees(angular_distance(d, sd[None, None, :]))
    aureole = (np.maximum(theta, 0.3) ** -1.5)[..., None].astype(np.float32)
    narrow = estimate_key_light(to_ldr(img + 40.0 * aureole, exposure=0.35))[0]
    wide = estimate_key_light(to_ldr(img + 600.0 * aureole, exposure=0.35))[0]
    assert np.degrees(narrow.angular_radius) < 15.0 and narrow.direction_note() is None
    assert np.degrees(wide.angular_radius) > 15.0 and "settings.lights" in wide.direction_note()
    assert wide.to_dict()["direction_note"] == wide.direction_note()
    assert "direction_note" not in narrow.to_dict()


def test_ldr_low_sun_whose_glare_runs_on_below_the_horizon():
    """A low sun over bright ground (snow, sand, water): the white glare goes on below the horizon
    margin the sun is looked for in. Cut there, its deepest point would rise (3.3° here); the
    glare's depth is measured over all of it."""
    sd = lonlat_to_bearing(0.5, np.deg2rad(8.0))
    d = pixel_grid_bearings(1024, 512)
    ground = np.array([1.0, 1.0, 1.0]) * 0.5
    img = np.where(d[..., 1:2] > 0, np.array([0.35, 0.42, 0.6]), ground)
    theta = np.degrees(angular_distance(d, sd[None, None, :]))
    img = (img + 200.0 * np.maximum(theta, 0.3)[..., None] ** -1.5).astype(np.float32)
    ldr = to_ldr(img, exposure=0.35)
    assert ((ldr.min(-1) >= 250) & (d[..., 1] < -np.sin(np.deg2rad(8.0)))).any()    # white below −8°
    (lt,) = estimate_key_light(ldr)
    assert deg(lt.direction, sd) < 1.5 and lt.kind == "sun"


def test_ldr_sun_in_a_sky_whose_blue_channel_clips():
    """A deep-blue sky under auto exposure clips in blue almost everywhere; only the sun's glare clips
    white. The clipped blob is then the whole sky (far over the overexposure cap), but the light is
    its white part (procedural sky seeds: 'no light' or 128° off before)."""
    d = pixel_grid_bearings(1024, 512)
    up = d[..., 1:2] > 0
    img = np.where(up, np.array([0.3, 0.5, 1.3]) * (0.85 + 0.15 * d[..., 1:2]), 0.2).astype(np.float64)
    sd = lonlat_to_bearing(-2.0, 0.45)
    theta = np.degrees(angular_distance(d, sd[None, None, :]))
    img += np.where(up, 30.0 * np.maximum(theta, 0.3)[..., None] ** -1.5, 0.0)         # white aureole
    ldr = to_ldr(img.astype(np.float32))
    sky = up[..., 0] & (ldr.max(-1) >= 250)
    assert row_solid_angles(1024, 512)[np.nonzero(sky)[0]].sum() > 2 * np.pi * (1 - np.cos(np.deg2rad(60)))
    (lt,) = estimate_key_light(ldr)
    assert deg(lt.direction, sd) < 1.0 and lt.kind == "sun"


def test_world_frame_and_upper_hemisphere():
    """With the image's rotation the upper hemisphere is the world's and the direction is world."""
    sd_world = lonlat_to_bearing(0.4, 0.7)
    low_world = lonlat_to_bearing(2.0, -0.8)            # a brighter blob below the horizon
    world_img, _ = sky_map(suns=[(sd_world, np.deg2rad(2), [3000.0] * 3),
                                 (low_world, np.deg2rad(4), [5000.0] * 3)])
    r_wc = rotation_from_rotvec([0.6, -1.0, 0.4])
    cam_img = rotate_equirect(world_img, r_wc)          # what the tilted camera sees
    lights = estimate_key_light(cam_img, rotation=r_wc)
    assert lights[0].frame == "world" and deg(lights[0].direction, sd_world) < 0.5
    assert deg(lights[0].camera_direction, r_wc.T @ sd_world) < 0.5
    # without the rotation the low blob may be "up" for the tilted camera: the frame matters
    assert deg(stabilise_frame(cam_img, r_wc)[0, 0], world_img[0, 0]) < 1.0


def test_indoor_lamps_and_no_light():
    a = lonlat_to_bearing(-1.0, 0.9)
    b = lonlat_to_bearing(1.5, 0.6)
    img, _ = sky_map(suns=[(a, np.deg2rad(3), [300.0] * 3), (b, np.deg2rad(3), [200.0] * 3)])
    lights = estimate_key_light(img, max_lights=3)
    assert len(lights) == 2
    assert deg(lights[0].direction, a) < 0.5 and deg(lights[1].direction, b) < 0.5
    assert lights[1].kind == "lamp"
    overcast, _ = sky_map()
    assert estimate_key_light(overcast) == []
    assert estimate_key_light(to_ldr(overcast, 0.5)) == []
    # an overexposed LDR sky is one huge clipped region, not a light
    assert estimate_key_light(to_ldr(overcast, 4.0)) == []


@pytest.mark.parametrize("img,msg", [
    (np.zeros((64, 128, 3), np.uint8), "black"),
    (np.full((64, 128, 3), 255, np.uint8), "white"),
    (np.full((64, 128, 3), 120, np.uint8), "flat colour"),
    (np.zeros((64, 128, 3), np.float32), "black"),
    (np.full((64, 128, 3), 2.0, np.float32), "flat colour"),
    (np.full((64, 128, 3), np.nan, np.float32), "NaN"),
])
def test_bad_images_give_a_clear_message(img, msg):
    with pytest.raises(InputError, match=msg):
        estimate_key_light(img)


def test_user_light_validation():
    lt = Light.from_dict({"direction": [0, 2, 0], "intensity": 5})
    np.testing.assert_allclose(lt.direction, [0, 1, 0])
    assert lt.source == "user"
    d = lt.to_dict()
    json.dumps(d, allow_nan=False)
    for bad, field in (({}, "direction"), ({"direction": [0, 0, 0]}, "direction"), ({"direction": [1, 2]}, "direction"),
                       ({"direction": [0, 1, 0], "kind": "x"}, "kind"),
                       ({"direction": [0, 1, 0], "intensity": [-1, 0, 0]}, "intensity"),
                       ({"direction": [0, 1, 0], "position": [1, None, 2]}, "position"),
                       ({"direction": [0, 1, 0], "angular_radius_deg": 90}, "angular_radius_deg")):
        with pytest.raises(InputError) as err:
            Light.from_dict(bad, "settings.lights[2]")
        assert str(err.value).startswith(f"settings.lights[2].{field}: ") and "\n" not in str(err.value)


def test_a_users_light_keeps_its_own_keys_and_flags():
    """lights.json read back: what the light stage derives is recomputed, typed flags stay typed,
    keys it does not know are written back as they were."""
    d = {"direction": [0, 0, -1], "kind": "lamp", "position": [0, 1, -2], "found_by": "hand", "lit_spot": True,
         "radiant_intensity": [4, 4, 4], "intensity_measured": True, "my_note": {"a": 1}, "elevation_deg": 45.0}
    lt = Light.from_dict(d, image_size=(512, 256))
    assert lt.found_by == "hand" and lt.lit_spot and lt.intensity_measured and lt.extra == {"my_note": {"a": 1}}
    out = lt.to_dict()
    assert out["elevation_deg"] == 0.0 and out["my_note"] == {"a": 1} and out["radiant_intensity"] == [4.0] * 3
    assert Light.from_dict(out, image_size=(512, 256)).to_dict() == out


def test_video_lamp_before_the_ceiling_spot_it_lights():
    """An LDR room: a lamp 0.6 m under the ceiling lights a soft spot there that clips white too and,
    wider than the lamp (hidden by its shade from a third of the frames), is seen from every frame.
    The lamp — the sharp-edged one — is the key light, the spot comes after it (synthetic lamp
    rooms: the spot came first before)."""
    n = 12
    centres = np.c_[np.linspace(-1.5, 1.5, n), np.full(n, 1.5), np.linspace(0.5, -0.5, n)]
    lamp, spot = np.array([0.3, 2.4, -1.6]), np.array([0.3, 3.0, -1.6])
    d = pixel_grid_bearings(512, 256)
    frames = []
    for k, c in enumerate(centres):
        img = np.full((256, 512, 3), 0.25)
        theta = np.degrees(angular_distance(d, (spot - c)[None, None, :] / np.linalg.norm(spot - c)))
        img += (1.2 / (1 + (theta / 6.0) ** 2))[..., None]                   # lit plaster, fading out
        if k % 3:
            to_lamp = (lamp - c) / np.linalg.norm(lamp - c)
            img[(d @ to_lamp) > np.cos(np.deg2rad(2.0))] = 40.0              # the bulb: a sharp disc
        frames.append(to_ldr(img.astype(np.float32)))
    lights = estimate_key_light_video(frames, np.repeat(np.eye(3)[None], n, 0), centres, max_lights=2)
    assert [lt.kind for lt in lights] == ["lamp", "lamp"]
    assert np.linalg.norm(lights[0].position - lamp) < 0.1 and lights[0].frames < n
    assert np.linalg.norm(lights[1].position - spot) < 0.15 and lights[1].lit_spot
    assert lights[0].rim_level < lights[1].rim_level
    assert np.linalg.norm(estimate_key_light_video(frames, np.repeat(np.eye(3)[None], n, 0),
                                                   centres)[0].position - lamp) < 0.1


def test_image_lamp_before_the_ceiling_spot_it_lights():
    """The same room in one photo: the bulb, smaller than the lit spot beside it, is reported first
    (`panocomp sun` named the spot, 7.9° off the lamp, on a synthetic lamp room)."""
    c = np.array([0.0, 1.5, 0.0])
    lamp, spot = np.array([0.3, 2.4, -1.6]), np.array([0.3, 3.0, -1.6])
    d = pixel_grid_bearings(512, 256)
    img = np.full((256, 512, 3), 0.25)
    theta = np.degrees(angular_distance(d, (spot - c)[None, None, :] / np.linalg.norm(spot - c)))
    img += (1.2 / (1 + (theta / 6.0) ** 2))[..., None]
    to_lamp = (lamp - c) / np.linalg.norm(lamp - c)
    img[(d @ to_lamp) > np.cos(np.deg2rad(2.0))] = 40.0
    lights = estimate_key_light(to_ldr(img.astype(np.float32)))
    assert len(lights) == 1 and np.degrees(angular_distance(lights[0].direction, to_lamp)) < 1.0
    both = estimate_key_light(to_ldr(img.astype(np.float32)), max_lights=2)
    assert both[1].lit_spot and both[0].rim_level < both[1].rim_level


def test_video_median_and_lamp_parallax():
    """A lamp at P seen from a moving camera: its direction moves → kind lamp, triangulated."""
    rng = np.random.default_rng(0)
    n = 12
    centres = np.c_[np.linspace(-1.5, 1.5, n), np.full(n, 1.5), np.zeros(n)]
    lamp = np.array([0.3, 2.8, -1.2])
    rots = np.stack([rotation_from_rotvec(rng.normal(size=3) * 0.4) for _ in range(n)])
    frames = []
    for c, r in zip(centres, rots):
        d = lamp - c
        world, _ = sky_map(256, 128, suns=[(d, np.deg2rad(4), [400.0] * 3)], ss=2)
        frames.append(rotate_equirect(world, r))
    lights = estimate_key_light_video(frames, rots, centres)
    assert len(lights) == 1 and lights[0].kind == "lamp"
    assert np.linalg.norm(lights[0].position - lamp) < 0.15
    # the same frames with a sun (fixed direction): kind sun, median direction
    sd = lonlat_to_bearing(0.5, 0.6)
    world, _ = sky_map(256, 128, suns=[(sd, np.deg2rad(1), [4000.0] * 3)], ss=2)
    sun = estimate_key_light_video([rotate_equirect(world, r) for r in rots], rots, centres)
    assert sun[0].kind == "sun" and deg(sun[0].direction, sd) < 0.5 and sun[0].frames == n
    np.testing.assert_allclose(median_direction(np.array([[0, 1, 0], [0, 1, 0], [1, 0, 0.]])), [0, 1, 0],
                               atol=1e-6)


# ---------------------------------------------------------------------------------------------
# real maps (skipped when ../shared/assets is absent)


def _real(name):
    if HDR_DIR is None or not (HDR_DIR / name).is_file():
        pytest.skip(f"{name} not present in ../shared/assets/hdr")
    from panocomp.engine.io import read_hdr_image

    return read_hdr_image(HDR_DIR / name)


@pytest.mark.shared
@pytest.mark.parametrize("name,pixel", [
    ("sky.hdr", (609.5, 119.5)),                  # clear sun disc (2 pixels above half max)
    ("immenstadter_horn_1k.hdr", (614.5, 155.5)),  # sun through thin cloud
])
def test_sun_on_real_maps(name, pixel):
    img = _real(name)
    lt = estimate_key_light(img)[0]
    h, w = img.shape[:2]
    truth = pixel_to_bearing(*pixel, w, h)
    err = deg(lt.direction, truth)
    print(f"{name}: {err:.2f}° from the sun pixel {pixel}")
    assert err < 1.0 and lt.kind == "sun"


@pytest.mark.shared
def test_dawn_glow_on_real_map():
    """kiara_1_dawn: the sun is just below the horizon; the light is the glow above it."""
    img = _real("kiara_1_dawn_1k.hdr")
    h, w = img.shape[:2]
    y = img @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    upper = np.zeros_like(y, bool)
    upper[: h // 2 + 10] = True
    core = upper & (y > 0.5 * y[upper].max())
    wgt = (y * core * row_solid_angles(w, h)[:, None])[..., None]
    truth = (pixel_grid_bearings(w, h) * wgt).sum((0, 1))
    lt = estimate_key_light(img)[0]
    print(f"kiara dawn: {deg(lt.direction, truth):.2f}° from the glow centroid, elevation {lt.elevation_deg:.1f}°")
    assert deg(lt.direction, truth) < 3.0
    assert -1.0 < lt.elevation_deg < 10.0


# ---------------------------------------------------------------------------------------------
# the synthetic renderer: its sun in the world frame (scene.json) through the GT camera path


@pytest.fixture(scope="module")
def sunny_render(tmp_path_factory):
    if _GL_REASON is not None:
        pytest.skip(f"no headless OpenGL 3.3 context: {_GL_REASON}")
    from panocomp.engine.synth import render_synthetic

    out = tmp_path_factory.mktemp("sun") / "s29"
    # seed 29's window lets the camera see the sun from part of the jittered circle
    render_synthetic(out, path="circle_jitter", frames=30, width=256, seed=29, samples=2, env_width=128)
    return out


@gl
@pytest.mark.gl
def test_synthetic_sun_in_world_coordinates(sunny_render):
    from panocomp.engine.io import read_hdr_image

    out = sunny_render
    doc = json.loads((out / "scene.json").read_text())
    sun = np.asarray(doc["light"]["sun_direction"])
    traj = read_tum(out / "groundtruth.tum")
    envs = [read_hdr_image(p) for p in sorted((out / "env").glob("frame_*.exr"))]
    lights = estimate_key_light_video(envs, traj.rotations, traj.centres)
    assert lights and lights[0].kind == "sun" and lights[0].frames >= 3
    err_hdr = deg(lights[0].direction, sun)
    np.testing.assert_allclose(lights[0].intensity, doc["light"]["sun_irradiance"], rtol=0.15)
    # the LDR video as the pipeline sees it
    ldr = estimate_key_light_video(out / "video.mp4", traj.rotations, traj.centres)
    err_ldr = deg(ldr[0].direction, sun)
    print(f"synthetic sun: HDR env {err_hdr:.2f}°, LDR video {err_ldr:.2f}° over {ldr[0].frames} frames")
    assert err_hdr < 1.0 and err_ldr < 2.0 and ldr[0].saturated
    # the world-aligned map puts the sun's pixel where scene.json says (R_wcᵀ resampling)
    k = lights[0].frame_indices[0]
    world = stabilise_frame(envs[k], traj.rotations[k])
    j, i = np.unravel_index(np.argmax(world.sum(-1)), world.shape[:2])
    assert deg(pixel_to_bearing(i + 0.5, j + 0.5, 128, 64), sun) < 3.0


# ---------------------------------------------------------------------------------------------
# the CLI


def _panocomp(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "panocomp.app", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=120)


def test_cli_sun(tmp_path):
    import cv2

    from panocomp.engine.io import write_exr

    sd = lonlat_to_bearing(1.2, 0.5)
    img, _ = sky_map(suns=[(sd, np.deg2rad(1.0), [5000.0] * 3)])
    write_exr(tmp_path / "m.exr", img, half=False)
    r = _panocomp("sun", tmp_path / "m.exr", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    lt = doc["lights"][0]
    assert deg(lt["direction"], sd) < 0.3
    u, v = bearing_to_pixel(sd, 512, 256)
    assert abs(lt["pixel"][0] - u) < 1.0 and abs(lt["pixel"][1] - v) < 1.0
    r = _panocomp("sun", tmp_path / "m.exr")
    assert r.returncode == 0 and "direction" in r.stdout and "pixel (u, v)" in r.stdout
    cv2.imwrite(str(tmp_path / "black.png"), np.zeros((64, 128, 3), np.uint8))
    r = _panocomp("sun", tmp_path / "black.png")
    assert r.returncode == 2 and "all black" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _panocomp("itm", tmp_path / "m.exr", tmp_path / "o.exr")
    assert r.returncode == 2 and "already HDR" in r.stderr
    cv2.imwrite(str(tmp_path / "flat.png"), np.full((64, 128, 3), 77, np.uint8))
    r = _panocomp("sun", tmp_path / "flat.png")
    assert r.returncode == 2 and "flat colour" in r.stderr and "flat.png" in r.stderr
    wide = np.zeros((40, 200, 3), np.uint8)
    wide[5:8, 50:53] = 255
    wide[20:] = 60
    cv2.imwrite(str(tmp_path / "wide.png"), wide)
    r = _panocomp("itm", tmp_path / "wide.png", tmp_path / "wide.exr")
    assert r.returncode == 0 and "not 2:1" in r.stdout and (tmp_path / "wide.exr").is_file()
    r = _panocomp("sun", tmp_path / "wide.png")
    assert r.returncode == 0 and "not 2:1" in r.stderr


def test_grey_16_bit_and_rgba_images_are_read_as_rgb(tmp_path):
    """`panocomp sun` crashed on a single-channel PNG ("not enough values to unpack")."""
    import cv2

    from panocomp.engine.io import read_image

    grey = np.tile(np.arange(64, dtype=np.uint8)[None] * 4, (32, 1))
    for name, data in [("grey.png", grey), ("grey16.png", grey.astype(np.uint16) * 257)]:
        cv2.imwrite(str(tmp_path / name), data)
        img = read_image(tmp_path / name)
        assert img.shape == (32, 64, 3) and img.dtype == np.uint8
        assert np.array_equal(img[..., 0], grey) and np.array_equal(img[..., 2], grey)
    rgba = np.dstack([np.zeros_like(grey), grey, np.full_like(grey, 200), np.full_like(grey, 255)])  # BGRA
    cv2.imwrite(str(tmp_path / "rgba.png"), rgba)
    img = read_image(tmp_path / "rgba.png")
    assert np.array_equal(img[..., 0], np.full_like(grey, 200)) and np.array_equal(img[..., 2], np.zeros_like(grey))


def test_energy_around_a_light_measures_its_disc():
    """A recovered map may hold a small sun's energy without a peak to detect: the light stage then
    measures it over the disc the LDR blob gave (lighting.light_intensity.measure_intensities)."""
    from panocomp.lighting.key_light import energy_around

    sd = lonlat_to_bearing(0.7, 0.6)
    rad = np.deg2rad(0.8)
    img, exact = sky_map(suns=[(sd, rad, [400.0, 300.0, 200.0])])
    e = energy_around(img, sd, rad)
    # minus the sky the disc covers (≈ 1.2 × its solid angle)
    np.testing.assert_allclose(e, np.asarray(exact[0]) - 1.2 * np.pi * rad ** 2, rtol=0.05)
    far = lonlat_to_bearing(-2.0, 0.3)
    assert float(energy_around(img, far, rad).max()) < 1e-3 * float(e.max())


def test_video_light_seen_in_one_frame_is_not_a_light():

    sd = lonlat_to_bearing(0.4, 0.7)
    sunny = to_ldr(sky_map(w=256, h=128, suns=[(sd, np.deg2rad(1.5), [3000.0] * 3)])[0], 0.5)
    plain = to_ldr(sky_map(w=256, h=128)[0], 0.5)
    rots = np.repeat(np.eye(3)[None], 20, axis=0)
    assert estimate_key_light_video([sunny] + [plain] * 19, rots) == []       # a flash in frame 0
    found = estimate_key_light_video([sunny] * 3 + [plain] * 17, rots)        # a glimpse: 3 frames
    assert len(found) == 1 and found[0].frames == 3 and deg(found[0].direction, sd) < 1.0


def test_one_ldr_image_calls_its_light_a_sun_only_under_a_blue_sky():
    sd = lonlat_to_bearing(0.4, 0.7)
    img, _ = sky_map(suns=[(sd, np.deg2rad(1.0), [3000.0] * 3)])
    [sun] = estimate_key_light(to_ldr(img, 0.5))
    grey = np.repeat(img.mean(axis=-1, keepdims=True), 3, axis=-1)       # a room: no blue above
    [lamp] = estimate_key_light(to_ldr(grey, 0.5))
    assert sun.kind == "sun" and lamp.kind == "lamp" and deg(lamp.direction, sd) < 1.0
