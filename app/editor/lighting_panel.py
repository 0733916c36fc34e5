"""The lighting panel: the shot's key lights (kind, direction, intensity, colour; add, remove, back to
the estimated ones), the probe count, the footage's camera response, the user's own HDRI in place
of the recovered HDR, and the ground plane (re-fitted from points picked in the viewport). Every
change is an undoable settings edit through the context; what the light stage
would have to rebuild is said in a banner with a Process button (``process_requested``). The
viewport draws a handle per light (:meth:`LightingPanel.light_handles`) and drags it through
:meth:`LightingPanel.set_light_direction`."""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor, QIcon, QPainter, QPixmap
from PySide6.QtWidgets import (QAbstractSpinBox, QColorDialog, QComboBox, QDoubleSpinBox, QFormLayout, QFrame,
                               QGroupBox, QHBoxLayout, QLabel, QListWidget, QListWidgetItem, QPushButton,
                               QScrollArea, QSizePolicy, QSpinBox, QVBoxLayout, QWidget)

from panocomp.app.pipeline import light_edit as le

from .camera_response_controls import CameraResponseControls
from .document_binding import DocumentBinding
from .shot_loader import ShotLoader

KINDS = (("sun", "Sun (directional)"), ("lamp", "Lamp (point)"))
STALE_TEXT = "Lighting out of date — Process to update"
UNPROCESSED_TEXT = "No lighting yet — Process to estimate it"
_RELEVANT = {"lights", "probe_segments", "ground_selection", "hdri", "camera_response"}
HDRI_FILTER = "HDR panoramas (*.exr *.hdr)"


def ask_hdri_file(parent: QWidget, start: str = "") -> str:
    """The HDR panorama the user picks ('' when cancelled); tests replace it."""
    from PySide6.QtWidgets import QFileDialog

    return QFileDialog.getOpenFileName(parent, "Light the shot with an HDRI", start, HDRI_FILTER)[0]


def _spin(lo: float, hi: float, decimals: int, suffix: str = "", wrap: bool = False) -> QDoubleSpinBox:
    s = QDoubleSpinBox()
    s.setRange(lo, hi)
    s.setDecimals(decimals)
    s.setSuffix(suffix)
    s.setWrapping(wrap)
    s.setKeyboardTracking(False)        # one edit when the user is done typing, not per key
    s.setStepType(QAbstractSpinBox.AdaptiveDecimalStepType)
    return s


def _swatch(rgb, size: int = 14) -> QIcon:
    """A square of the light's colour, outlined so a white light shows on a white list."""
    pix = QPixmap(size, size)
    pix.fill(QColor(90, 90, 90))
    p = QPainter(pix)
    p.fillRect(1, 1, size - 2, size - 2, QColor.fromRgbF(*[min(max(float(c), 0.0), 1.0) for c in rgb]))
    p.end()
    return QIcon(pix)


