"""The scene over time (engine.scene) and editing it (app.pipeline.scene_edit): keyframe
interpolation per channel, the T·R·S order, the user's yaw/pitch/roll, and objects added at a
point, on the ground in front of the camera or under a pixel's ray, keyed and removed, in metres."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from panocomp.engine.errors import InputError, UsageError
from panocomp.engine.geometry import angular_distance, bearing_to_pixel, quat_to_matrix
from panocomp.engine.project import Keyframe, SceneObject, load_project, save_project
from panocomp.engine.scene import (asset_path, channel_at, object_transform, quat_from_yaw_pitch_roll,
                                   yaw_pitch_roll)
from panocomp.app.pipeline import scene_edit

from scene_inputs import CAMERA_HEIGHT, FPS, SIZE, camera_path, make_project, write_box_gltf, write_entries

finite = st.floats(-100, 100, allow_nan=False)
vec3 = st.lists(finite, min_size=3, max_size=3)
scale3 = st.lists(st.floats(0.01, 10), min_size=3, max_size=3)
quat = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)
times = st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=6, unique=True).map(sorted)


def rot_close(a, b, tol=1e-9):
    """Quaternions of one rotation (either sign)."""
    return min(np.abs(np.asarray(a) - b).max(), np.abs(np.asarray(a) + b).max()) < tol


def keyed(ts, draw_values):
    return SceneObject(id="o", asset="m.glb", keyframes=[Keyframe(time=t, **draw_values(i)) for i, t in enumerate(ts)])


# --------------------------------------------------------------------------------------------
# object_transform


@given(vec3, quat, scale3, finite)
def test_without_keyframes_the_object_stands_still(p, q, s, t):
    obj = SceneObject(id="o", asset="m.glb", position=p, rotation=q, scale=s)
    m = object_transform(obj, t)
    np.testing.assert_allclose(m, object_transform(obj, 0.0))
    np.testing.assert_allclose(m[:3, 3], p)


@given(vec3, quat, scale3)
def test_the_matrix_is_translation_rotation_scale(p, q, s):
    """T · R · S built by hand: a model point is scaled, then rotated, then moved."""
    obj = SceneObject(id="o", asset="m.glb", position=p, rotation=q, scale=s)
    t, r, sc = np.eye(4), np.eye(4), np.diag(list(s) + [1.0])
    t[:3, 3] = p
    r[:3, :3] = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(object_transform(obj, 3.0), t @ r @ sc, atol=1e-9)
    x = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(object_transform(obj, 0)[:3] @ np.r_[x, 1.0],
                               Rotation.from_quat(q).apply(x * s) + p, atol=1e-9)


@given(times, st.data())
@settings(max_examples=60)
def test_held_before_the_first_and_after_the_last_key_exact_at_keys(ts, data):
    ps = [data.draw(vec3) for _ in ts]
    qs = [data.draw(quat) for _ in ts]
    ss = [data.draw(scale3) for _ in ts]
    obj = keyed(ts, lambda i: dict(position=ps[i], rotation=qs[i], scale=ss[i]))
    stored = obj.keyframes
    for t, k in ((ts[0] - 1.0, stored[0]), (ts[-1] + 1.0, stored[-1])):
        np.testing.assert_array_equal(channel_at(obj, "position", t), k.position)
        np.testing.assert_array_equal(channel_at(obj, "scale", t), k.scale)
        assert rot_close(channel_at(obj, "rotation", t), k.rotation)
    for t, k in zip(ts, stored):
        np.testing.assert_array_equal(channel_at(obj, "position", t), k.position)
        np.testing.assert_array_equal(channel_at(obj, "scale", t), k.scale)
        assert rot_close(channel_at(obj, "rotation", t), k.rotation)


@given(st.floats(0, 10), st.floats(0.1, 10), vec3, vec3, st.floats(0, 1))
def test_position_and_scale_lerp_between_keys(t0, dt, p0, p1, a):
    obj = keyed([t0, t0 + dt], lambda i: dict(position=[p0, p1][i], scale=[[1.0] * 3, [3.0] * 3][i]))
    t = t0 + a * dt
    a = (t - t0) / dt
    np.testing.assert_allclose(channel_at(obj, "position", t), (1 - a) * np.array(p0) + a * np.array(p1),
                               atol=1e-9)
    np.testing.assert_allclose(channel_at(obj, "scale", t), [1 + 2 * a] * 3, atol=1e-9)


def test_each_channel_follows_only_the_keyframes_that_key_it():
    obj = SceneObject(id="o", asset="m.glb", position=[9, 9, 9], scale=[2, 2, 2], keyframes=[
        Keyframe(time=1.0, position=[0, 0, 0]),
        Keyframe(time=2.0, rotation=quat_from_yaw_pitch_roll(np.pi / 2, 0, 0).tolist()),
        Keyframe(time=3.0, position=[4, 0, 0]),
        Keyframe(time=4.0, rotation=[0, 0, 0, 1])])
    # position interpolates 1 s → 3 s, skipping the rotation-only key at 2 s
    np.testing.assert_allclose(channel_at(obj, "position", 2.0), [2, 0, 0])
    np.testing.assert_allclose(channel_at(obj, "position", 0.0), [0, 0, 0])   # held, not the object's
    # rotation: held at the 2 s key before it, 45° halfway to the 4 s key
    yaw = lambda t: np.degrees(yaw_pitch_roll(channel_at(obj, "rotation", t))[0])
    assert yaw(0.5) == pytest.approx(90) and yaw(3.0) == pytest.approx(45) and yaw(9) == pytest.approx(0)
    # scale is keyed nowhere: the object's own
    np.testing.assert_allclose(object_transform(obj, 2.5)[:3, :3],
                               quat_to_matrix(channel_at(obj, "rotation", 2.5)) * 2.0)


@given(quat, st.floats(0.0, 3.0), st.floats(0, 1))
def test_rotation_slerps_along_the_short_arc(q0, angle, a):
    """Keys 0 → angle about an axis, the second stored with its sign flipped: the path at ``a`` is
    ``a · angle`` from the first key and never the long way round."""
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    r0 = Rotation.from_quat(q0)
    r1 = Rotation.from_rotvec(axis * angle) * r0
    obj = keyed([0.0, 1.0], lambda i: dict(rotation=[r0.as_quat(), -r1.as_quat()][i].tolist()))
    r = Rotation.from_quat(channel_at(obj, "rotation", a))
    assert (r * r0.inv()).magnitude() == pytest.approx(a * angle, abs=1e-7)
    assert (r1 * r.inv()).magnitude() == pytest.approx((1 - a) * angle, abs=1e-7)


def test_yaw_pitch_roll_axes():
    fwd = np.array([0.0, 0.0, -1.0])
    deg = np.radians
    np.testing.assert_allclose(quat_to_matrix(quat_from_yaw_pitch_roll(deg(90), 0, 0)) @ fwd, [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(quat_from_yaw_pitch_roll(0, deg(90), 0)) @ fwd, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(quat_from_yaw_pitch_roll(0, 0, deg(90))) @ [1, 0, 0], [0, -1, 0],
                               atol=1e-12)
    # yaw, then pitch in the yawed frame: forward ends up raised and turned left
    d = quat_to_matrix(quat_from_yaw_pitch_roll(deg(90), deg(30), 0)) @ fwd
    np.testing.assert_allclose(d, [-np.cos(deg(30)), np.sin(deg(30)), 0], atol=1e-12)


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_yaw_pitch_roll_round_trip(y, p, r):
    np.testing.assert_allclose(yaw_pitch_roll(quat_from_yaw_pitch_roll(y, p, r)), [y, p, r], atol=1e-9)


# --------------------------------------------------------------------------------------------
# editing a project


@pytest.fixture()
def project(tmp_path):
    return make_project(tmp_path)


@pytest.fixture()
def box(project):
    return write_box_gltf(project.root / "models" / "box.gltf")


def placed_corners(obj, lo=(-0.2, 0.3, -0.1), hi=(0.4, 0.9, 0.3), time=0.0):
    lo, hi = (np.asarray(b, np.float32).astype(np.float64) for b in (lo, hi))   # as the file stores them
    c = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return (c @ object_transform(obj, time).T)[:, :3]


def footprint(obj):
    c = placed_corners(obj)
    return np.array([(c[:, 0].min() + c[:, 0].max()) / 2, c[:, 1].min(), (c[:, 2].min() + c[:, 2].max()) / 2])


def test_on_ground_in_front_of_the_camera(project, box):
    write_entries(project)
    placed = scene_edit.add_object(project, box, on_ground=True, scale=2.0)
    assert placed.obj.asset == "models/box.gltf" and placed.obj.id == "box"
    assert asset_path(project, placed.obj) == box
    # camera 0 at (0, 1.5, 0) looks along −z: 1.5 camera heights ahead on the floor
    np.testing.assert_allclose(footprint(placed.obj), [0, 0, -scene_edit.GROUND_DISTANCE_HEIGHTS * CAMERA_HEIGHT],
                               atol=1e-9)
    np.testing.assert_allclose(placed.obj.scale, [2, 2, 2])


@pytest.mark.parametrize("frame", [0, 7])
def test_on_ground_under_a_pixel_rotated_object(project, box, frame):
    """A floor point seen by camera ``frame`` through its equirect pixel: the object, yawed and
    pitched, rests there with its lowest bounding-box corner on the floor."""
    write_entries(project)
    traj = camera_path()
    target = np.array([1.3, 0.0, 0.8])
    d_cam = traj.world_to_camera(target, frame)
    u, v = bearing_to_pixel(d_cam / np.linalg.norm(d_cam), *SIZE)
    q = quat_from_yaw_pitch_roll(0.4, 0.3, -0.2)
    placed = scene_edit.add_object(project, box, pixel=(float(u), float(v)), frame=frame, rotation=q)
    np.testing.assert_allclose(footprint(placed.obj), target, atol=1e-6)
    assert "pixel" in placed.where and f"frame {frame}" in placed.where


def test_a_pixel_above_the_horizon_is_a_clear_error(project, box):
    write_entries(project)
    with pytest.raises(InputError, match="does not meet the floor"):
        scene_edit.add_object(project, box, pixel=(SIZE[0] / 2, SIZE[1] * 0.3))
    assert project.objects == []


def test_on_ground_before_processing_says_what_to_run(project, box):
    with pytest.raises(InputError, match=r"run `panocomp process PROJECT` first"):
        scene_edit.add_object(project, box, on_ground=True)
    # no placement given and no ground yet: at the origin, said so
    placed = scene_edit.add_object(project, box)
    assert placed.obj.position == [0, 0, 0] and "process" in placed.where


def test_metres_are_converted_to_scene_units(project, box):
    write_entries(project, metres_per_unit=0.5)        # 1 scene unit = 0.5 m
    obj = scene_edit.add_object(project, box, at=[1.0, 0.0, 2.0], scale=1.5).obj
    np.testing.assert_allclose(obj.position, [2, 0, 4])
    np.testing.assert_allclose(obj.scale, [3, 3, 3])
    listing = scene_edit.scene_listing(project)
    assert listing["units"] == "metres" and listing["metres_per_unit"] == 0.5
    assert listing["objects"][0]["position"] == [1, 0, 2] and listing["objects"][0]["scale"] == [1.5] * 3
    # on the ground: the distance ahead is camera heights, whatever the scale
    obj2 = scene_edit.add_object(project, box, on_ground=True).obj
    assert footprint(obj2)[2] == pytest.approx(-scene_edit.GROUND_DISTANCE_HEIGHTS * CAMERA_HEIGHT)


def test_names_are_unique_and_errors_name_what_is_missing(project, box, tmp_path):
    assert scene_edit.add_object(project, box).obj.id == "box"
    assert scene_edit.add_object(project, box).obj.id == "box_2"
    scene_edit.add_object(project, box, name="crate")
    with pytest.raises(InputError, match="'crate' already exists"):
        scene_edit.add_object(project, box, name="crate")
    with pytest.raises(InputError, match="model not found"):
        scene_edit.add_object(project, tmp_path / "nope.glb")
    (tmp_path / "model.obj").write_text("o x\n")
    with pytest.raises(InputError, match=r"\.glb or \.gltf"):
        scene_edit.add_object(project, tmp_path / "model.obj")
    with pytest.raises(InputError, match="no object named 'ghost'"):
        scene_edit.remove_object(project, "ghost")
    with pytest.raises(UsageError):
        scene_edit.add_object(project, box, at=[0, 0, 0], on_ground=True)
    assert scene_edit.remove_object(project, "box_2").id == "box_2"
    assert [o.id for o in project.objects] == ["box", "crate"]


def test_a_model_far_away_is_stored_absolute(project, tmp_path_factory):
    far = write_box_gltf(tmp_path_factory.mktemp("elsewhere") / "deep" / "er" / "box.glb")
    obj = scene_edit.add_object(project, far, at=[0, 0, 0]).obj
    assert obj.asset == str(far) and asset_path(project, obj) == far


def test_keys_in_time_order_merged_at_a_frame(project, box):
    write_entries(project)
    scene_edit.add_object(project, box, at=[0, 0, 0], name="b")
    scene_edit.key_object(project, "b", 10, at=[1, 0, 0])
    scene_edit.key_object(project, "b", 2, at=[0, 0, 0], rotation=quat_from_yaw_pitch_roll(1.0, 0, 0))
    scene_edit.key_object(project, "b", 10, scale=2.0)           # same frame: position kept
    obj = scene_edit.find_object(project, "b")
    assert [k.time for k in obj.keyframes] == [2 / FPS, 10 / FPS]
    assert obj.keyframes[1].position == [1, 0, 0] and obj.keyframes[1].scale == [2, 2, 2]
    assert obj.keyframes[1].rotation is None
    # no channel given: all three keyed at their values there (position halfway 0.2 s → 1.0 s)
    key = scene_edit.key_object(project, "b", 6)
    np.testing.assert_allclose(key.position, [0.5, 0, 0])
    assert rot_close(key.rotation, quat_from_yaw_pitch_roll(1.0, 0, 0))
    np.testing.assert_allclose(object_transform(obj, 0.6)[:3, 3], [0.5, 0, 0])
    with pytest.raises(UsageError, match="outside the video"):
        scene_edit.key_object(project, "b", 99)
    with pytest.raises(InputError, match="no object named"):
        scene_edit.key_object(project, "nobody", 1)
    # the edits survive a save and a load
    save_project(project)
    again = load_project(project.root)
    assert again.objects == project.objects
    listing = scene_edit.scene_listing(again)["objects"][0]
    assert [k["frame"] for k in listing["keyframes"]] == [2, 6, 10]
    assert listing["keyframes"][0]["rotation_ypr_deg"] == [pytest.approx(np.degrees(1.0)), 0, 0]


def test_ground_point_matches_the_camera_bearing(project):
    """The point in front is where the camera's forward, flattened, meets the floor (frame 7 turned)."""
    write_entries(project)
    world = scene_edit.scene_world(project)
    traj = camera_path()
    p = scene_edit.ground_point(project, world, 7)
    assert p[1] == 0.0
    fwd = traj.rotations[7] @ [0, 0, -1.0]
    flat = np.array([fwd[0], 0, fwd[2]])
    assert np.degrees(angular_distance(p - [traj.centres[7][0], 0, 0], flat)) < 1e-9
