"""The editor's lighting and assets panels on a small project (pytest-qt, run under xvfb), and
``panocomp thumbnail``: lights listed from the light entry, an edit copying them into
settings.lights and undone, the ground re-fit from picked points; a folder's models listed with
thumbnails the worker processes draw, a bad model's error tile, dragging and double-click adding."""
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("pytestqt")

from gl_skip import gl
from editor_testing import results_read  # noqa: E402
from synthetic_inputs import bracketed_photos  # noqa: E402
from scene_inputs import make_project, write_box_gltf, write_entries

SUN = {"kind": "sun", "direction": [0.0, 0.5, -0.8660254], "intensity": [2.0, 1.8, 1.5]}
LAMP = {"kind": "lamp", "direction": [0.6, 0.8, 0.0], "position": [1.2, 3.1, 0.0], "intensity": [0.5, 0.5, 0.5]}



def screenshot(widget, tmp_path: Path, name: str) -> Path:
    """The widget as the user sees it, in tmp_path and in $PANOCOMP_SCREENSHOTS when set."""
    from PySide6.QtWidgets import QApplication

    QApplication.processEvents()            # laid out as shown, not as first constructed
    out = tmp_path / f"{name}.png"
    assert widget.grab().save(str(out))
    if os.environ.get("PANOCOMP_SCREENSHOTS"):
        folder = Path(os.environ["PANOCOMP_SCREENSHOTS"])
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copy(out, folder / out.name)
    return out


def estimated(light: dict) -> dict:
    """A lights.json entry as the light stage writes it (derived keys and all)."""
    from panocomp.lighting.light import Light

    lt = Light.from_dict(light, image_size=(128, 64))
    lt.source = "estimated"
    return lt.to_dict()


@pytest.fixture
def context(tmp_path):
    """An editor context on a processed project whose shot has an estimated sun and lamp."""
    from panocomp.app.editor.context import EditorContext
    from panocomp.app.pipeline.document import SceneDocument

    project = make_project(tmp_path)

    def lights(folder):
        (folder / "lights.json").write_text(json.dumps({
            "schema_version": 1, "source": "estimated", "lights": [estimated(SUN), estimated(LAMP)]}))

    write_entries(project, more_light_files=lights)
    return EditorContext(SceneDocument(project))


def test_lighting_panel_lists_and_edits_the_lights(qtbot, context, tmp_path):
    from panocomp.app.editor.lighting_panel import STALE_TEXT, LightingPanel
    from panocomp.app.pipeline.light_edit import angles_of

    panel = LightingPanel(context)
    qtbot.addWidget(panel)
    results_read(qtbot, context)
    panel.resize(340, 720)
    panel.show()
    settings = lambda: context.document.project.settings
    assert panel.objectName() == "lighting" and panel.lights_list.count() == 2
    assert panel.banner.isHidden()                        # the light entry matches the settings
    handles = panel.light_handles()
    assert [i for i, _ in handles] == [0, 1]
    assert np.allclose(handles[0][1], SUN["direction"])
    panel.lights_list.setCurrentRow(0)
    assert panel.elevation.value() == pytest.approx(30.0, abs=0.05)
    assert panel.intensity.value() == pytest.approx(2.0)
    screenshot(panel, tmp_path, "lighting_panel")

    panel.elevation.setValue(55.0)                        # the first edit copies both lights
    lights = settings().lights
    assert lights is not None and len(lights) == 2
    assert angles_of(lights[0]["direction"]) == pytest.approx((0.0, 55.0), abs=1e-6)
    assert np.allclose(lights[1]["position"], LAMP["position"]) and lights[1]["kind"] == "lamp"
    assert "pixel" not in lights[0] and "elevation_deg" not in lights[0]   # derived keys are not stored
    assert not panel.banner.isHidden() and panel.banner_label.text() == STALE_TEXT
    with qtbot.waitSignal(panel.process_requested, timeout=1000):
        panel.process_button.click()
    screenshot(panel, tmp_path, "lighting_panel_stale")

    context.undo_stack.undo()
    assert settings().lights is None and panel.banner.isHidden()
    assert panel.elevation.value() == pytest.approx(30.0, abs=0.05)