class LightingPanel(QWidget):
    """``lights_list`` (objectName "lighting_lights"), the selected light's ``kind``, ``azimuth``,
    ``elevation``, ``intensity``, ``colour_button``, ``distance`` (lamps); ``probes`` (0 = auto);
    ``banner`` / ``process_button``; ``ground_label``, ``refit_button``, ``auto_ground_button``."""

    process_requested = Signal()        # the banner's Process button: the main window runs Process
    lights_changed = Signal()           # light_handles() changed (the viewport redraws them)
    light_selected = Signal(int)        # the light being edited (-1: none)

    def __init__(self, context, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("lighting")
        self.context = context
        self.state: le.LightingState | None = None
        self.picked_points: list[int] = []
        self._updating = False
        self._build()
        self._stale = (True, None)           # light_edit.light_stale of what is shown
        self.loader = ShotLoader.shared(context)       # the results, read off the UI thread
        self.loader.loaded.connect(self._loaded)
        self._binding = DocumentBinding(context, self, {
            "settings_changed": self._settings_changed,
        }, on_document=self._document_replaced)

    # -- layout ----------------------------------------------------------------------------------

    def _build(self) -> None:
        self.banner = QFrame(objectName="lighting_banner")
        self.banner.setStyleSheet("#lighting_banner { background: #5a4a1e; border-radius: 4px; }"
                                  "#lighting_banner QLabel { color: #ffe9a8; }")
        self.banner_label = QLabel(STALE_TEXT)
        self.banner_label.setWordWrap(True)
        self.process_button = QPushButton("Process", objectName="lighting_process")
        self.process_button.clicked.connect(self.process_requested)
        row = QHBoxLayout(self.banner)
        row.setContentsMargins(8, 4, 4, 4)
        row.addWidget(self.banner_label, 1)
        row.addWidget(self.process_button)

        lights_box = QGroupBox("Key lights")
        self.source_label = QLabel(objectName="lighting_source")
        self.source_label.setStyleSheet("color: gray; font-style: italic;")
        self.lights_list = QListWidget(objectName="lighting_lights")
        self.lights_list.setMaximumHeight(96)
        self.lights_list.currentRowChanged.connect(self._row_changed)
        self.add_button = QPushButton("Add light", objectName="lighting_add")
        self.remove_button = QPushButton("Remove", objectName="lighting_remove")
        self.estimate_button = QPushButton("Use estimated", objectName="lighting_estimated")
        self.estimate_button.setToolTip("Forget your lights: the next Process estimates them from the shot")
        self.add_button.clicked.connect(self.add_light)
        self.remove_button.clicked.connect(lambda: self.remove_light(self.lights_list.currentRow()))
        self.estimate_button.clicked.connect(self.use_estimated)
        buttons = QHBoxLayout()
        for b in (self.add_button, self.remove_button, self.estimate_button):
            buttons.addWidget(b)

        self.kind = QComboBox(objectName="lighting_kind")
        for key, text in KINDS:
            self.kind.addItem(text, key)
        self.azimuth = _spin(-180.0, 180.0, 1, "°", wrap=True)
        self.azimuth.setToolTip("0° forward, 90° right (the levelled world)")
        self.elevation = _spin(-90.0, 90.0, 1, "°")
        self.elevation.setToolTip("above the horizon")
        self.intensity = _spin(0.0, 1e6, 3)
        self.intensity.setToolTip("irradiance at normal incidence, map units (its brightest channel)")
        self.colour_button = QPushButton(objectName="lighting_colour")
        self.colour_button.setToolTip("the light's colour")
        self.distance = _spin(0.001, 1e5, 2)
        self.distance.setToolTip("a lamp's distance from the mean camera position")
        for name, w in (("azimuth", self.azimuth), ("elevation", self.elevation), ("intensity", self.intensity),
                        ("distance", self.distance)):
            w.setObjectName(f"lighting_{name}")
        self.kind.activated.connect(lambda _i: self._edit(kind=self.kind.currentData()))
        self.azimuth.valueChanged.connect(lambda _v: self._edit_direction())
        self.elevation.valueChanged.connect(lambda _v: self._edit_direction())
        self.intensity.valueChanged.connect(lambda v: self._edit(strength=v))
        self.distance.valueChanged.connect(lambda v: self._edit(distance=v / (self._mpu() or 1.0)))
        self.colour_button.clicked.connect(self._pick_colour)
        self.form = QFormLayout()
        self.form.addRow("Kind", self.kind)
        self.form.addRow("Azimuth", self.azimuth)
        self.form.addRow("Elevation", self.elevation)
        self.form.addRow("Intensity", self.intensity)
        self.form.addRow("Colour", self.colour_button)
        self.form.addRow("Distance", self.distance)
        lights_layout = QVBoxLayout(lights_box)
        lights_layout.addWidget(self.source_label)
        lights_layout.addWidget(self.lights_list)
        lights_layout.addLayout(buttons)
        lights_layout.addLayout(self.form)

        probes_box = QGroupBox("Probes")
        self.probes = QSpinBox(objectName="lighting_probes")
        self.probes.setRange(0, 999)
        self.probes.setSpecialValueText("auto")
        self.probes.setKeyboardTracking(False)
        self.probes.setToolTip("light probes along the camera path (auto: from the path's length)")
        self.probes.valueChanged.connect(self._probes_changed)
        self.probes_label = QLabel()
        self.probes_label.setStyleSheet("color: gray; font-style: italic;")
        self.hdri_label = QLabel(objectName="lighting_hdri")
        self.hdri_label.setWordWrap(True)
        self.hdri_button = QPushButton("Use HDRI…", objectName="lighting_hdri_choose")
        self.hdri_button.setToolTip("a real HDR panorama shot at the location replaces the HDR recovered "
                                    "from the video; it is aligned to the video when Process runs")
        self.hdri_button.clicked.connect(self.choose_hdri)
        self.hdri_clear = QPushButton("Recover from video", objectName="lighting_hdri_clear")
        self.hdri_clear.clicked.connect(lambda: self.set_hdri(None))
        hdri_buttons = QHBoxLayout()
        hdri_buttons.addWidget(self.hdri_button)
        hdri_buttons.addWidget(self.hdri_clear)
        self.camera = CameraResponseControls(self.context, lambda: self.document)
        probes_form = QFormLayout(probes_box)
        probes_form.addRow("Along the path", self.probes)
        probes_form.addRow(self.probes_label)
        probes_form.addRow("Camera response", self.camera)
        probes_form.addRow("Light from", self.hdri_label)
        probes_form.addRow(hdri_buttons)

        ground_box = QGroupBox("Ground plane")
        self.ground_label = QLabel(objectName="lighting_ground")
        self.ground_label.setWordWrap(True)
        self.ground_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.refit_button = QPushButton("Re-fit from picked points", objectName="lighting_refit")
        self.refit_button.setToolTip("pick floor points in the viewport's point cloud first")
        self.refit_button.clicked.connect(lambda: self.refit_ground(self.picked_points))
        self.auto_ground_button = QPushButton("Automatic", objectName="lighting_auto_ground")
        self.auto_ground_button.setToolTip("forget the picked points: the next Process finds the floor itself")
        self.auto_ground_button.clicked.connect(lambda: self.refit_ground(None))
        ground_buttons = QHBoxLayout()
        ground_buttons.addWidget(self.refit_button)
        ground_buttons.addWidget(self.auto_ground_button)
        ground_layout = QVBoxLayout(ground_box)
        ground_layout.addWidget(self.ground_label)
        ground_layout.addLayout(ground_buttons)

        body = QWidget()
        column = QVBoxLayout(body)
        column.setContentsMargins(6, 6, 6, 6)
        column.addWidget(self.banner)
        column.addWidget(lights_box)
        column.addWidget(probes_box)
        column.addWidget(ground_box)
        column.addStretch(1)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QFrame.NoFrame)
        scroll.setWidget(body)
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        outer.addWidget(scroll)
        self.setSizePolicy(QSizePolicy.Preferred, QSizePolicy.Expanding)

    # -- the document's state into the widgets --------------------------------------------------

    @property
    def document(self):
        return self.context.document

    def _mpu(self) -> float | None:
        return self.state.metres_per_unit if self.state else None

    def _settings_changed(self, keys) -> None:
        self.refresh()

    def _document_replaced(self, doc) -> None:
        bundle = self.loader.bundle
        if doc is None or (bundle is not None and bundle.project is doc.project):
            self.refresh(bundle)
        else:                                # until the loader has read the new project's results
            self.state = None
            self.setEnabled(False)
            self.banner.hide()

    def _loaded(self, bundle) -> None:
        if bundle.lighting is not None:
            self.refresh(bundle)

    def refresh(self, bundle=None) -> None:
        """Read the project's lights, probes and ground again (a settings edit), or show those of
        a ShotLoader ``bundle`` (a stage finished, a project opened: read off the UI thread)."""
        doc = self.document
        if bundle is not None and doc is not None and bundle.lighting is not None:
            self.state, self._stale = bundle.lighting, bundle.light_stale
        else:
            self.state = None if doc is None else le.lighting_state(doc.project)
            self._stale = (True, None) if doc is None else le.light_stale(doc.project)
        self.setEnabled(doc is not None)
        self._updating = True
        try:
            self._show_banner()
            self._show_lights()
            self._show_probes()
            self._show_ground()
        finally:
            self._updating = False
        self.lights_changed.emit()

    def _show_banner(self) -> None:
        if self.document is None:
            self.banner.hide()
            return
        stale, why = self._stale
        self.banner_label.setText(why or (STALE_TEXT if self.state.processed else UNPROCESSED_TEXT))
        self.process_button.setEnabled(why is None)
        self.banner.setVisible(stale)

    def _show_lights(self) -> None:
        st = self.state
        row = self.lights_list.currentRow()
        self.lights_list.clear()
        lights = st.lights if st else []
        for i, light in enumerate(lights):
            item = QListWidgetItem(_swatch(le.split_intensity(light.get("intensity"))[1]), le.light_label(light, i))
            self.lights_list.addItem(item)
        if st is None:
            self.source_label.setText("")
        elif st.user:
            self.source_label.setText("Your lights (settings.lights)")
            self.source_label.setToolTip("They replace the lights estimated from the shot at the next Process; "
                                         "“Use estimated” goes back to those")
        elif st.processed:
            self.source_label.setText("Estimated from the shot" if lights else "No key light found: add one")
            self.source_label.setToolTip("Editing a light makes it yours (settings.lights); the others are kept")
        else:
            self.source_label.setText("Not processed yet: Process, or add a light")
            self.source_label.setToolTip("")
        self.lights_list.setCurrentRow(min(max(row, 0), len(lights) - 1) if lights else -1)
        self.remove_button.setEnabled(bool(lights))
        self.estimate_button.setEnabled(bool(st and st.user))
        self._show_selected()

    def _show_selected(self) -> None:
        index = self.lights_list.currentRow()
        light = self.state.lights[index] if self.state and 0 <= index < len(self.state.lights) else None
        for w in (self.kind, self.azimuth, self.elevation, self.intensity, self.colour_button, self.distance):
            w.setEnabled(light is not None)
        if light is None:
            return
        was, self._updating = self._updating, True
        try:
            self.kind.setCurrentIndex(1 if light.get("kind") == "lamp" else 0)
            az, el = le.angles_of(light["direction"])
            self.azimuth.setValue(az)
            self.elevation.setValue(el)
            strength, colour = le.split_intensity(light.get("intensity"))
            self.intensity.setValue(strength)
            self.colour_button.setIcon(_swatch(colour, 16))
            self.colour_button.setText(QColor.fromRgbF(*colour).name())
            lamp = light.get("kind") == "lamp"
            self.distance.setVisible(lamp)
            self.form.labelForField(self.distance).setVisible(lamp)
            dist = le.lamp_distance(light, self.state.reference)
            self.distance.setSuffix(" m" if self._mpu() else " units")
            self.distance.setValue((dist or 0.0) * (self._mpu() or 1.0))
        finally:
            self._updating = was

    def _show_probes(self) -> None:
        doc = self.document
        self.probes.setValue(0 if doc is None or doc.project.settings.probe_segments is None
                             else doc.project.settings.probe_segments)
        built = None
        if self.state and self.state.entry is not None:
            from panocomp.app.pipeline.light_stage import read_report

            built = read_report(self.state.entry).get("probes")
        self.probes_label.setText("" if built is None else f"{built} probe{'s' if built != 1 else ''} "
                                  f"in the {'current' if self.state.current else 'last'} lighting")
        self.probes_label.setVisible(built is not None)
        self._show_hdri()
        self.camera.show_current()

    def _show_hdri(self) -> None:
        doc = self.document
        hdri = None if doc is None else doc.project.settings.hdri
        text = "the video (HDR recovered by inverse tone mapping)" if hdri is None else Path(hdri).name
        report = None
        if hdri is not None and self.state and self.state.entry is not None and self.state.current:
            from panocomp.app.pipeline.light_stage import read_report

            report = read_report(self.state.entry).get("hdri")
        if report:
            text += f" — aligned, residual {report['residual']:.2f}"
        elif hdri is not None:
            text += " — aligned when Process runs"
        self.hdri_label.setText(text)
        self.hdri_clear.setEnabled(hdri is not None)

    def _show_ground(self) -> None:
        st, doc = self.state, self.document
        selection = None if doc is None else doc.project.settings.ground_selection
        self.refit_button.setText(f"Re-fit from picked points ({len(self.picked_points)})")
        self.refit_button.setEnabled(len(self.picked_points) >= le.MIN_GROUND_POINTS)
        self.auto_ground_button.setEnabled(selection is not None)
        self.ground_label.setText(ground_text(st, selection))

    # -- the user's edits ------------------------------------------------------------------------

    def _row_changed(self, row: int) -> None:
        self._show_selected()
        if not self._updating:
            self.light_selected.emit(row)

    def _lights(self) -> list[dict]:
        return [dict(d) for d in self.state.lights] if self.state else []

    def _push(self, lights: list[dict], text: str, merge_key: str | None = None) -> bool:
        doc = self.document
        return doc is not None and self.context.attempt(lambda: le.lights_edit(doc, lights, text, merge_key))

    def _edit(self, index: int | None = None, text: str | None = None, merge_key: str | None = None,
              **changes) -> bool:
        if self._updating or self.state is None:
            return False
        index = self.lights_list.currentRow() if index is None else index
        lights = self._lights()
        if not 0 <= index < len(lights):
            return False
        lights[index] = le.changed_light(lights[index], reference=self.state.reference,
                                         metres_per_unit=self._mpu(), **changes)
        return self._push(lights, text or f"Edit light {index + 1}", merge_key)

    def _edit_direction(self) -> None:
        self._edit(direction=le.direction_from_angles(self.azimuth.value(), self.elevation.value()))

    def _pick_colour(self) -> None:
        index = self.lights_list.currentRow()
        if self.state is None or not 0 <= index < len(self.state.lights):
            return
        _, colour = le.split_intensity(self.state.lights[index].get("intensity"))
        chosen = QColorDialog.getColor(QColor.fromRgbF(*colour), self, "Light colour")
        if chosen.isValid():
            self.set_light_colour(index, (chosen.redF(), chosen.greenF(), chosen.blueF()))

    def _probes_changed(self, value: int) -> None:
        doc = self.document
        if self._updating or doc is None:
            return
        from panocomp.app.pipeline.edits import change_settings

        self.context.attempt(lambda: change_settings(doc, "Probe count", probe_segments=value or None))

    def choose_hdri(self) -> bool:
        doc = self.document
        if doc is None:
            return False
        path = ask_hdri_file(self, str(doc.project.root))
        return bool(path) and self.set_hdri(path)

    def set_hdri(self, path) -> bool:
        """Light the probes from the HDR panorama at ``path`` (None: from the video again)."""
        doc = self.document
        if doc is None:
            return False
        from panocomp.app.pipeline.edits import change_settings

        stored = None if path is None else doc.project.store_path(path)
        return self.context.attempt(lambda: change_settings(
            doc, "Use HDRI" if path is not None else "Recover HDR from the video", hdri=stored))

    # -- public API (the viewport and the tests call these) -------------------------------------

    def light_handles(self) -> list[tuple[int, "object"]]:
        """(index, unit direction towards the light, levelled world) of every light shown."""
        import numpy as np

        if self.state is None:
            return []
        return [(i, np.asarray(d["direction"], np.float64) / np.linalg.norm(d["direction"]))
                for i, d in enumerate(self.state.lights)]

    def set_light_direction(self, index: int, direction, merge_key: str | None = None) -> bool:
        """Turn light ``index`` towards ``direction`` (levelled world). A handle drag passes one
        ``merge_key`` for the whole drag (a new one per drag) so it is one undo step."""
        return self._edit(index, "Turn light", merge_key, direction=direction)

    def set_light_colour(self, index: int, rgb) -> bool:
        return self._edit(index, "Light colour", colour=rgb)

    def select_light(self, index: int) -> None:
        self.lights_list.setCurrentRow(index)

    def current_light(self) -> int:
        """The light being edited (-1: none); the viewport highlights its handle."""
        return self.lights_list.currentRow()

    def add_light(self) -> bool:
        lights = self._lights()
        lights.append(le.new_light(lights))
        if self._push(lights, "Add light"):
            self.lights_list.setCurrentRow(len(lights) - 1)
            return True
        return False

    def remove_light(self, index: int) -> bool:
        lights = self._lights()
        if not 0 <= index < len(lights):
            return False
        del lights[index]
        return self._push(lights, f"Remove light {index + 1}")

    def use_estimated(self) -> bool:
        doc = self.document
        if doc is None or doc.project.settings.lights is None:
            return False
        from panocomp.app.pipeline.edits import change_settings

        return self.context.attempt(lambda: change_settings(doc, "Use estimated lights", lights=None))

    def set_picked_points(self, indices) -> None:
        """The floor points picked in the viewport (points.ply indices), for the Re-fit button."""
        self.picked_points = sorted({int(i) for i in indices})
        self._show_ground()

    def refit_ground(self, indices) -> bool:
        """Fit the ground plane to these points.ply indices at the next Process (None: automatic)."""
        doc = self.document
        return doc is not None and self.context.attempt(lambda: le.ground_edit(doc, indices))


