"""The light and process stages (app.pipeline) on project folders: cache layout and skipping,
levelling by the ground plane, probes and lights in the levelled world, user overrides, the
"no SfM results" message, and the CLI. SfM results are written from ground truth (the track
stage itself is sfm's, tested there); one test runs the whole chain on a synthetic render."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import (Trajectory, angular_distance, lonlat_to_bearing, pixel_grid_bearings, read_tum,
                             rotate_equirect, rotation_angle, rotation_from_rotvec, write_tum)
from panocomp.engine.io import load_npz, write_ply
from panocomp.engine.project import StageCache, create_project, load_project, save_project
from panocomp.app import pipeline
from synthetic_inputs import wall_texture  # noqa: E402
from panocomp.lighting.stabilise import levelling_rotation

ROOT = Path(__file__).resolve().parents[1]


from gl_skip import GL_REASON as _GL_REASON, gl  # noqa: E402,F401

SUN = lonlat_to_bearing(0.8, 0.6)            # world direction of the analytic sun
TILT_UP = np.array([0.12, 1.0, -0.07])       # the SfM world's idea of "up" (≈ 8° off)


def world_ldr(w=256, h=128):
    """Textured walls, a brighter sky half, a clipped sun disc of 3° at SUN (world frame)."""
    d = pixel_grid_bearings(w, h)
    img = 0.35 + 0.05 * wall_texture(w, h, 2) + 0.15 * np.clip(d[..., 1:2], 0, 1)
    img = np.clip(img, 0, 0.9)
    img[d @ SUN > np.cos(np.deg2rad(3.0))] = 1.0
    return np.round(img * 255).astype(np.uint8)


def make_case(tmp_path, n=12):
    """A project whose video is the world seen by rotated cameras along a line, plus SfM results
    in a tilted world (T maps true up to TILT_UP) with floor points at y = 0."""
    from panocomp.engine.video import VideoWriter

    rng = np.random.default_rng(5)
    rots = np.stack([rotation_from_rotvec(rng.normal(size=3) * 0.3) for _ in range(n)])
    centres = np.c_[np.linspace(-1.0, 1.0, n), np.full(n, 1.5), np.linspace(0, 0.5, n)]
    world = world_ldr()
    video = tmp_path / "video.mp4"
    with VideoWriter(video, 256, 128, 10.0, crf=12) as vw:
        for r in rots:
            vw.write(rotate_equirect(world, r))
    floor = np.c_[rng.uniform(-3, 3, 400), np.zeros(400), rng.uniform(-3, 3, 400)]
    wall = np.c_[rng.uniform(-3, 3, 150), rng.uniform(0, 2.7, 150), np.full(150, -3.0)]
    tilt = levelling_rotation(TILT_UP).T                      # y → TILT_UP, minimal
    sfm = Trajectory(np.arange(n) / 10.0, tilt @ rots, centres @ tilt.T)
    project = create_project(tmp_path / "proj", video)
    return project, sfm, np.r_[floor, wall] @ tilt.T, rots, centres


def write_track_entry(project, traj, points, scale="metric"):
    cache = StageCache(project.cache_dir)
    key = pipeline.track_key(project)
    with cache.write("track", key) as tmp:
        write_tum(tmp / "trajectory.tum", traj)
        write_ply(tmp / "points.ply", points)
        (tmp / "cameras.json").write_text(json.dumps({
            "schema_version": 1, "video": str(project.video_path), "fps": 10.0, "first_frame": 0,
            "frames": len(traj), "scale": scale}))
        (tmp / "report.json").write_text("{}")
        pipeline.record_track_source(cache, tmp, project.video_path)
    return key


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("light")
    project, sfm, points, rots, centres = make_case(tmp)
    write_track_entry(project, sfm, points)
    res = pipeline.run_light(project)
    return project, res, rots, centres


def test_light_stage_outputs_in_the_levelled_world(processed, capsys):
    project, res, rots, centres = processed
    assert not res.skipped and res.path.parent.name == "light"
    for name in ("ground.json", "stabilisation.npz", "trajectory_levelled.tum", "lights.json",
                 "report.json", "probes/probes.json", "probes/probe_00.exr", "probes/probe_00_ggx.npz"):
        assert (res.path / name).is_file(), name
    ground = json.loads((res.path / "ground.json").read_text())
    assert list(ground)[0] == "schema_version"
    assert ground["up_source"].startswith("ground plane")
    up_err = np.degrees(angular_distance(np.array(ground["up"]), TILT_UP / np.linalg.norm(TILT_UP)))
    assert up_err < 0.5
    assert ground["camera_height"] == pytest.approx(1.5, rel=0.02)
    assert ground["metres_per_unit"] == 1.0 and abs(ground["floor_y_levelled"]) < 0.02
    probes = json.loads((res.path / "probes" / "probes.json").read_text())
    assert probes["metres_per_unit"] == 1.0 and probes["metres_per_unit_source"].startswith("camera_height_m")
    assert probes["probes"][0]["position_m"] == probes["probes"][0]["position"]
    # the stabilising rotations undo the tilt: S_i = L·T·R_i ≈ R_i (true world)
    stab = load_npz(res.path / "stabilisation.npz")
    assert stab["rotations"].shape == (12, 3, 3)
    worst = max(np.degrees(rotation_angle(s @ r.T)) for s, r in zip(stab["rotations"], rots))
    assert worst < 0.5
    # the viewport samples the raw frame along sampling_rotation · (world direction): the sun's
    # world direction lands where the true camera saw it
    seen = np.einsum("nij,j->ni", stab["sampling_rotations"], SUN)
    truth = np.einsum("nji,j->ni", rots, SUN)
    assert max(np.degrees(angular_distance(a, b)) for a, b in zip(seen, truth)) < 0.5
    lev_traj = read_tum(res.path / "trajectory_levelled.tum")
    np.testing.assert_allclose(lev_traj.centres, centres, atol=0.05)
    # the sun of the video, in the levelled world
    lights = json.loads((res.path / "lights.json").read_text())
    assert lights["source"] == "estimated" and len(lights["lights"]) == 1
    sun_err = np.degrees(angular_distance(np.array(lights["lights"][0]["direction"]), SUN))
    print(f"light stage: up {up_err:.2f}° off, sun {sun_err:.2f}° off")
    assert sun_err < 2.0 and lights["lights"][0]["kind"] == "sun"
    # probes: positions in the levelled world, default count from the path length (≈ 2.1 m)
    probes = json.loads((res.path / "probes" / "probes.json").read_text())
    assert len(probes["probes"]) == 2
    for pr in probes["probes"]:
        np.testing.assert_allclose(pr["position"], centres[pr["frame"]], atol=0.05)
    rep = json.loads((res.path / "report.json").read_text())
    assert rep["probes"] == 2 and rep["lights"] == 1
    for path in res.path.rglob("*.json"):
        json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{path}: {c}"))
    from panocomp.app.cli.lighting import print_light_summary

    capsys.readouterr()
    print_light_summary(res)            # what `panocomp light` prints: direction and intensity
    out = capsys.readouterr().out
    assert "sun: direction" in out and "intensity (RGB)" in out


@pytest.fixture
def processed_copy(processed, tmp_path):
    """A copy of the processed project (its video and cache too) that a test may change."""
    project = processed[0]
    shutil.copytree(project.root.parent, tmp_path / "case")
    copy = load_project(tmp_path / "case" / project.root.name)
    return copy, pipeline.run_light(copy)


def test_light_stage_is_cached_and_rekeyed_by_settings(processed_copy):
    project, res = processed_copy
    again = pipeline.run_light(project)
    assert again.skipped and again.key == res.key
    project.settings.probe_segments = 1
    save_project(project)
    one = pipeline.run_light(load_project(project.root))
    assert not one.skipped and one.key != res.key
    assert len(json.loads((one.path / "probes" / "probes.json").read_text())["probes"]) == 1
    # the stabilisation the CLI uses comes from the light entry
    rots = pipeline.stabilisation_for_project(load_project(project.root))
    np.testing.assert_allclose(rots, load_npz(one.path / "stabilisation.npz")["rotations"])


def test_user_light_skips_estimation_and_bad_ground_selection(processed_copy):
    project, _ = processed_copy
    p = load_project(project.root)
    p.settings.lights = [{"direction": [0, 1, 1], "intensity": 10.0}]
    save_project(p)
    res = pipeline.run_light(load_project(project.root))
    lights = json.loads((res.path / "lights.json").read_text())
    assert lights["source"] == "user"
    np.testing.assert_allclose(lights["lights"][0]["direction"], np.array([0, 1, 1]) / np.sqrt(2))
    u, v = lights["lights"][0]["pixel"]          # in a stabilised frame of the video's size
    w, h = lights["lights"][0]["image_size"]
    assert (min(u, w - u), v) == pytest.approx((0.0, h / 4))   # +z is behind the camera: the seam
    # only the lights changed: the probes (and their inverse tone mapping) are reused, not rebuilt
    rep = json.loads((res.path / "report.json").read_text())
    src = pipeline.project_cache(p).entry_path(pipeline.LIGHT_STAGE, rep["probes_reused_from"])
    assert rep["probes_reused_from"] != res.key and (src / "report.json").is_file()
    for f in (src / "probes").iterdir():
        assert (res.path / "probes" / f.name).read_bytes() == f.read_bytes()
    p.settings.lights = [{"direction": [0, 1, 1], "position": [0, "x", 1]}]
    save_project(p)
    with pytest.raises(InputError, match=r"project\.json: settings\.lights\[0\]\.position: "):
        pipeline.run_light(load_project(project.root))
    p.settings.lights = None
    p.settings.ground_selection = [3, 4]
    save_project(p)
    with pytest.raises(InputError, match="at least 3"):
        pipeline.run_light(load_project(project.root))


def test_light_without_sfm_results_says_run_process(tmp_path):
    project, *_ = make_case(tmp_path, n=4)
    with pytest.raises(InputError, match="panocomp process"):
        pipeline.run_light(project)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "panocomp.app", "light", str(project.root)], capture_output=True,
                       text=True, env=env, timeout=120)
    assert r.returncode == 2 and "panocomp process" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (project.cache_dir / "light").exists() or not any((project.cache_dir / "light").iterdir())


def test_process_runs_track_then_light_and_skips_unchanged(tmp_path, monkeypatch):
    import panocomp.sfm.pipeline as sfm_pipeline

    project, sfm_traj, points, _, _ = make_case(tmp_path, n=8)
    calls = []

    class _Rec:
        report = {"registered_frames": 8, "points": len(points)}

    def fake_track(video, out_dir, options=None, progress=None):
        calls.append(Path(video))
        out = Path(out_dir)
        write_tum(out / "trajectory.tum", sfm_traj)
        write_ply(out / "points.ply", points)
        (out / "cameras.json").write_text(json.dumps({"video": str(video), "fps": 10.0, "first_frame": 0,
                                                      "frames": 8, "scale": "first_baseline"}))
        return _Rec()

    monkeypatch.setattr(sfm_pipeline, "track_video", fake_track)
    first = pipeline.run_process(project)
    assert [r.stage for r in first] == ["track", "light"] and not any(r.skipped for r in first)
    assert first[0].path == project.cache_dir / "track" / first[0].key
    assert first[0].key == pipeline.track_key(project)
    second = pipeline.run_process(load_project(project.root))
    assert all(r.skipped for r in second) and len(calls) == 1
    assert [r.key for r in second] == [r.key for r in first]
    ground = json.loads((first[1].path / "ground.json").read_text())
    assert ground["metres_per_unit"] is None                   # unknown scale, no camera height
    # a camera height is a tracking option (metric SfM) too: both stages run again
    p = load_project(project.root)
    p.settings.camera_height_m = 1.5
    save_project(p)
    third = pipeline.run_process(load_project(project.root))
    assert not any(r.skipped for r in third) and len(calls) == 2
    g3 = json.loads((third[1].path / "ground.json").read_text())
    assert g3["metres_per_unit"] == pytest.approx(1.0, rel=0.02)


def test_a_barely_moving_camera_without_a_floor_gets_one_probe(tmp_path):
    """No floor in the points (so no camera height) and SfM units of a centimetre: probes are spaced
    as if the points were a room's 3 m away, so 8 cm of motion is one probe, not one per unit."""
    project, sfm_traj, points, _, _ = make_case(tmp_path, n=6)
    c0 = sfm_traj.centres[:1]
    slow = Trajectory(sfm_traj.timestamps, sfm_traj.rotations, 100.0 * (c0 + 0.04 * (sfm_traj.centres - c0)))
    write_track_entry(project, slow, 100.0 * points[400:], scale="first_baseline")    # the wall only
    res = pipeline.run_light(project)
    assert res.summary["probes"] == 1
    assert any("points are about 3 m away" in w for w in res.summary["warnings"])