def test_lighting_panel_handles_add_and_ground(qtbot, context, tmp_path):
    from panocomp.app.editor.lighting_panel import LightingPanel
    from panocomp.app.pipeline.light_edit import angles_of, direction_from_angles

    panel = LightingPanel(context)
    qtbot.addWidget(panel)
    results_read(qtbot, context)
    panel.resize(340, 720)
    panel.show()
    settings = lambda: context.document.project.settings
    with qtbot.waitSignal(panel.light_selected, timeout=1000):
        panel.select_light(1)
    assert panel.current_light() == 1 and not panel.distance.isHidden()   # a lamp has a distance
    screenshot(panel, tmp_path, "lighting_panel_lamp")
    steps = context.undo_stack.count()
    for el in (10.0, 20.0, 40.0):                         # one drag of the lamp's handle: one step
        assert panel.set_light_direction(1, direction_from_angles(90.0, el), merge_key="drag-1")
    assert context.undo_stack.count() == steps + 1
    lamp = settings().lights[1]
    assert angles_of(lamp["direction"]) == pytest.approx((90.0, 40.0), abs=1e-6)
    ref = panel.state.reference                           # the lamp kept its distance as it turned
    before = np.linalg.norm(np.subtract(LAMP["position"], ref))
    assert np.linalg.norm(np.subtract(lamp["position"], ref)) == pytest.approx(before)

    panel.distance.setValue(4.0)                          # metres (the project's scale is 1 m per unit)
    assert np.linalg.norm(np.subtract(settings().lights[1]["position"], ref)) == pytest.approx(4.0, abs=1e-3)
    assert panel.set_light_colour(0, (1.0, 0.5, 0.25))
    assert settings().lights[0]["intensity"] == pytest.approx([2.0, 1.0, 0.5])
    assert panel.add_light() and len(settings().lights) == 3 and panel.lights_list.currentRow() == 2
    errors = []
    context.error.connect(errors.append)
    assert not panel.refit_ground([4, 7]) and "at least 3" in errors[-1]
    panel.set_picked_points([7, 2, 4, 2])
    assert panel.refit_button.isEnabled()
    panel.refit_button.click()
    assert settings().ground_selection == [2, 4, 7]
    assert "3 picked points" in panel.ground_label.text()
    while context.undo_stack.canUndo():
        context.undo_stack.undo()
    assert settings().ground_selection is None and settings().lights is None
    assert "Camera 1.50 m above the floor" in panel.ground_label.text()


def test_lighting_panel_uses_the_users_hdri(qtbot, context, tmp_path, monkeypatch):
    from panocomp.app.editor import lighting_panel
    from panocomp.app.editor.lighting_panel import LightingPanel

    hdri = context.document.project.root / "place.hdr"
    cv2.imwrite(str(hdri), np.full((16, 32, 3), 0.5, np.float32))
    panel = LightingPanel(context)
    qtbot.addWidget(panel)
    results_read(qtbot, context)
    assert "recovered" in panel.hdri_label.text() and not panel.hdri_clear.isEnabled()
    monkeypatch.setattr(lighting_panel, "ask_hdri_file", lambda parent, start="": "")
    assert not panel.choose_hdri()                       # cancelled: nothing changes
    monkeypatch.setattr(lighting_panel, "ask_hdri_file", lambda parent, start="": str(hdri))
    assert panel.choose_hdri()
    assert context.document.project.settings.hdri == "place.hdr"        # stored relative to the project
    assert panel.hdri_label.text().startswith("place.hdr") and "Process" in panel.hdri_label.text()
    monkeypatch.setattr(lighting_panel, "ask_hdri_file", lambda parent, start="": str(tmp_path / "x.png"))
    with qtbot.waitSignal(context.error, timeout=1000) as said:
        assert not panel.choose_hdri()                   # not an HDR file: refused with a message
    assert "settings.hdri" in said.args[0]
    context.undo_stack.undo()
    assert context.document.project.settings.hdri is None and "recovered" in panel.hdri_label.text()


