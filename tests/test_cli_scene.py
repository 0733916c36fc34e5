"""`panocomp add / key / remove / scene` as a user runs them: real processes, project.json edited
(with its .bak), exit codes, one-line errors."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scene_inputs import CAMERA_HEIGHT, make_project, write_box_gltf, write_entries

ROOT = Path(__file__).resolve().parents[1]


def panocomp(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "panocomp.app", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=300)


def one_line_error(r, *words):
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("panocomp: error:"), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture()
def project(tmp_path):
    p = make_project(tmp_path)
    write_box_gltf(p.root / "box.gltf")
    return p


def listing(project):
    r = panocomp("scene", project.root, "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_add_key_list_remove(project):
    root = project.root
    r = panocomp("add", root, root / "box.gltf", "--at", "1,0,-2", "--rotate", "90,0,0", "--scale", "2")
    assert r.returncode == 0, r.stderr
    assert "added 'box'" in r.stdout and "scene units" in r.stdout
    assert (root / "project.json.bak").is_file()
    doc = json.loads((root / "project.json").read_text())
    assert doc["objects"][0]["asset"] == "box.gltf" and doc["objects"][0]["position"] == [1, 0, -2]

    r = panocomp("key", root, "box", "--frame", "5", "--at", "0,0,-3")
    assert r.returncode == 0 and "frame 5 (0.5 s): position" in r.stdout, r.stderr
    assert panocomp("key", root, "box", "--frame", "2", "--rotate", "0,10,0").returncode == 0

    scene = listing(project)
    (obj,) = scene["objects"]
    assert obj["name"] == "box" and obj["visible"] is True and obj["scale"] == [2, 2, 2]
    assert obj["rotation_ypr_deg"] == [pytest.approx(90), 0, 0]
    assert [k["frame"] for k in obj["keyframes"]] == [2, 5]
    assert obj["keyframes"][0]["rotation_ypr_deg"] == [0, pytest.approx(10), 0]
    text = panocomp("scene", root).stdout
    assert "1 object;" in text and "box: box.gltf" in text and "key frame 5" in text

    r = panocomp("remove", root, "box")
    assert r.returncode == 0 and "removed 'box'" in r.stdout
    assert listing(project)["objects"] == []


def test_on_ground_in_metres_after_processing(project):
    write_entries(project, metres_per_unit=2.0)
    root = project.root
    r = panocomp("add", root, root / "box.gltf", "--on-ground", "--name", "crate")
    assert r.returncode == 0 and "on the ground in front of the camera of frame 0" in r.stdout, r.stderr
    (obj,) = listing(project)["objects"]
    assert obj["name"] == "crate"
    # 1.5 camera heights ahead along −z, in metres (2 m per scene unit); the box's bottom (y = 0.3)
    # lies on the floor
    assert obj["position"][2] == pytest.approx(-2.0 * 1.5 * CAMERA_HEIGHT - 0.1, abs=1e-5)
    assert obj["position"][1] == pytest.approx(-0.3, abs=1e-5)
    assert panocomp("add", root, root / "box.gltf", "--pixel", "64,60", "--frame", "3").returncode == 0
    assert [o["name"] for o in listing(project)["objects"]] == ["crate", "box"]


def test_errors_are_one_line_exit_2(project, tmp_path):
    root = project.root
    one_line_error(panocomp("add", root, root / "box.gltf", "--on-ground"),
                   "run `panocomp process PROJECT` first")
    one_line_error(panocomp("add", root, tmp_path / "missing.glb"), "model not found", "missing.glb")
    one_line_error(panocomp("key", root, "ghost", "--frame", "1"), "no object named 'ghost'")
    one_line_error(panocomp("remove", root, "ghost"), "no object named 'ghost'")
    assert panocomp("add", root, root / "box.gltf", "--name", "a").returncode == 0
    one_line_error(panocomp("add", root, root / "box.gltf", "--name", "a"), "'a' already exists")
    one_line_error(panocomp("key", root, "a", "--frame", "500"), "outside the video")
    one_line_error(panocomp("scene", tmp_path / "nowhere"), "panocomp new")
    write_entries(project)
    one_line_error(panocomp("add", root, root / "box.gltf", "--pixel", "64,10"), "does not meet the floor")
    bad = root / "bad.gltf"
    bad.write_text("{not json")
    r = panocomp("add", root, bad)
    one_line_error(r, "bad.gltf")
    r = panocomp("add", root, root / "box.gltf", "--at", "1,2")
    assert r.returncode == 2 and "expected 3 numbers X,Y,Z" in r.stderr
    assert [o["name"] for o in listing(project)["objects"]] == ["a"]


def test_help_says_the_units():
    r = panocomp("add", "--help")
    assert r.returncode == 0 and "metres" in r.stdout and "levelled world" in r.stdout
    assert "yaw about +y" in r.stdout
