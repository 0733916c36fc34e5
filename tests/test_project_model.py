"""The project.json schema: every field validated with its path named, unknown keys kept, the
scene and export blocks, and any valid document surviving load → save → load."""
from __future__ import annotations

import json
import math
import tempfile
from datetime import timezone
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from panocomp.engine.errors import InputError
from panocomp.engine.project import (
    SCHEMA_VERSION,
    Animation,
    ExportSettings,
    Keyframe,
    Material,
    PerspectiveView,
    SceneObject,
    Settings,
    load_project,
    save_project,
    validated,
)

def valid_dict() -> dict:
    kf = lambda t: {"time": t, "position": [t, 0.0, -1.0], "rotation": [0.0, 0.0, 0.0, 1.0],
                    "scale": [1.0, 1.0, 1.0]}
    obj = lambda i: {"id": f"obj{i}", "name": f"Object {i}", "asset": f"assets/o{i}.glb",
                     "position": [0.0, 0.0, -2.0], "rotation": [0.0, 0.0, 0.0, 1.0],
                     "scale": [1.0, 1.0, 1.0], "visible": True, "cast_shadows": True,
                     "material": {"tint": [1.0, 0.5, 0.5], "roughness": 0.4, "metallic": 0.0},
                     "animation": {"clip": "walk", "speed": 1.0},
                     "keyframes": [kf(0.0), kf(1.5)]}
    return {
        "schema_version": SCHEMA_VERSION,
        "video": "../clip.mp4",
        "video_info": {"fps": 29.97, "width": 3840, "height": 1920,
                       "streams": [{"fps": 29.97, "codec": "h264"}]},
        "settings": {"working_width": 2048, "camera_height_m": 1.6, "probe_segments": 4,
                     "export": {"codec": "h264", "crf": 18, "projection": "perspective",
                                "width": 1920, "height": 1080, "in_frame": 10, "out_frame": 99,
                                "fps": 30.0, "perspective": {"fov_deg": 75.0, "yaw_deg": -30.0,
                                                             "pitch_deg": 10.0}}},
        "objects": [obj(0), obj(1), obj(2)],
        "created": "2024-05-01T10:00:00+00:00",
        "modified": "2024-05-01T10:00:00+00:00",
    }


def write(folder: Path, data) -> Path:
    p = Path(folder) / "project.json"
    p.write_text(data if isinstance(data, str) else json.dumps(data, indent=2), "utf-8")
    return p


def load_error(folder: Path, data) -> str:
    """The message of loading ``data``: it names the file and is one line."""
    write(folder, data)
    with pytest.raises(InputError) as info:
        load_project(folder)
    msg = str(info.value)
    assert info.value.path == str(folder / "project.json"), msg
    assert "\n" not in msg, msg
    return info.value.message


# -------------------------------------------------------------------------------- round trip


def test_unknown_keys_preserved_at_every_level(tmp_path):
    d = valid_dict()
    d["future_top"] = {"b": 1, "a": [1, 2]}
    d["root"] = "not the folder"
    d["settings"]["future_setting"] = "x"
    d["settings"]["export"]["future_export"] = {"bitrate": "8M"}
    d["settings"]["export"]["perspective"]["roll_deg"] = 5
    d["objects"][0]["material_override"] = {"roughness": 0.5}
    d["objects"][0]["material"]["emission"] = [1, 1, 1]
    d["objects"][0]["animation"]["loop"] = True
    d["objects"][0]["keyframes"][0]["easing"] = "ease-in"
    write(tmp_path, d)
    p = load_project(tmp_path)
    assert p.settings.model_extra == {"future_setting": "x"}
    assert p.root == tmp_path
    save_project(p)
    back = json.loads(p.json_path.read_text())
    assert back["future_top"] == {"b": 1, "a": [1, 2]} and back["root"] == "not the folder"
    assert back["settings"]["future_setting"] == "x"
    assert back["settings"]["export"]["future_export"] == {"bitrate": "8M"}
    assert back["settings"]["export"]["perspective"]["roll_deg"] == 5
    assert back["objects"][0]["material_override"] == {"roughness": 0.5}
    assert back["objects"][0]["material"]["emission"] == [1, 1, 1]
    assert back["objects"][0]["animation"]["loop"] is True
    assert back["objects"][0]["keyframes"][0]["easing"] == "ease-in"
    assert load_project(tmp_path) == p


