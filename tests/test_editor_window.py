"""The editor's main window (pytest-qt under Xvfb, the real window and panels): the title and its
asterisk, the docks and their remembered layout, Save / Ctrl+S, autosave and the recovery offer,
the unsaved-changes prompt, New from a video refusing a bad file, a moved video found again,
recent projects, processing in a worker while the UI thread never stalls, and the export dialog
writing a file. The dialogs are answered by monkeypatching project_actions' ``ask_*``."""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")


from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QApplication, QDockWidget

from panocomp.app.editor import export_dialog
from panocomp.app.editor.main_window import DOCKS, MainWindow
from panocomp.app.pipeline import edits
from panocomp.app.pipeline.document import autosave_path
from panocomp.engine.project import load_project

from editor_testing import install_dialogs, results_read
from scene_inputs import make_project, write_entries
from test_export import write_light_extras

STALL_LIMIT_S = 1.0      # no gap between two 10 ms ticks this long (a wait on the worker would be seconds)
UI_WORK_LIMIT_S = 0.1    # nor this much work on the UI thread in one gap (on 2 shared cores the OS alone
                         # delays a tick by 100–300 ms while the worker runs: wall time cannot tell)


@pytest.fixture(autouse=True)
def dialogs(monkeypatch, tmp_path):
    """No real dialog ever blocks a test; the editor's settings live in the test's folder."""
    return install_dialogs(monkeypatch, tmp_path)


@pytest.fixture
def project(tmp_path):
    p = make_project(tmp_path)
    write_light_extras(write_entries(p))
    return p


def new_window(qtbot, path=None) -> MainWindow:
    w = MainWindow()
    qtbot.addWidget(w)
    w.show()
    w.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w)    # shortcuts reach the active window only
    if path is not None:
        assert w.actions.open_path(path)
    return w


def screenshot(widget, name: str, tmp_path: Path) -> Path:
    """The window as on screen (the viewport's GL included, which QWidget.grab leaves out), in the
    test's folder and in $PANOCOMP_SCREENSHOTS when set."""
    for _ in range(5):
        QApplication.processEvents()
        time.sleep(0.05)
    image = widget.screen().grabWindow(widget.winId())
    out = tmp_path / f"{name}.png"
    image.save(str(out))
    if os.environ.get("PANOCOMP_SCREENSHOTS"):
        folder = Path(os.environ["PANOCOMP_SCREENSHOTS"])
        folder.mkdir(parents=True, exist_ok=True)
        image.save(str(folder / f"{name}.png"))
    return out


def rename(doc, text="Camera height"):
    return edits.change_settings(doc, text, camera_height_m=1.7)


# --- the window ------------------------------------------------------------------------------------

def test_title_docks_and_a_remembered_layout(qtbot, project, tmp_path):
    w = new_window(qtbot, project.root)
    assert w.windowTitle() == "panocomp — proj"
    assert w.centralWidget() is w.viewport and w.viewport.objectName() == "viewport"
    for name, _title, _area in DOCKS:
        dock = w.findChild(QDockWidget, name)
        assert dock is not None and dock.widget() is w.panels[name]
        assert w.findChild(type(w.docks[name].toggleViewAction()), f"show_{name}") is not None
    assert w.dockWidgetArea(w.docks["assets"]) == Qt.LeftDockWidgetArea
    assert w.docks["timeline"].isVisible() and not w.docks["history"].isVisible()
    screenshot(w, "window_opened", tmp_path)

    w.addDockWidget(Qt.RightDockWidgetArea, w.docks["assets"])     # the user rearranges
    w.docks["tasks"].hide()
    w.resize(1100, 760)
    size = w.size()
    w.close()

    again = new_window(qtbot)
    assert again.dockWidgetArea(again.docks["assets"]) == Qt.RightDockWidgetArea
    assert not again.docks["tasks"].isVisible()
    assert again.size() == size
    again.reset_layout()
    assert again.dockWidgetArea(again.docks["assets"]) == Qt.LeftDockWidgetArea
    assert again.docks["tasks"].isVisible()


