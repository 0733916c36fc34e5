"""The editor's viewport driven as a user would (pytest-qt under Xvfb) on a small processed shot: a
360° clip of a checkered floor under a sky seen by the scene_inputs camera path, its track and light
entries, a box model. What is on screen is checked against engine.geometry, never the renderer:
the video frame through the view, an object where the camera sees it, a drop landing on the
ground under the cursor, a click selecting (GPU picking), G / X / mouse / click moving along x
only as one undo step, Esc cancelling, the gizmo dragging along its axis."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QEvent, QMimeData, QPoint, QPointF, Qt, QUrl  # noqa: E402
from PySide6.QtGui import QDragEnterEvent, QDropEvent, QImage, QKeySequence, QMouseEvent  # noqa: E402
from PySide6.QtWidgets import QApplication, QToolButton  # noqa: E402

from panocomp.app.pipeline import edits  # noqa: E402
from panocomp.app.pipeline.document import SceneDocument  # noqa: E402
from panocomp.app.pipeline.scene_edit import place_object  # noqa: E402
from panocomp.engine.geometry import (bearing_to_perspective, perspective_grid_bearings,  # noqa: E402
                                      perspective_to_bearing, pixel_grid_bearings, sample_equirect)

from gl_skip import gl  # noqa: E402
from scene_inputs import FPS, FRAMES, camera_path, write_box_gltf, write_entries  # noqa: E402
from test_render_composite import write_shot  # noqa: E402

pytestmark = gl
SIZE = (480, 270)           # the viewport (device pixels: Xvfb has a device pixel ratio of 1)
VIDEO = (256, 128)
BOX = dict(lo=(-0.15, 0.0, -0.15), hi=(0.15, 0.3, 0.15))    # its origin at the middle of its base




def write_floor_video(path: Path) -> Path:
    """What the scene_inputs camera sees of a world with a 1 m checkered floor at y = 0 under a sky."""
    from panocomp.engine.video import VideoWriter

    traj = camera_path()
    w, h = VIDEO
    d_cam = pixel_grid_bearings(w, h)
    with VideoWriter(path, w, h, FPS) as vw:
        for i in range(FRAMES):
            d = d_cam @ traj.rotations[i].T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -traj.centres[i][1] / d[..., 1]
            x, z = traj.centres[i][0] + t * d[..., 0], traj.centres[i][2] + t * d[..., 2]
            dark = (np.floor(x) + np.floor(z)) % 2 == 0
            floor = np.where(dark[..., None], [110, 92, 72], [170, 150, 118])
            up = np.clip(d[..., 1:2], 0.0, 1.0)
            sky = (1 - up) * np.array([150, 190, 235]) + up * np.array([40, 90, 180])
            vw.write(np.where(d[..., 1:2] < 0, floor, sky).astype(np.uint8))
    return path


def write_viewport_shot(project, lights=()):
    """test_render_composite's shot (probes, lights) with the light entry's stabilisation.npz too
    (its levelling: the identity, so the track entry's points are already levelled)."""
    import test_render_composite
    from panocomp.engine.io import save_npz

    def with_levelling(project, more_light_files=None, **kw):
        def files(folder):
            more_light_files(folder)
            save_npz(folder / "stabilisation.npz", levelling=np.eye(3))
        return write_entries(project, more_light_files=files, **kw)

    test_render_composite.write_entries = with_levelling      # write_shot's own call, for this shot
    try:
        return write_shot(project, probe_radiance=0.6, lights=lights)
    finally:
        test_render_composite.write_entries = write_entries


@pytest.fixture()
def open_viewport(tmp_path, qtbot):
    """``open_viewport(lights=())``: the viewport on a new processed shot with those key lights."""
    from panocomp.app.editor.context import EditorContext
    from panocomp.app.editor.playback import Playback
    from panocomp.app.editor.viewport import Viewport
    from panocomp.engine.project import create_project
    from panocomp.engine.video import probe_video

    contexts = []

    def open_(lights=()):
        video = write_floor_video(tmp_path / "floor.mp4")
        project = create_project(tmp_path / "proj", video, video_info=probe_video(video).to_dict())
        write_viewport_shot(project, lights)
        write_box_gltf(project.root / "models" / "box.glb", **BOX)
        ctx = EditorContext(SceneDocument(project))
        contexts.append(ctx)
        errors: list[str] = []
        ctx.error.connect(lambda message: errors.append(message))
        vp = Viewport(ctx)
        vp.errors = errors
        undo = ctx.undo_stack.createUndoAction(vp)
        undo.setShortcut(QKeySequence.Undo)             # the main window's Edit ▸ Undo, for Ctrl+Z
        undo.setShortcutContext(Qt.WidgetShortcut)
        vp.addAction(undo)
        qtbot.addWidget(vp)
        vp.resize(*SIZE)
        vp.show()
        qtbot.waitExposed(vp)
        vp.activateWindow()
        qtbot.waitActive(vp)                           # shortcuts (Ctrl+Z) go to the active window
        qtbot.waitUntil(lambda: vp._video[1] is not None and not vp._video[2], timeout=10000)
        # the results are read off the UI thread (ShotLoader), then uploaded at a paint
        qtbot.waitUntil(lambda: not vp.loader.busy and vp.loader.bundle is not None, timeout=20000)
        qtbot.waitUntil(lambda: vp.scene.world is not None, timeout=10000)    # … at a paint
        return vp

    yield open_
    for ctx in contexts:
        for pb in ctx.findChildren(Playback):          # their decode threads
            pb.close()


@pytest.fixture()
def viewport(open_viewport):
    return open_viewport()


def show_frame(qtbot, vp, frame: int) -> np.ndarray:
    """Go to ``frame``, wait for its full frame, and return that frame as decoded."""
    from panocomp.engine.video import VideoReader

    vp.document.set_frame(frame)
    qtbot.waitUntil(lambda: vp._video[0] == frame and not vp._video[2], timeout=10000)
    with VideoReader(vp.document.project.video_path) as reader:
        return reader.read(frame)


def grab(vp) -> np.ndarray:
    """(H, W, 3) uint8 of the GL framebuffer (the composited view and its GL overlays)."""
    img = vp.grabFramebuffer().convertToFormat(QImage.Format_RGB888)
    w, h = img.width(), img.height()
    buf = np.frombuffer(img.constBits(), np.uint8, count=img.bytesPerLine() * h).reshape(h, img.bytesPerLine())
    return buf[:, : 3 * w].reshape(h, w, 3).copy()


def screenshot(vp, tmp_path: Path, name: str) -> Path:
    """The viewport as the user sees it (toolbar and message too), in tmp_path and in
    $PANOCOMP_SCREENSHOTS when set."""
    path = tmp_path / f"{name}.png"
    for _ in range(5):                               # the native windows' expose and paint events
        QApplication.processEvents()
        time.sleep(0.02)
    image = vp.screen().grabWindow(vp.winId())       # as on screen: the GL surface is a native window
    assert image.save(str(path))
    if os.environ.get("PANOCOMP_SCREENSHOTS"):
        out = Path(os.environ["PANOCOMP_SCREENSHOTS"])
        out.mkdir(parents=True, exist_ok=True)
        image.save(str(out / f"{name}.png"))
    return path


def send_mouse(vp, kind, x, y, button=Qt.NoButton, buttons=Qt.NoButton, modifiers=Qt.NoModifier):
    pos = QPointF(x, y)
    event = QMouseEvent(kind, pos, vp.mapToGlobal(pos), button, buttons, modifiers)
    QApplication.sendEvent(vp, event)


def look_at(vp, world_point, frame: int, offset=(0.0, 0.0), fov=np.deg2rad(70.0)):
    """Turn the (levelled) view towards a world point, offset by (yaw, pitch) radians."""
    traj = camera_path()
    d = np.asarray(world_point, np.float64) - traj.centres[frame]
    yaw, pitch = np.arctan2(d[0], -d[2]), np.arcsin(d[1] / np.linalg.norm(d))
    vp.set_view(yaw + offset[0], pitch + offset[1], fov)


def pixel_of(vp, world_point, frame: int) -> tuple[float, float]:
    """Where engine.geometry puts a world point in the levelled perspective view."""
    cam = vp.camera
    d = np.asarray(world_point, np.float64) - camera_path().centres[frame]
    u, v, front = bearing_to_perspective(d, cam.yaw, cam.pitch, cam.fov, *SIZE)
    assert front
    return float(u), float(v)


def add_box(vp, at) -> str:
    doc = vp.document
    placed = place_object(doc.project, doc.project.root / "models" / "box.glb", at=at)
    assert vp.editor.push(edits.AddObjects([placed.obj], "Add box"))
    doc.select([])
    return placed.obj.id


def test_the_view_shows_the_video_frame_levelled(viewport, qtbot, tmp_path):
    vp, frame = viewport, 3
    video = show_frame(qtbot, vp, frame)
    vp.set_view(0.7, -0.35, np.deg2rad(80.0))
    vp.set_overlay("grid", False)
    shot = grab(vp)
    cam, r_wc = vp.camera, camera_path().rotations[frame]
    # the stabilised view's pixel with bearing d (levelled world) shows the camera's bearing R_wcᵀ d
    want = sample_equirect(video, perspective_grid_bearings(cam.yaw, cam.pitch, cam.fov, *SIZE) @ r_wc)
    diff = np.abs(shot.astype(int) - want.astype(int))
    assert shot.shape == (SIZE[1], SIZE[0], 3) and np.percentile(diff, 99) <= 2 and diff.mean() < 0.5
    vp.set_overlay("grid", True)
    screenshot(vp, tmp_path, "viewport_video")

    vp.set_overlay("grid", False)
    vp.set_flat(True)
    flat = grab(vp)
    x0, y0, w, h = vp.camera.flat_rect(*SIZE)
    want = sample_equirect(video, pixel_grid_bearings(w, h) @ r_wc)
    inner = flat[y0 + 2:y0 + h - 2, x0 + 2:x0 + w - 2].astype(int) - want[2:-2, 2:-2].astype(int)
    assert np.percentile(np.abs(inner), 99) <= 2 and np.abs(inner).mean() < 0.5
    assert np.all(flat[: max(y0 - 1, 0)] == flat[0, 0])   # letterboxed: nothing above the image
    vp.set_overlay("grid", True)
    screenshot(vp, tmp_path, "viewport_flat")


def test_an_object_appears_where_the_geometry_puts_it(viewport, qtbot, tmp_path):
    vp, frame = viewport, 3
    show_frame(qtbot, vp, frame)
    traj = camera_path()
    target = traj.centres[frame] + traj.rotations[frame] @ np.array([0.4, -0.4, -2.5])
    look_at(vp, target, frame, offset=(-0.2, 0.1))
    vp.set_overlay("grid", False)
    before = grab(vp)
    add_box(vp, target - [0.0, 0.15, 0.0])          # the box's middle at the target
    after = grab(vp)
    changed = np.any(np.abs(after.astype(int) - before.astype(int)) > 6, axis=2)
    ys, xs = np.nonzero(changed)
    u, v = pixel_of(vp, target, frame)
    assert changed.sum() > 50 and abs(xs.mean() + 0.5 - u) < 2.0 and abs(ys.mean() + 0.5 - v) < 2.0
    assert changed.sum() < 0.1 * SIZE[0] * SIZE[1]
    vp.document.select([vp.document.objects[0].id])
    vp.set_overlay("grid", True)
    vp.set_overlay("path", True)
    vp.set_overlay("probes", True)
    screenshot(vp, tmp_path, "viewport_selected")


def test_a_dropped_model_lands_on_the_ground_under_the_cursor_and_a_click_selects_it(viewport, qtbot, tmp_path):
    vp, frame = viewport, 2
    show_frame(qtbot, vp, frame)
    vp.set_view(0.4, -0.5, np.deg2rad(80.0))
    model = vp.document.project.root / "models" / "box.glb"
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(model)), QUrl.fromLocalFile(str(tmp_path / "notes.txt"))])
    x, y = 300.0, 180.0
    # as the window system delivers them: to the GL surface (a native window), which hands them on
    enter = QDragEnterEvent(QPointF(x, y), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier)
    QApplication.sendEvent(vp.surface, enter)
    assert enter.isAccepted()
    QApplication.sendEvent(vp.surface, QDropEvent(QPointF(x, y), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier))
    doc = vp.document
    assert len(doc.objects) == 1 and not vp.errors
    obj = doc.objects[0]
    # the ray through the cursor (levelled view, camera at the frame's centre) meets the floor y = 0 here
    cam, c = vp.camera, camera_path().centres[frame]
    d = perspective_to_bearing(x, y, cam.yaw, cam.pitch, cam.fov, *SIZE)
    hit = c + d * (-c[1] / d[1])
    pos, lo, hi = np.asarray(obj.position), np.asarray(BOX["lo"]), np.asarray(BOX["hi"])
    footprint = pos + 0.5 * (lo + hi)
    assert np.allclose(footprint[[0, 2]], hit[[0, 2]], atol=1e-6) and abs(pos[1] + lo[1]) < 1e-9
    assert doc.selection == (obj.id,)

    doc.select([])
    u, v = pixel_of(vp, pos + [0.0, 0.15, 0.0], frame)
    qtbot.mouseClick(vp.surface, Qt.LeftButton, pos=QPoint(int(u), int(v)))
    assert doc.selection == (obj.id,) and vp.hasFocus()            # keys go to the viewport now
    screenshot(vp, tmp_path, "viewport_dropped")
    qtbot.mouseClick(vp, Qt.LeftButton, pos=QPoint(10, SIZE[1] - 10))      # bare floor: nothing there
    assert doc.selection == ()
    vp.editor.undo_stack.undo()                                    # the drop is one step
    assert doc.objects == []

    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00 not really")
    mime.setUrls([QUrl.fromLocalFile(str(bad))])
    steps = vp.editor.undo_stack.count()
    QApplication.sendEvent(vp, QDragEnterEvent(QPointF(x, y), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier))
    QApplication.sendEvent(vp, QDropEvent(QPointF(x, y), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier))
    assert doc.objects == [] and vp.editor.undo_stack.count() == steps
    assert len(vp.errors) == 1 and "broken.glb" in vp.errors[0] and "\n" not in vp.errors[0]