def test_lighting_settings_round_trip(tmp_path):
    d = valid_dict()
    d["settings"].update({"mask": "masks/operator.png", "track_nadir_mask_deg": 15, "nadir_mask_deg": 25.0,
                          "ground_selection": [4, 8, 15], "lights": [{"direction": [0, 1, 1], "kind": "sun"}],
                          "max_lights": 3, "probe_width": 512, "itm_method": "classical"})
    write(tmp_path, d)
    p = load_project(tmp_path)
    s = p.settings
    assert (s.mask, s.track_nadir_mask_deg, s.nadir_mask_deg, s.ground_selection, s.max_lights,
            s.probe_width, s.itm_method) == ("masks/operator.png", 15.0, 25.0, [4, 8, 15], 3, 512, "classical")
    assert s.lights == [{"direction": [0, 1, 1], "kind": "sun"}] and s.model_extra == {}
    save_project(p)
    assert load_project(tmp_path).settings == s


def test_scene_and_export_fields_round_trip(tmp_path):
    write(tmp_path, valid_dict())
    p = load_project(tmp_path)
    o = p.objects[0]
    assert (o.material.tint, o.material.roughness, o.material.metallic) == ([1.0, 0.5, 0.5], 0.4, 0.0)
    assert (o.animation.clip, o.animation.speed) == ("walk", 1.0)
    e = p.settings.export
    assert (e.projection, e.width, e.height, e.in_frame, e.out_frame, e.fps, e.crf) == \
        ("perspective", 1920, 1080, 10, 99, 30.0, 18)
    assert (e.perspective.fov_deg, e.perspective.yaw_deg, e.perspective.pitch_deg) == (75.0, -30.0, 10.0)
    assert e.model_extra == {"codec": "h264"}
    save_project(p)
    assert load_project(tmp_path) == p


def test_settings_defaults_are_the_stages_defaults():
    s = Settings()
    assert (s.working_width, s.camera_height_m, s.probe_segments, s.mask, s.track_nadir_mask_deg,
            s.nadir_mask_deg, s.ground_selection, s.lights, s.max_lights, s.probe_width,
            s.itm_method, s.level) == (None, None, None, None, 0.0, None, None, None, 1, None,
                                       "auto", "auto")
    assert s.export == ExportSettings() and s.export.perspective == PerspectiveView()
    assert (s.export.projection, s.export.width, s.export.in_frame, s.export.out_frame,
            s.export.fps, s.export.crf) == ("equirect", None, 0, None, None, 18)


def test_defaults_for_optional_fields(tmp_path):
    write(tmp_path, {"schema_version": 1, "video": "v.mp4",
                     "objects": [{"id": "a", "asset": "a.glb", "keyframes": [{"time": 1}]}]})
    p = load_project(tmp_path)
    assert p.settings == Settings()
    o = p.objects[0]
    assert (o.name, o.position, o.rotation, o.scale, o.visible, o.cast_shadows) == \
        ("", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0], True, True)
    assert o.material == Material() and o.animation == Animation()
    k = o.keyframes[0]
    assert (k.time, k.position, k.rotation, k.scale) == (1.0, None, None, None)  # keys nothing
    assert p.video_info == {}


def test_null_setting_is_its_default(tmp_path):
    d = valid_dict()
    d["settings"].update({"max_lights": None, "level": None, "track_nadir_mask_deg": None,
                          "export": None})
    write(tmp_path, d)
    s = load_project(tmp_path).settings
    assert (s.max_lights, s.level, s.track_nadir_mask_deg, s.export) == (1, "auto", 0.0, ExportSettings())


@pytest.mark.parametrize("q, expected", [
    ([0, 0, 0, 2], [0, 0, 0, 1]),
    ([0, 0, 0, -1], [0, 0, 0, 1]),
    ([1, 1, 1, 1], [0.5, 0.5, 0.5, 0.5]),
    ([-1, -1, -1, -1], [0.5, 0.5, 0.5, 0.5]),
])
def test_quaternions_normalised(tmp_path, q, expected):
    d = valid_dict()
    d["objects"][1]["rotation"] = q
    d["objects"][1]["keyframes"][0]["rotation"] = q
    write(tmp_path, d)
    p = load_project(tmp_path)
    for got in (p.objects[1].rotation, p.objects[1].keyframes[0].rotation):
        assert got == pytest.approx(expected, abs=1e-15)
        assert math.isclose(sum(x * x for x in got), 1.0, rel_tol=1e-12)


