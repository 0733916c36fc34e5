"""Projects in the editor: New from a video, Open, Save, Save As, recent projects, the minute's
autosave and the recovery it offers, the unsaved-changes prompt, and a moved video found again.

The file dialogs and questions are the module's ``ask_*`` functions, so a test answers them by
monkeypatching, and every refusal is one line on ``context.error`` (the project stays as it was).
The checks on a new video are the ones ``panocomp new`` makes (engine.video.probe_video and
check_projection, engine.project.create_project), so the editor and the CLI refuse the same files.
"""
from __future__ import annotations

import os
from pathlib import Path

from PySide6.QtCore import QObject, QSettings, QTimer, Signal
from PySide6.QtWidgets import QFileDialog, QMessageBox, QWidget

from panocomp.app.pipeline.document import SceneDocument, recovery_available
from panocomp.engine.errors import InputError, PanocompError

AUTOSAVE_MS = 60_000        # the side file is written once a minute while there are unsaved edits
MAX_RECENT = 10
VIDEO_FILTER = "360° videos (*.mp4 *.mov *.webm *.mkv *.MP4 *.MOV);;All files (*)"
PROJECT_FILTER = "panocomp project (project.json);;All files (*)"


def settings() -> QSettings:
    """The editor's stored preferences (recent projects, window layout)."""
    return QSettings(QSettings.IniFormat, QSettings.UserScope, "panocomp", "editor")


# --- what the user is asked (tests monkeypatch these) ---------------------------------------------

def ask_open_file(parent: QWidget, title: str, filter_: str, start: str = "") -> str:
    return QFileDialog.getOpenFileName(parent, title, start, filter_)[0]


def ask_folder(parent: QWidget, title: str, start: str = "") -> str:
    return QFileDialog.getExistingDirectory(parent, title, start)


def ask_yes_no(parent: QWidget, title: str, text: str) -> bool:
    answer = QMessageBox.question(parent, title, text, QMessageBox.Yes | QMessageBox.No,
                                  QMessageBox.Yes)
    return answer == QMessageBox.Yes


def ask_save_changes(parent: QWidget, name: str) -> str:
    """'save', 'discard' or 'cancel'."""
    box = QMessageBox(QMessageBox.Warning, "Unsaved changes",
                      f"Save the changes to {name} before closing it?",
                      QMessageBox.Save | QMessageBox.Discard | QMessageBox.Cancel, parent)
    box.setDefaultButton(QMessageBox.Save)
    return {QMessageBox.Save: "save", QMessageBox.Discard: "discard"}.get(box.exec(), "cancel")


# --- the actions ---------------------------------------------------------------------------------

