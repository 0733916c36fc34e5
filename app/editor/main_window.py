"""The editor's main window: the viewport in the middle, the panels as dock widgets around it
(rearrangeable; the layout and the window's geometry are remembered), the menus and their
shortcuts, and the status bar where ``context.status_message`` and ``context.error`` appear.

The window holds no editing logic: the panels take the :class:`EditorContext` and observe the
document; File's actions are :class:`.project_actions.ProjectActions`; background jobs are the
tasks panel's. The playback clock (``context.playback``) is made before the panels, since the
timeline and the viewport share it.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QByteArray, Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QDockWidget, QLabel, QMainWindow, QMessageBox, QUndoView, QWidget

from .context import EditorContext
from .document_binding import DocumentBinding
from .project_actions import ProjectActions, ask_yes_no, settings

LAYOUT_VERSION = 1        # bump when the docks change, so an old saved layout is not restored
STATUS_MS = 8000          # how long a status line stays
ERROR_MS = 15000
# objectName, title, dock area, and the docks it shares a tab with or sits under
DOCKS = (
    ("assets", "Assets", Qt.LeftDockWidgetArea),
    ("outliner", "Outliner", Qt.RightDockWidgetArea),
    ("inspector", "Inspector", Qt.RightDockWidgetArea),
    ("lighting", "Lighting", Qt.RightDockWidgetArea),
    ("timeline", "Timeline", Qt.BottomDockWidgetArea),
    ("tasks", "Tasks", Qt.LeftDockWidgetArea),
    ("history", "History", Qt.RightDockWidgetArea),
)


def panel_classes() -> dict:
    """The widget class of the viewport and of every dock, each built as ``Class(context)``."""
    from .assets_panel import AssetsPanel
    from .inspector import Inspector
    from .lighting_panel import LightingPanel
    from .outliner import Outliner
    from .tasks_panel import TasksPanel
    from .timeline import Timeline
    from .viewport import Viewport

    return {"viewport": Viewport, "assets": AssetsPanel, "outliner": Outliner, "inspector": Inspector,
            "lighting": LightingPanel, "timeline": Timeline, "tasks": TasksPanel,
            "history": lambda context: QUndoView(context.undo_stack)}


class MainWindow(QMainWindow):
    """``panocomp — PROJECT`` (``*`` while there are unsaved edits). ``docks[name]`` are the
    dock widgets, ``panels[name]`` their widgets, ``viewport`` the central widget."""

    def __init__(self, context: EditorContext | None = None):
        super().__init__()
        self.setObjectName("main_window")
        self.context = context if context is not None else EditorContext(parent=self)
        from .playback import Playback

        self.context.playback = Playback.shared(self.context)     # the timeline and viewport share it
        self.actions = ProjectActions(self.context, self)
        classes = panel_classes()
        self.viewport = classes["viewport"](self.context)
        self.viewport.setObjectName("viewport")
        self.setCentralWidget(self.viewport)
        self.docks: dict[str, QDockWidget] = {}
        self.panels: dict[str, QWidget] = {}
        for name, title, area in DOCKS:
            self._add_dock(name, title, area, classes[name](self.context))
        self.tasks = self.panels["tasks"]
        self._wire_panels()
        self.setDockOptions(QMainWindow.AnimatedDocks | QMainWindow.AllowTabbedDocks
                            | QMainWindow.AllowNestedDocks)
        self._default_layout()
        self.default_state = self.saveState(LAYOUT_VERSION)
        self._build_menus()
        self._build_status_bar()
        self._error_box: QMessageBox | None = None
        self.context.status_message.connect(self.show_status)
        self.context.error.connect(self.show_error)
        self.context.document_changed.connect(self._document_changed)
        self.actions.project_opened.connect(lambda _doc: self.update_title())
        self.actions.recent_changed.connect(self._fill_recent)
        self._binding = DocumentBinding(self.context, self, {"dirty_changed": self._dirty_changed,
                                                             "saved": self._saved})
        self.restore_layout()
        self._document_changed(self.context.document)

    # -- docks ------------------------------------------------------------------------------------

    def _add_dock(self, name: str, title: str, area, widget: QWidget) -> None:
        dock = QDockWidget(title, self)
        dock.setObjectName(name)
        dock.setWidget(widget)
        dock.setFeatures(QDockWidget.DockWidgetMovable | QDockWidget.DockWidgetFloatable
                         | QDockWidget.DockWidgetClosable)
        self.addDockWidget(area, dock)
        self.docks[name], self.panels[name] = dock, widget

    def _wire_panels(self) -> None:
        """What one panel asks of another (the window knows them all; they only know the context)."""
        p = self.panels
        p["lighting"].process_requested.connect(self.tasks.process)
        self.viewport.attach_lighting(p["lighting"])        # light handles on the view, picked floor points
        p["outliner"].object_activated.connect(lambda _id: self.viewport.frame_selection())

    def _default_layout(self) -> None:
        d = self.docks
        self.splitDockWidget(d["outliner"], d["inspector"], Qt.Vertical)
        self.tabifyDockWidget(d["inspector"], d["lighting"])
        self.tabifyDockWidget(d["lighting"], d["history"])
        d["inspector"].raise_()
        self.splitDockWidget(d["assets"], d["tasks"], Qt.Vertical)
        self.resizeDocks([d["assets"]], [300], Qt.Horizontal)
        self.resizeDocks([d["assets"], d["tasks"]], [420, 260], Qt.Vertical)
        self.resizeDocks([d["outliner"]], [320], Qt.Horizontal)
        self.resizeDocks([d["outliner"], d["inspector"]], [220, 460], Qt.Vertical)
        self.resizeDocks([d["timeline"]], [120], Qt.Vertical)
        d["history"].hide()

    def reset_layout(self) -> None:
        for dock in self.docks.values():
            dock.setFloating(False)
        self.restoreState(self.default_state, LAYOUT_VERSION)

    def save_layout(self) -> None:
        s = settings()
        s.setValue("window/geometry", self.saveGeometry())
        s.setValue("window/state", self.saveState(LAYOUT_VERSION))
        s.sync()

    def restore_layout(self) -> bool:
        """The geometry and dock layout of the last session (False: none stored, defaults)."""
        s = settings()
        geometry, state = s.value("window/geometry"), s.value("window/state")
        if not isinstance(geometry, QByteArray) or not self.restoreGeometry(geometry):
            screen = self.screen().availableGeometry()
            self.resize(min(1500, screen.width()), min(920, screen.height()))
        return isinstance(state, QByteArray) and self.restoreState(state, LAYOUT_VERSION)

    # -- menus ------------------------------------------------------------------------------------

    def _action(self, menu, text: str, slot, shortcut=None, name: str | None = None) -> QAction:
        act = QAction(text, self)
        if shortcut is not None:
            act.setShortcuts(shortcut if isinstance(shortcut, list) else [QKeySequence(shortcut)])
        act.triggered.connect(lambda _checked=False: slot())
        if name:
            act.setObjectName(name)
        menu.addAction(act)
        return act

    def _build_menus(self) -> None:
        bar = self.menuBar()
        a = self.actions
        f = bar.addMenu("&File")
        self.new_action = self._action(f, "&New from video…", a.new_from_video, QKeySequence.New, "new")
        self.open_action = self._action(f, "&Open…", a.open, "Ctrl+O", "open")
        self.recent_menu = f.addMenu("Open &Recent")
        self.recent_menu.setObjectName("recent")
        f.addSeparator()
        self.save_action = self._action(f, "&Save", a.save, "Ctrl+S", "save")
        self.save_as_action = self._action(f, "Save &As…", a.save_as, "Ctrl+Shift+S", "save_as")
        self.relink_action = self._action(f, "Find the &video…", a.relocate_video, None, "relink")
        f.addSeparator()
        self.process_action = self._action(f, "&Process", self.tasks.process, "Ctrl+P", "process")
        self.export_action = self._action(f, "&Export…", self.export, "Ctrl+E", "export")
        f.addSeparator()
        self._action(f, "&Quit", self.close, "Ctrl+Q", "quit")

        e = bar.addMenu("&Edit")
        undo = self.context.undo_stack.createUndoAction(self, "&Undo")
        undo.setShortcut(QKeySequence("Ctrl+Z"))
        redo = self.context.undo_stack.createRedoAction(self, "&Redo")
        redo.setShortcuts([QKeySequence("Ctrl+Shift+Z"), QKeySequence("Ctrl+Y")])
        undo.setObjectName("undo")
        redo.setObjectName("redo")
        e.addAction(undo)
        e.addAction(redo)
        self.undo_action, self.redo_action = undo, redo

        v = bar.addMenu("&View")
        for act in self.viewport.view_actions():          # 360° / level / gizmo / overlays
            v.addAction(act)
        v.addSeparator()
        for name, _title, _area in DOCKS:
            toggle = self.docks[name].toggleViewAction()
            toggle.setObjectName(f"show_{name}")
            v.addAction(toggle)
        v.addSeparator()
        self._action(v, "Reset &layout", self.reset_layout, None, "reset_layout")
        self._fill_recent(self.actions.recent())
        self._document_actions = (self.save_action, self.save_as_action, self.relink_action,
                                  self.process_action, self.export_action)

    def _fill_recent(self, items: list[str]) -> None:
        m = self.recent_menu
        m.clear()
        for path in items:
            act = m.addAction(Path(path).name)
            act.setToolTip(path)
            act.setStatusTip(path)
            act.triggered.connect(lambda _c=False, p=path: self.actions.open_path(p))
        if items:
            m.addSeparator()
            m.addAction("Clear the list").triggered.connect(self.actions.clear_recent)
        m.setEnabled(bool(items))

    def export(self) -> None:
        if self.context.document is None:
            return
        from .export_dialog import ExportDialog

        dialog = ExportDialog(self.context, self.tasks, self)
        dialog.show()
        self.export_dialog = dialog

    # -- status and title -------------------------------------------------------------------------

    def _build_status_bar(self) -> None:
        self.frame_label = QLabel("")
        self.frame_label.setObjectName("status_project")
        self.statusBar().addPermanentWidget(self.frame_label)
        self.statusBar().setObjectName("status_bar")

    def show_status(self, text: str) -> None:
        self.statusBar().setStyleSheet("")
        self.statusBar().showMessage(text, STATUS_MS)

    def show_error(self, text: str) -> None:
        """The line in the status bar, and in a message box that does not block the editor."""
        self.statusBar().setStyleSheet("QStatusBar { color: #e05d5d; }")
        self.statusBar().showMessage(text, ERROR_MS)
        box = self._error_box
        if box is None:
            box = QMessageBox(QMessageBox.Warning, "panocomp", "", QMessageBox.Ok, self)
            box.setObjectName("error_box")
            box.setWindowModality(Qt.NonModal)
            self._error_box = box
        box.setText(text)
        box.show()

    def update_title(self) -> None:
        doc = self.context.document
        if doc is None:
            self.setWindowTitle("panocomp")
            self.frame_label.setText("")
            return
        root = doc.project.root
        self.setWindowTitle(f"panocomp — {root.name}{'*' if doc.dirty else ''}")
        self.frame_label.setText(str(root))

    def _document_changed(self, doc) -> None:
        for act in self._document_actions:
            act.setEnabled(doc is not None)
        self.update_title()

    def _dirty_changed(self, _dirty: bool) -> None:
        self.update_title()

    def _saved(self, _path) -> None:
        self.update_title()

    # -- closing ----------------------------------------------------------------------------------

    def closeEvent(self, event) -> None:
        running = self.tasks.running
        if running and not ask_yes_no(self, "Tasks are running",
                                      f"{len(running)} background job(s) still run. Stop them and quit?"):
            event.ignore()
            return
        if not self.actions.close_document():
            event.ignore()
            return
        self.tasks.cancel_all()
        self.actions.autosave_timer.stop()
        self.save_layout()
        event.accept()