def test_light_never_uses_the_tracking_of_a_video_that_has_changed(tmp_path):
    """A track entry made with other settings serves the light stage only while the video's
    content is the one it was tracked from; after the file is replaced, "run process" again."""
    from panocomp.engine.video import VideoWriter

    project, sfm_traj, points, _, _ = make_case(tmp_path, n=6)
    write_track_entry(project, sfm_traj, points)
    project.settings.working_width = 128                 # another track key, the same video
    key, _ = pipeline.find_track_result(project)
    assert key != pipeline.track_key(project)
    with VideoWriter(project.video_path, 256, 128, 10.0, crf=12) as vw:   # the user replaces the file
        for k in range(6):
            vw.write(np.full((128, 256, 3), 40 * k, np.uint8))
    with pytest.raises(InputError, match="no SfM results"):
        pipeline.find_track_result(project)


# ---------------------------------------------------------------------------------------------
# the whole chain on a synthetic render (sun through a window, ground-truth SfM)


def light_stage_on_synthetic_room(tmp_path, seed: int, light: str = "sun", width: int = 256):
    """A 30-frame ``panocomp synth`` room with SfM results from its ground truth (so the levelled
    world is the scene's, in metres), through the light stage: (scene.json, trajectory, result);
    the project is ``tmp_path / "proj"``."""
    from panocomp.engine.io import read_ply
    from panocomp.engine.synth import render_synthetic

    out = tmp_path / f"{light}{seed}"
    render_synthetic(out, path="circle_jitter", frames=30, width=width, seed=seed, light=light,
                     samples=2, env_width=64)
    project = create_project(tmp_path / "proj", out / "video.mp4")
    traj = read_tum(out / "groundtruth.tum")
    pts, _ = read_ply(out / "points.ply")
    write_track_entry(project, traj, pts)
    return json.loads((out / "scene.json").read_text()), traj, pipeline.run_light(project)