class ProjectActions(QObject):
    """What File does to the window's ``context``. ``recent_changed`` lists the recent projects."""

    recent_changed = Signal(list)
    project_opened = Signal(object)      # the new SceneDocument

    def __init__(self, context, window: QWidget):
        super().__init__(window)
        self.context, self.window = context, window
        self.autosave_timer = QTimer(self)
        self.autosave_timer.setInterval(AUTOSAVE_MS)
        self.autosave_timer.timeout.connect(self.autosave)
        self.autosave_timer.start()

    @property
    def document(self) -> SceneDocument | None:
        return self.context.document

    # -- new / open -------------------------------------------------------------------------------

    def new_from_video(self, video: str | os.PathLike | None = None,
                       folder: str | os.PathLike | None = None) -> bool:
        """A project for a 360° video (asked for when not given) in a folder (asked for too), then
        opened; Process runs its stages. False when refused or cancelled."""
        if not self.close_document():
            return False
        video = video or ask_open_file(self.window, "New project from a 360° video", VIDEO_FILTER)
        if not video:
            return False
        try:
            from panocomp.engine.video import check_projection, probe_video

            info = probe_video(video)
            try:
                check_projection(info)
            except InputError as exc:       # the CLI's --force, as a question
                if not ask_yes_no(self.window, "Not a 360° video?",
                                  f"{exc.message.split('; pass --')[0]}.\n\n"
                                  "Create the project with the whole frame anyway?"):
                    self.context.error.emit(str(exc))
                    return False
            folder = folder or ask_folder(self.window, "Folder for the new project",
                                          str(Path(video).with_suffix("")))
            if not folder:
                return False
            from panocomp.engine.project import create_project

            project = create_project(folder, video, video_info=info.to_dict())
        except (PanocompError, OSError) as exc:
            self.context.error.emit(_one_line(exc))
            return False
        for warning in info.warnings:
            self.context.status_message.emit(f"warning: {info.path}: {warning}")
        self._install(SceneDocument(project))
        self.context.status_message.emit(
            f"created {project.root} for {Path(video).name} ({info.width}×{info.height}, "
            f"{info.frame_count} frames at {info.fps:g} fps); Process (Ctrl+P) tracks and lights it")
        return True

    def open(self) -> bool:
        path = ask_open_file(self.window, "Open a panocomp project", PROJECT_FILTER,
                             str(self.document.project.root) if self.document else "")
        return bool(path) and self.open_path(path)

    def open_path(self, path: str | os.PathLike) -> bool:
        """Open a project folder or project.json, offering its autosave when one is newer."""
        if not self.close_document():
            return False
        path = Path(path)
        root = path.parent if path.name == "project.json" else path
        try:
            recover = recovery_available(root) and ask_yes_no(
                self.window, "Recover unsaved changes?",
                f"{root.name} has unsaved changes from a session that ended without saving "
                "(autosaved). Recover them?")
            doc = SceneDocument.open(root, recover=recover)
            if not recover:
                doc.discard_autosave()
        except (PanocompError, OSError) as exc:
            self.context.error.emit(_one_line(exc))
            self.forget_recent(root)
            return False
        self._install(doc)
        self.context.status_message.emit(f"opened {doc.project.root}" + (" (recovered)" if recover else ""))
        if not doc.project.video_path.is_file():
            self.relocate_video()
        return True

    def _install(self, doc: SceneDocument) -> None:
        self.context.set_document(doc)
        self.add_recent(doc.project.root)
        self.project_opened.emit(doc)

    def relocate_video(self) -> bool:
        """Point the project at its video again (asked first when it has moved): the file is
        checked as `panocomp new` does, stored relative where it can be, and the project saved."""
        doc = self.document
        if doc is None:
            return False
        current = doc.project.video_path
        if not current.is_file() and not ask_yes_no(
                self.window, "Video not found", f"The project's video is not at {current} any more. Find it?"):
            self.context.error.emit(f"{current}: the project's video is missing; "
                                    "File ▸ Find the video… relinks it")
            return False
        start = current.parent if current.parent.is_dir() else doc.project.root
        path = ask_open_file(self.window, f"Where is {current.name} now?", VIDEO_FILTER, str(start))
        if not path:
            return False
        try:
            from panocomp.engine.video import check_projection, probe_video

            info = probe_video(path)
            # a shape the project already had (made with "anyway") is accepted again
            check_projection(info, force=_shape(doc.project.video_info) == (info.width, info.height))
            doc.project.set_video(path)
            doc.project.video_info = info.to_dict()
            doc.save()
        except (PanocompError, OSError) as exc:
            self.context.error.emit(_one_line(exc))
            return False
        self.context.undo_stack.setClean()
        doc.notify_results()            # the viewport and the playback read the video again
        self.context.status_message.emit(f"the video is now {path}; saved")
        return True

    # -- save -------------------------------------------------------------------------------------

    def save(self) -> bool:
        if self.document is None:
            return False
        try:
            path = self.document.save()
        except (PanocompError, OSError) as exc:
            self.context.error.emit(f"not saved: {_one_line(exc)}")
            return False
        self.context.undo_stack.setClean()
        self.context.status_message.emit(f"saved {path}")
        return True

    def save_as(self, folder: str | os.PathLike | None = None) -> bool:
        if self.document is None:
            return False
        folder = folder or ask_folder(self.window, "Save the project in a folder",
                                      str(self.document.project.root.parent))
        if not folder:
            return False
        try:
            path = self.document.save_as(folder)
        except (PanocompError, OSError) as exc:
            self.context.error.emit(f"not saved: {_one_line(exc)}")
            return False
        self.context.undo_stack.setClean()
        self.add_recent(self.document.project.root)
        from .shot_loader import ShotLoader

        ShotLoader.shared(self.context).reload()     # the results again, from the new folder's cache
        self.project_opened.emit(self.document)      # the title names the new folder
        self.context.status_message.emit(f"saved as {path}")
        return True

    def autosave(self) -> None:
        """Unsaved edits to the side file (project.autosave.json); project.json is not touched."""
        if self.document is None or not self.document.dirty:
            return
        try:
            path = self.document.autosave()
        except (PanocompError, OSError) as exc:
            self.context.status_message.emit(f"autosave failed: {_one_line(exc)}")
            return
        if path is not None:
            self.context.status_message.emit(f"autosaved to {path.name}")

    def close_document(self) -> bool:
        """Ask about unsaved changes; False when the user cancels (the document stays open)."""
        doc = self.document
        if doc is None or not doc.dirty:
            return True
        answer = ask_save_changes(self.window, doc.project.root.name)
        if answer == "save":
            return self.save()
        if answer == "discard":
            doc.discard_autosave()
            return True
        return False

    # -- recent projects --------------------------------------------------------------------------

    def recent(self) -> list[str]:
        value = settings().value("recent", [])
        items = [value] if isinstance(value, str) else list(value or [])
        return [p for p in items if p]

    def add_recent(self, root: str | os.PathLike) -> None:
        root = os.fspath(Path(root).resolve())
        items = [root] + [p for p in self.recent() if p != root]
        self._store_recent(items[:MAX_RECENT])

    def forget_recent(self, root: str | os.PathLike) -> None:
        root = os.fspath(Path(root).resolve())
        if root in self.recent():
            self._store_recent([p for p in self.recent() if p != root])

    def clear_recent(self) -> None:
        self._store_recent([])

    def _store_recent(self, items: list[str]) -> None:
        s = settings()
        s.setValue("recent", items)
        s.sync()
        self.recent_changed.emit(items)


def _shape(video_info: dict | None) -> tuple[int, int] | None:
    info = video_info or {}
    return (info.get("width"), info.get("height")) if info else None


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and not isinstance(exc, PanocompError):
        text = f"{exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else str(exc)
    else:
        text = str(exc)
    return " ".join((text or type(exc).__name__).split())
