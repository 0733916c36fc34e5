"""Compositing a project's frame: probes and key lights read from the light entry without counting a
light twice, probes cross-faded without a jump, the camera response, and ``panocomp render``
putting an object where the camera sees it and leaving every other pixel of the frame as it was."""
import json

import numpy as np
import pytest

from gl_skip import gl
from scene_inputs import CAMERA_HEIGHT, camera_path, make_project, write_box_gltf, write_entries

from panocomp.engine.geometry import bearing_to_pixel
from panocomp.engine.project import save_project
from panocomp.engine.render import Probe, ProbeSet, composite_over, decode_footage, encode_like_footage
from panocomp.lighting.sh import irradiance_sh9, project_sh9


def test_footage_codes_round_trip_and_no_objects_leave_the_frame_as_it_is():
    codes = np.arange(256, dtype=np.uint8)
    assert np.array_equal(encode_like_footage(decode_footage(codes)), codes)
    frame = np.random.default_rng(1).integers(0, 256, (16, 32, 3), dtype=np.uint8)
    assert np.array_equal(composite_over(np.zeros((16, 32, 4), np.float32), frame), frame)
    half = np.zeros((16, 32, 4), np.float32)
    half[..., 3] = 0.5                       # half coverage of black: half the light of the frame
    out = composite_over(half, frame)
    assert np.allclose(decode_footage(out), 0.5 * decode_footage(frame), atol=0.01)


def test_probes_cross_fade_without_a_jump():
    probes = [Probe(np.array([x, 0.0, 0.0]), np.zeros((9, 3)), (np.zeros((4, 8, 3), np.float32),), np.zeros(1))
              for x in (0.0, 2.0, 5.0)]
    ps = ProbeSet(probes, blend_distance=0.5)
    xs = np.linspace(-1.0, 6.0, 2801)

    def weight_of(k, x):
        return dict(ps.weights([x, 0.3, 0.0])).get(k, 0.0)

    for k in range(3):
        w = np.array([weight_of(k, x) for x in xs])
        assert np.max(np.abs(np.diff(w))) < 0.01            # 2.5 mm steps: no jump anywhere
    assert weight_of(0, 0.2) == 1.0 and weight_of(1, 2.0) == 1.0   # the nearest alone away from a bisector
    assert abs(weight_of(0, 1.0) - 0.5) < 1e-9                      # equal on the bisector


def test_a_key_light_is_taken_out_of_the_probe_irradiance_once():
    from panocomp.lighting.sh import without_light

    rng = np.random.default_rng(3)
    env = np.full((32, 64, 3), 0.2, np.float32) + 0.05 * rng.random((32, 64, 3), np.float32)
    sun_dir, sun_e = np.array([0.3, 0.8, -0.52]), np.array([2.0, 1.8, 1.5])
    from panocomp.lighting.sh import sh_basis
    with_sun = project_sh9(env) + sun_e[None, :] * sh_basis(sun_dir / np.linalg.norm(sun_dir))[:, None]
    assert np.allclose(without_light(with_sun, sun_dir, sun_e), project_sh9(env), atol=1e-9)
    # a light brighter than what the probe holds: taken out only as far as irradiance stays ≥ 0
    rest = without_light(project_sh9(env), sun_dir, 50 * sun_e)
    dirs = rng.normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    assert irradiance_sh9(rest, dirs).min() > -1e-6


def write_shot(project, probe_radiance=0.4, lights=(), blob=None):
    """Track and light entries for the project's current key: the scene_inputs camera path, a floor at
    y = 0, one uniform probe (``blob``: (mask, radiance) of a brighter patch in its map), ``lights``
    (lights.json entries)."""
    from panocomp.lighting.prefilter import prefilter_ggx

    def probes_and_lights(folder):
        (folder / "probes").mkdir()
        env = np.full((32, 64, 3), probe_radiance, np.float32)
        if blob is not None:
            env[blob[0]] = blob[1]
        chain = prefilter_ggx(env, levels=3, base_width=32)
        chain.save(folder / "probes" / "probe_00_ggx.npz")
        (folder / "probes" / "probes.json").write_text(json.dumps({"schema_version": 1, "itm": ["test"], "probes": [
            {"frame": 0, "position": [0.0, CAMERA_HEIGHT, 0.0], "exr": "probe_00.exr", "ggx": "probe_00_ggx.npz",
             "sh9": project_sh9(chain.mips[0]).tolist()}]}))
        (folder / "lights.json").write_text(json.dumps({"schema_version": 1, "source": "test",
                                                        "lights": list(lights)}))

    return write_entries(project, more_light_files=probes_and_lights)