def test_normalised_quaternion_is_a_fixed_point(tmp_path):
    d = valid_dict()
    d["objects"][0]["rotation"] = [0.1, 0.2, 0.3, 0.4]
    write(tmp_path, d)
    p = load_project(tmp_path)
    save_project(p)
    assert load_project(tmp_path).objects[0].rotation == p.objects[0].rotation


# -------------------------------------------------------------------------------- property


_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=8)
_names = _text.filter(str.strip)
_floats = st.floats(-1e6, 1e6, allow_nan=False)
_json = st.recursive(st.none() | st.booleans() | st.integers(-10**9, 10**9) | _floats | _text,
                     lambda c: st.lists(c, max_size=3) | st.dictionaries(_text, c, max_size=3),
                     max_leaves=8)
_unknown = st.dictionaries(_text.map(lambda s: "future_" + s), _json, max_size=2)


def _vector(elements, n: int):
    return st.lists(elements, min_size=n, max_size=n)


_quaternions = _vector(st.floats(-1, 1), 4).filter(lambda q: sum(x * x for x in q) > 1e-6)
_scales = _vector(_floats.filter(lambda x: x != 0), 3)
_fraction = st.floats(0, 1)


def _model(required: dict, optional: dict):
    """A dict of a model's fields (each optional one present or not) plus unknown keys."""
    return st.tuples(st.fixed_dictionaries(required, optional=optional), _unknown).map(
        lambda t: {**t[1], **t[0]})


_keyframe_channels = {"position": _vector(_floats, 3), "rotation": _quaternions, "scale": _scales}
_objects = _model(
    {"id": _names, "asset": _names.map(lambda s: s + ".glb")},
    {"name": _text, "position": _vector(_floats, 3), "rotation": _quaternions, "scale": _scales,
     "visible": st.booleans(), "cast_shadows": st.booleans(),
     "material": _model({}, {"tint": _vector(st.floats(0, 10), 3), "roughness": _fraction,
                             "metallic": _fraction}),
     "animation": _model({}, {"clip": _names, "speed": st.floats(0.01, 100)}),
     "keyframes": st.lists(st.floats(0, 1e5), unique=True, max_size=3).flatmap(
         lambda times: st.tuples(*[_model({"time": st.just(t)}, _keyframe_channels)
                                   for t in sorted(times)]).map(list))})
_export = _model({}, {"projection": st.sampled_from(["equirect", "perspective"]),
                      "width": st.integers(8, 4096).map(lambda n: 2 * n),
                      "in_frame": st.integers(0, 100), "fps": st.floats(1, 240),
                      "crf": st.integers(0, 51),
                      "perspective": _model({}, {"fov_deg": st.floats(1, 179),
                                                 "yaw_deg": st.floats(-180, 180),
                                                 "pitch_deg": st.floats(-90, 90)})})
_settings = _model({}, {"working_width": st.integers(1, 8192), "camera_height_m": st.floats(0.01, 100),
                        "probe_segments": st.integers(1, 64) | st.none(), "mask": _names,
                        "track_nadir_mask_deg": st.floats(0, 89.9), "ground_selection":
                        st.lists(st.integers(0, 10**6), max_size=4),
                        "lights": st.lists(st.fixed_dictionaries({"direction": _vector(_floats, 3)},
                                                                 optional={"kind": _text}), max_size=2),
                        "max_lights": st.integers(1, 8), "itm_method": st.sampled_from(["auto", "gamma"]),
                        "level": st.sampled_from(["auto", "camera"]), "export": _export})
