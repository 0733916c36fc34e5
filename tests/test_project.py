"""project.json: round trip, every validation error, .bak handling, crash-safe save, paths."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import panocomp.engine.project.project_file as pf
from panocomp.engine.errors import InputError
from panocomp.engine.project import (
    SCHEMA_VERSION,
    Keyframe,
    Project,
    SceneObject,
    Settings,
    create_project,
    load_project,
    restore_backup,
    save_project,
)

REPO = Path(__file__).resolve().parents[1]


def valid_dict() -> dict:
    kf = lambda t: {"time": t, "position": [t, 0.0, -1.0], "rotation": [0.0, 0.0, 0.0, 1.0],
                    "scale": [1.0, 1.0, 1.0]}
    obj = lambda i: {"id": f"obj{i}", "name": f"Object {i}", "asset": f"assets/o{i}.glb",
                     "position": [0.0, 0.0, -2.0], "rotation": [0.0, 0.0, 0.0, 1.0],
                     "scale": [1.0, 1.0, 1.0], "visible": True, "cast_shadows": True,
                     "keyframes": [kf(0.0), kf(1.5)]}
    return {
        "schema_version": SCHEMA_VERSION,
        "video": "../clip.mp4",
        "video_info": {"fps": 29.97, "width": 3840, "height": 1920,
                       "streams": [{"fps": 29.97, "codec": "h264"}]},
        "settings": {"working_width": 2048, "camera_height_m": 1.6, "probe_segments": 4,
                     "export": {"codec": "h264", "crf": 18}},
        "objects": [obj(0), obj(1), obj(2)],
        "created": "2024-05-01T10:00:00+00:00",
        "modified": "2024-05-01T10:00:00+00:00",
    }


def write(folder: Path, data, name: str = "project.json") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text(data if isinstance(data, str) else json.dumps(data, indent=2), "utf-8")
    return p


def load_error(folder: Path, data) -> str:
    write(folder, data)
    with pytest.raises(InputError) as info:
        load_project(folder)
    msg = str(info.value)
    assert "project.json" in msg, msg  # every message names the file
    return msg


def sample_project(root: Path) -> Project:
    return Project(
        root=root, video="clip.mp4",
        settings=Settings(working_width=1024, camera_height_m=1.5, export={"crf": 20}),
        objects=[SceneObject("a", "Chair", "assets/chair.glb", position=[1, 0, -2],
                             rotation=[0, 0.70710678, 0, 0.70710678], scale=[2, 2, 2],
                             keyframes=[Keyframe(0.0), Keyframe(2.5, [1, 2, 3], [0, 0, 1, 0])]),
                 SceneObject("b", "Lamp", "lamp.gltf", visible=False, cast_shadows=False)],
        video_info={"fps": 30.0, "frames": 300},
    )


# -------------------------------------------------------------------------------- round trip


def test_round_trip_equal(tmp_path):
    p = sample_project(tmp_path / "proj")
    save_project(p)
    q = load_project(tmp_path / "proj")
    assert q == p
    assert q.modified and q.created
    assert load_project(tmp_path / "proj" / "project.json") == p


def test_file_is_deterministic_and_schema_version_first(tmp_path, monkeypatch):
    monkeypatch.setattr(pf, "now_iso", lambda: "2024-01-01T00:00:00+00:00")
    p = sample_project(tmp_path)
    p.video_info = {"z": 1, "a": {"y": 2, "b": 3}}
    save_project(p)
    first = p.json_path.read_bytes()
    assert first.decode().lstrip("{\n ").startswith('"schema_version"')
    q = load_project(tmp_path)
    q.video_info = {"a": {"b": 3, "y": 2}, "z": 1}  # same content, other insertion order
    save_project(q)
    assert p.json_path.read_bytes() == first


def test_unknown_keys_preserved(tmp_path):
    d = valid_dict()
    d["future_top"] = {"b": 1, "a": [1, 2]}
    d["settings"]["future_setting"] = "x"
    d["objects"][0]["material_override"] = {"roughness": 0.5}
    d["objects"][0]["keyframes"][0]["easing"] = "ease-in"
    write(tmp_path, d)
    p = load_project(tmp_path)
    assert p.settings.extra == {"future_setting": "x"}
    save_project(p)
    back = json.loads(p.json_path.read_text())
    assert back["future_top"] == {"b": 1, "a": [1, 2]}
    assert back["settings"]["future_setting"] == "x"
    assert back["objects"][0]["material_override"] == {"roughness": 0.5}
    assert back["objects"][0]["keyframes"][0]["easing"] == "ease-in"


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
    assert s.lights == [{"direction": [0, 1, 1], "kind": "sun"}] and s.extra == {}
    save_project(p)
    assert load_project(tmp_path).settings == s


def test_defaults_for_optional_fields(tmp_path):
    write(tmp_path, {"schema_version": 1, "video": "v.mp4",
                     "objects": [{"id": "a", "asset": "a.glb"}]})
    p = load_project(tmp_path)
    assert p.settings == Settings()
    o = p.objects[0]
    assert (o.name, o.position, o.rotation, o.scale, o.visible, o.cast_shadows, o.keyframes) == \
        ("", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0], True, True, [])
    assert p.video_info == {}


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

CASES = [
    ("objects.2.keyframes.0.rotation", [0, 0, 1],
     "objects[2].keyframes[0].rotation: expected 4 numbers, got 3"),
    ("objects.0.position", "here", "objects[0].position: expected 3 numbers, got a string"),
    ("objects.0.position", [0, float("nan"), 0], "objects[0].position[1]: must be finite, got NaN"),
    ("objects.1.scale", [1, float("inf"), 1], "objects[1].scale[1]: must be finite, got Infinity"),
    ("objects.1.scale", [1, 0, 1], "objects[1].scale[1]: a scale of 0"),
    ("objects.1.rotation", [0, 0, 0, 0], "objects[1].rotation: the zero quaternion"),
    ("objects.2.keyframes.0.position", ["x", 0, 0],
     "objects[2].keyframes[0].position[0]: expected a number, got a string 'x'"),
    ("objects.2.keyframes.1.time", 0.0, "objects[2].keyframes[1].time: 0.0 s is not after"),
    ("objects.2.keyframes.0.time", -1, "objects[2].keyframes[0].time: must be ≥ 0"),
    ("objects.2.keyframes.0.time", _DELETE, "objects[2].keyframes[0].time: missing"),
    ("objects.2.keyframes.0.time", True, "objects[2].keyframes[0].time: expected a number, got true"),
    ("objects.2.keyframes.0", [1, 2], "objects[2].keyframes[0]: expected an object"),
    ("objects.2.keyframes", {}, "objects[2].keyframes: expected a list"),
    ("objects.0.id", _DELETE, "objects[0].id: missing"),
    ("objects.0.id", "  ", "objects[0].id: must not be empty"),
    ("objects.0.id", 7, "objects[0].id: expected a string, got 7"),
    ("objects.2.id", "obj0", "objects[2].id: duplicate id 'obj0' (objects[0]"),
    ("objects.0.asset", "chair.obj", "objects[0].asset: expected a .glb or .gltf file"),
    ("objects.0.asset", _DELETE, "objects[0].asset: missing"),
    ("objects.0.name", None, "objects[0].name: expected a string, got null"),
    ("objects.0.visible", "yes", "objects[0].visible: expected true or false"),
    ("objects.0.cast_shadows", 1, "objects[0].cast_shadows: expected true or false, got 1"),
    ("objects.1", "chair", "objects[1]: expected an object"),
    ("objects", {"a": 1}, "objects: expected a list, got an object"),
    ("schema_version", _DELETE, "schema_version: missing"),
    ("schema_version", "1", "schema_version: expected a whole number"),
    ("schema_version", 0, "schema_version: unsupported version 0"),
    ("schema_version", SCHEMA_VERSION + 1, "made by a newer panocomp"),
    ("video", _DELETE, "video: missing"),
    ("video", 5, "video: expected a string, got 5"),
    ("video", "", "video: must not be empty"),
    ("video_info", [1], "video_info: expected an object"),
    ("video_info.streams.0.fps", float("nan"), "video_info.streams[0].fps: must be finite"),
    ("settings", 3, "settings: expected an object"),
    ("settings.working_width", 0, "settings.working_width: must be at least 1"),
    ("settings.working_width", "wide", "settings.working_width: expected a whole number"),
    ("settings.working_width", 1.5, "settings.working_width: expected a whole number, got 1.5"),
    ("settings.camera_height_m", -1, "settings.camera_height_m: must be > 0"),
    ("settings.camera_height_m", float("-inf"), "settings.camera_height_m: must be finite"),
    ("settings.probe_segments", True, "settings.probe_segments: expected a whole number, got true"),
    ("settings.export", [], "settings.export: expected an object"),
    ("settings.export", {"crf": float("nan")}, "settings.export.crf: must be finite"),
    ("settings.future", float("inf"), "settings.future: must be finite"),
    ("settings.mask", 3, "settings.mask: expected a string, got 3"),
    ("settings.track_nadir_mask_deg", 95, "settings.track_nadir_mask_deg: must be in [0, 90) degrees"),
    ("settings.nadir_mask_deg", -1, "settings.nadir_mask_deg: must be in [0, 90) degrees"),
    ("settings.ground_selection", "floor", "settings.ground_selection: expected a list of point indices"),
    ("settings.ground_selection", [1, -2], "settings.ground_selection[1]: must be at least 0"),
    ("settings.lights", {"direction": [0, 1, 0]}, "settings.lights: expected a list of lights"),
    ("settings.lights", [{"intensity": 3}], "settings.lights[0].direction: missing"),
    ("settings.lights", [{"direction": [0, 1]}], "settings.lights[0].direction: expected 3 numbers, got 2"),
    ("settings.max_lights", 0, "settings.max_lights: must be at least 1"),
    ("settings.max_lights", 50, "settings.max_lights: at most 8"),
    ("settings.probe_width", 16, "settings.probe_width: must be at least 64"),
    ("settings.itm_method", "magic", "settings.itm_method: unknown value 'magic'; valid: auto"),
    ("settings.level", "tilted", "settings.level: unknown value 'tilted'; valid: auto, ground"),
    ("created", "yesterday", "created: not an ISO 8601 timestamp"),
    ("modified", 12, "modified: expected a string"),
]


@pytest.mark.parametrize("field, value, expected", CASES, ids=[c[2][:45] for c in CASES])
def test_validation_errors_name_the_field(tmp_path, field, value, expected):
    msg = load_error(tmp_path, _set(field, value)(valid_dict()))
    assert expected in msg, msg


def test_top_level_not_an_object(tmp_path):
    assert "top level: expected an object" in load_error(tmp_path, "[1, 2]")


def test_huge_number_literal_is_rejected(tmp_path):
    text = json.dumps(valid_dict()).replace('"camera_height_m": 1.6', '"camera_height_m": 1e999')
    assert "settings.camera_height_m: must be finite, got Infinity" in load_error(tmp_path, text)


@pytest.mark.parametrize("text, expected", [
    ('{\n  "schema_version": 1,\n  "video": "a.mp4"\n  "objects": []\n}',
     "invalid JSON at line 4, column 3"),
    ("", "invalid JSON at line 1, column 1"),
    ('{"schema_version": 1, "video": "a", "video": "b"}', "key 'video' appears twice"),
])
def test_invalid_json_reports_position(tmp_path, text, expected):
    assert expected in load_error(tmp_path, text)


def test_not_utf8(tmp_path):
    (tmp_path / "project.json").write_bytes(b'{"video": "\xff\xfe"}')
    with pytest.raises(InputError, match="not UTF-8"):
        load_project(tmp_path)


@pytest.mark.parametrize("arg", ["dir", "json", "missing_dir"])
def test_missing_file_says_how_to_create(tmp_path, arg):
    target = {"dir": tmp_path, "json": tmp_path / "project.json",
              "missing_dir": tmp_path / "nope"}[arg]
    with pytest.raises(InputError) as info:
        load_project(target)
    msg = str(info.value)
    assert "project.json" in msg and "not found" in msg and "panocomp new" in msg


def test_save_refuses_an_invalid_in_memory_project(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    before = p.json_path.read_bytes()
    p.objects[0].position[0] = float("nan")
    with pytest.raises(InputError, match=r"objects\[0\].position\[0\]: must be finite"):
        save_project(p)
    assert p.json_path.read_bytes() == before


def test_keyframe_constructor_rejects_zero_quaternion():
    with pytest.raises(ValueError):
        Keyframe(0.0, rotation=[0, 0, 0, 0])


# -------------------------------------------------------------------------------- .bak


def test_backup_holds_previous_version(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    first = p.json_path.read_text()
    assert not p.backup_path.exists()
    p.objects[0].name = "Renamed"
    save_project(p)
    assert p.backup_path.read_text() == first
    assert json.loads(p.backup_path.read_text())["objects"][0]["name"] == "Chair"
    assert load_project(tmp_path).objects[0].name == "Renamed"


def test_corrupt_file_with_valid_backup_is_not_swapped(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    save_project(p)  # now project.json.bak is valid
    p.json_path.write_text('{"schema_version": 1, "video": ')
    with pytest.raises(InputError) as info:
        load_project(tmp_path)
    msg = str(info.value)
    assert "invalid JSON" in msg
    assert "project.json.bak is valid" in msg and "copy project.json.bak over project.json" in msg
    assert info.value.backup == p.backup_path
    assert p.json_path.read_text() == '{"schema_version": 1, "video": '  # untouched
    restored = restore_backup(tmp_path)
    assert restored == load_project(tmp_path)
    assert (tmp_path / "project.json.broken").read_text() == '{"schema_version": 1, "video": '


def test_invalid_field_with_valid_backup_mentions_backup(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    save_project(p)
    d = json.loads(p.json_path.read_text())
    d["objects"][1]["rotation"] = [0, 0, 0]
    p.json_path.write_text(json.dumps(d))
    msg = str(pytest.raises(InputError, load_project, tmp_path).value)
    assert "objects[1].rotation: expected 4 numbers, got 3" in msg and ".bak is valid" in msg


def test_newer_schema_does_not_suggest_the_backup(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    save_project(p)
    d = json.loads(p.json_path.read_text())
    d["schema_version"] = SCHEMA_VERSION + 1
    p.json_path.write_text(json.dumps(d))
    msg = str(pytest.raises(InputError, load_project, tmp_path).value)
    assert "newer panocomp" in msg and ".bak" not in msg


def test_saving_over_a_corrupt_file_keeps_the_good_backup(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    save_project(p)
    good_backup = p.backup_path.read_bytes()
    p.json_path.write_text("garbage")
    save_project(p)
    assert p.backup_path.read_bytes() == good_backup
    assert load_project(tmp_path) == p


def test_restore_without_backup(tmp_path):
    save_project(sample_project(tmp_path))
    with pytest.raises(InputError, match="no backup"):
        restore_backup(tmp_path)


# -------------------------------------------------------------------------------- crash safety


def _leftovers(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if n.startswith("."))


@pytest.mark.parametrize("where", ["replace_main", "replace_backup", "dumps", "fsync"])
def test_crash_mid_save_keeps_old_file(tmp_path, monkeypatch, where):
    p = sample_project(tmp_path)
    save_project(p)
    save_project(p)
    old_main, old_bak = p.json_path.read_bytes(), p.backup_path.read_bytes()
    old_modified = p.modified
    p.objects[0].name = "New name"

    real_replace = os.replace

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    if where == "replace_main":
        monkeypatch.setattr(os, "replace", lambda src, dst: boom() if Path(dst).name ==
                            "project.json" else real_replace(src, dst))
    elif where == "replace_backup":
        monkeypatch.setattr(os, "replace", lambda src, dst: boom() if Path(dst).name ==
                            "project.json.bak" else real_replace(src, dst))
    elif where == "dumps":
        monkeypatch.setattr(json, "dumps", boom)
    else:
        monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError):
        save_project(p)
    monkeypatch.undo()
    assert p.json_path.read_bytes() == old_main
    assert load_project(tmp_path).objects[0].name == "Chair"
    if where != "replace_main":  # a backup written just before the failed replace is the same
        assert p.backup_path.read_bytes() == old_bak
    assert _leftovers(tmp_path) == []
    assert p.modified == old_modified


# -------------------------------------------------------------------------------- paths


def test_relative_video_survives_moving_folder_with_video(tmp_path):
    base = tmp_path / "a"
    base.mkdir()
    (base / "clip.mp4").write_bytes(b"video")
    p = create_project(base / "proj", base / "clip.mp4", {"fps": 30.0})
    assert p.video == "../clip.mp4"
    assert (base / "proj" / "cache").is_dir()
    shutil.move(str(base), str(tmp_path / "b"))
    q = load_project(tmp_path / "b" / "proj")
    assert q.video_path == tmp_path / "b" / "clip.mp4"
    assert q.video_path.read_bytes() == b"video"
    assert q.video_info == {"fps": 30.0}


def test_video_inside_project_is_relative(tmp_path):
    (tmp_path / "proj" / "media").mkdir(parents=True)
    (tmp_path / "proj" / "media" / "clip.mp4").write_bytes(b"v")
    p = create_project(tmp_path / "proj", tmp_path / "proj" / "media" / "clip.mp4")
    assert p.video == "media/clip.mp4"
    assert p.video_path == tmp_path / "proj" / "media" / "clip.mp4"


def test_far_away_video_is_absolute(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"v")
    p = create_project(tmp_path / "x" / "y" / "proj", tmp_path / "clip.mp4")
    assert Path(p.video).is_absolute() and p.video_path == tmp_path / "clip.mp4"
    shutil.move(str(tmp_path / "x"), str(tmp_path / "z"))
    assert load_project(tmp_path / "z" / "y" / "proj").video_path == tmp_path / "clip.mp4"


def test_store_path_for_assets(tmp_path):
    p = Project(root=tmp_path / "proj", video="v.mp4")
    assert p.store_path(tmp_path / "proj" / "assets" / "chair.glb") == "assets/chair.glb"
    assert p.resolve("assets/chair.glb") == tmp_path / "proj" / "assets" / "chair.glb"
    p.set_video(tmp_path / "other.mp4")
    assert p.video == "../other.mp4"


# -------------------------------------------------------------------------------- create


def test_create_refuses_to_overwrite_unless_forced(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"v")
    p = create_project(tmp_path / "proj", tmp_path / "clip.mp4")
    assert p.video_info == {} and load_project(tmp_path / "proj") == p
    first = p.json_path.read_bytes()
    with pytest.raises(InputError) as info:
        create_project(tmp_path / "proj", tmp_path / "clip.mp4")
    assert "project.json" in str(info.value) and "--force" in str(info.value)
    assert p.json_path.read_bytes() == first
    q = create_project(tmp_path / "proj", tmp_path / "clip.mp4", {"fps": 25}, force=True)
    assert q.video_info == {"fps": 25}
    assert p.backup_path.read_bytes() == first


def test_create_with_missing_video(tmp_path):
    with pytest.raises(InputError, match="video not found") as info:
        create_project(tmp_path / "proj", tmp_path / "nope.mp4")
    assert "nope.mp4" in str(info.value)
    assert not (tmp_path / "proj").exists()


def test_create_where_a_file_is(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"v")
    (tmp_path / "proj").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        create_project(tmp_path / "proj", tmp_path / "clip.mp4")


def test_create_rejects_nan_video_info(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"v")
    with pytest.raises(InputError, match=r"video_info.fps: must be finite"):
        create_project(tmp_path / "proj", tmp_path / "clip.mp4", {"fps": float("nan")})
    assert not (tmp_path / "proj" / "project.json").exists()


# -------------------------------------------------------------------------------- hygiene


def test_import_pulls_in_neither_video_nor_qt():
    code = ("import sys, engine.project; "
            "bad = [m for m in sys.modules if m.startswith(('panocomp.engine.video', 'PySide6', 'panocomp.app'))]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_no_pickle_in_sources():
    for f in (REPO / "engine" / "project").glob("*.py"):
        assert "pickle" not in f.read_text(), f
