"""`panocomp editor` and the demo's object, without opening a window: no display or a bad project
is one line and exit 2; the demo's sphere stands on the project's floor, placed once."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from panocomp.app.cli.demo import SPHERE_RADIUS_M, add_demo_object
from panocomp.app.cli.editor import editor_command, has_display
from panocomp.engine.gltf import load_gltf

from scene_inputs import make_project, write_entries

ROOT = Path(__file__).resolve().parents[1]


def panocomp(*args, env=None):
    env = dict(os.environ if env is None else env, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "panocomp.app", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=120)


def test_editor_without_a_display_or_with_a_bad_project_says_so(tmp_path):
    headless = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    r = panocomp("editor", env=headless)
    assert r.returncode == 2 and "no display" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = panocomp("editor", tmp_path / "nowhere")
    assert r.returncode == 2 and "nowhere" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11 / Wayland")
def test_has_display(monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM"):
        monkeypatch.delenv(name, raising=False)
    assert not has_display()
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert has_display()
    monkeypatch.delenv("WAYLAND_DISPLAY")
    monkeypatch.setenv("QT_QPA_PLATFORM", "offscreen")        # the user's own choice of platform
    assert has_display()


def test_the_editor_is_its_own_program():
    assert editor_command("p", demo=True)[1:] == ["-m", "panocomp.app.editor", "p", "--demo"]
    r = subprocess.run([sys.executable, "-m", "panocomp.app.editor", "--help"], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert r.returncode == 0 and "PROJECT" in r.stdout.upper()


def test_the_demo_object_rests_on_the_floor_once(tmp_path):
    project = make_project(tmp_path)
    write_entries(project, floor_y=0.25)
    assert add_demo_object(project).startswith("placed sphere on the ground")
    (obj,) = project.objects
    lo, hi = load_gltf(project.resolve(obj.asset)).bounds()
    assert np.allclose(hi - lo, 2 * SPHERE_RADIUS_M, atol=1e-3)          # metres: metres_per_unit = 1
    assert obj.position[1] + lo[1] * obj.scale[1] == pytest.approx(0.25, abs=1e-6)
    assert add_demo_object(project) is None and len(project.objects) == 1