_documents = _model(
    {"schema_version": st.just(SCHEMA_VERSION), "video": _names},
    {"video_info": st.dictionaries(_text, _json, max_size=3), "settings": _settings,
     "objects": st.lists(_objects, max_size=3, unique_by=(lambda o: o["id"],)),
     "created": st.datetimes(timezones=st.just(timezone.utc)).map(lambda t: t.isoformat())})


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=_documents)
def test_any_valid_document_round_trips(doc):
    """load → save → load gives the same project, and every key the file had is written back."""
    for i, o in enumerate(doc.get("objects", [])):
        o["name"] = f"{o.get('name', '')}#{i}"  # names are unique
    with tempfile.TemporaryDirectory() as folder:
        write(Path(folder), doc)
        first = load_project(folder)
        save_project(first)
        assert load_project(folder) == first
        back = json.loads(Path(folder, "project.json").read_text("utf-8"))

    def keys_kept(a, b):
        if isinstance(a, dict):
            assert set(a) <= set(b)
            for k in a:
                if a[k] is not None or b[k] is not None:
                    keys_kept(a[k], b[k])
        elif isinstance(a, list):
            assert len(a) == len(b)
            for x, y in zip(a, b):
                keys_kept(x, y)

    keys_kept(doc, back)


# -------------------------------------------------------------------------------- validation


def _set(path: str, value):
    """A mutation of valid_dict(): ``path`` like 'objects.2.keyframes.0.rotation'."""
    def mutate(d):
        *parents, last = path.split(".")
        node = d
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]
        if value is _DELETE:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
        return d
    return mutate


_DELETE = object()

# (what is changed, to what, the field the message must name)
CASES = [
    ("objects.2.keyframes.0.rotation", [0, 0, 1], "objects[2].keyframes[0].rotation"),
    ("objects.0.position", "here", "objects[0].position"),
    ("objects.0.position", [0, float("nan"), 0], "objects[0].position[1]"),
    ("objects.1.scale", [1, float("inf"), 1], "objects[1].scale[1]"),
    ("objects.1.scale", [1, 0, 1], "objects[1].scale[1]"),
    ("objects.1.rotation", [0, 0, 0, 0], "objects[1].rotation"),
    ("objects.2.keyframes.0.position", ["x", 0, 0], "objects[2].keyframes[0].position[0]"),
    ("objects.2.keyframes.1.time", 0.0, "objects[2].keyframes[1].time"),
    ("objects.2.keyframes.0.time", -1, "objects[2].keyframes[0].time"),
    ("objects.2.keyframes.0.time", _DELETE, "objects[2].keyframes[0].time"),
    ("objects.2.keyframes.0.time", True, "objects[2].keyframes[0].time"),
    ("objects.2.keyframes.0.scale", [1, 1, 0], "objects[2].keyframes[0].scale[2]"),
    ("objects.2.keyframes.0", [1, 2], "objects[2].keyframes[0]"),
    ("objects.2.keyframes", {}, "objects[2].keyframes"),
    ("objects.0.id", _DELETE, "objects[0].id"),
    ("objects.0.id", "  ", "objects[0].id"),
    ("objects.0.id", 7, "objects[0].id"),
    ("objects.2.id", "obj0", "objects[2].id"),
    ("objects.2.name", "Object 1", "objects[2].name"),
    ("objects.0.asset", "chair.obj", "objects[0].asset"),
    ("objects.0.asset", _DELETE, "objects[0].asset"),
    ("objects.0.name", None, "objects[0].name"),
    ("objects.0.visible", "yes", "objects[0].visible"),
    ("objects.0.cast_shadows", 1, "objects[0].cast_shadows"),
    ("objects.0.material", "shiny", "objects[0].material"),
    ("objects.0.material.tint", [1, 1], "objects[0].material.tint"),
    ("objects.0.material.tint", [1, -0.5, 1], "objects[0].material.tint[1]"),
    ("objects.0.material.roughness", 1.5, "objects[0].material.roughness"),
    ("objects.0.material.metallic", "no", "objects[0].material.metallic"),
    ("objects.1.animation.clip", "", "objects[1].animation.clip"),
    ("objects.1.animation.speed", 0, "objects[1].animation.speed"),
    ("objects.1.animation.future", float("nan"), "objects[1].animation.future"),
    ("objects.1", "chair", "objects[1]"),
    ("objects", {"a": 1}, "objects"),
    ("schema_version", _DELETE, "schema_version"),
    ("schema_version", "1", "schema_version"),
    ("schema_version", 0, "schema_version"),
    ("video", _DELETE, "video"),
    ("video", 5, "video"),
    ("video", "", "video"),
    ("video_info", [1], "video_info"),
    ("video_info.streams.0.fps", float("nan"), "video_info.streams[0].fps"),
    ("settings", 3, "settings"),
    ("settings.working_width", 0, "settings.working_width"),
    ("settings.working_width", "wide", "settings.working_width"),
    ("settings.working_width", "2048", "settings.working_width"),
    ("settings.working_width", 1.5, "settings.working_width"),
    ("settings.camera_height_m", -1, "settings.camera_height_m"),
    ("settings.camera_height_m", float("-inf"), "settings.camera_height_m"),
    ("settings.probe_segments", True, "settings.probe_segments"),
    ("settings.export", [], "settings.export"),
    ("settings.export.crf", float("nan"), "settings.export.crf"),
    ("settings.export.crf", 52, "settings.export.crf"),
    ("settings.export.projection", "fisheye", "settings.export.projection"),
    ("settings.export.width", 1919, "settings.export.width"),
    ("settings.export.height", 0, "settings.export.height"),
    ("settings.export.in_frame", -1, "settings.export.in_frame"),
    ("settings.export.out_frame", 5, "settings.export.out_frame"),
    ("settings.export.fps", 0, "settings.export.fps"),
    ("settings.export.perspective.fov_deg", 180, "settings.export.perspective.fov_deg"),
    ("settings.export.perspective.yaw_deg", 200, "settings.export.perspective.yaw_deg"),
    ("settings.export.perspective.pitch_deg", -95, "settings.export.perspective.pitch_deg"),
    ("settings.future", float("inf"), "settings.future"),
    ("settings.mask", 3, "settings.mask"),
    ("settings.track_nadir_mask_deg", 95, "settings.track_nadir_mask_deg"),
    ("settings.nadir_mask_deg", -1, "settings.nadir_mask_deg"),
    ("settings.ground_selection", "floor", "settings.ground_selection"),
    ("settings.ground_selection", [1, -2], "settings.ground_selection[1]"),
    ("settings.lights", {"direction": [0, 1, 0]}, "settings.lights"),
    ("settings.lights", [{"intensity": 3}], "settings.lights[0].direction"),
    ("settings.lights", [{"direction": [0, 1]}], "settings.lights[0].direction"),
    ("settings.lights", [{"direction": [0, 1, 0], "size": float("nan")}], "settings.lights[0].size"),
    ("settings.max_lights", 0, "settings.max_lights"),
    ("settings.max_lights", 50, "settings.max_lights"),
    ("settings.probe_width", 16, "settings.probe_width"),
    ("settings.itm_method", "magic", "settings.itm_method"),
    ("settings.level", "tilted", "settings.level"),
    ("created", "yesterday", "created"),
    ("modified", 12, "modified"),
    ("future_top", {"a": [float("inf")]}, "future_top.a[0]"),
]