@gl
@pytest.mark.gl
def test_light_stage_on_a_synthetic_sunny_room(tmp_path):
    doc, traj, res = light_stage_on_synthetic_room(tmp_path, 29)
    ground = json.loads((res.path / "ground.json").read_text())
    lights = json.loads((res.path / "lights.json").read_text())["lights"]
    up_err = np.degrees(angular_distance(np.array(ground["up"]), [0, 1, 0]))
    sun_err = np.degrees(angular_distance(np.array(lights[0]["direction"]), doc["light"]["sun_direction"]))
    height_err = abs(ground["camera_height"] - doc["camera_height"])
    rep = json.loads((res.path / "report.json").read_text())
    print(f"synthetic room: up {up_err:.2f}°, sun {sun_err:.2f}° ({lights[0]['frames']} frames), "
          f"camera height {ground['camera_height']:.3f} m (true {doc['camera_height']:.3f}), "
          f"probes {rep['probes']} in {rep['timings_s']['probes_s']:.2f} s, light stage {rep['timings_s']['total_s']:.2f} s")
    assert up_err < 0.5 and height_err < 0.05
    assert sun_err < 5.0 and lights[0]["kind"] == "sun"


def test_a_lamps_intensity_is_read_along_each_probes_own_ray(tmp_path):
    """Probes 2 m apart see a lamp 1.5 m above the first one in directions 50° apart: each probe's
    map is searched along its own ray to the triangulated lamp, not along one mean direction."""
    from panocomp.engine.io import write_exr
    from panocomp.engine.geometry import row_solid_angles
    from panocomp.lighting.light import Light
    from panocomp.lighting.light_intensity import measure_intensities

    lamp = np.array([0.0, 1.5, 0.0])
    probes, w, h = [], 512, 256
    d_all = pixel_grid_bearings(w, h)
    omega = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    for k, c in enumerate([np.zeros(3), np.array([2.0, 0.0, 0.0])]):
        ray = (lamp - c) / np.linalg.norm(lamp - c)
        disc = np.degrees(np.arccos(np.clip(d_all @ ray, -1, 1))) < 1.5
        img = np.full((h, w, 3), 0.2, np.float32)
        img[disc] = 400.0
        write_exr(tmp_path / f"p{k}.exr", img, half=False)
        probes.append({"exr": f"p{k}.exr", "position": c.tolist()})
    truth = float((omega[disc] * (400.0 - 0.2)).sum())
    mean_dir = (lamp - np.array([1.0, 0.0, 0.0])) / np.linalg.norm(lamp - np.array([1.0, 0.0, 0.0]))
    lt = Light(kind="lamp", direction=mean_dir, pixel=(0.0, 0.0), intensity=np.full(3, 0.001),
               angular_radius=np.deg2rad(1.5), solid_angle=2e-3, peak=1.0, background=0.2,
               saturated=True, position=lamp, frame="world")
    measure_intensities([lt], tmp_path, {"probes": probes, "itm": ["lighting.itm:blend"]})
    assert lt.intensity_source.endswith("2 probe(s)")
    np.testing.assert_allclose(lt.intensity, truth, rtol=0.1)