def test_shot_lighting_reads_probes_and_lights(tmp_path):
    from panocomp.app.pipeline.composite import shot_lighting
    from panocomp.engine.render import DirectionalLight, PointLight

    from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles

    project = make_project(tmp_path)
    side = np.array([1.0, 0.3, 0.0]) / np.hypot(1.0, 0.3)
    blob = pixel_grid_bearings(64, 32) @ side > np.cos(np.deg2rad(8.0))      # the sun's clipped disc
    entry = write_shot(project, blob=(blob, 3.0), lights=[
        {"kind": "sun", "direction": side.tolist(), "intensity": [40.0, 40.0, 40.0],    # from the floor
         "sunlit_outline": [[1.0, -1.0], [2.0, -1.0], [2.0, 1.0]]},
        {"kind": "lamp", "direction": [0.0, 1.0, 0.0], "position": [0.0, 3.5, 0.0], "intensity": [0.5, 0.5, 0.5]}])
    probes, lights = shot_lighting(entry)
    assert len(probes.probes) == 1 and probes.blend_distance == pytest.approx(0.5)
    sun, lamp = lights
    assert isinstance(sun, DirectionalLight) and np.allclose(sun.direction, side) and not sun.specular
    # the sun lights only what its floor patch casts, the patch on the floor plane, edges a floor cell wide
    assert np.allclose(sun.sunlit_outline, [[1.0, -1.0], [2.0, -1.0], [2.0, 1.0]]) and sun.sunlit_floor_y == 0.0
    assert sun.sunlit_soft == pytest.approx(0.05 * CAMERA_HEIGHT) and lamp.__class__.__name__ == "PointLight"
    # the lamp's irradiance at the probe (2 m below it) times d²
    assert isinstance(lamp, PointLight) and np.allclose(lamp.intensity, 0.5 * 4.0)
    doc = json.loads((entry / "probes" / "probes.json").read_text())
    stored = np.asarray(doc["probes"][0]["sh9"])
    # of each light, what the map holds is taken out of the SH9, no more: the sun's blob (its
    # energy above the uniform 0.4, the map the probe stores), nothing of the lamp the map lacks
    from panocomp.lighting.prefilter import GGXChain

    m = GGXChain.load(entry / "probes" / "probe_00_ggx.npz").mips[0]
    held = np.einsum("h,hwc->c", row_solid_angles(m.shape[1], m.shape[0]), np.maximum(m - 0.4, 0.0))
    assert held[0] < 0.1 * 40.0
    at_sun, before = (irradiance_sh9(sh, side) for sh in (probes.probes[0].sh9, stored))
    # a delta's order-2 SH irradiance in its own direction is 1.0625 E
    assert np.allclose(at_sun, before - 1.0625 * held, rtol=0.03)
    assert np.allclose(irradiance_sh9(probes.probes[0].sh9, -side), irradiance_sh9(stored, -side) + 0.0625 * 0.5 * held,
                       rtol=0.05)


@gl
def test_render_command_draws_the_object_where_the_camera_sees_it(tmp_path):
    from panocomp.app.cli.main import main
    from panocomp.app.pipeline.scene_edit import add_object
    from panocomp.engine.video import VideoReader

    import cv2

    project = make_project(tmp_path)
    write_shot(project, probe_radiance=0.6)
    frame = 3
    before = tmp_path / "before.png"
    assert main(["render", str(project.root), str(before), "--frame", str(frame)]) == 0
    with VideoReader(project.video_path) as reader:
        video = reader.read(frame)
    assert np.array_equal(cv2.imread(str(before))[..., ::-1], video)          # no objects: the frame itself

    model = write_box_gltf(project.root / "models" / "box.glb", lo=(-0.15, -0.15, -0.15), hi=(0.15, 0.15, 0.15))
    traj = camera_path()
    target = traj.centres[frame] + traj.rotations[frame] @ np.array([0.5, -0.3, -2.0])
    add_object(project, model, at=target)
    save_project(project)
    out = tmp_path / "after.png"
    assert main(["render", str(project.root), str(out), "--frame", str(frame)]) == 0
    img = cv2.imread(str(out))[..., ::-1]
    changed = np.any(img != video, axis=2)
    assert changed.any()
    h, w = video.shape[:2]
    ys, xs = np.nonzero(changed)
    u, v = bearing_to_pixel(traj.rotations[frame].T @ (target - traj.centres[frame]), w, h)
    assert abs(xs.mean() + 0.5 - u) < 1.5 and abs(ys.mean() + 0.5 - v) < 1.5
    assert changed.sum() < 0.05 * w * h                                        # the rest of the frame as it was

    persp = tmp_path / "view.png"
    assert main(["render", str(project.root), str(persp), "--frame", str(frame), "--perspective", "10,-5,90",
                 "--size", "64x48"]) == 0
    assert cv2.imread(str(persp)).shape == (48, 64, 3)
    assert main(["render", str(project.root), str(tmp_path / "s.png"), "--frame", str(frame), "--stabilised"]) == 0
    assert main(["render", str(project.root), str(tmp_path / "x.png"), "--frame", "999"]) == 2