def test_lighting_panel_sets_the_camera_response(qtbot, context, tmp_path, monkeypatch):
    from panocomp.app.editor import camera_response_controls
    from panocomp.app.editor.lighting_panel import LightingPanel

    settings = lambda: context.document.project.settings      # noqa: E731
    panel = LightingPanel(context)
    qtbot.addWidget(panel)
    results_read(qtbot, context)
    assert panel.camera.response.currentData() == "auto"
    panel.camera.response.setCurrentIndex(panel.camera.response.findData("rec709"))
    panel.camera.response.activated.emit(panel.camera.response.currentIndex())       # what picking it in the list does
    assert settings().camera_response == "rec709"
    panel.camera.response.setEditText("shoulder:6")                            # another curve, typed in
    panel.camera.response.lineEdit().editingFinished.emit()
    assert settings().camera_response == "shoulder:6"
    panel.camera.response.setEditText("sepia")
    with qtbot.waitSignal(context.error, timeout=1000) as said:
        panel.camera.response.lineEdit().editingFinished.emit()
    assert "camera_response" in said.args[0] and settings().camera_response == "shoulder:6"
    assert panel.camera.response.currentText() == "shoulder:6"                 # the box shows what holds
    table = context.document.project.root / "camera.csv"
    table.write_text("\n".join(str((k / 255) ** 2.2) for k in range(256)))
    monkeypatch.setattr(camera_response_controls, "ask_response_file", lambda parent, start="": str(table))
    assert panel.camera.choose_response_file()
    assert settings().camera_response == "camera.csv"                  # stored relative to the project
    from panocomp.engine.camera_response import parse_response

    shots = bracketed_photos(tmp_path, parse_response("gamma:2.2"), [0.25, 1.0, 4.0], exif=True)
    monkeypatch.setattr(camera_response_controls, "ask_bracket_photos", lambda parent, start="": [str(p) for p in shots])
    assert panel.camera.measure_response()                                        # measured off the UI thread
    qtbot.waitUntil(lambda: settings().camera_response == "camera_response.csv", timeout=10000)
    measured = parse_response("camera_response.csv", root=context.document.project.root)
    assert measured.table[128, 1] == pytest.approx((128 / 255) ** 2.2, rel=0.05) and panel.camera.response_photos.isEnabled()
    assert panel.camera.measure_response()                                 # again: a new file, the old one kept
    qtbot.waitUntil(lambda: settings().camera_response == "camera_response_2.csv", timeout=10000)
    monkeypatch.setattr(camera_response_controls, "ask_bracket_photos", lambda parent, start="": [str(shots[0])])
    with qtbot.waitSignal(context.error, timeout=10000) as said:
        panel.camera.measure_response()                                           # one photo: refused, said why
    assert "at least two images" in said.args[0]
    for expected in ("camera_response.csv", "camera.csv", "shoulder:6", "rec709", "auto"):
        context.undo_stack.undo()
        assert settings().camera_response == expected
    assert panel.camera.response.currentData() == "auto"


# --------------------------------------------------------------------------------------------
# thumbnails