def test_edit_marks_the_title_and_ctrl_s_saves(qtbot, project):
    w = new_window(qtbot, project.root)
    doc = w.context.document
    assert w.context.push(rename(doc))
    assert w.windowTitle() == "panocomp — proj*"
    qtbot.keyClick(w, Qt.Key_S, Qt.ControlModifier)
    assert w.windowTitle() == "panocomp — proj"
    assert load_project(project.root).settings.camera_height_m == pytest.approx(1.7)
    assert "saved" in w.statusBar().currentMessage()
    qtbot.keyClick(w, Qt.Key_Z, Qt.ControlModifier)              # undo: back to unsaved
    assert doc.project.settings.camera_height_m is None and w.windowTitle().endswith("*")
    qtbot.keyClick(w, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    assert doc.project.settings.camera_height_m == pytest.approx(1.7)


def test_a_full_disk_during_save_leaves_the_project_as_it_was(qtbot, project, monkeypatch):
    import errno

    from panocomp.engine.project import storage

    w = new_window(qtbot, project.root)
    before = project.json_path.read_bytes()
    w.context.push(rename(w.context.document))

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device", str(project.json_path))

    with monkeypatch.context() as m:
        m.setattr(storage, "atomic_write_text", full)
        w.save_action.trigger()
    assert "not saved" in w._error_box.text() and "No space left on device" in w._error_box.text()
    assert project.json_path.read_bytes() == before and w.windowTitle().endswith("*")
    assert w.actions.save() and not w.windowTitle().endswith("*")


def test_autosave_and_the_recovery_offer(qtbot, project, dialogs):
    w = new_window(qtbot, project.root)
    w.actions.autosave_timer.setInterval(30)
    w.context.push(rename(w.context.document))
    side = autosave_path(project.root)
    qtbot.waitUntil(side.is_file, timeout=3000)
    assert load_project(project.root).settings.camera_height_m is None     # project.json untouched
    assert json.loads(side.read_text())["settings"]["camera_height_m"] == pytest.approx(1.7)
    w.context.set_document(None)        # the session "crashes": nothing saved, nothing discarded

    dialogs.yes = True
    recovered = new_window(qtbot, project.root)
    assert dialogs.asked[-1][0] == "Recover unsaved changes?"
    assert recovered.context.document.project.settings.camera_height_m == pytest.approx(1.7)
    assert recovered.windowTitle().endswith("*")
    recovered.context.set_document(None)

    dialogs.yes = False
    declined = new_window(qtbot, project.root)
    assert declined.context.document.project.settings.camera_height_m is None
    assert not side.exists() and not declined.windowTitle().endswith("*")


@pytest.mark.parametrize("answer", ["cancel", "save", "discard"])
def test_the_unsaved_changes_prompt_on_close(qtbot, project, dialogs, answer):
    w = new_window(qtbot, project.root)
    w.context.push(rename(w.context.document))
    dialogs.save_changes = answer
    w.close()
    assert dialogs.asked[-1] == ("save changes", "proj")
    assert w.isVisible() == (answer == "cancel")
    saved = load_project(project.root).settings.camera_height_m
    assert (saved is not None) == (answer == "save")
    if answer == "cancel":
        dialogs.save_changes = "discard"


def test_new_from_video_refuses_a_bad_file_with_a_message(qtbot, tmp_path, dialogs):
    from panocomp.engine.video import VideoWriter

    w = new_window(qtbot)
    bad = tmp_path / "notes.mp4"
    bad.write_text("not a video")
    dialogs.files = [str(bad)]
    assert not w.actions.new_from_video()
    assert str(bad) in w.statusBar().currentMessage()
    assert w._error_box.isVisible() and str(bad) in w._error_box.text()
    assert w.context.document is None and w.windowTitle() == "panocomp"

    square = tmp_path / "square.mp4"
    with VideoWriter(square, 96, 64, 10) as vw:
        for i in range(3):
            vw.write(np.full((64, 96, 3), 40 * i, np.uint8))
    dialogs.yes = False                       # "create it anyway?" — no
    dialogs.files, dialogs.folders = [str(square)], [str(tmp_path / "sq")]
    assert not w.actions.new_from_video()
    assert "not an equirectangular 2:1 video" in dialogs.asked[-1][1]
    assert not (tmp_path / "sq" / "project.json").exists()
    assert "square.mp4" in w.statusBar().currentMessage()
    dialogs.yes = True                        # the CLI's --force
    dialogs.files, dialogs.folders = [str(square)], [str(tmp_path / "sq")]
    assert w.actions.new_from_video()
    assert load_project(tmp_path / "sq").video_info["width"] == 96
    assert w.windowTitle() == "panocomp — sq"


def test_a_moved_video_is_found_again_and_saved(qtbot, project, dialogs, tmp_path):
    moved = tmp_path / "elsewhere" / "clip.mp4"
    moved.parent.mkdir()
    shutil.move(project.video_path, moved)
    dialogs.yes, dialogs.files = True, [str(moved)]
    w = new_window(qtbot, project.root)
    assert dialogs.asked[0][0] == "Video not found"
    assert load_project(project.root).video_path == moved
    assert w.context.document.project.video_path == moved and not w.context.document.dirty


def test_find_the_video_from_the_menu(qtbot, project, dialogs, tmp_path):
    copy = tmp_path / "copy of the clip.mp4"
    shutil.copy(project.video_path, copy)
    w = new_window(qtbot, project.root)
    dialogs.files = [str(copy)]
    w.relink_action.trigger()
    assert dialogs.asked[-1][0].startswith("Where is")           # the video is there: no question first
    assert load_project(project.root).video_path == copy


def test_run_editor_opens_the_project_given(qtbot, project):
    from panocomp.app.editor.app import run_editor

    seen = []

    def look_and_close():
        (win,) = [t for t in QApplication.topLevelWidgets() if isinstance(t, MainWindow) and t.isVisible()]
        seen.append(win.windowTitle())
        win.close()

    QTimer.singleShot(300, look_and_close)
    assert run_editor(project.root) == 0
    assert seen == ["panocomp — proj"]


def test_recent_projects(qtbot, project, tmp_path):
    w = new_window(qtbot, project.root)
    other = tmp_path / "copy"
    assert w.actions.save_as(other)
    assert w.windowTitle() == "panocomp — copy"
    assert w.actions.recent()[:2] == [str(other.resolve()), str(project.root.resolve())]
    names = [a.text() for a in w.recent_menu.actions() if a.text()]
    assert names[:2] == ["copy", "proj"]
    results_read(qtbot, w.context)          # the reader is done with the copy's cache
    shutil.rmtree(other)
    assert not w.actions.open_path(other)               # gone: refused and forgotten
    assert str(other.resolve()) not in w.actions.recent()


# --- background jobs --------------------------------------------------------------------------------

def test_processing_runs_in_a_worker_and_never_stalls_the_ui(qtbot, tmp_path, dialogs):
    from panocomp.engine.project import create_project
    from panocomp.engine.synth import render_synthetic
    from panocomp.engine.video import probe_video

    clip = render_synthetic(tmp_path / "synth", path="circle", frames=20, width=256, samples=1, env_width=32)
    proj = create_project(tmp_path / "shot", clip.video, video_info=probe_video(clip.video).to_dict())
    w = new_window(qtbot, proj.root)
    tasks = w.tasks
    qtbot.waitUntil(lambda: tasks.stale is not None, timeout=10000)
    assert "track" in tasks.stale and "light" in tasks.stale
    results = []
    w.context.document.results_changed.connect(lambda: results.append(1))

    # each tick of a 10 ms timer: when it came, the wall-clock gap since the last one, and the UI
    # thread's own CPU time in that gap (its work, not the time the OS gave the busy worker)
    ticks, last = [], [time.monotonic(), time.thread_time()]

    def tick():
        now, cpu = time.monotonic(), time.thread_time()
        ticks.append((now, now - last[0], cpu - last[1]))
        last[:] = now, cpu

    timer = QTimer()
    timer.setInterval(10)
    timer.timeout.connect(tick)
    timer.start()
    tasks.process_button.click()
    row = tasks.process_row
    assert row is not None and not tasks.process_button.isEnabled()
    with qtbot.waitSignal(tasks.job_finished, timeout=90000):
        pass
    timer.stop()
    screenshot(w, "window_processed", tmp_path)
    assert row.last_event.state == "done", row.error.text()
    assert results, "the document was told that results are ready"
    assert row.bar.value() == 1000 and row.log.toPlainText()
    running = [(gap, cpu) for t, gap, cpu in ticks if t <= row.finished_at]   # while the worker ran
    wall, work = max(g for g, _ in running), max(c for _, c in running)
    print(f"while processing ({len(running)} ticks): longest gap {wall * 1000:.0f} ms, most UI-thread "
          f"work in one gap {work * 1000:.0f} ms")
    assert len(running) > 50
    assert work < UI_WORK_LIMIT_S and wall < STALL_LIMIT_S, (wall, work)
    qtbot.waitUntil(lambda: tasks.stale == [], timeout=10000)
    assert tasks.process() is None                    # nothing stale: nothing runs


def test_a_failing_job_shows_its_error_and_the_editor_goes_on(qtbot, project):
    w = new_window(qtbot, project.root)
    row = w.tasks.run("Light", ["light", str(project.root / "nowhere")])
    with qtbot.waitSignal(row.finished, timeout=30000):
        pass
    assert row.state == "failed" and row.error.isVisible()
    assert "nowhere" in row.error.text()
    assert "nowhere" in w.statusBar().currentMessage()


def test_the_export_dialog_writes_the_range(qtbot, project, tmp_path, monkeypatch):
    from panocomp.engine.video import probe_video

    opened = []
    monkeypatch.setattr(export_dialog, "open_folder", opened.append)
    w = new_window(qtbot, project.root)
    w.export_action.trigger()
    dialog = w.export_dialog
    qtbot.waitUntil(dialog.isVisible)
    out = tmp_path / "out.mp4"
    dialog.out.setText(str(out))
    dialog.first.setValue(2)
    dialog.last.setValue(5)
    dialog.crf.setValue(30)
    screenshot(dialog, "export_dialog", tmp_path)
    dialog.export_button.click()
    with qtbot.waitSignal(dialog.row.finished, timeout=60000):
        pass
    assert dialog.row.state == "done", dialog.status.text()
    assert probe_video(out).frame_count == 4
    ex = w.context.document.project.settings.export
    assert (ex.in_frame, ex.out_frame, ex.crf) == (2, 5, 30)       # remembered, one undo step
    assert w.context.undo_stack.undoText() == "Export settings"
    assert dialog.folder_button.isVisible()
    dialog.folder_button.click()
    assert opened == [out.parent]



def test_an_export_cancelled_writes_nothing(qtbot, project, tmp_path):
    w = new_window(qtbot, project.root)
    w.export_action.trigger()
    dialog = w.export_dialog
    out = tmp_path / "cancelled.mp4"
    dialog.out.setText(str(out))
    dialog.export_button.click()
    assert dialog.running and not dialog.export_button.isEnabled()
    dialog.cancel_button.click()
    with qtbot.waitSignal(dialog.row.finished, timeout=60000):
        pass
    assert dialog.row.state == "cancelled" and "nothing was written" in dialog.status.text()
    assert not out.exists() and not list(tmp_path.glob("*cancelled*"))
    assert dialog.export_button.isEnabled() and not dialog.folder_button.isVisible()