def test_the_real_pointer_reaches_the_toolbar_over_the_surface_and_the_surface_itself(viewport, qtbot):
    """Through the window system (the GL surface is a native window with native widgets over it):
    a click on the toolbar's 360° button toggles it, a drag on the surface turns the view."""
    from x_pointer import XPointer

    pointer = XPointer.open()
    if pointer is None:
        pytest.skip("no X display with XTest for Qt's window")
    vp = viewport
    vp.raise_()                                      # nothing else between the pointer and it
    qtbot.wait(50)
    try:
        button = next(b for b in vp.toolbar.findChildren(QToolButton) if b.defaultAction() is vp.action_flat)
        at = button.mapToGlobal(button.rect().center())
        for want in (True, False):
            pointer.move(at.x(), at.y())
            qtbot.wait(100)
            pointer.button(True)
            pointer.button(False)
            qtbot.waitUntil(lambda: vp.action_flat.isChecked() == want, timeout=3000)
        yaw = vp.camera.yaw
        centre = vp.mapToGlobal(QPoint(vp.width() // 2, vp.height() // 2))
        pointer.move(centre.x(), centre.y())
        qtbot.wait(100)
        pointer.button(True)
        for k in range(1, 9):
            pointer.move(centre.x() + 12 * k, centre.y())
            qtbot.wait(20)
        pointer.button(False)
        qtbot.waitUntil(lambda: abs(vp.camera.yaw - yaw) > 0.1, timeout=3000)
    finally:
        pointer.close()


def test_g_x_moves_along_x_only_as_one_step_and_esc_cancels(viewport, qtbot, tmp_path):
    vp, frame = viewport, 0
    show_frame(qtbot, vp, frame)
    start = [0.2, 0.0, -2.5]
    box = add_box(vp, start)
    look_at(vp, start, frame, fov=np.deg2rad(75.0))
    doc, stack = vp.document, vp.editor.undo_stack
    doc.select([box])
    steps = stack.count()
    x0, y0 = pixel_of(vp, start, frame)
    send_mouse(vp, QEvent.MouseMove, x0, y0)
    qtbot.keyClick(vp, Qt.Key_G)
    qtbot.keyClick(vp, Qt.Key_X)
    assert vp.modal is not None and vp.modal.axis == 0
    for dx, dy in ((10, 3), (25, -8), (40, 12)):
        send_mouse(vp, QEvent.MouseMove, x0 + dx, y0 + dy)
    screenshot(vp, tmp_path, "viewport_grab_x")
    qtbot.mouseClick(vp, Qt.LeftButton, pos=QPoint(int(x0 + 40), int(y0 + 12)))
    moved = np.asarray(doc.object(box).position)
    assert vp.modal is None and stack.count() == steps + 1          # the whole drag: one step
    assert moved[0] > start[0] + 0.05 and moved[1] == start[1] and moved[2] == start[2]
    # its origin is now drawn where the cursor meets the x axis through where it was, on screen
    a, b = np.array([x0, y0]), np.array(pixel_of(vp, np.add(start, [1.0, 0.0, 0.0]), frame))
    axis = (b - a) / np.linalg.norm(b - a)
    foot = a + axis * ((np.array([x0 + 40, y0 + 12]) - a) @ axis)
    assert np.linalg.norm(np.array(pixel_of(vp, moved, frame)) - foot) < 2.0
    qtbot.keyClick(vp, Qt.Key_Z, Qt.ControlModifier)                # Ctrl+Z
    assert np.allclose(doc.object(box).position, start)

    qtbot.keyClick(vp, Qt.Key_G)
    send_mouse(vp, QEvent.MouseMove, x0 - 30, y0 + 20)
    assert not np.allclose(doc.object(box).position, start)         # it follows the mouse …
    qtbot.keyClick(vp, Qt.Key_Escape)
    assert vp.modal is None and np.allclose(doc.object(box).position, start)   # … until Esc
    assert stack.index() == steps


def test_the_gizmo_drags_along_its_axis_and_r_rotates(viewport, qtbot):
    vp, frame = viewport, 0
    show_frame(qtbot, vp, frame)
    start = [-0.3, 0.0, -2.2]
    box = add_box(vp, start)
    look_at(vp, start, frame, offset=(0.0, 0.15), fov=np.deg2rad(75.0))
    doc, stack = vp.document, vp.editor.undo_stack
    doc.select([box])
    steps = stack.count()
    from panocomp.app.editor import gizmo

    handles = gizmo.handles("move", vp.projector(), start)
    y_handle = next(h for h in handles if h.axis == 1)
    x, y = y_handle.segments[len(y_handle.segments) // 2, 0]
    send_mouse(vp, QEvent.MouseButtonPress, x, y, Qt.LeftButton, Qt.LeftButton)
    for k in range(1, 5):
        send_mouse(vp, QEvent.MouseMove, x + 2 * k, y - 8 * k, Qt.NoButton, Qt.LeftButton)
    send_mouse(vp, QEvent.MouseButtonRelease, x + 8, y - 32, Qt.LeftButton, Qt.NoButton)
    moved = np.asarray(doc.object(box).position)
    assert stack.count() == steps + 1 and moved[1] > 0.05 and moved[0] == start[0] and moved[2] == start[2]

    # R, Y, a quarter turn counter-clockwise on screen around the box (seen from above: +yaw)
    cx, cy = pixel_of(vp, moved, frame)
    send_mouse(vp, QEvent.MouseMove, cx + 60, cy)
    qtbot.keyClick(vp, Qt.Key_R)
    qtbot.keyClick(vp, Qt.Key_Y)
    send_mouse(vp, QEvent.MouseMove, cx + 1.6, cy - 60, modifiers=Qt.ControlModifier)   # 88.5°; Ctrl: 5° steps
    qtbot.keyClick(vp, Qt.Key_Return)
    from panocomp.engine.scene import yaw_pitch_roll

    yaw, pitch, roll = np.degrees(yaw_pitch_roll(doc.object(box).rotation))
    assert abs(yaw - 90.0) < 1e-6 and abs(pitch) < 1e-6 and abs(roll) < 1e-6
    assert np.allclose(doc.object(box).position, moved)             # turned in place
    assert stack.count() == steps + 2


def test_a_light_handle_turns_the_light_and_ctrl_click_picks_floor_points(open_viewport, qtbot, tmp_path):
    from panocomp.app.editor.lighting_panel import LightingPanel

    sun = np.array([0.35, 0.5, -1.0]) / np.linalg.norm([0.35, 0.5, -1.0])
    vp, frame = open_viewport(lights=[{"kind": "sun", "direction": sun.tolist(), "intensity": [1.0, 1.0, 1.0]}]), 6
    show_frame(qtbot, vp, frame)
    doc, stack = vp.document, vp.editor.undo_stack
    panel = LightingPanel(vp.editor)
    qtbot.addWidget(panel)
    vp.attach_lighting(panel)
    vp.set_view(0.0, 0.0, np.deg2rad(100.0))
    cam = vp.camera
    u, v, _ = bearing_to_perspective(sun, cam.yaw, cam.pitch, cam.fov, *SIZE)
    grab(vp)
    steps = stack.count()
    send_mouse(vp, QEvent.MouseButtonPress, u + 3, v - 2, Qt.LeftButton, Qt.LeftButton)
    for k in range(1, 4):
        send_mouse(vp, QEvent.MouseMove, u + 20 * k, v + 10 * k, Qt.NoButton, Qt.LeftButton)
    send_mouse(vp, QEvent.MouseButtonRelease, u + 60, v + 30, Qt.LeftButton, Qt.NoButton)
    turned = np.asarray(doc.project.settings.lights[0]["direction"])
    want = perspective_to_bearing(u + 60, v + 30, cam.yaw, cam.pitch, cam.fov, *SIZE)
    assert np.allclose(turned, want, atol=1e-9) and stack.count() == steps + 1      # the drag: one step
    assert vp.scene.world is not None and vp.scene.compositor is not None            # the last shot stays
    screenshot(vp, tmp_path, "viewport_light_handle")

    # the track entry's sparse points (scene_inputs: all at the origin, on the floor) under Ctrl+click
    vp.set_overlay("points", True)
    look_at(vp, [0.0, 0.0, 0.0], frame)
    x, y = pixel_of(vp, [0.0, 0.0, 0.0], frame)
    qtbot.mouseClick(vp, Qt.LeftButton, Qt.ControlModifier, QPoint(int(x), int(y)))
    assert vp.picked_points == {0} and panel.picked_points == [0]
    qtbot.mouseClick(vp, Qt.LeftButton, Qt.ControlModifier, QPoint(int(x), int(y)))
    assert panel.picked_points == []
    qtbot.mouseClick(vp, Qt.LeftButton, Qt.ControlModifier, QPoint(int(x) + 30, int(y)))   # no point there
    assert panel.picked_points == []


def test_ctrl_d_duplicates_and_grabs_f_frames_delete_deletes_right_click_cancels(viewport, qtbot):
    vp, frame = viewport, 0
    show_frame(qtbot, vp, frame)
    start = [0.5, 0.0, -2.0]
    box = add_box(vp, start)
    doc, stack = vp.document, vp.editor.undo_stack
    doc.select([box])
    vp.set_view(-1.2, 0.3, np.deg2rad(60.0))              # looking away from it
    qtbot.keyClick(vp, Qt.Key_F)
    centre = np.add(start, [0.0, 0.15, 0.0])               # the middle of its bounds
    assert np.allclose(pixel_of(vp, centre, frame), (SIZE[0] / 2, SIZE[1] / 2), atol=1e-6)

    x, y = SIZE[0] / 2, SIZE[1] / 2
    send_mouse(vp, QEvent.MouseMove, x, y)
    qtbot.keyClick(vp, Qt.Key_D, Qt.ControlModifier)
    assert vp.modal is not None and len(doc.objects) == 2 and doc.selection != (box,)
    copy = doc.selection[0]
    send_mouse(vp, QEvent.MouseMove, x - 60, y)
    qtbot.keyClick(vp, Qt.Key_Return)
    assert np.allclose(doc.object(box).position, start)
    assert doc.object(copy).position[0] < start[0] - 0.05 and doc.object(copy).position[1] == start[1]

    qtbot.keyClick(vp, Qt.Key_S)                          # scale the copy, then right-click: as it was
    send_mouse(vp, QEvent.MouseMove, x + 40, y + 40)
    assert doc.object(copy).scale[0] != 1.0
    send_mouse(vp, QEvent.MouseButtonPress, x + 40, y + 40, Qt.RightButton, Qt.RightButton)
    assert vp.modal is None and np.allclose(doc.object(copy).scale, 1.0)

    steps = stack.index()
    qtbot.keyClick(vp, Qt.Key_Delete)
    assert [o.id for o in doc.objects] == [box] and stack.index() == steps + 1
    qtbot.keyClick(vp, Qt.Key_Z, Qt.ControlModifier)
    assert {o.id for o in doc.objects} == {box, copy}


def test_the_results_are_read_off_the_ui_thread_and_only_uploaded_at_paint(viewport, qtbot, monkeypatch):
    import threading

    from panocomp.app.editor import shot_loader

    vp, doc = viewport, viewport.document
    readers, uploads = [], []
    read = shot_loader.read_bundle
    monkeypatch.setattr(shot_loader, "read_bundle", lambda *a: (readers.append(threading.current_thread()), read(*a))[1])
    grab(vp)
    comp = vp.scene.compositor
    assert comp is not None and vp.scene.world is not None
    vp.scene.renderer.load_asset = (lambda load: lambda asset: (uploads.append(threading.current_thread()),
                                                                  load(asset))[1])(vp.scene.renderer.load_asset)
    add_box(vp, [0.0, 0.0, -2.0])
    for _ in range(3):                                    # stages finished: read everything again …
        doc.notify_results()                              # … once now and once more after it, not thrice
    qtbot.waitUntil(lambda: not vp.loader.busy, timeout=20000)
    grab(vp)
    assert len(readers) == 2 and all(t is not threading.main_thread() for t in readers)
    assert vp.scene.compositor is not comp and vp.scene.drawn_ids() == [o.id for o in doc.objects]
    assert uploads and all(t is threading.main_thread() for t in uploads)          # GL: the UI thread only
    bundle = vp.loader.bundle
    assert bundle.project is doc.project and bundle.entry is not None and bundle.shot is not None
    assert len(bundle.models) == 1 and bundle.info.world is not None
