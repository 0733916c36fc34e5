"""The inspector's field widgets: spin boxes whose edits are one undo step per focus session, a row
of three of them, a key button per transform channel, a colour swatch, an optional override."""
from __future__ import annotations

import itertools

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QColorDialog, QDoubleSpinBox, QGridLayout, QHBoxLayout, QLabel,
                               QPushButton, QToolButton, QWidget)

from panocomp.engine.colour import srgb_eotf, srgb_oetf

_SESSIONS = itertools.count(1)
ANIMATED_STYLE = "QDoubleSpinBox { background: rgba(110, 190, 80, 80); }"   # Blender's green: follows keys
KEYED_STYLE = "QDoubleSpinBox { background: rgba(230, 190, 50, 110); }"     # … yellow: keyed at this frame


class FieldSpin(QDoubleSpinBox):
    """A number field. ``edited(value, merge_key)``: the user changed it (typed + Enter, arrows,
    wheel); edits with one ``merge_key`` (one focus session) are one undo step. Setting the value
    from the document (``show``) says nothing."""

    edited = Signal(float, str)

    def __init__(self, name: str, lo: float, hi: float, decimals: int = 3, step: float = 0.1,
                 suffix: str = "", parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName(name)
        self.setRange(lo, hi)
        self.setDecimals(decimals)
        self.setSingleStep(step)
        self.setSuffix(suffix)
        self.setKeyboardTracking(False)
        self.setAccelerated(True)
        self.setFocusPolicy(Qt.StrongFocus)      # no edit by a wheel passing over the panel
        self.setMinimumWidth(70)
        self._session = next(_SESSIONS)
        self._quiet = False
        self.valueChanged.connect(self._changed)
        self.editingFinished.connect(self._new_session)

    @property
    def merge_key(self) -> str:
        return f"inspector:{self.objectName()}:{self._session}"

    def show_value(self, value: float) -> None:
        if self.hasFocus() and self.lineEdit().isModified():
            return                                # the user is typing: their text wins
        self._quiet = True
        try:
            self.setValue(float(value))
        finally:
            self._quiet = False

    def focusInEvent(self, event):
        self._new_session()
        super().focusInEvent(event)

    def wheelEvent(self, event):
        if self.hasFocus():
            super().wheelEvent(event)
        else:
            event.ignore()

    def _new_session(self) -> None:
        self._session = next(_SESSIONS)

    def _changed(self, value: float) -> None:
        if not self._quiet:
            self.edited.emit(float(value), self.merge_key)


AXIS_COLOURS = ("#e06666", "#7fbf5f", "#6b9be0")   # x, y, z as Blender draws them


class Vec3Row(QWidget):
    """Three FieldSpins (x/y/z or yaw/pitch/roll) one under the other, each with its label, and
    ``side`` (the channel's key button) beside the first. ``edited(axis, value, merge_key)``."""

    edited = Signal(int, float, str)

    def __init__(self, name: str, labels: tuple[str, str, str], lo: float, hi: float, decimals: int,
                 step: float, suffix: str = "", parent: QWidget | None = None, side: QWidget | None = None,
                 coloured: bool = True):
        super().__init__(parent)
        self.setObjectName(name)
        grid = QGridLayout(self)
        grid.setContentsMargins(0, 0, 0, 0)
        grid.setHorizontalSpacing(4)
        grid.setVerticalSpacing(2)
        grid.setColumnStretch(1, 1)
        self.spins = []
        for axis, label in enumerate(labels):
            tag = QLabel(label, self)
            if coloured:
                tag.setStyleSheet(f"color: {AXIS_COLOURS[axis]}; font-weight: bold;")
            tag.setAlignment(Qt.AlignRight | Qt.AlignVCenter)
            spin = FieldSpin(f"{name}_{label.lower()}", lo, hi, decimals, step, suffix, self)
            spin.setToolTip(f"{name.replace('_', ' ')}: {label}")
            spin.edited.connect(lambda v, key, a=axis: self.edited.emit(a, v, key))
            grid.addWidget(tag, axis, 0)
            grid.addWidget(spin, axis, 1)
            self.spins.append(spin)
        if side is not None:
            grid.addWidget(side, 0, 2)

    def show_values(self, values) -> None:
        for spin, v in zip(self.spins, values):
            spin.show_value(v)

    def values(self) -> np.ndarray:
        return np.array([s.value() for s in self.spins], np.float64)

    def set_suffix(self, suffix: str) -> None:
        for s in self.spins:
            s.setSuffix(suffix)

    def set_style(self, style: str) -> None:
        for s in self.spins:
            s.setStyleSheet(style)


class KeyButton(QToolButton):
    """◆ keyed at this frame, ◇ animated (keyed elsewhere), · not animated. Click: key the channel."""

    def __init__(self, channel: str, parent: QWidget | None = None):
        super().__init__(parent)
        self.channel = channel
        self.setObjectName(f"key_{channel}")
        self.setAutoRaise(True)
        self.setFixedWidth(22)
        self.show_state("none")

    def show_state(self, state: str) -> None:
        text, tip, colour = {
            "keyed": ("◆", f"{self.channel} is keyed at this frame (click: key it again)", "#e8c547"),
            "animated": ("◇", f"{self.channel} is animated; click to key it at this frame", "#8fcf6a"),
            "none": ("◇", f"click to key {self.channel} at this frame (it then follows keyframes)", "#888888"),
        }[state]
        self.state = state
        self.setText(text)
        self.setToolTip(tip)
        self.setStyleSheet(f"QToolButton {{ color: {colour}; font-size: 13px; }}")


def linear_to_qcolor(rgb) -> QColor:
    e = np.clip(srgb_oetf(np.clip(np.asarray(rgb, np.float64), 0.0, 1.0)), 0.0, 1.0)
    return QColor.fromRgbF(*(float(x) for x in e))


def qcolor_to_linear(colour: QColor) -> list[float]:
    return [float(x) for x in srgb_eotf(np.array([colour.redF(), colour.greenF(), colour.blueF()]))]


class ColourButton(QPushButton):
    """A swatch of a linear-RGB colour (None: the asset's own). ``picked(rgb)`` after the dialog."""

    picked = Signal(list)

    def __init__(self, name: str, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName(name)
        self.setMinimumWidth(90)
        self.rgb = None
        self.clicked.connect(self._pick)
        self.show_colour(None)

    def show_colour(self, rgb) -> None:
        self.rgb = None if rgb is None else [float(x) for x in rgb]
        if rgb is None:
            self.setText("from asset")
            self.setStyleSheet("")
            return
        c = linear_to_qcolor(rgb)
        ink = "#000" if c.lightnessF() > 0.55 else "#fff"
        self.setText(c.name())
        self.setStyleSheet(f"QPushButton {{ background: {c.name()}; color: {ink}; }}")

    def _pick(self) -> None:
        start = linear_to_qcolor(self.rgb if self.rgb is not None else [1.0, 1.0, 1.0])
        colour = QColorDialog.getColor(start, self, "Material tint")
        if colour.isValid():
            self.picked.emit(qcolor_to_linear(colour))


class OverrideField(QWidget):
    """A checkbox that turns an override on (the value) or off (None: the asset's value) and its
    value. ``edited(value_or_None, merge_key)``."""

    edited = Signal(object, str)

    def __init__(self, name: str, lo: float, hi: float, default: float, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName(name)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.check = QCheckBox("override", self)
        self.check.setObjectName(f"{name}_override")
        self.check.setToolTip("off: the asset's own value")
        self.spin = FieldSpin(f"{name}_value", lo, hi, 2, 0.05, "", self)
        self.default = default
        layout.addWidget(self.check)
        layout.addWidget(self.spin, 1)
        self.check.toggled.connect(self._toggled)
        self.spin.edited.connect(lambda v, key: self.edited.emit(v, key))
        self._quiet = False

    def show_value(self, value) -> None:
        self._quiet = True
        try:
            self.check.setChecked(value is not None)
            self.spin.setEnabled(value is not None)
            self.spin.setSpecialValueText("" if value is not None else "from asset")
            self.spin.show_value(self.spin.minimum() if value is None else value)
        finally:
            self._quiet = False

    def _toggled(self, on: bool) -> None:
        if not self._quiet:                  # its own undo step; turned on, it starts at ``default``
            self.edited.emit(float(self.default) if on else None, "")


__all__ = ["FieldSpin", "Vec3Row", "KeyButton", "ColourButton", "OverrideField", "linear_to_qcolor",
           "qcolor_to_linear", "ANIMATED_STYLE", "KEYED_STYLE"]
