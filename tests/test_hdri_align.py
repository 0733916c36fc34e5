"""lighting.hdri_align / hdri_probes and settings.hdri: a user's HDR panorama is turned and scaled
onto the video (rotation from edges, exposure from well-exposed pixels), refused with one clear
line when it does not match, and replaces the recovered HDR of the light stage's probes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from panocomp.engine.colour import srgb_oetf
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import (Trajectory, angular_distance, lonlat_to_bearing, pixel_grid_bearings,
                                      rotate_equirect, rotation_angle, rotation_from_rotvec, write_tum)
from synthetic_inputs import wall_texture  # noqa: E402
from panocomp.lighting.hdri_align import align_hdri, tilt_yaw_rotation

SUN = lonlat_to_bearing(0.8, 0.6)


def world_hdr(w=256, h=128, seed=2):
    """Linear HDR world: textured walls with edges, a brighter sky, a sun of radiance 400 at SUN."""
    d = pixel_grid_bearings(w, h)
    rng = np.random.default_rng(seed)
    img = 0.12 + 0.02 * wall_texture(w, h, rng) + 0.25 * np.clip(d[..., 1:2], 0, 1)
    for _ in range(5):                                   # "windows": bright step edges
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        img[d @ n > 0.93] *= 4.0
    img[d @ SUN > np.cos(np.deg2rad(3.0))] = 400.0
    return np.maximum(img, 1e-4).astype(np.float32)


def to_ldr(hdr, exposure=1.0):
    return np.round(255 * srgb_oetf(np.clip(hdr * exposure, 0, 1))).astype(np.uint8)


def test_alignment_recovers_rotation_and_exposure():
    hdri = world_hdr()
    truth = tilt_yaw_rotation(-123.0, 4.0, -3.0)
    frame = to_ldr(rotate_equirect(hdri, truth), exposure=2.5)   # frame(d) = hdri(truth · d) · 2.5
    usable = np.ones(frame.shape[:2], bool)
    usable[-20:] = False                                          # a tripod cap
    a = align_hdri(hdri, [frame], [usable])
    err = np.degrees(rotation_angle(a.rotation.T @ truth))
    assert err < 1.0, err
    assert a.scales[0] == pytest.approx(2.5, rel=0.03)
    assert a.residual < 0.3 and a.margin > 0.05
    assert a.to_dict()["residual"] == pytest.approx(1.0 - a.ncc, abs=1e-3)


def test_an_hdri_of_another_place_or_without_structure_is_refused(tmp_path):
    frame = to_ldr(world_hdr(seed=2))
    with pytest.raises(InputError, match="does not match the video") as e:
        align_hdri(world_hdr(seed=7)[:, ::-1] * 0.5 + 0.1, [frame], path=tmp_path / "other.exr")
    assert "other.exr" in str(e.value)
    # a map that only changes with latitude fits every heading equally: ambiguous, not a guess
    d = pixel_grid_bearings(256, 128)
    bands = (0.2 + 0.5 * (np.sin(6 * d[..., 1:2]) > 0)).repeat(3, axis=-1).astype(np.float32)
    with pytest.raises(InputError, match="ambiguous|does not match"):
        align_hdri(bands, [to_ldr(bands)], path="bands.hdr")


def test_read_hdri_refuses_ldr_files(tmp_path):
    import cv2

    from panocomp.lighting.hdri_probes import read_hdri

    png = tmp_path / "pano.png"
    cv2.imwrite(str(png), np.zeros((64, 128, 3), np.uint8))
    with pytest.raises(InputError, match="must be an HDR panorama"):
        read_hdri(png)
    with pytest.raises(InputError, match="not found"):
        read_hdri(tmp_path / "missing.exr")


def _project_with_hdri(tmp_path, n=6):
    """A project whose video is ``world_hdr`` seen by rotated cameras (8-bit, clipped), its SfM
    entry written from the truth, and the world's HDRI turned by 70° of yaw and 8× brighter."""
    from panocomp.app import pipeline
    from panocomp.engine.io import write_exr, write_ply
    from panocomp.engine.project import StageCache, create_project, save_project
    from panocomp.engine.video import VideoWriter

    rng = np.random.default_rng(5)
    rots = np.stack([rotation_from_rotvec(rng.normal(size=3) * 0.3) for _ in range(n)])
    centres = np.c_[np.linspace(-0.3, 0.3, n), np.full(n, 1.5), np.zeros(n)]
    world = world_hdr()
    video = tmp_path / "video.mp4"
    with VideoWriter(video, 256, 128, 10.0, crf=12) as vw:
        for r in rots:
            vw.write(to_ldr(rotate_equirect(world, r)))
    project = create_project(tmp_path / "proj", video)
    turn = tilt_yaw_rotation(70.0, 0.0, 0.0)
    write_exr(project.root / "site.exr", rotate_equirect(world, turn.T) * 8.0)   # its own heading
    project.settings.hdri = "site.exr"
    project.settings.camera_height_m = 1.5
    save_project(project)
    floor = np.c_[rng.uniform(-3, 3, 300), np.zeros(300), rng.uniform(-3, 3, 300)]
    cache = StageCache(project.cache_dir)
    with cache.write("track", pipeline.track_key(project)) as tmp:
        write_tum(tmp / "trajectory.tum", Trajectory(np.arange(n) / 10.0, rots, centres))
        write_ply(tmp / "points.ply", floor)
        (tmp / "cameras.json").write_text(json.dumps({
            "schema_version": 1, "video": str(project.video_path), "fps": 10.0, "first_frame": 0,
            "frames": n, "scale": "metric"}))
        (tmp / "report.json").write_text("{}")
        pipeline.record_track_source(cache, tmp, project.video_path)
    return project, turn


