"""What the editor's tests share: the editor's questions answered (project_actions' and main_window's
``ask_*`` replaced by a :class:`Dialogs` that records what was asked, the settings kept in the
test's folder, so no real dialog ever blocks a test), and a wait for the results reader."""
from __future__ import annotations

from PySide6.QtCore import QSettings

from panocomp.app.editor import main_window, project_actions


class Dialogs:
    """Answers to the window's questions, and what was asked."""

    def __init__(self):
        self.asked: list[tuple[str, str]] = []
        self.yes = True
        self.save_changes = "discard"
        self.files: list[str] = []          # answers of ask_open_file, in order
        self.folders: list[str] = []

    def ask_yes_no(self, parent, title, text):
        self.asked.append((title, text))
        return self.yes

    def ask_save_changes(self, parent, name):
        self.asked.append(("save changes", name))
        return self.save_changes

    def ask_open_file(self, parent, title, filter_, start=""):
        self.asked.append((title, start))
        return self.files.pop(0) if self.files else ""

    def ask_folder(self, parent, title, start=""):
        self.asked.append((title, start))
        return self.folders.pop(0) if self.folders else ""


def install_dialogs(monkeypatch, tmp_path) -> Dialogs:
    """A :class:`Dialogs` answering every question of the editor, its settings under ``tmp_path``."""
    QSettings.setPath(QSettings.IniFormat, QSettings.UserScope, str(tmp_path / "settings"))
    d = Dialogs()
    for name in ("ask_yes_no", "ask_save_changes", "ask_open_file", "ask_folder"):
        monkeypatch.setattr(project_actions, name, getattr(d, name))
    monkeypatch.setattr(main_window, "ask_yes_no", d.ask_yes_no)
    return d


def results_read(qtbot, context) -> None:
    """Wait for the stage results, read off the UI thread (ShotLoader), to reach the panels.

    Also before a test deletes a project folder: the reader may be inside its cache.
    """
    from panocomp.app.editor.shot_loader import ShotLoader

    loader = ShotLoader.shared(context)
    qtbot.waitUntil(lambda: not loader.busy and loader.bundle is not None, timeout=20000)
