"""The lighting panel's camera response: how the footage's codes map to light (settings.camera_response,
engine.camera_response). A box of the usual curves that also takes ``gamma:G`` / ``shoulder:W`` typed in,
a measured response file, or one measured here from a bracketed set of photos (off the UI thread).
Every change is an undoable settings edit through the context."""
from __future__ import annotations

import threading
from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QPushButton, QVBoxLayout, QWidget

RESPONSE_FILTER = "Camera responses (*.csv *.txt *.cube)"
PHOTO_FILTER = "Photos (*.jpg *.jpeg *.png *.tif *.tiff)"
MEASURED_NAME = "camera_response.csv"      # where a response measured in the editor is written
RESPONSES = (("auto", "Auto"), ("srgb", "sRGB"), ("rec709", "Rec. 709"), ("gamma:2.2", "Gamma 2.2"),
             ("hlg", "HLG (BT.2100)"), ("pq", "PQ (ST 2084)"), ("shoulder:4", "sRGB + soft shoulder"),
             ("shoulder:16", "sRGB + strong shoulder"))


def ask_response_file(parent: QWidget, start: str = "") -> str:
    """The measured camera response file the user picks ('' when cancelled); tests replace it."""
    from PySide6.QtWidgets import QFileDialog

    return QFileDialog.getOpenFileName(parent, "The camera's response", start, RESPONSE_FILTER)[0]


def ask_bracket_photos(parent: QWidget, start: str = "") -> list[str]:
    """The bracketed photos the user picks ([] when cancelled); tests replace it."""
    from PySide6.QtWidgets import QFileDialog

    return QFileDialog.getOpenFileNames(parent, "A bracketed set: one view at several exposures", start,
                                        PHOTO_FILTER)[0]


def _free_name(folder: Path) -> Path:
    """``MEASURED_NAME`` in ``folder``, numbered past the ones there: a new measurement never
    overwrites an earlier one, so undoing it gives back the earlier response as it was."""
    stem, suffix = Path(MEASURED_NAME).stem, Path(MEASURED_NAME).suffix
    path, k = folder / MEASURED_NAME, 2
    while path.exists():
        path, k = folder / f"{stem}_{k}{suffix}", k + 1
    return path


class CameraResponseControls(QWidget):
    """``response`` (the box, objectName "lighting_response"), ``response_file`` ("Measured…") and
    ``response_photos`` ("From photos…"); ``document()`` gives the open document (or None)."""

    measured = Signal(object, str)        # (the written file or None, error text): from the measuring thread

    def __init__(self, context, document, parent: QWidget | None = None):
        super().__init__(parent)
        self.context = context
        self.document = document
        self._updating = False
        self.response = QComboBox(objectName="lighting_response")
        self.response.setEditable(True)
        self.response.setInsertPolicy(QComboBox.NoInsert)
        self.response.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.response.setMinimumContentsLength(14)          # the long names do not widen the dock
        for value, label in RESPONSES:
            self.response.addItem(label, value)
        self.response.setToolTip("how the video's codes map to light, as the camera recorded it: the HDR "
                                 "recovery decodes by it and the objects are encoded by it. Auto: the video's "
                                 "HLG / PQ / linear tag, else sRGB; a shoulder rolls the highlights off and "
                                 "clips 4 or 16 times brighter than sRGB (type gamma:G or shoulder:W for another)")
        self.response.activated.connect(lambda i: self.set_response(self.response.itemData(i)))
        self.response.lineEdit().editingFinished.connect(self._typed)
        self.response_file = QPushButton("Measured…", objectName="lighting_response_file")
        self.response_file.setToolTip("a response measured from bracketed shots (256 rows of code → light, "
                                      ".csv/.txt, or a 1D .cube LUT)")
        self.response_file.clicked.connect(self.choose_response_file)
        self.response_photos = QPushButton("From photos…", objectName="lighting_response_photos")
        self.response_photos.setToolTip("measure the camera's response from a bracketed set: one still view "
                                        "shot at several exposure times (their EXIF says which)")
        self.response_photos.clicked.connect(self.measure_response)
        self.measured.connect(self._measured, Qt.QueuedConnection)
        buttons = QHBoxLayout()
        buttons.addWidget(self.response_file)
        buttons.addWidget(self.response_photos)
        column = QVBoxLayout(self)
        column.setContentsMargins(0, 0, 0, 0)
        column.addWidget(self.response)
        column.addLayout(buttons)

    def show_current(self) -> None:
        """Show what the project holds."""
        doc = self.document()
        value = "auto" if doc is None else doc.project.settings.camera_response
        was, self._updating = self._updating, True
        try:
            i = self.response.findData(value)
            if i >= 0:
                self.response.setCurrentIndex(i)
            else:
                self.response.setEditText(Path(value).name if Path(value).suffix else value)
        finally:
            self._updating = was

    def _typed(self) -> None:
        text = self.response.currentText().strip()
        i = self.response.findText(text)
        self.set_response(self.response.itemData(i) if i >= 0 else text)

    def choose_response_file(self) -> bool:
        doc = self.document()
        if doc is None:
            return False
        path = ask_response_file(self, str(doc.project.root))
        return bool(path) and self.set_response(doc.project.store_path(path))

    def measure_response(self) -> bool:
        """Measure the response from bracketed photos into a new file in the project folder
        (:func:`_free_name`), on a thread (large photos take seconds to read); ``measured`` then
        sets it."""
        doc = self.document()
        if doc is None:
            return False
        photos = ask_bracket_photos(self, str(doc.project.root))
        if not photos:
            return False
        self.response_photos.setEnabled(False)
        self.context.status_message.emit(f"measuring the camera's response from {len(photos)} photos…")
        threading.Thread(target=self._measure, args=(_free_name(doc.project.root), [Path(p) for p in photos]),
                         name="response", daemon=True).start()
        return True

    def _measure(self, out: Path, photos: list[Path]) -> None:                  # the measuring thread
        from panocomp.app.pipeline.response_measure import measure_response
        from panocomp.engine.errors import InputError

        try:
            measure_response(out, photos)
            result = (out, "")
        except (InputError, OSError) as exc:
            result = (None, str(exc))
        try:
            self.measured.emit(*result)
        except RuntimeError:       # the panel went with its window
            pass

    def _measured(self, out, error: str) -> None:
        self.response_photos.setEnabled(True)
        doc = self.document()
        if error:
            self.context.error.emit(error)
        elif doc is not None:
            self.set_response(doc.project.store_path(out))

    def set_response(self, value: str) -> bool:
        """The footage's camera response (a curve's name, or a response file's stored path)."""
        doc = self.document()
        if self._updating or doc is None or not value or value == doc.project.settings.camera_response:
            return False
        from panocomp.app.pipeline.edits import change_settings

        ok = self.context.attempt(lambda: change_settings(doc, "Camera response", camera_response=value))
        if not ok:
            self.show_current()           # back to what the project holds
        return ok


__all__ = ["CameraResponseControls", "RESPONSES", "ask_response_file", "ask_bracket_photos"]