def _length(st, value) -> str:
    if value is None:
        return "?"
    mpu = st.metres_per_unit
    return f"{float(value) * mpu:.2f} m" if mpu else f"{float(value):.3f} units"


def ground_text(st: le.LightingState | None, selection) -> str:
    """The ground plane in a few lines: height, normal, where it comes from, the picked points."""
    picked = ("found automatically" if selection is None
              else f"fitted to {len(selection)} picked point{'s' if len(selection) != 1 else ''}")
    if st is None or not st.ground:
        return f"Not fitted yet (Process first); {picked}."
    g = st.ground
    lines = []
    if g.get("floor_y_levelled") is None:
        lines.append("No ground plane found: pick floor points in the viewport")
    else:
        lines.append(f"Camera {_length(st, g.get('camera_height'))} above the floor "
                     f"(y = {float(g['floor_y_levelled']):.3f})")
    plane = g.get("plane") or {}
    if plane.get("normal") is not None:
        n = ", ".join(f"{float(v):.3f}" for v in plane["normal"])
        lines.append(f"Normal ({n}) in the SfM world, {plane.get('inliers', '?')} points "
                     f"({plane.get('source', '?')}{'' if plane.get('trusted', True) else ', not trusted'})")
    if g.get("up_source"):
        lines.append(f"Levelled by the {g['up_source']}")
    lines.append(f"Plane {picked}")
    return "\n".join(lines)


__all__ = ["LightingPanel", "ground_text", "STALE_TEXT", "UNPROCESSED_TEXT"]