@gl
@pytest.mark.gl
def test_light_stage_measures_a_lamp_by_the_floor_it_lights(tmp_path):
    """A synthetic lamp room: the lamp is triangulated and its intensity read from the floor's falloff (the
    inverse tone mapped probes alone hold about 1 % of it: bench/results/lamp_intensity.md). The falloff
    gives I / E_amb; E_amb is the probes' upward irradiance, which under the generator's tone-curve
    shoulder holds about 0.4 of the room's true indirect light (bench/results/plane_match.md, issue 17),
    so the intensity comes out at 0.41 of the renderer's: checked within 0.35–2. Told the camera's
    curve (settings.camera_response), it is within 0.6–1.6."""
    doc, traj, res = light_stage_on_synthetic_room(tmp_path, 11, "lamp")
    lamp = np.array(doc["light"]["lamp_position"])

    def measured(entry, scale):
        lt = json.loads((entry / "lights.json").read_text())["lights"][0]
        probes = json.loads((entry / "probes" / "probes.json").read_text())["probes"]
        truth = scale * doc["tone"]["exposure"] * np.array(doc["light"]["lamp_intensity"])
        at_probes = np.median([truth / np.sum((lamp - traj.centres[p["frame"]]) ** 2) for p in probes], axis=0)
        assert lt["kind"] == "lamp" and np.linalg.norm(np.array(lt["position"]) - lamp) < 0.1
        assert lt["intensity_source"].startswith("the falloff of its light on the floor")
        return float(np.mean(lt["intensity"]) / np.mean(at_probes)), float(np.mean(lt["radiant_intensity"]) / np.mean(truth))

    ratio, radiant = measured(res.path, 1.0)
    # the camera's curve told (its clip is white = 16 times sRGB's, engine.camera_response shoulder:W)
    project = load_project(tmp_path / "proj")
    project.settings.camera_response = f"shoulder:{doc['tone']['white']:g}"
    save_project(project)
    known_ratio, known = measured(pipeline.run_light(load_project(tmp_path / "proj")).path, 1.0 / doc["tone"]["white"])
    print(f"lamp room: estimated / true: irradiance at the probes {ratio:.2f}, radiant intensity {radiant:.2f}; "
          f"with the camera's curve known {known_ratio:.2f}, {known:.2f}")
    assert 0.35 < ratio < 2.0 and 0.35 < radiant < 2.0
    assert 0.6 < known_ratio < 1.6 and 0.6 < known < 1.6


@gl
@pytest.mark.gl
def test_light_stage_finds_the_sun_through_a_window_by_its_patch(tmp_path):
    """A synthetic sun room whose camera never stands in the sun's beam: no frame shows the sun, but the sunlit patch on the floor and the window behind it give its
    direction (bench/results/sun_rooms.md)."""
    doc, _, res = light_stage_on_synthetic_room(tmp_path, 22, "sun", width=384)
    lights = json.loads((res.path / "lights.json").read_text())["lights"]
    rep = json.loads((res.path / "report.json").read_text())
    assert lights and lights[0]["kind"] == "sun"
    assert lights[0]["found_by"] == "the patch of floor it lights through a window"
    err = np.degrees(angular_distance(np.array(lights[0]["direction"]), doc["light"]["sun_direction"]))
    print(f"sun room: sun from its floor patch {err:.2f}° off; {rep['warnings']}")
    assert err < 5.0
    assert any("sunlit patch" in w for w in rep["warnings"])
