"""A project on disk: round trip, readable errors for broken files, .bak handling, crash-safe
save, paths relative to the folder, creating a project."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import panocomp.engine.project.storage as storage
from panocomp.engine.errors import InputError
from panocomp.engine.project import (
    SCHEMA_VERSION,
    Animation,
    Keyframe,
    Material,
    Project,
    SceneObject,
    Settings,
    create_project,
    load_project,
    restore_backup,
    save_project,
)

REPO = Path(__file__).resolve().parents[1]


def sample_project(root: Path) -> Project:
    return Project(
        root, video="clip.mp4",
        settings=Settings(working_width=1024, camera_height_m=1.5, export={"crf": 20}),
        objects=[SceneObject(id="a", name="Chair", asset="assets/chair.glb", position=[1, 0, -2],
                             rotation=[0, 0.70710678, 0, 0.70710678], scale=[2, 2, 2],
                             material=Material(roughness=0.8),
                             animation=Animation(clip="sway", speed=0.5),
                             keyframes=[Keyframe(time=0.0),
                                        Keyframe(time=2.5, position=[1, 2, 3], rotation=[0, 0, 1, 0]),
                                        Keyframe(time=3.0, scale=[1, 1, 2])]),
                 SceneObject(id="b", name="Lamp", asset="lamp.gltf", visible=False,
                             cast_shadows=False)],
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
    monkeypatch.setattr(storage, "now_iso", lambda: "2024-01-01T00:00:00+00:00")
    p = sample_project(tmp_path)
    p.video_info = {"z": 1, "a": {"y": 2, "b": 3}}
    save_project(p)
    first = p.json_path.read_bytes()
    assert first.decode().lstrip("{\n ").startswith('"schema_version"')
    q = load_project(tmp_path)
    q.video_info = {"a": {"b": 3, "y": 2}, "z": 1}  # same content, other insertion order
    save_project(q)
    assert p.json_path.read_bytes() == first


# -------------------------------------------------------------------------------- broken files


@pytest.mark.parametrize("text, where", [
    ('{\n  "schema_version": 1,\n  "video": "a.mp4"\n  "objects": []\n}', "line 4, column 3"),
    ("", "line 1, column 1"),
    ('{"schema_version": 1, "video": "a", "video": "b"}', "'video'"),
])
def test_invalid_json_reports_position(tmp_path, text, where):
    (tmp_path / "project.json").write_text(text, "utf-8")
    with pytest.raises(InputError) as info:
        load_project(tmp_path)
    assert info.value.path == str(tmp_path / "project.json")
    assert "invalid JSON" in info.value.message and where in info.value.message


def test_not_utf8(tmp_path):
    (tmp_path / "project.json").write_bytes(b'{"video": "\xff\xfe"}')
    with pytest.raises(InputError, match="UTF-8"):
        load_project(tmp_path)


@pytest.mark.parametrize("arg", ["dir", "json", "missing_dir"])
def test_missing_file_says_how_to_create(tmp_path, arg):
    target = {"dir": tmp_path, "json": tmp_path / "project.json",
              "missing_dir": tmp_path / "nope"}[arg]
    with pytest.raises(InputError) as info:
        load_project(target)
    msg = str(info.value)
    assert "project.json" in msg and "panocomp new" in msg


def test_save_refuses_an_invalid_in_memory_project(tmp_path):
    p = sample_project(tmp_path)
    save_project(p)
    before = p.json_path.read_bytes()
    p.objects[0].position[0] = float("nan")
    with pytest.raises(InputError, match=r"^\S*project.json: objects\[0\].position\[0\]: "):
        save_project(p)
    p.objects[0].position[0] = 0.0
    p.settings.probe_segments = "many"
    with pytest.raises(InputError, match=r"settings.probe_segments: "):
        save_project(p)
    assert p.json_path.read_bytes() == before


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
    assert "invalid JSON" in msg and "project.json.bak" in msg and "\n" not in msg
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
    assert "objects[1].rotation: " in msg and "project.json.bak" in msg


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
    with pytest.raises(InputError) as info:
        restore_backup(tmp_path)
    assert info.value.path == str(tmp_path / "project.json.bak")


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
    p = Project(tmp_path / "proj", video="v.mp4")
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
    with pytest.raises(InputError) as info:
        create_project(tmp_path / "proj", tmp_path / "nope.mp4")
    assert info.value.path == str(tmp_path / "nope.mp4")
    assert not (tmp_path / "proj").exists()


def test_create_where_a_file_is(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"v")
    (tmp_path / "proj").write_text("x")
    with pytest.raises(InputError) as info:
        create_project(tmp_path / "proj", tmp_path / "clip.mp4")
    assert info.value.path == str(tmp_path / "proj")


def test_create_rejects_nan_video_info(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"v")
    with pytest.raises(InputError, match=r"video_info.fps: "):
        create_project(tmp_path / "proj", tmp_path / "clip.mp4", {"fps": float("nan")})
    assert not (tmp_path / "proj" / "project.json").exists()


# -------------------------------------------------------------------------------- hygiene


def test_import_pulls_in_neither_video_nor_qt():
    code = ("import sys, panocomp.engine.project; "
            "bad = [m for m in sys.modules if m.startswith(('panocomp.engine.video', 'PySide6', 'panocomp.app'))]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_no_pickle_in_sources():
    for f in (REPO / "engine" / "project").glob("*.py"):
        assert "pickle" not in f.read_text(), f
