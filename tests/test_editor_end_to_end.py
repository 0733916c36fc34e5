"""The editor end to end, driven as a user would (pytest-qt under Xvfb, the real MainWindow): a new
project from a `panocomp synth` video, Process from the tasks panel, a glTF dropped onto the view,
moved with the gizmo and with G + X, keyed at two frames and scrubbed between them (where the box is
drawn is checked against engine.geometry's projection of the interpolated position, never the
renderer), every step undone and redone, saved, closed, reopened the same, and a range exported
and read back. Screenshots of the main states go to $PANOCOMP_SCREENSHOTS when it is set (the
committed ones: PANOCOMP_SCREENSHOTS=bench/results/editor), else to the test's temporary folder;
look at them."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QEvent, QMimeData, QPoint, QPointF, Qt, QUrl  # noqa: E402
from PySide6.QtGui import QDragEnterEvent, QDropEvent, QImage, QMouseEvent  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from panocomp.app.editor.main_window import MainWindow  # noqa: E402
from panocomp.app.pipeline.scene_edit import scene_world  # noqa: E402
from panocomp.engine.geometry import (bearing_to_perspective, perspective_grid_bearings,  # noqa: E402
                                      perspective_to_bearing, sample_equirect)
from panocomp.engine.scene import channel_at  # noqa: E402

from editor_testing import install_dialogs  # noqa: E402
from gl_skip import gl  # noqa: E402
from scene_inputs import write_box_gltf  # noqa: E402

pytestmark = gl
ROOT = Path(__file__).resolve().parents[1]
SHOTS = Path(os.environ["PANOCOMP_SCREENSHOTS"]) if os.environ.get("PANOCOMP_SCREENSHOTS") else None
WINDOW = (1280, 800)
BOX = (0.12, 0.3)      # half width and height of the box, in camera heights (SfM's scale varies)
KEYS = (4, 12)         # the two keyframes' frames
PROCESS_TIMEOUT_MS = 120_000


@pytest.fixture
def dialogs(monkeypatch, tmp_path):
    return install_dialogs(monkeypatch, tmp_path)


# --- what is on screen ---------------------------------------------------------------------------

def settle():
    for _ in range(4):
        QApplication.processEvents()
        time.sleep(0.03)


def shoot(window, name: str) -> Path:
    """The window as on screen (the GL viewport included), into SHOTS or the temporary folder."""
    settle()
    folder = SHOTS or Path(tempfile.gettempdir()) / "panocomp-editor-shots"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    assert window.screen().grabWindow(window.winId()).save(str(path))
    return path


def grab(vp) -> np.ndarray:
    img = vp.grabFramebuffer().convertToFormat(QImage.Format_RGB888)
    w, h = img.width(), img.height()
    buf = np.frombuffer(img.constBits(), np.uint8, count=img.bytesPerLine() * h).reshape(h, img.bytesPerLine())
    return buf[:, : 3 * w].reshape(h, w, 3).copy()


def send_mouse(vp, kind, x, y, button=Qt.NoButton, buttons=Qt.NoButton):
    pos = QPointF(x, y)
    QApplication.sendEvent(vp, QMouseEvent(kind, pos, vp.mapToGlobal(pos), button, buttons, Qt.NoModifier))


def wait_full_frame(qtbot, vp, frame: int) -> None:
    """Until the viewport shows ``frame`` at full resolution (not the proxy, not the half-size
    frame it draws while the user interacts)."""
    qtbot.waitUntil(lambda: vp._video[0] == frame and not vp._video[2] and not vp._settle.isActive(),
                    timeout=15000)


class Eye:
    """engine.geometry's view of the processed shot: the levelled camera path of the light stage
    and the viewport's look direction."""

    def __init__(self, vp):
        self.vp = vp
        self.world = scene_world(vp.document.project)
        self.traj = self.world.trajectory

    def pixel(self, point, frame: int) -> tuple[float, float]:
        cam = self.vp.camera
        w, h = self.vp.device_size()
        u, v, front = bearing_to_perspective(np.asarray(point, np.float64) - self.traj.centres[frame],
                                             cam.yaw, cam.pitch, cam.fov, w, h)
        assert front
        return float(u), float(v)

    def floor_hit(self, x: float, y: float, frame: int) -> np.ndarray:
        cam = self.vp.camera
        c = self.traj.centres[frame]
        d = perspective_to_bearing(x, y, cam.yaw, cam.pitch, cam.fov, *self.vp.device_size())
        return c + d * ((self.world.floor_y - c[1]) / d[1])

    def background(self, frame: int) -> np.ndarray:
        """The video frame through the levelled view, as engine.geometry samples it."""
        from panocomp.engine.video import VideoReader

        with VideoReader(self.vp.document.project.video_path) as reader:
            video = reader.read(frame)
        cam = self.vp.camera
        bearings = perspective_grid_bearings(cam.yaw, cam.pitch, cam.fov, *self.vp.device_size())
        return sample_equirect(video, bearings @ self.traj.rotations[frame])

    def drawn_centre(self, frame: int) -> np.ndarray:
        """The middle of the pixels where the shot differs from the plain video frame (the box)."""
        diff = np.abs(grab(self.vp).astype(int) - self.background(frame).astype(int)).max(axis=2)
        ys, xs = np.nonzero(diff > 40)
        assert len(xs) > 30, "the box is not drawn"
        return np.array([np.median(xs) + 0.5, np.median(ys) + 0.5])


