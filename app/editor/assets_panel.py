"""The assets panel: the glTF models (.glb / .gltf) of a folder as a grid of thumbnails the engine's
renderer draws (``panocomp thumbnail`` in worker processes, never on the UI thread nor in the
editor's GL context; cached by path, mtime and size). A model is dragged onto the viewport as a
file URL, or double-clicked to stand on the ground in front of the camera at the play head. The
folder is watched: models copied in or changed appear without a refresh."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from PySide6.QtCore import QCoreApplication, QFileSystemWatcher, QMimeData, QProcess, QSize, Qt, QTimer, QUrl, Signal
from PySide6.QtGui import QColor, QFont, QIcon, QPainter, QPixmap
from PySide6.QtWidgets import (QAbstractItemView, QFileDialog, QHBoxLayout, QLabel, QListView, QListWidget,
                               QListWidgetItem, QPushButton, QSizePolicy, QVBoxLayout, QWidget)

from panocomp.app.pipeline.thumbnail import THUMBNAIL_SIZE, cached_thumbnail
from panocomp.engine.project.model import ASSET_SUFFIXES

from .document_binding import DocumentBinding

ROLE_PATH = Qt.UserRole + 1          # an item's model path (str)
ROLE_STATE = Qt.UserRole + 2         # "pending" | "ready" | "error"
ICON_SIZE = 96                       # shown; rendered at THUMBNAIL_SIZE for sharp HiDPI tiles
WORKERS = 2                          # thumbnail processes at a time (the machine has few cores)
RESCAN_DELAY_MS = 300                # a copy in progress changes the folder many times: wait for quiet
MODELS_FOLDER = "models"             # a project's own models, the panel's default folder
WORKER_TIMEOUT_MS = 60_000           # a model that takes longer is reported, its worker killed
_SESSION_ERRORS: dict[str, str] = {}  # thumbnail key → why not (crashes, no GL): retried next session


def model_files(folder: str | os.PathLike | None) -> list[Path]:
    """The glTF files directly in ``folder``, by name (case-insensitive)."""
    if folder is None:
        return []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return []
    return sorted((p for p in entries if p.suffix.lower() in ASSET_SUFFIXES and p.is_file()),
                  key=lambda p: p.name.lower())


def default_folder(project) -> Path | None:
    """The project's ``models/`` folder, else the folder of the scene's last asset, else None."""
    if project is None:
        return None
    own = project.root / MODELS_FOLDER
    if own.is_dir():
        return own
    for obj in reversed(project.objects):
        folder = project.resolve(obj.asset).parent
        if folder.is_dir():
            return folder
    return None


def _tile(mark: str, caption: str, background: str, foreground: str, size: int = THUMBNAIL_SIZE) -> QIcon:
    """A tile in place of a thumbnail: a big mark and a caption (drawing…, cannot load)."""
    pix = QPixmap(size, size)
    pix.fill(QColor(background))
    p = QPainter(pix)
    p.setRenderHint(QPainter.Antialiasing)
    p.setPen(QColor(foreground))
    font = QFont(p.font())
    font.setPixelSize(size // 3)
    font.setBold(True)
    p.setFont(font)
    p.drawText(0, 0, size, int(size * 0.7), Qt.AlignCenter, mark)
    font.setPixelSize(max(size // 9, 9))
    font.setBold(False)
    p.setFont(font)
    p.drawText(0, int(size * 0.62), size, int(size * 0.3), Qt.AlignHCenter | Qt.AlignTop, caption)
    p.end()
    return QIcon(pix)


class ElidedLabel(QLabel):
    """A one-line label that elides its text in the middle to fit (a long folder path)."""

    def __init__(self, text: str = "", **kwargs):
        super().__init__(**kwargs)
        self._full = text
        self.setMinimumWidth(40)
        self.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.set_full_text(text)

    def set_full_text(self, text: str) -> None:
        self._full = text
        self._elide()

    def full_text(self) -> str:
        return self._full

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        self._elide()

    def _elide(self) -> None:
        self.setText(self.fontMetrics().elidedText(self._full, Qt.ElideMiddle, max(self.width(), 40)))


class AssetList(QListWidget):
    """The grid; dragging items carries their files as ``file://`` URLs (the viewport's drop)."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("assets_list")
        self.setViewMode(QListView.IconMode)
        self.setIconSize(QSize(ICON_SIZE, ICON_SIZE))
        self.setGridSize(QSize(ICON_SIZE + 22, ICON_SIZE + 34))
        self.setResizeMode(QListView.Adjust)
        self.setMovement(QListView.Static)
        self.setWordWrap(True)
        self.setUniformItemSizes(True)
        self.setSelectionMode(QAbstractItemView.SingleSelection)
        self.setDragEnabled(True)
        self.setDragDropMode(QAbstractItemView.DragOnly)
        self.setDefaultDropAction(Qt.CopyAction)
        self.setTextElideMode(Qt.ElideMiddle)

    def mimeTypes(self) -> list[str]:
        return ["text/uri-list"]

    def mimeData(self, items) -> QMimeData:
        data = QMimeData()
        data.setUrls([QUrl.fromLocalFile(str(i.data(ROLE_PATH))) for i in items])
        return data


