"""The export dialog over ``panocomp export``: the 360° frame or a perspective view, size, quality
and frame range (from the project's export settings, the timeline's in/out), run as a background
job of the tasks panel with progress and cancel, and "Open folder" once the file is written.

The choices are checked with the same :func:`plan_export` the command uses before the job starts
(one line on what is wrong), and kept in the project's export settings as one undoable step.
"""
from __future__ import annotations

import os
from pathlib import Path

from PySide6.QtCore import Qt, QUrl
from PySide6.QtGui import QDesktopServices
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDialog, QDoubleSpinBox, QFileDialog, QFormLayout,
                               QHBoxLayout, QLabel, QLineEdit, QProgressBar, QPushButton, QSpinBox,
                               QToolButton, QVBoxLayout, QWidget)

from panocomp.app.pipeline import edits
from panocomp.app.pipeline.export import plan_export
from panocomp.app.pipeline.jobs import CANCELLED, DONE
from panocomp.engine.errors import PanocompError

PERSPECTIVE_DEFAULT = (1280, 720)


def ask_save_file(parent: QWidget, start: str) -> str:
    return QFileDialog.getSaveFileName(parent, "Export the composite video", start,
                                       "H.264 video (*.mp4)")[0]


def open_folder(path: Path) -> None:
    """Show the folder in the file manager (tests replace this)."""
    QDesktopServices.openUrl(QUrl.fromLocalFile(str(path)))