@pytest.mark.parametrize("field, value, named", CASES, ids=[f"{c[2]}={c[1]!r}"[:60] for c in CASES])
def test_validation_errors_name_the_field(tmp_path, field, value, named):
    msg = load_error(tmp_path, _set(field, value)(valid_dict()))
    assert msg.startswith(f"{named}: "), msg


def test_newer_schema_says_so(tmp_path):
    assert "newer panocomp" in load_error(tmp_path, _set("schema_version", SCHEMA_VERSION + 1)(valid_dict()))


def test_top_level_not_an_object(tmp_path):
    assert load_error(tmp_path, "[1, 2]").startswith("top level: ")


def test_huge_number_literal_is_rejected(tmp_path):
    text = json.dumps(valid_dict()).replace('"camera_height_m": 1.6', '"camera_height_m": 1e999')
    assert load_error(tmp_path, text).startswith("settings.camera_height_m: ")


def test_settings_alone_are_checked_with_their_place_in_the_file(tmp_path):
    with pytest.raises(InputError) as info:
        validated(Settings, {"probe_segments": 0}, tmp_path / "project.json", ("settings",))
    assert info.value.message.startswith("settings.probe_segments: ")
    assert validated(Settings, {"probe_segments": 3.0}, tmp_path).probe_segments == 3



def test_model_constructors_validate():
    with pytest.raises(ValidationError):
        Keyframe(time=0.0, rotation=[0, 0, 0, 0])
    with pytest.raises(ValidationError):
        ExportSettings(in_frame=10, out_frame=9)
    assert SceneObject(id="a", asset="a.glb", rotation=[0, 0, 0, -2]).rotation == [0, 0, 0, 1]