def test_light_stage_uses_the_users_hdri(tmp_path):
    from panocomp.app import pipeline
    from panocomp.engine.io import load_npz, read_hdr_image
    from panocomp.engine.project import load_project, save_project
    from panocomp.lighting.key_light import estimate_key_light

    project, turn = _project_with_hdri(tmp_path)
    res = pipeline.run_light(project)
    rep = json.loads((res.path / "report.json").read_text())
    assert rep["itm"] == ["hdri"] and rep["hdri"]["residual"] < 0.4
    # the probes are in the levelled world L · world: aligned(d) = hdri(R d) = world(Lᵀ d)
    lev = load_npz(res.path / "stabilisation.npz")["levelling"]
    assert np.degrees(rotation_angle(np.array(rep["hdri"]["rotation"]).T @ turn @ lev.T)) < 2.0
    assert rep["hdri"]["scales"][0] == pytest.approx(1 / 8, rel=0.1)
    probe = read_hdr_image(res.path / "probes" / "probe_00.exr")
    assert probe.max() > 30.0                          # the sun the 8-bit frames clipped at 1
    sun = estimate_key_light(probe)[0]
    assert np.degrees(angular_distance(sun.direction, lev @ SUN)) < 2.0
    # a new HDRI file is a new entry; a missing one is one clear line
    p = load_project(project.root)
    p.settings.hdri = "gone.hdr"
    save_project(p)
    with pytest.raises(InputError, match="HDRI not found") as e:
        pipeline.run_light(load_project(project.root))
    assert "gone.hdr" in str(e.value)


def test_panocomp_settings_hdri(tmp_path, capsys):
    from panocomp.app.cli import main
    from panocomp.engine.project import create_project, load_project

    video = tmp_path / "clip.mp4"
    video.write_bytes(b"")                                # the settings never read the video
    project = create_project(tmp_path / "proj", video)
    assert main(["settings", str(project.root), "hdri=site.exr"]) == 0
    assert load_project(project.root).settings.hdri == "site.exr"
    capsys.readouterr()
    assert main(["settings", str(project.root), "hdri=site.png"]) != 0
    err = capsys.readouterr().err
    assert "settings.hdri" in err and ".exr or .hdr" in err and err.count("\n") == 1
    assert main(["settings", str(project.root), "hdri=null"]) == 0
    assert load_project(project.root).settings.hdri is None


SHARED_HDR = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "assets" / "hdr" / "hall.hdr"


@pytest.mark.skipif(not SHARED_HDR.is_file(), reason="the shared real HDR maps are absent")
def test_a_real_map_is_found_again_in_its_own_8bit_frame():
    from panocomp.engine.io import read_hdr_image

    hdri = read_hdr_image(SHARED_HDR)
    truth = tilt_yaw_rotation(77.0, -6.0, 2.0)
    frame = to_ldr(rotate_equirect(hdri, truth, (512, 256)), exposure=0.8)
    a = align_hdri(hdri, [frame])
    assert np.degrees(rotation_angle(a.rotation.T @ truth)) < 1.0
    assert a.scales[0] == pytest.approx(0.8, rel=0.05)