class ExportDialog(QDialog):
    """Non-modal: the editor stays usable while the export runs (its row is in the tasks panel)."""

    def __init__(self, context, tasks, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("export_dialog")
        self.setWindowTitle("Export the composite video")
        self.context, self.tasks = context, tasks
        self.row = None
        doc = context.document
        ex = doc.project.settings.export
        info = doc.project.video_info or {}
        self.video_size = (int(info.get("width") or 0), int(info.get("height") or 0))
        last = doc.frame_count - 1

        self.out = QLineEdit(str(doc.project.root / f"{doc.project.root.name}_composite.mp4"))
        self.out.setObjectName("export_out")
        browse = QToolButton()
        browse.setText("…")
        browse.clicked.connect(self._browse)
        out_row = QHBoxLayout()
        out_row.addWidget(self.out, 1)
        out_row.addWidget(browse)

        self.projection = QComboBox()
        self.projection.setObjectName("export_projection")
        self.projection.addItem("360° (equirectangular)", "equirect")
        self.projection.addItem("Perspective view", "perspective")
        self.projection.setCurrentIndex(1 if ex.projection == "perspective" else 0)
        self.stabilised = QCheckBox("Stabilised (levelled, world-aligned)")
        self.same_size = QCheckBox("The video's size")
        self.width_box, self.height_box = QSpinBox(), QSpinBox()
        for box in (self.width_box, self.height_box):
            box.setRange(16, 16384)
            box.setSingleStep(2)
        self.width_box.setObjectName("export_width")
        self.height_box.setObjectName("export_height")
        size_row = QHBoxLayout()
        size_row.addWidget(self.same_size)
        size_row.addWidget(self.width_box)
        size_row.addWidget(QLabel("×"))
        size_row.addWidget(self.height_box)
        size_row.addStretch(1)
        self.yaw, self.pitch, self.fov = (QDoubleSpinBox() for _ in range(3))
        for box, (lo, hi), value in ((self.yaw, (-180, 180), ex.perspective.yaw_deg),
                                     (self.pitch, (-90, 90), ex.perspective.pitch_deg),
                                     (self.fov, (1, 179), ex.perspective.fov_deg)):
            box.setRange(lo, hi)
            box.setDecimals(1)
            box.setSuffix("°")
            box.setValue(float(value))
        view_row = QHBoxLayout()
        for label, box in (("yaw", self.yaw), ("pitch", self.pitch), ("fov", self.fov)):
            view_row.addWidget(QLabel(label))
            view_row.addWidget(box)
        view_row.addStretch(1)
        self.crf = QSpinBox()
        self.crf.setObjectName("export_crf")
        self.crf.setRange(0, 51)
        self.crf.setValue(int(ex.crf))
        self.crf.setToolTip("H.264 CRF: lower is better and larger; 18 is visually lossless")
        crf_row = QHBoxLayout()
        crf_row.addWidget(self.crf)
        crf_row.addWidget(QLabel("lower is better and larger (18: visually lossless)"))
        crf_row.addStretch(1)
        self.first, self.last = QSpinBox(), QSpinBox()
        self.first.setObjectName("export_first")
        self.last.setObjectName("export_last")
        for box in (self.first, self.last):
            box.setRange(0, last)
        self.first.setValue(min(int(ex.in_frame), last))
        self.last.setValue(last if ex.out_frame is None else min(int(ex.out_frame), last))
        range_row = QHBoxLayout()
        range_row.addWidget(self.first)
        range_row.addWidget(QLabel("to"))
        range_row.addWidget(self.last)
        range_row.addWidget(QLabel(f"(of 0–{last}, inclusive)"))
        range_row.addStretch(1)

        form = QFormLayout()
        form.addRow("File", out_row)
        form.addRow("Projection", self.projection)
        form.addRow("", self.stabilised)
        form.addRow("Size", size_row)
        form.addRow("View", view_row)
        form.addRow("Quality (CRF)", crf_row)
        form.addRow("Frames", range_row)
        self._view_row_widgets = [self.yaw, self.pitch, self.fov]

        self.bar = QProgressBar()
        self.bar.setObjectName("export_progress")
        self.bar.setRange(0, 1000)
        self.bar.setValue(0)
        self.bar.setVisible(False)
        self.status = QLabel("")
        self.status.setObjectName("export_status")
        self.status.setWordWrap(True)
        self.export_button = QPushButton("Export")
        self.export_button.setObjectName("export_start")
        self.export_button.setDefault(True)
        self.export_button.clicked.connect(self.start)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setObjectName("export_cancel")
        self.cancel_button.clicked.connect(self.cancel)
        self.folder_button = QPushButton("Open folder")
        self.folder_button.setObjectName("export_open_folder")
        self.folder_button.setVisible(False)
        self.folder_button.clicked.connect(lambda: open_folder(Path(self.out.text()).parent))
        buttons = QHBoxLayout()
        buttons.addWidget(self.folder_button)
        buttons.addStretch(1)
        buttons.addWidget(self.cancel_button)
        buttons.addWidget(self.export_button)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.bar)
        lay.addWidget(self.status)
        lay.addLayout(buttons)

        if ex.width is not None:
            self.same_size.setChecked(False)
            self.width_box.setValue(int(ex.width))
            self.height_box.setValue(int(ex.height or ex.width // 2))
        else:
            self.same_size.setChecked(ex.projection == "equirect")
        self.projection.currentIndexChanged.connect(self._projection_changed)
        self.same_size.toggled.connect(self._update_enabled)
        self._projection_changed(notify=False)
        self.resize(560, self.sizeHint().height())

    # -- the form ---------------------------------------------------------------------------------

    def _browse(self) -> None:
        path = ask_save_file(self, self.out.text())
        if path:
            self.out.setText(path if path.lower().endswith(".mp4") else path + ".mp4")

    def _projection_changed(self, *_args, notify: bool = True) -> None:
        equirect = self.projection.currentData() == "equirect"
        self.same_size.setVisible(equirect)
        if equirect:
            w, h = self.video_size
            if self.same_size.isChecked() and w and h:
                self.width_box.setValue(w)
                self.height_box.setValue(h)
        elif notify or not self.width_box.value() > 16:
            self.width_box.setValue(PERSPECTIVE_DEFAULT[0])
            self.height_box.setValue(PERSPECTIVE_DEFAULT[1])
        self._update_enabled()

    def _update_enabled(self) -> None:
        equirect = self.projection.currentData() == "equirect"
        own = not (equirect and self.same_size.isChecked())
        self.width_box.setEnabled(own)
        self.height_box.setEnabled(own)
        for box in self._view_row_widgets:
            box.setEnabled(not equirect)

    def output_size(self) -> tuple[int, int] | None:
        """The chosen output size; None: the video's."""
        if self.projection.currentData() == "equirect" and self.same_size.isChecked():
            return None
        return self.width_box.value(), self.height_box.value()

    # -- running ----------------------------------------------------------------------------------

    def argv(self) -> list[str]:
        """``panocomp export`` with every choice spelled out (the worker reads nothing else)."""
        doc = self.context.document
        out = Path(os.path.abspath(self.out.text()))
        argv = ["export", str(doc.project.root), str(out), "--frames", f"{self.first.value()}:{self.last.value()}",
                "--crf", str(self.crf.value())]
        if self.projection.currentData() == "perspective":
            argv += ["--perspective", "--view", f"{self.yaw.value():g},{self.pitch.value():g},{self.fov.value():g}"]
        else:
            argv.append("--equirect")
        if self.output_size() is not None:
            argv += ["--size", "{}x{}".format(*self.output_size())]
        if self.stabilised.isChecked():
            argv.append("--stabilised")
        return argv

    def _check(self) -> bool:
        doc = self.context.document
        perspective = self.projection.currentData() == "perspective"
        try:
            plan_export(doc.project, Path(os.path.abspath(self.out.text())),
                        projection=self.projection.currentData(), size=self.output_size(),
                        view_deg=(self.yaw.value(), self.pitch.value(), self.fov.value()) if perspective else None,
                        stabilised=self.stabilised.isChecked(), crf=self.crf.value(),
                        frames=(self.first.value(), self.last.value()))
        except PanocompError as exc:
            self._say(str(exc), error=True)
            return False
        return True

    def _remember(self) -> None:
        """The choices into settings.export (one undo step), so the next export starts from them."""
        doc = self.context.document
        ex = doc.project.settings.export
        size = self.output_size()
        new = ex.model_copy(update={
            "projection": self.projection.currentData(), "crf": self.crf.value(),
            "width": None if size is None else size[0], "height": None if size is None else size[1],
            "in_frame": self.first.value(),
            "out_frame": None if self.last.value() == doc.frame_count - 1 else self.last.value(),
            "perspective": ex.perspective.model_copy(update={
                "yaw_deg": self.yaw.value(), "pitch_deg": self.pitch.value(), "fov_deg": self.fov.value()})})
        if new != ex:
            self.context.attempt(lambda: edits.change_settings(doc, "Export settings",
                                                               export=new.model_dump(warnings=False)))

    def start(self) -> None:
        if self.running or not self._check():
            return
        self._remember()
        doc = self.context.document
        if doc.dirty:                       # the worker exports project.json: what is on screen
            try:
                doc.save()
            except (PanocompError, OSError) as exc:
                self._say(f"not exported: the project could not be saved first ({exc})", error=True)
                return
            self.context.undo_stack.setClean()
        self.folder_button.setVisible(False)
        self.bar.setValue(0)
        self.bar.setVisible(True)
        self._say("starting…")
        self.row = self.tasks.run(f"Export {Path(self.out.text()).name}", self.argv())
        self.row.progressed.connect(self._progress)
        self.row.finished.connect(self._finished)
        self.export_button.setEnabled(False)

    @property
    def running(self) -> bool:
        return self.row is not None and self.row.running

    def cancel(self) -> None:
        if self.running:
            self.row.cancel()
            self._say("cancelling…")
        else:
            self.close()

    def _progress(self, fraction: float, text: str, eta: str) -> None:
        self.bar.setValue(int(round(1000 * fraction)))
        self._say(" · ".join(t for t in (text, eta) if t))

    def _finished(self, row, ev) -> None:
        self.export_button.setEnabled(True)
        if ev.state == DONE:
            self.bar.setValue(1000)
            self._say(f"wrote {self.out.text()}")
            self.folder_button.setVisible(True)
            self.cancel_button.setText("Close")
        elif ev.state == CANCELLED:
            self.bar.setValue(0)
            self._say("cancelled: nothing was written")
        else:
            self._say(ev.message or "the export failed", error=True)

    def _say(self, text: str, error: bool = False) -> None:
        self.status.setStyleSheet("color: #e05d5d;" if error else "")
        self.status.setText(text)

    def closeEvent(self, event) -> None:
        # closing the dialog leaves the export running in the tasks panel
        event.accept()

    def keyPressEvent(self, event) -> None:
        if event.key() == Qt.Key_Escape and self.running:
            self.hide()                     # Esc must not cancel an export by accident
            return
        super().keyPressEvent(event)