def box_middle(position, height: float) -> np.ndarray:
    return np.asarray(position, np.float64) + [0.0, 0.5 * height, 0.0]


def position(doc, box) -> np.ndarray:
    return np.asarray(doc.object(box).position, np.float64)


def undo_redo(qtbot, window, what: str, before, after) -> None:
    """Ctrl+Z brings the state before ``what`` back (``before()`` holds), Ctrl+Shift+Z the state
    after it."""
    qtbot.keyClick(window, Qt.Key_Z, Qt.ControlModifier)
    assert before(), f"Ctrl+Z did not undo {what}"
    qtbot.keyClick(window, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    assert after(), f"Ctrl+Shift+Z did not redo {what}"


# --- the test ------------------------------------------------------------------------------------

def test_a_user_session_from_a_new_video_to_an_export(qtbot, tmp_path, dialogs):
    from panocomp.engine.video import VideoReader

    t0 = time.monotonic()
    lap = {}
    synth = subprocess.run([sys.executable, "-m", "panocomp.app", "synth", str(tmp_path / "synth"),
                            "--frames", "30", "--width", "320", "--samples", "1", "--env-width", "32",
                            "--quiet"], capture_output=True, text=True, timeout=120)
    assert synth.returncode == 0, synth.stderr
    video = tmp_path / "synth" / "video.mp4"
    lap["synth"] = time.monotonic() - t0

    w = MainWindow()
    qtbot.addWidget(w)
    w.resize(*WINDOW)
    w.show()
    w.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w)
    vp, tasks, timeline = w.viewport, w.tasks, w.panels["timeline"]

    # File ▸ New from video
    dialogs.files, dialogs.folders = [str(video)], [str(tmp_path / "shot")]
    w.new_action.trigger()
    doc = w.context.document
    assert doc is not None and w.windowTitle() == "panocomp — shot"
    assert doc.frame_count == 30 and doc.project.video_info["width"] == 320
    qtbot.waitUntil(lambda: tasks.stale is not None, timeout=15000)
    assert {"track", "light"} <= set(tasks.stale)
    qtbot.waitUntil(lambda: vp._video[1] is not None, timeout=15000)
    # the view says what to run, once the results' background read has told it there are none
    qtbot.waitUntil(lambda: "Process" in vp.message.text(), timeout=15000)
    shoot(w, "01_new_project")

    # Process from the tasks panel
    with qtbot.waitSignal(tasks.job_finished, timeout=PROCESS_TIMEOUT_MS) as done:
        tasks.process_button.click()
        assert not tasks.process_button.isEnabled()
    row, ev = done.args
    assert ev.state == "done", row.error.text()
    lap["process"] = time.monotonic() - t0
    qtbot.waitUntil(lambda: tasks.stale == [], timeout=15000)
    # the results are read off the UI thread, then uploaded at the next paint
    qtbot.waitUntil(lambda: not vp.loader.busy and vp.loader.bundle is not None and vp.loader.bundle.entry is not None,
                    timeout=15000)
    eye = Eye(vp)
    assert eye.world.floor_y is not None and len(eye.traj) == 30
    frame = KEYS[0]
    doc.set_frame(frame)
    c = eye.traj.centres[frame]
    height = c[1] - eye.world.floor_y                     # the camera's, in scene units
    assert height > 0
    half, tall = BOX[0] * height, BOX[1] * height
    model = write_box_gltf(tmp_path / "models" / "crate.glb", lo=(-half, 0.0, -half), hi=(half, tall, half))
    # look at the floor ahead, a little down: the box will stand there
    spot = np.array([c[0], eye.world.floor_y, c[2] - 1.8 * height])
    d = spot - c
    vp.set_view(np.arctan2(d[0], -d[2]), np.arcsin(d[1] / np.linalg.norm(d)) + 0.15, np.deg2rad(90.0))
    vp.set_overlay("grid", True)
    wait_full_frame(qtbot, vp, frame)
    qtbot.waitUntil(lambda: vp.scene.world is not None, timeout=5000)
    assert vp.scene.world is not None and not vp.message.isVisible()
    shoot(w, "02_processed")

    # drop the glTF onto the view, on the ground under the cursor
    x, y = eye.pixel(spot, frame)
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(model))])
    enter = QDragEnterEvent(QPointF(x, y), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier)
    QApplication.sendEvent(vp, enter)
    assert enter.isAccepted()
    QApplication.sendEvent(vp, QDropEvent(QPointF(x, y), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier))
    assert len(doc.objects) == 1
    box = doc.objects[0].id
    dropped = position(doc, box)
    hit = eye.floor_hit(x, y, frame)
    assert np.allclose(dropped[[0, 2]], hit[[0, 2]], atol=1e-6) and abs(dropped[1] - eye.world.floor_y) < 1e-6
    assert doc.selection == (box,)
    wait_full_frame(qtbot, vp, frame)
    shoot(w, "03_dropped")
    undo_redo(qtbot, w, "the drop", lambda: doc.objects == [],
              lambda: np.allclose(position(doc, box), dropped))
    doc.select([box])

    # the gizmo's x handle dragged: along x only, one undo step
    from panocomp.app.editor import gizmo

    stack = w.context.undo_stack
    steps = stack.index()
    handle = next(h for h in gizmo.handles("move", vp.projector(), dropped) if h.axis == 0)
    hx, hy = handle.segments[len(handle.segments) // 2, 0]
    tip = handle.direction
    send_mouse(vp, QEvent.MouseButtonPress, hx, hy, Qt.LeftButton, Qt.LeftButton)
    for k in range(1, 6):
        send_mouse(vp, QEvent.MouseMove, hx + 8 * k * tip[0], hy + 8 * k * tip[1], Qt.NoButton, Qt.LeftButton)
    send_mouse(vp, QEvent.MouseButtonRelease, hx + 40 * tip[0], hy + 40 * tip[1], Qt.LeftButton, Qt.NoButton)
    gizmoed = position(doc, box)
    assert stack.index() == steps + 1 and gizmoed[0] > dropped[0] + 0.05
    assert gizmoed[1] == dropped[1] and gizmoed[2] == dropped[2]
    undo_redo(qtbot, w, "the gizmo move", lambda: np.allclose(position(doc, box), dropped),
              lambda: np.allclose(position(doc, box), gizmoed))

    # G, X, the mouse, a click: along x only, one undo step
    vp.setFocus()
    x0, y0 = eye.pixel(gizmoed, frame)
    send_mouse(vp, QEvent.MouseMove, x0, y0)
    qtbot.keyClick(vp, Qt.Key_G)
    qtbot.keyClick(vp, Qt.Key_X)
    assert vp.modal is not None and vp.modal.axis == 0
    for dx, dy in ((-10, 4), (-30, -6), (-60, 8)):
        send_mouse(vp, QEvent.MouseMove, x0 + dx, y0 + dy)
    shoot(w, "04_grab_x")
    qtbot.mouseClick(vp, Qt.LeftButton, pos=QPoint(int(x0 - 60), int(y0 + 8)))
    grabbed = position(doc, box)
    assert vp.modal is None and stack.index() == steps + 2
    assert grabbed[0] < gizmoed[0] - 0.05 and grabbed[1] == gizmoed[1] and grabbed[2] == gizmoed[2]
    undo_redo(qtbot, w, "G X", lambda: np.allclose(position(doc, box), gizmoed),
              lambda: np.allclose(position(doc, box), grabbed))

    # a keyframe here (I), then at the second frame a move keys itself
    vp.setFocus()
    qtbot.keyClick(vp, Qt.Key_I)
    obj = doc.object(box)
    assert [round(k.time * doc.fps) for k in obj.keyframes] == [KEYS[0]]
    undo_redo(qtbot, w, "the first keyframe", lambda: doc.object(box).keyframes == [],
              lambda: len(doc.object(box).keyframes) == 1)
    bar = timeline.bar
    qtbot.mouseClick(bar, Qt.LeftButton, pos=QPoint(int(bar.x_of(KEYS[1])), bar.height() // 2))
    assert doc.frame == KEYS[1]
    wait_full_frame(qtbot, vp, KEYS[1])
    x1, y1 = eye.pixel(grabbed, KEYS[1])
    vp.setFocus()
    send_mouse(vp, QEvent.MouseMove, x1, y1)
    qtbot.keyClick(vp, Qt.Key_G)
    qtbot.keyClick(vp, Qt.Key_X)
    send_mouse(vp, QEvent.MouseMove, x1 + 70, y1)
    qtbot.keyClick(vp, Qt.Key_Return)
    keyed = doc.object(box)
    assert [round(k.time * doc.fps) for k in keyed.keyframes] == list(KEYS)
    first, second = (np.asarray(k.position, np.float64) for k in keyed.keyframes)
    assert np.allclose(first, grabbed) and second[0] > grabbed[0] + 0.1 and second[2] == grabbed[2]
    undo_redo(qtbot, w, "the keyed move", lambda: len(doc.object(box).keyframes) == 1,
              lambda: len(doc.object(box).keyframes) == 2)
    assert bar.keys == list(KEYS)                           # the timeline shows both keys
    shoot(w, "05_two_keyframes")

    # scrub across with the mouse: the box is drawn where the geometry puts it, frame by frame
    mid = (KEYS[0] + KEYS[1]) // 2
    a_mid = (mid - KEYS[0]) / (KEYS[1] - KEYS[0])
    centre = box_middle((1 - a_mid) * first + a_mid * second, tall)
    d = centre - eye.traj.centres[mid]
    vp.set_view(np.arctan2(d[0], -d[2]), np.arcsin(d[1] / np.linalg.norm(d)), np.deg2rad(90.0))   # turned to it
    inspector = w.panels["inspector"]
    inspector.cast_shadows.click()                         # its shadow off: only the box differs from the video
    assert doc.object(box).cast_shadows is False
    doc.select([])                                         # nor an outline or the gizmo over it
    vp.set_overlay("grid", False)
    presented = []
    vp.frame_presented.connect(presented.append)
    y_bar = bar.height() // 2
    qtbot.mousePress(bar, Qt.LeftButton, pos=QPoint(int(bar.x_of(KEYS[0])), y_bar))
    for f in [*range(KEYS[0] + 1, KEYS[1] + 1), *range(KEYS[1] - 1, mid - 1, -1)]:   # there and back
        qtbot.mouseMove(bar, QPoint(int(bar.x_of(f)), y_bar))
        qtbot.waitUntil(lambda: presented[-1:] == [f], timeout=10000)       # each frame dragged over is shown
        assert doc.frame == f
    qtbot.mouseRelease(bar, Qt.LeftButton, pos=QPoint(int(bar.x_of(mid)), y_bar))
    drawn = {}
    for f in (mid, KEYS[0], KEYS[1]):
        if f != mid:
            qtbot.mouseClick(bar, Qt.LeftButton, pos=QPoint(int(bar.x_of(f)), y_bar))
        assert doc.frame == f and timeline.frame_spin.value() == f
        wait_full_frame(qtbot, vp, f)
        a = (f - KEYS[0]) / (KEYS[1] - KEYS[0])
        want = (1 - a) * first + a * second                # linear between the keys
        assert np.allclose(channel_at(doc.object(box), "position", doc.time), want)
        drawn[f] = eye.drawn_centre(f)
        expect = np.array(eye.pixel(box_middle(want, tall), f))
        assert np.linalg.norm(drawn[f] - expect) < 4.0, (f, drawn[f], expect)
    assert np.linalg.norm(drawn[KEYS[1]] - drawn[KEYS[0]]) > 20          # it moved on screen
    undo_redo(qtbot, w, "the shadow switched off", lambda: doc.object(box).cast_shadows,
              lambda: not doc.object(box).cast_shadows)
    qtbot.keyClick(w, Qt.Key_Z, Qt.ControlModifier)        # the shadow back for the pictures
    assert doc.object(box).cast_shadows
    vp.set_overlay("grid", True)
    doc.select([box])
    doc.set_frame(mid)
    wait_full_frame(qtbot, vp, mid)
    shoot(w, "06_scrubbed_between_keys")
    before_close = grab(vp)

    # save (Ctrl+S), close, reopen: the same scene
    qtbot.keyClick(w, Qt.Key_S, Qt.ControlModifier)
    assert not doc.dirty and w.windowTitle() == "panocomp — shot"
    saved = [o.model_dump() for o in doc.objects]
    w.close()
    assert not w.isVisible()
    again = MainWindow()
    qtbot.addWidget(again)
    again.resize(*WINDOW)
    again.show()
    again.activateWindow()
    dialogs.files = [str(tmp_path / "shot" / "project.json")]
    again.open_action.trigger()
    doc2 = again.context.document
    assert doc2 is not None and [o.model_dump() for o in doc2.objects] == saved
    assert again.windowTitle() == "panocomp — shot"
    doc2.select([box])
    doc2.set_frame(mid)
    vp2 = again.viewport
    vp2.set_view(vp.camera.yaw, vp.camera.pitch, vp.camera.fov)
    wait_full_frame(qtbot, vp2, mid)
    shoot(again, "07_reopened")
    reopened = grab(vp2)                                   # the same shot as before closing
    assert reopened.shape == before_close.shape
    assert np.abs(reopened.astype(int) - before_close.astype(int)).mean() < 1.0

    # File ▸ Export…, a range, read back
    again.export_action.trigger()
    dialog = again.export_dialog
    qtbot.waitUntil(dialog.isVisible)
    out = tmp_path / "composite.mp4"
    dialog.out.setText(str(out))
    dialog.first.setValue(KEYS[0])
    dialog.last.setValue(KEYS[1])
    dialog.crf.setValue(30)
    shoot(dialog, "08_export_dialog")
    dialog.export_button.click()
    with qtbot.waitSignal(dialog.row.finished, timeout=60000):
        pass
    assert dialog.row.state == "done", dialog.status.text()
    with VideoReader(out) as reader:
        assert reader.frame_count == KEYS[1] - KEYS[0] + 1
        assert (reader.width, reader.height) == (320, 160)
        first_frame = reader.read(0)
    assert first_frame.shape == (160, 320, 3)
    shoot(again, "09_exported")
    lap["total"] = time.monotonic() - t0
    print("end to end:", ", ".join(f"{k} {v:.1f} s" for k, v in lap.items()))