@gl
def test_the_compositor_shadows_the_ground_plane_of_the_shot_away_from_its_sun(tmp_path):
    from panocomp.app.pipeline.composite import Compositor
    from panocomp.engine.geometry import pixel_grid_bearings
    from panocomp.engine.video import VideoReader

    project = make_project(tmp_path)
    sun = np.array([-1.0, 1.2, 0.0]) / np.linalg.norm([-1.0, 1.2, 0.0])
    write_shot(project, probe_radiance=0.3, lights=[{"kind": "sun", "direction": sun.tolist(),
                                                    "intensity": [1.0, 1.0, 1.0]}])
    model = write_box_gltf(project.root / "models" / "box.glb", lo=(-0.15, 0.0, -0.15), hi=(0.15, 0.3, 0.15))
    foot = np.array([0.0, 0.0, -2.0])
    from panocomp.app.pipeline.scene_edit import add_object
    add_object(project, model, at=foot + [0.0, 0.5, 0.0])           # floating 0.5 above the floor
    save_project(project)
    with VideoReader(project.video_path) as reader:
        video = np.full_like(reader.read(0), 128)        # a grey floor (the clip's is black: no shadow shows)
    with Compositor(project) as comp:
        assert comp.ground_y == 0.0
        out = comp.composite(0, video)
        covered = comp.renderer.render_equirect(comp.frame_scene(0), video.shape[1], video.shape[0])[..., 3] > 0
    h, w = video.shape[:2]
    dark = ((out.astype(int) - video.astype(int)).sum(axis=2) < -3) & ~covered
    traj = camera_path()
    d = pixel_grid_bearings(w, h) @ traj.rotations[0].T
    with np.errstate(divide="ignore", invalid="ignore"):
        pts = traj.centres[0] + (-traj.centres[0][1] / d[..., 1])[..., None] * d
    shadow = foot + [0.0, 0.65, 0.0] - sun * (0.65 / sun[1])           # the box's centre along the sun
    assert dark.sum() > 5 and np.linalg.norm(pts[dark].mean(axis=0) - shadow) < 0.15
    assert np.abs(out[~dark & ~covered].astype(int) - video[~dark & ~covered]).max() <= 3


@gl
def test_set_objects_uploads_each_model_once_and_composite_follows_edits(tmp_path, monkeypatch):
    import os

    from panocomp.app.pipeline.composite import Compositor
    from panocomp.app.pipeline.scene_edit import add_object
    from panocomp.engine.render import Renderer
    from panocomp.engine.video import VideoReader

    project = make_project(tmp_path)
    write_shot(project, probe_radiance=0.6)
    model = write_box_gltf(project.root / "models" / "box.glb", lo=(-0.15, -0.15, -0.15), hi=(0.15, 0.15, 0.15))
    traj = camera_path()
    at = traj.centres[0] + np.array([0.0, -0.3, -2.0])
    first = add_object(project, model, at=at).obj
    second = add_object(project, model, at=at + [1.0, 0.0, 0.0]).obj
    loads = []
    load = Renderer.load_asset
    monkeypatch.setattr(Renderer, "load_asset", lambda self, asset: loads.append(asset) or load(self, asset))
    with VideoReader(project.video_path) as reader:
        video = np.full_like(reader.read(0), 90)
    h, w = video.shape[:2]

    def drawn_at(comp):
        changed = np.any(comp.composite(0, video) != video, axis=2)
        ys, xs = np.nonzero(changed)
        return changed.sum(), (xs.mean() + 0.5, ys.mean() + 0.5)

    with Compositor(project) as comp:
        assert len(loads) == 1 and len(comp.objects) == 2            # one model file: one upload
        second.visible = False
        comp.set_objects(project.objects)
        assert len(comp.objects) == 1
        n_before, _ = drawn_at(comp)
        first.position = (at + [0.8, 0.0, 0.0]).tolist()              # an edit, no set_objects
        n_after, (u, v) = drawn_at(comp)
        want = bearing_to_pixel(traj.rotations[0].T @ (np.asarray(first.position) - traj.centres[0]), w, h)
        assert n_before > 0 and n_after > 0 and abs(u - want[0]) < 1.5 and abs(v - want[1]) < 1.5
        comp.set_objects([first, first, second])                      # again: nothing reloaded
        assert len(loads) == 1 and len(comp.objects) == 2
        comp.set_objects([])
        assert np.array_equal(comp.composite(0, video), video)
        st = os.stat(model)
        os.utime(model, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))   # the file changed: loaded again
        comp.set_objects([first])
        assert len(loads) == 2 and len(comp.renderer._handles) == 1