class AssetsPanel(QWidget):
    """``list`` (an :class:`AssetList`), ``folder_button``, ``folder_label``. ``cache_dir``: where
    thumbnails are kept (default: the user cache, pipeline.thumbnail.thumbnail_cache_dir)."""

    thumbnails_done = Signal()          # no thumbnail is pending any more
    asset_added = Signal(str)           # the object id a double-click added

    def __init__(self, context, parent: QWidget | None = None, cache_dir: str | os.PathLike | None = None,
                 workers: int = WORKERS):
        super().__init__(parent)
        self.setObjectName("assets")
        self.context = context
        self.cache_dir = cache_dir
        self.workers = max(1, int(workers))
        self.folder: Path | None = None
        self._chosen = False                      # the user picked the folder: keep it across projects
        self._queue: list[Path] = []
        self._running: dict[QProcess, tuple[Path, Path, Path]] = {}
        self.watcher = QFileSystemWatcher(self)
        self.watcher.directoryChanged.connect(lambda _p: self._rescan_timer.start())
        self.watcher.fileChanged.connect(lambda _p: self._rescan_timer.start())
        self._rescan_timer = QTimer(self, singleShot=True, interval=RESCAN_DELAY_MS)
        self._rescan_timer.timeout.connect(self.rescan)

        self.folder_label = ElidedLabel(objectName="assets_folder")
        self.folder_label.setStyleSheet("color: gray;")
        self.folder_button = QPushButton("Folder…", objectName="assets_choose")
        self.folder_button.setToolTip("Choose the folder of glTF models to show")
        self.folder_button.clicked.connect(self.choose_folder)
        self.hint = QLabel("Choose a folder of glTF models (.glb, .gltf)", objectName="assets_hint")
        self.hint.setAlignment(Qt.AlignCenter)
        self.hint.setWordWrap(True)
        self.list = AssetList(self)
        self.list.itemActivated.connect(lambda item: self.add_asset(item.data(ROLE_PATH)))
        top = QHBoxLayout()
        top.addWidget(self.folder_label, 1)
        top.addWidget(self.folder_button)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(top)
        layout.addWidget(self.hint)
        layout.addWidget(self.list, 1)
        self._pending_icon = _tile("…", "drawing", "#d4d4d8", "#70757a")
        self._error_icon = _tile("!", "cannot load", "#f3d6d3", "#a4282c")
        self._binding = DocumentBinding(context, self, {"object_added": self._object_added},
                                        on_document=self._document_replaced)
        app = QCoreApplication.instance()
        if app is not None:                  # no worker outlives the editor
            app.aboutToQuit.connect(self.stop_thumbnails)

    @property
    def document(self):
        return self.context.document

    # -- the folder ------------------------------------------------------------------------------

    def _document_replaced(self, doc) -> None:
        if not self._chosen:
            self.set_folder(default_folder(None if doc is None else doc.project), chosen=False)

    def _object_added(self, object_id: str) -> None:
        if self.folder is None and self.document is not None:
            self.set_folder(default_folder(self.document.project), chosen=False)

    def choose_folder(self) -> None:
        start = str(self.folder) if self.folder else str(Path.home())
        folder = QFileDialog.getExistingDirectory(self, "Folder of glTF models", start)
        if folder:
            self.set_folder(folder)

    def set_folder(self, folder: str | os.PathLike | None, chosen: bool = True) -> None:
        """Show the models of ``folder`` (None: none) and watch it."""
        self._chosen = self._chosen or (chosen and folder is not None)
        new = None if folder is None else Path(os.path.abspath(folder))
        if new != self.folder:
            self.stop_thumbnails()
            self.list.clear()
        self.folder = new
        for paths in (self.watcher.directories(), self.watcher.files()):
            if paths:
                self.watcher.removePaths(paths)
        if new is not None and new.is_dir():
            self.watcher.addPath(str(new))
        self.folder_label.set_full_text(str(new) if new else "No folder chosen")
        self.folder_label.setToolTip(str(new) if new else "")
        self.rescan()

    def paths(self) -> list[Path]:
        return [Path(self.list.item(i).data(ROLE_PATH)) for i in range(self.list.count())]

    def item(self, path: str | os.PathLike) -> QListWidgetItem | None:
        key = str(Path(path).absolute())
        return next((self.list.item(i) for i in range(self.list.count()) if self.list.item(i).data(ROLE_PATH) == key),
                    None)

    def thumbnail_state(self, path: str | os.PathLike) -> str | None:
        item = self.item(path)
        return None if item is None else item.data(ROLE_STATE)

    def rescan(self) -> None:
        """The folder's models again: new ones added, gone ones dropped, changed ones re-drawn."""
        files = model_files(self.folder)
        self.hint.setVisible(self.folder is None or not files)
        if self.folder is not None and not files:
            self.hint.setText("No glTF models (.glb, .gltf) in this folder")
        elif self.folder is None:
            self.hint.setText("Choose a folder of glTF models (.glb, .gltf)")
        wanted = {str(p.absolute()) for p in files}
        for i in reversed(range(self.list.count())):
            if self.list.item(i).data(ROLE_PATH) not in wanted:
                self.list.takeItem(i)
        watched = set(self.watcher.files())
        for row, path in enumerate(files):
            key = str(path.absolute())
            item = self.item(key)
            if item is None:
                item = QListWidgetItem(path.stem)
                item.setData(ROLE_PATH, key)
                item.setFlags(Qt.ItemIsEnabled | Qt.ItemIsSelectable | Qt.ItemIsDragEnabled)
                self.list.insertItem(row, item)
            if key not in watched:
                self.watcher.addPath(key)
            self._thumbnail(item, path)
        if not self._queue and not self._running:
            self.thumbnails_done.emit()

    # -- thumbnails ------------------------------------------------------------------------------

    def _thumbnail(self, item: QListWidgetItem, path: Path) -> None:
        """Show the cached thumbnail (or error) of the file as it is now, else queue a worker."""
        try:
            png, err = cached_thumbnail(path, THUMBNAIL_SIZE, self.cache_dir)
        except OSError:                       # gone between the listing and now
            return
        if item.data(Qt.UserRole + 3) == png.name:
            return                            # already shown or queued for this version of the file
        item.setData(Qt.UserRole + 3, png.name)
        if png.is_file():
            self._show(item, "ready", QIcon(str(png)), f"{path.name}\n{path.parent}")
        elif err.is_file() or png.name in _SESSION_ERRORS:
            self._show(item, "error", self._error_icon,
                       _read_line(err) if err.is_file() else _SESSION_ERRORS[png.name])
        else:
            self._show(item, "pending", self._pending_icon, f"{path.name}: drawing its thumbnail…")
            if path not in self._queue:
                self._queue.append(path)
            self._start_workers()

    def _show(self, item: QListWidgetItem, state: str, icon: QIcon, tip: str) -> None:
        item.setData(ROLE_STATE, state)
        item.setIcon(icon)
        item.setToolTip(tip)

    def _start_workers(self) -> None:
        while self._queue and len(self._running) < self.workers:
            path = self._queue.pop(0)
            try:
                png, err = cached_thumbnail(path, THUMBNAIL_SIZE, self.cache_dir)
            except OSError:
                continue
            png.parent.mkdir(parents=True, exist_ok=True)
            proc = QProcess(self)
            proc.setProcessChannelMode(QProcess.SeparateChannels)
            proc.finished.connect(lambda code, status, p=proc: self._finished(p, code, status))
            proc.errorOccurred.connect(lambda error, p=proc: self._failed(p, error))
            self._running[proc] = (path, png, err)
            QTimer.singleShot(WORKER_TIMEOUT_MS, proc, lambda p=proc: self._timed_out(p))
            proc.start(sys.executable, ["-m", "panocomp.app", "thumbnail", str(path), str(png),
                                        "--size", str(THUMBNAIL_SIZE), "--quiet"])

    def _timed_out(self, proc: QProcess) -> None:
        if proc in self._running:
            proc.setProperty("timed_out", True)
            proc.kill()

    def _failed(self, proc: QProcess, error) -> None:
        if error == QProcess.FailedToStart:
            self._finished(proc, -1, QProcess.CrashExit)

    def _finished(self, proc: QProcess, code: int, status) -> None:
        job = self._running.pop(proc, None)
        if job is None:
            return
        path, png, err = job
        stderr = bytes(proc.readAllStandardError()).decode("utf-8", "replace")
        proc.deleteLater()
        item = self.item(path)
        if code == 0 and status == QProcess.NormalExit and png.is_file():
            if item is not None:
                self._show(item, "ready", QIcon(str(png)), f"{path.name}\n{path.parent}")
        else:
            reason = ("drawing its thumbnail took too long" if proc.property("timed_out")
                      else _reason(stderr, path, code, status))
            if code == 2 and status == QProcess.NormalExit and str(path) in stderr:
                try:                    # the model's own fault: not re-tried until the file changes
                    err.write_text(reason + "\n", "utf-8")
                except OSError:
                    _SESSION_ERRORS[png.name] = reason
            else:                       # a crash, a timeout, no OpenGL: re-tried next session
                _SESSION_ERRORS[png.name] = reason
            if item is not None:
                self._show(item, "error", self._error_icon, reason)
        self._start_workers()
        if not self._queue and not self._running:
            self.thumbnails_done.emit()

    def pending(self) -> int:
        """Thumbnails queued or being drawn."""
        return len(self._queue) + len(self._running)

    def stop_thumbnails(self) -> None:
        """Cancel the queued and running workers (a new folder; the editor closing)."""
        self._queue.clear()
        for proc in list(self._running):
            self._running.pop(proc, None)
            proc.kill()
            proc.waitForFinished(1000)
            proc.deleteLater()
        for i in range(self.list.count()):
            self.list.item(i).setData(Qt.UserRole + 3, None)

    def closeEvent(self, event) -> None:
        self.stop_thumbnails()
        super().closeEvent(event)

    # -- adding ----------------------------------------------------------------------------------

    def add_asset(self, path: str | os.PathLike) -> bool:
        """The model as a new object on the ground in front of the camera at the play head."""
        doc = self.document
        if doc is None:
            self.context.error.emit("open a project first")
            return False
        from panocomp.app.pipeline import edits
        from panocomp.app.pipeline.scene_edit import place_object

        placed = []

        def build():
            placed.append(place_object(doc.project, path, frame=doc.frame))
            return edits.AddObjects([placed[0].obj], f"Add {placed[0].obj.id}")

        if not self.context.attempt(build):
            return False
        self.context.status_message.emit(f"added {placed[0].obj.id} {placed[0].where}")
        self.asset_added.emit(placed[0].obj.id)
        return True


def _read_line(path: Path) -> str:
    try:
        return path.read_text("utf-8").strip().splitlines()[0]
    except (OSError, IndexError):
        return "the thumbnail could not be drawn"


def _reason(stderr: str, path: Path, code: int, status) -> str:
    """The worker's one line (``panocomp: error: …``), or what happened to it."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    ours = [ln for ln in lines if ln.startswith("panocomp:")]
    if ours:
        text = ours[-1].removeprefix("panocomp:").strip().removeprefix("error:").strip()
        return text.replace(f"{path}: ", "", 1) if text.startswith(str(path)) else text
    if status != QProcess.NormalExit or code < 0:
        return "the thumbnail worker crashed on this model"
    return lines[-1] if lines else f"the thumbnail worker failed (exit code {code})"


__all__ = ["AssetsPanel", "AssetList", "model_files", "default_folder", "ROLE_PATH", "ROLE_STATE"]
