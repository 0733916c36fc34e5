"""The editor's timeline (with the shared playback), outliner and inspector, driven as a user would
(pytest-qt under Xvfb), on a small processed project with one box in it."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import QPoint, Qt  # noqa: E402
from PySide6.QtWidgets import (QAbstractItemView, QDockWidget, QDoubleSpinBox, QLabel,  # noqa: E402
                               QLineEdit, QMainWindow)

from panocomp.app.pipeline import edits, scene_edit  # noqa: E402
from panocomp.app.pipeline.document import SceneDocument  # noqa: E402
from panocomp.app.pipeline.proxy import ensure_proxy  # noqa: E402
from panocomp.engine.scene import channel_at, quat_from_yaw_pitch_roll, yaw_pitch_roll  # noqa: E402

from editor_testing import results_read  # noqa: E402
from scene_inputs import FPS, FRAMES, make_project, write_box_gltf, write_entries  # noqa: E402

MPU = 2.0            # metres per scene unit: what the inspector shows is twice what is stored


def _lights(folder: Path):
    """A light entry the compositor can read too: one sun, three uniform probes along the path."""
    import json

    from panocomp.lighting.prefilter import prefilter_ggx
    from panocomp.lighting.sh import project_sh9

    (folder / "probes").mkdir()
    chain = prefilter_ggx(np.full((32, 64, 3), 0.4, np.float32), levels=3, base_width=32)
    chain.save(folder / "probes" / "probe_ggx.npz")
    sh9 = project_sh9(chain.mips[0]).tolist()
    (folder / "probes" / "probes.json").write_text(json.dumps({"schema_version": 1, "itm": ["test"], "probes": [
        {"frame": 4 * i, "position": [0.4 * i, 1.5, 0.0], "exr": "probe.exr", "ggx": "probe_ggx.npz", "sh9": sh9}
        for i in range(3)]}))
    (folder / "lights.json").write_text(json.dumps({"schema_version": 1, "source": "estimated", "lights": [
        {"kind": "sun", "direction": [0.5, 0.7071067811865476, -0.5], "intensity": [3.0, 3.0, 3.0]}]}))


@pytest.fixture()
def context(tmp_path, qtbot):
    from panocomp.app.editor.context import EditorContext

    project = make_project(tmp_path)
    write_entries(project, metres_per_unit=MPU, more_light_files=_lights)
    ensure_proxy(project)
    box = write_box_gltf(project.root / "models" / "box.gltf")
    doc = SceneDocument(project)
    scene_edit.add_object(doc, box, at=[1.0, 0.0, -4.0], name="box")     # metres
    scene_edit.add_object(doc, box, at=[-1.0, 0.0, -4.0], name="crate")
    doc.select([])
    ctx = EditorContext(doc)
    yield ctx
    from panocomp.app.editor.playback import Playback

    for pb in ctx.findChildren(Playback):          # their decode threads
        pb.close()



def screenshot(widget, tmp_path: Path, name: str) -> Path:
    """The widget as the user sees it, in tmp_path and in $PANOCOMP_SCREENSHOTS when set."""
    path = tmp_path / f"{name}.png"
    image = widget.grab()
    assert image.save(str(path))
    if os.environ.get("PANOCOMP_SCREENSHOTS"):
        out = Path(os.environ["PANOCOMP_SCREENSHOTS"])
        out.mkdir(parents=True, exist_ok=True)
        image.save(str(out / f"{name}.png"))
    return path


def window_with(qtbot, widget, title: str, size=(900, 140)) -> QMainWindow:
    win = QMainWindow()
    win.setWindowTitle(title)
    win.setCentralWidget(widget)
    win.resize(*size)
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    win.activateWindow()                                 # shortcuts need the active window
    qtbot.waitUntil(win.isActiveWindow, timeout=3000)
    return win


# -- timeline and playback ------------------------------------------------------------------------


def test_play_follows_the_clock_and_stops_on_the_last_frame(context, qtbot, tmp_path):
    from panocomp.app.editor.timeline import Timeline

    timeline = Timeline(context)
    win = window_with(qtbot, timeline, "timeline")       # kept: the window owns the timeline
    assert win.isVisible()
    pb = timeline.playback
    seen = []
    pb.frame_ready.connect(lambda i, img, proxy: seen.append((i, time.monotonic(), proxy, img.shape)))
    qtbot.waitUntil(lambda: pb.shown_frame == 0, timeout=5000)
    t0 = time.monotonic()
    qtbot.keyClick(win, Qt.Key_Space)                   # the window-level shortcut
    assert pb.is_playing()
    with qtbot.waitSignal(pb.playing_changed, timeout=15000) as stopped:
        pass
    elapsed = time.monotonic() - t0
    assert stopped.args == [False]
    assert context.document.frame == FRAMES - 1 == pb.shown_frame
    played = [(i, t) for i, t, proxy, _ in seen if t >= t0]
    frames = [i for i, _ in played]
    assert frames == sorted(frames) and len(set(frames)) == len(frames)     # forward, no repeats
    # never ahead of the clock: frame i is on screen no earlier than i / fps after the start
    assert all(t - t0 >= i / FPS - 0.03 for i, t in played)
    assert (FRAMES - 1) / FPS - 0.05 <= elapsed < (FRAMES - 1) / FPS + 5.0
    assert len(frames) >= FRAMES // 3                   # a loaded machine may drop some, not most
    assert timeline.frame_spin.value() == FRAMES - 1 and timeline.timecode.text() == "00:00:01:01"
    assert not any(proxy for _, _, proxy, _ in seen)


def test_scrubbing_shows_the_proxy_then_the_full_frame(context, qtbot, tmp_path):
    from panocomp.app.editor.playback import Playback
    from panocomp.app.editor.timeline import Timeline

    # no read-ahead: the frames scrubbed to are not decoded yet (else the full frame is shown at once)
    timeline = Timeline(context, Playback(context, cache_frames=0))
    win = window_with(qtbot, timeline, "timeline")
    pb = timeline.playback
    qtbot.waitUntil(lambda: pb.shown_frame == 0, timeout=5000)
    assert pb.has_proxy
    full_shape = pb.current_image().shape
    got = []
    pb.frame_ready.connect(lambda i, img, proxy: got.append((i, proxy, img.shape)))
    bar = timeline.bar
    y = bar.height() // 2
    qtbot.mousePress(bar, Qt.LeftButton, pos=QPoint(int(bar.x_of(2)), y))
    qtbot.mouseMove(bar, QPoint(int(bar.x_of(6)), y))
    target = bar.frame_at(int(bar.x_of(9)))
    qtbot.mouseMove(bar, QPoint(int(bar.x_of(9)), y))
    assert context.document.frame == target == 9         # the head moves with the mouse at once
    qtbot.waitUntil(lambda: any(i == 9 and proxy for i, proxy, _ in got), timeout=5000)
    proxy_shape = next(s for i, p, s in got if i == 9 and p)
    assert proxy_shape[0] <= full_shape[0]
    assert timeline.quality.text() == "proxy"
    screenshot(win, tmp_path, "timeline_scrubbing")
    qtbot.mouseRelease(bar, Qt.LeftButton, pos=QPoint(int(bar.x_of(9)), y))
    qtbot.waitUntil(lambda: pb.shown_frame == 9 and not pb.shown_is_proxy, timeout=5000)
    assert pb.current_image().shape == full_shape and timeline.quality.text() == ""
    # the full frame is frame 9 of the video: its white bar at column 45 (scene_inputs.write_video)
    img = pb.current_image()
    assert img[:, 45:53].mean() > 200 and img[:, 20:30].mean() < 60
    timeline.step_back_action.trigger()
    assert context.document.frame == 8
    qtbot.waitUntil(lambda: pb.shown_frame == 8 and not pb.shown_is_proxy, timeout=5000)
    context.document.set_frame(3)                       # someone else moves the head: followed
    qtbot.waitUntil(lambda: pb.shown_frame == 3, timeout=5000)
    assert timeline.frame_spin.value() == 3


def test_keyframe_markers_follow_the_selection_and_in_out_is_undoable(context, qtbot, tmp_path):
    from panocomp.app.editor.timeline import Timeline

    doc = context.document
    timeline = Timeline(context)
    win = window_with(qtbot, timeline, "timeline", (1000, 90))
    assert timeline.bar.keys == []
    doc.select(["box"])
    doc.set_frame(2)
    qtbot.keyClick(win, Qt.Key_I)
    doc.set_frame(7)
    assert context.push(edits.transform(doc, "box", position=[0.0, 0.0, -1.0]))   # auto-keyed at 7
    assert [int(round(k.time * FPS)) for k in doc.object("box").keyframes] == [2, 7]
    assert timeline.bar.keys == [2, 7]
    doc.select(["crate"])
    assert timeline.bar.keys == []
    doc.select(["box", "crate"])
    assert timeline.bar.keys == [2, 7]

    stack = context.undo_stack
    n = stack.count()
    timeline.set_in(3)
    doc.set_frame(9)
    timeline.set_out_action.trigger()
    assert (doc.project.settings.export.in_frame, doc.project.settings.export.out_frame) == (3, 9)
    assert timeline.bar.in_out == (3, 9) and timeline.in_spin.value() == 3 and timeline.out_spin.value() == 9
    assert stack.count() == n + 2
    screenshot(win, tmp_path, "timeline_keys_range")
    stack.undo()
    assert doc.project.settings.export.out_frame is None and timeline.bar.in_out == (3, FRAMES - 1)
    assert timeline.out_spin.text() == "out: end"
    stack.undo()
    assert doc.project.settings.export.in_frame == 0 and timeline.in_spin.value() == 0
    stack.redo()
    assert doc.project.settings.export.in_frame == 3
    timeline.out_spin.setValue(1)                       # an out before the in: the in goes back to 0
    assert (doc.project.settings.export.in_frame, doc.project.settings.export.out_frame) == (0, 1)
    stack.undo()
    assert (doc.project.settings.export.in_frame, doc.project.settings.export.out_frame) == (3, None)


# -- outliner -------------------------------------------------------------------------------------


def test_outliner_lists_the_scene_and_edits_are_undoable(context, qtbot, tmp_path):
    from panocomp.app.editor.outliner import Outliner

    doc = context.document
    outliner = Outliner(context)
    win = window_with(qtbot, outliner, "outliner", (300, 330))
    results_read(qtbot, context)
    groups = outliner.groups
    assert groups["Objects"].text(0) == "Objects (2)"
    assert [groups["Objects"].child(i).text(0) for i in range(2)] == ["box", "crate"]
    assert groups["Lights"].childCount() == 1 and groups["Lights"].child(0).text(0).startswith("Sun")
    assert groups["Probes"].text(0) == "Probes (3)"
    assert "y = 0" in groups["Ground plane"].child(0).text(0)

    # visibility: the checkbox, undoable
    item = outliner.object_item("crate")
    item.setCheckState(0, Qt.Unchecked)
    assert doc.object("crate").visible is False
    context.undo_stack.undo()
    assert doc.object("crate").visible is True and item.checkState(0) == Qt.Checked

    # rename by double-click: the editor opens, typing + Enter renames; a taken name is refused
    errors = []
    context.error.connect(errors.append)
    rect = outliner.tree.visualItemRect(item)
    qtbot.mouseClick(outliner.tree.viewport(), Qt.LeftButton, pos=rect.center())
    qtbot.mouseDClick(outliner.tree.viewport(), Qt.LeftButton, pos=rect.center())
    assert outliner.tree.state() == QAbstractItemView.EditingState
    editor = outliner.tree.viewport().findChild(QLineEdit)
    assert editor is not None and editor.text() == "crate"
    editor.selectAll()
    qtbot.keyClicks(editor, "barrel")
    qtbot.keyClick(editor, Qt.Key_Return)              # the delegate commits on a queued call
    qtbot.waitUntil(lambda: doc.object("crate").name == "barrel")
    assert item.text(0) == "barrel"
    assert not outliner.rename("crate", "box") and errors and "box" in errors[-1]
    assert item.text(0) == "barrel"
    context.undo_stack.undo()
    assert doc.object("crate").name == "crate" and item.text(0) == "crate"

    # selection both ways
    doc.select(["box"])
    assert outliner.selected_ids() == ["box"]
    outliner.tree.clearSelection()
    outliner.object_item("crate").setSelected(True)
    assert doc.selection == ("crate",)
    screenshot(win, tmp_path, "outliner")

    # Delete removes the selection; undo puts it back in its place
    outliner.tree.setFocus()
    qtbot.keyClick(outliner.tree, Qt.Key_Delete)
    assert [o.id for o in doc.objects] == ["box"] and groups["Objects"].text(0) == "Objects (1)"
    context.undo_stack.undo()
    assert [o.id for o in doc.objects] == ["box", "crate"]
    assert [groups["Objects"].child(i).text(0) for i in range(2)] == ["box", "crate"]


# -- inspector ------------------------------------------------------------------------------------


def _spin(inspector, name) -> QDoubleSpinBox:
    spin = inspector.findChild(QDoubleSpinBox, name)
    assert spin is not None, name
    return spin


def test_inspector_shows_metres_and_degrees_and_edits_move_the_object(context, qtbot, tmp_path):
    from panocomp.app.editor.inspector import Inspector

    doc = context.document
    stored = doc.object("box").position
    assert np.allclose(stored, np.array([1.0, 0.0, -4.0]) / MPU)            # scene units
    q = quat_from_yaw_pitch_roll(*np.radians([30.0, 10.0, -5.0]))
    assert context.push(edits.transform(doc, "box", rotation=q))
    inspector = Inspector(context)
    results_read(qtbot, context)
    win = window_with(qtbot, inspector, "inspector", (380, 640))
    assert inspector.stack.currentIndex() == 0                              # nothing selected
    doc.select(["box"])
    assert inspector.stack.currentIndex() == 1 and inspector.title.text() == "box"
    assert inspector.units.text() == "metres"
    assert [_spin(inspector, f"position_{a}").value() for a in "xyz"] == pytest.approx([1.0, 0.0, -4.0])
    assert _spin(inspector, "position_x").suffix() == " m"
    assert [_spin(inspector, f"rotation_{a}").value() for a in ("yaw", "pitch", "roll")] == \
        pytest.approx([30.0, 10.0, -5.0], abs=0.051)

    # typing a position (metres) moves the object (scene units), one undo step
    n = context.undo_stack.count()
    spin = _spin(inspector, "position_x")
    spin.setFocus()
    spin.lineEdit().selectAll()
    qtbot.keyClicks(spin.lineEdit(), "2.5")
    qtbot.keyClick(spin.lineEdit(), Qt.Key_Return)
    assert doc.object("box").position == pytest.approx([2.5 / MPU, 0.0, -4.0 / MPU])
    # the arrows of one focus session are one step too
    for _ in range(3):
        spin.stepBy(1)
    assert doc.object("box").position[0] == pytest.approx((2.5 + 0.15) / MPU)
    assert context.undo_stack.count() == n + 2
    context.undo_stack.undo()
    assert doc.object("box").position[0] == pytest.approx(2.5 / MPU) and spin.value() == pytest.approx(2.5)
    context.undo_stack.undo()
    assert doc.object("box").position == pytest.approx(stored) and spin.value() == pytest.approx(1.0)

    # yaw in degrees; the other angles stay
    yaw = _spin(inspector, "rotation_yaw")
    yaw.setValue(-60.0)
    assert np.degrees(yaw_pitch_roll(doc.object("box").rotation)) == pytest.approx([-60.0, 10.0, -5.0], abs=1e-6)

    # material overrides and their clearing, visibility, shadows
    inspector.roughness.check.setChecked(True)
    _spin(inspector, "roughness_value").setValue(0.25)
    assert doc.object("box").material.roughness == pytest.approx(0.25)
    inspector.roughness.check.setChecked(False)
    assert doc.object("box").material.roughness is None
    assert inspector.set_tint([1.0, 0.2, 0.1]) and doc.object("box").material.tint == [1.0, 0.2, 0.1]
    assert inspector.tint.text().startswith("#")
    inspector.cast_shadows.setChecked(False)
    assert doc.object("box").cast_shadows is False
    assert inspector.clip.count() == 1 and not inspector.clip.isEnabled()   # the box has no animations
    screenshot(win, tmp_path, "inspector")
    for _ in range(4):
        context.undo_stack.undo()
    assert doc.object("box").material.tint is None and doc.object("box").cast_shadows is True


def test_inspector_follows_the_play_head_on_animated_channels(context, qtbot, tmp_path):
    from panocomp.app.editor.inspector import Inspector

    doc = context.document
    doc.select(["box"])
    doc.set_frame(0)
    context.push(edits.insert_keyframe(doc, "box"))
    doc.set_frame(10)
    context.push(edits.transform(doc, "box", position=[3.0 / MPU, 0.0, -4.0 / MPU]))   # keyed at 10
    inspector = Inspector(context)
    results_read(qtbot, context)
    win = window_with(qtbot, inspector, "inspector", (380, 640))
    x = _spin(inspector, "position_x")
    assert x.value() == pytest.approx(3.0) and inspector.keys["position"].state == "keyed"
    doc.set_frame(5)
    assert x.value() == pytest.approx(2.0) and inspector.keys["position"].state == "animated"
    assert inspector.keys["rotation"].state == "animated"        # I keyed all three channels
    screenshot(win, tmp_path, "inspector_animated")
    x.setValue(1.0)                                              # at frame 5: a new key there
    frames = [int(round(k.time * FPS)) for k in doc.object("box").keyframes]
    assert frames == [0, 5, 10] and inspector.keys["position"].state == "keyed"
    assert channel_at(doc.object("box"), "position", 0.5)[0] == pytest.approx(1.0 / MPU)
    context.undo_stack.undo()
    assert [int(round(k.time * FPS)) for k in doc.object("box").keyframes] == [0, 10]
    assert x.value() == pytest.approx(2.0)


def test_panels_rebind_to_a_new_document(context, qtbot, tmp_path):
    from panocomp.app.editor.inspector import Inspector
    from panocomp.app.editor.outliner import Outliner
    from panocomp.app.editor.timeline import Timeline

    win = QMainWindow()
    qtbot.addWidget(win)
    timeline, outliner, inspector = Timeline(context), Outliner(context), Inspector(context)
    view = QLabel("(viewport)")
    view.setAlignment(Qt.AlignCenter)
    win.setCentralWidget(view)
    for title, w, area in (("Outliner", outliner, Qt.LeftDockWidgetArea),
                           ("Inspector", inspector, Qt.RightDockWidgetArea),
                           ("Timeline", timeline, Qt.BottomDockWidgetArea)):
        dock = QDockWidget(title, win)
        dock.setWidget(w)
        win.addDockWidget(area, dock)
    win.resize(1200, 600)
    win.show()
    results_read(qtbot, context)
    old = context.document
    old.select(["box"])
    assert inspector.object_id == "box"
    qtbot.waitExposed(win)
    screenshot(win, tmp_path, "panels")
    (tmp_path / "other").mkdir()
    other = SceneDocument(make_project(tmp_path / "other"))
    context.set_document(other)
    assert outliner.groups["Objects"].text(0) == "Objects (0)" and inspector.stack.currentIndex() == 0
    results_read(qtbot, context)
    assert outliner.groups["Lights"].child(0).text(0) == "not processed yet"
    old.select(["crate"])                              # the old document is no longer observed
    assert inspector.object_id is None and outliner.selected_ids() == []
    qtbot.waitUntil(lambda: timeline.playback.shown_frame == 0, timeout=5000)
    assert not timeline.playback.has_proxy
    screenshot(win, tmp_path, "panels_new_document")


def test_inspector_lists_the_models_animations_and_sets_clip_and_speed(context, qtbot, tmp_path):
    from gltf_builder import GltfBuilder

    from panocomp.app.editor.inspector import REST_POSE, Inspector

    b = GltfBuilder()
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32) * 0.5
    node = b.node(mesh=b.mesh(b.primitive(corners, indices=[[0, 1, 3], [0, 3, 2]])), name="bob")
    b.scene([node])
    for name in ("bounce", None):                       # an unnamed animation cannot be chosen by name
        i = b.animation([(node, "translation", [0.0, 1.0], [[0, 0, 0], [0, 1, 0]], "LINEAR")])
        if name:
            b.json["animations"][i]["name"] = name
    model = b.write_gltf(context.document.project.root / "models" / "bob.gltf")
    doc = context.document
    scene_edit.add_object(doc, model, at=[0.0, 0.0, -3.0], name="bob")
    inspector = Inspector(context)
    results_read(qtbot, context)
    win = window_with(qtbot, inspector, "inspector", (380, 760))
    doc.select(["bob"])
    clip = inspector.clip
    assert [clip.itemText(i) for i in range(clip.count())] == [REST_POSE, "bounce", "animation 1 (unnamed)"]
    assert clip.isEnabled() and not clip.model().item(2).isEnabled() and not inspector.speed.isEnabled()
    clip.setCurrentIndex(1)
    clip.activated.emit(1)                              # what choosing it in the popup does
    assert doc.object("bob").animation.clip == "bounce" and inspector.speed.isEnabled()
    inspector.speed.setValue(2.0)
    assert doc.object("bob").animation.speed == 2.0
    screenshot(win, tmp_path, "inspector_animation")
    context.undo_stack.undo()
    context.undo_stack.undo()
    assert doc.object("bob").animation.clip is None and clip.currentText() == REST_POSE