def blue_box(path: Path) -> Path:
    """write_box_gltf's box, painted blue: where it is drawn shows whatever the light (the
    backdrop and its shadow stay grey)."""
    from gltf_builder import GltfBuilder

    lo, hi = np.array([-0.2, 0.3, -0.1], np.float32), np.array([0.4, 0.9, 0.3], np.float32)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32)
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
             [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    b = GltfBuilder()
    blue = b.material(pbrMetallicRoughness={"baseColorFactor": [0.05, 0.2, 0.9, 1.0], "metallicFactor": 0.0})
    b.node(mesh=b.mesh(b.primitive(np.where(corners > 0, hi, lo), indices=faces, material=blue)), name="box")
    b.scene([0])
    path.parent.mkdir(parents=True, exist_ok=True)
    return b.write_glb(path)


@gl
def test_thumbnail_cli_frames_the_model(tmp_path, capsys):
    from panocomp.app.cli import main

    model = blue_box(tmp_path / "box.glb")
    out = tmp_path / "thumb.png"
    assert main(["thumbnail", str(model), str(out), "--size", "64"]) == 0
    assert out.stat().st_size > 0
    img = cv2.imread(str(out)).astype(np.int32)          # BGR
    assert img.shape == (64, 64, 3)
    drawn = img[..., 0] - img[..., 2] > 40               # blue: the box, not the grey backdrop or shadow
    assert drawn[24:40, 24:40].all()                     # the box covers the centre …
    for corner in (drawn[:5, :5], drawn[:5, -5:], drawn[-5:, :5], drawn[-5:, -5:]):
        assert not corner.any()                          # … and leaves the corners to the backdrop
    rows, cols = np.nonzero(drawn)
    assert rows.min() > 0 and cols.min() > 0 and rows.max() < 63 and cols.max() < 63   # framed, not cut
    assert drawn.mean() > 0.3                            # and not lost in the middle
    assert np.ptp(img[~drawn].mean(axis=1)) < 120        # the rest a grey backdrop (its shadow included)


def test_thumbnail_cli_refuses_a_bad_file(tmp_path, capsys):
    from panocomp.app.cli import main

    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a model at all")
    assert main(["thumbnail", str(bad), str(tmp_path / "t.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("panocomp: error:") and str(bad) in err[0]
    assert not (tmp_path / "t.png").exists()
    assert main(["thumbnail", str(tmp_path / "notes.txt"), str(tmp_path / "t.png")]) == 2
    assert "expected a glTF model" in capsys.readouterr().err


@gl
def test_assets_panel_thumbnails_drag_and_add(qtbot, context, tmp_path):
    from PySide6.QtCore import Qt

    from panocomp.app.editor.assets_panel import ROLE_PATH, AssetsPanel

    models = context.document.project.root / "models"
    blue_box(models / "box.glb")
    write_box_gltf(models / "crate.gltf", lo=(-0.5, 0.0, -0.5), hi=(0.5, 0.4, 0.5))
    (models / "broken.glb").write_bytes(b"glTF" + b"\0" * 8)
    (models / "readme.txt").write_text("not a model")
    cache = tmp_path / "thumbs"
    panel = AssetsPanel(context, cache_dir=cache)
    qtbot.addWidget(panel)
    panel.resize(420, 300)
    panel.show()
    assert panel.objectName() == "assets" and panel.folder == models     # the project's models/ folder
    assert [p.name for p in panel.paths()] == ["box.glb", "broken.glb", "crate.gltf"]
    qtbot.waitUntil(lambda: panel.pending() == 0, timeout=60000)
    assert panel.thumbnail_state(models / "box.glb") == "ready"
    assert panel.thumbnail_state(models / "crate.gltf") == "ready"
    broken = panel.item(models / "broken.glb")
    assert broken.data(Qt.UserRole + 2) == "error"
    assert "\n" not in broken.toolTip() and "GLB" in broken.toolTip()
    assert len(list(cache.glob("*.png"))) == 2
    screenshot(panel, tmp_path, "assets_panel")

    box = panel.item(models / "box.glb")
    urls = panel.list.mimeData([box]).urls()
    assert [u.toLocalFile() for u in urls] == [box.data(ROLE_PATH)] and urls[0].scheme() == "file"

    errors = []
    context.error.connect(errors.append)
    context.document.set_frame(3)
    rect = panel.list.visualItemRect(box)
    qtbot.mouseClick(panel.list.viewport(), Qt.LeftButton, pos=rect.center())   # as a mouse does:
    qtbot.mouseDClick(panel.list.viewport(), Qt.LeftButton, pos=rect.center())  # press, then double
    objs = context.document.objects
    assert errors == []
    assert len(objs) == 1 and objs[0].asset.endswith("box.glb")
    assert objs[0].position[1] == pytest.approx(-0.3)     # resting on the floor y = 0 (the box starts at 0.3)
    context.undo_stack.undo()
    assert context.document.objects == []

    shutil.copy(models / "box.glb", models / "copy.glb")   # the folder is watched
    qtbot.waitUntil(lambda: panel.thumbnail_state(models / "copy.glb") == "ready", timeout=60000)
    again = AssetsPanel(context, cache_dir=cache)           # cached: no worker runs again
    qtbot.addWidget(again)
    assert again.pending() == 0 and again.thumbnail_state(models / "box.glb") == "ready"
    assert again.thumbnail_state(models / "broken.glb") == "error"
