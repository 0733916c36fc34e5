"""The inspector: the selected object's name, transform (metres when the project has a scale,
else scene units; rotation as yaw / pitch / roll in degrees), visibility, shadow casting,
material overrides and animation clip. Animated channels show their value at the play head and
an edit keys them there (edits.transform). Every field edit is one undo step: a focus session of
a spin box (arrows, wheel, typing) merges into one."""
from __future__ import annotations

import os

import numpy as np
from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFormLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QScrollArea, QStackedWidget, QToolButton, QVBoxLayout, QWidget)

from panocomp.app.pipeline import edits
from panocomp.engine.errors import PanocompError
from panocomp.engine.scene import asset_path, channel_at, quat_from_yaw_pitch_roll, yaw_pitch_roll

from .document_binding import DocumentBinding
from .inspector_widgets import (ANIMATED_STYLE, KEYED_STYLE, ColourButton, FieldSpin, KeyButton, OverrideField,
                                Vec3Row)
from .scene_info import SceneInfo, info_of
from .shot_loader import ShotLoader

REST_POSE = "(rest pose)"
_animation_names: dict[str, tuple[float, list[str] | str]] = {}   # asset path → (mtime, names | error)


def animation_names(path) -> list[str] | str:
    """The asset's glTF animation names (a str: why they cannot be read), cached by mtime."""
    from panocomp.engine.gltf import load_gltf

    key = os.path.abspath(path)
    try:
        mtime = os.stat(key).st_mtime
    except OSError:
        return "the model file is missing"
    hit = _animation_names.get(key)
    if hit is not None and hit[0] == mtime:
        return hit[1]
    try:
        names: list[str] | str = [a.name for a in load_gltf(key).animations]
    except PanocompError as exc:
        names = str(exc)
    _animation_names[key] = (mtime, names)
    return names


def _group(title: str, parent: QWidget) -> tuple[QGroupBox, QFormLayout]:
    box = QGroupBox(title, parent)
    form = QFormLayout(box)
    form.setLabelAlignment(Qt.AlignRight | Qt.AlignVCenter)
    form.setFieldGrowthPolicy(QFormLayout.AllNonFixedFieldsGrow)
    form.setContentsMargins(8, 6, 8, 6)
    form.setSpacing(5)
    return box, form


class Inspector(QWidget):
    """``object_id``: the object shown (the last selected), or None. Its widgets have objectNames
    (``position_x`` …, ``rotation_yaw`` …, ``scale_x`` …, ``name_edit``, ``visible``, ``cast_shadows``,
    ``tint``, ``roughness``, ``metallic``, ``clip``, ``speed``) for tests and scripts."""

    def __init__(self, context, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("inspector")
        self.context = context
        self.info = SceneInfo()
        self.object_id: str | None = None
        self._quiet = False
        self.stack = QStackedWidget(self)
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        outer.addWidget(self.stack)
        self.empty = QLabel("Select an object in the viewport or the outliner to edit it here.", self)
        self.empty.setAlignment(Qt.AlignCenter)
        self.empty.setWordWrap(True)
        self.empty.setStyleSheet("color: #888; padding: 16px;")
        self.stack.addWidget(self.empty)
        scroll = QScrollArea(self)
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QScrollArea.NoFrame)
        self.page = QWidget()
        scroll.setWidget(self.page)
        self.stack.addWidget(scroll)
        self._build(self.page)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)      # narrower docks stop at the fields' width
        scroll.setMinimumWidth(self.page.minimumSizeHint().width() + scroll.verticalScrollBar().sizeHint().width() + 2)
        self.loader = ShotLoader.shared(context)       # the results (units, floor), read off the UI thread
        self.loader.loaded.connect(lambda _bundle: self._results_changed())
        self._binding = DocumentBinding(context, self, {
            "object_changed": self._object_changed, "object_removed": self._object_removed,
            "object_added": self._object_added, "selection_changed": self._selection_changed,
            "frame_changed": self._frame_changed,
        }, on_document=self._document_replaced)

    # -- layout ---------------------------------------------------------------------------------

    def _build(self, page: QWidget) -> None:
        col = QVBoxLayout(page)
        col.setContentsMargins(6, 6, 6, 6)
        col.setSpacing(8)
        self.title = QLabel(page)
        font = QFont(self.title.font())
        font.setBold(True)
        font.setPointSizeF(font.pointSizeF() * 1.15)
        self.title.setFont(font)
        self.subtitle = QLabel(page)
        self.subtitle.setStyleSheet("color: #999;")
        self.subtitle.setWordWrap(True)
        col.addWidget(self.title)
        col.addWidget(self.subtitle)

        box, form = _group("Object", page)
        self.name_edit = QLineEdit(box)
        self.name_edit.setObjectName("name_edit")
        self.name_edit.editingFinished.connect(self._rename)
        form.addRow("Name", self.name_edit)
        self.visible = QCheckBox("Visible", box)
        self.visible.setObjectName("visible")
        self.cast_shadows = QCheckBox("Casts shadow", box)
        self.cast_shadows.setObjectName("cast_shadows")
        flags = QWidget(box)
        fl = QHBoxLayout(flags)
        fl.setContentsMargins(0, 0, 0, 0)
        fl.addWidget(self.visible)
        fl.addWidget(self.cast_shadows)
        fl.addStretch(1)
        form.addRow("", flags)
        self.visible.toggled.connect(lambda on: self._set_fields("Show" if on else "Hide", visible=on))
        self.cast_shadows.toggled.connect(
            lambda on: self._set_fields("Cast shadows" if on else "No shadows", cast_shadows=on))
        col.addWidget(box)

        box, form = _group("Transform", page)
        self.units = QLabel(box)
        self.units.setObjectName("units")
        self.units.setStyleSheet("color: #999;")
        self.units.setWordWrap(True)
        form.addRow("Units", self.units)
        self.keys = {c: KeyButton(c, box) for c in edits.CHANNELS}
        self.position = Vec3Row("position", ("X", "Y", "Z"), -1e5, 1e5, 3, 0.05, "", box, self.keys["position"])
        self.rotation = Vec3Row("rotation", ("Yaw", "Pitch", "Roll"), -180.0, 180.0, 1, 5.0, "°", box,
                                self.keys["rotation"], coloured=False)
        self.rotation.spins[1].setRange(-90.0, 90.0)
        self.rotation.spins[0].setWrapping(True)
        self.rotation.spins[2].setWrapping(True)
        self.scale = Vec3Row("scale", ("X", "Y", "Z"), 1e-4, 1e4, 3, 0.05, "", box, self.keys["scale"])
        for c, row in zip(edits.CHANNELS, (self.position, self.rotation, self.scale)):
            self.keys[c].clicked.connect(lambda _=False, c=c: self._key(c))
            form.addRow(c.capitalize(), row)
        self.uniform = QCheckBox("Uniform scale", box)
        self.uniform.setObjectName("uniform_scale")
        self.uniform.setToolTip("on: editing one axis scales all three by the same factor")
        self.uniform.setChecked(True)
        form.addRow("", self.uniform)
        self.keyframes = QLabel(box)
        self.keyframes.setObjectName("keyframes")
        self.keyframes.setWordWrap(True)
        self.keyframes.setStyleSheet("color: #999;")
        form.addRow("Keyframes", self.keyframes)
        self.position.edited.connect(self._move)
        self.rotation.edited.connect(self._rotate)
        self.scale.edited.connect(self._scale)
        col.addWidget(box)

        box, form = _group("Material overrides", page)
        self.tint = ColourButton("tint", box)
        self.tint.picked.connect(lambda rgb: self.set_tint(rgb))
        clear = QToolButton(box)
        clear.setObjectName("tint_clear")
        clear.setText("✕")
        clear.setToolTip("back to the asset's colour")
        clear.clicked.connect(lambda: self.set_tint(None))
        row = QWidget(box)
        rl = QHBoxLayout(row)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(self.tint, 1)
        rl.addWidget(clear)
        form.addRow("Tint", row)
        self.roughness = OverrideField("roughness", 0.0, 1.0, 0.5, box)
        self.metallic = OverrideField("metallic", 0.0, 1.0, 0.0, box)
        self.roughness.edited.connect(lambda v, key: self._material("roughness", v, key))
        self.metallic.edited.connect(lambda v, key: self._material("metallic", v, key))
        form.addRow("Roughness", self.roughness)
        form.addRow("Metallic", self.metallic)
        col.addWidget(box)

        box, form = _group("Animation", page)
        self.clip = QComboBox(box)
        self.clip.setObjectName("clip")
        self.clip.activated.connect(self._clip_chosen)
        self.speed = FieldSpin("speed", 0.01, 100.0, 2, 0.1, "×", box)
        self.speed.edited.connect(lambda v, key: self._set_fields("Animation speed", key, animation={"speed": v}))
        form.addRow("Clip", self.clip)
        form.addRow("Speed", self.speed)
        col.addWidget(box)
        col.addStretch(1)

    def sizeHint(self):
        return QSize(320, 560)

    # -- what is shown --------------------------------------------------------------------------

    @property
    def document(self):
        return self.context.document

    def current(self):
        doc = self.document
        if doc is None or self.object_id is None:
            return None
        try:
            return doc.object(self.object_id)
        except KeyError:
            return None

    def _document_replaced(self, doc) -> None:
        self.info = info_of(self.loader.bundle, doc)
        self._selection_changed(() if doc is None else doc.selection)

    def _results_changed(self) -> None:
        self.info = info_of(self.loader.bundle, self.document)
        self.refresh()

    def _selection_changed(self, ids: tuple) -> None:
        self.object_id = ids[-1] if ids else None
        self.refresh()

    def _object_added(self, object_id: str) -> None:
        if object_id == self.object_id:
            self.refresh()

    def _object_removed(self, object_id: str) -> None:
        if object_id == self.object_id:
            self.refresh()

    def _object_changed(self, object_id: str, fields: tuple) -> None:
        if object_id == self.object_id:
            self.refresh(fields)

    def _frame_changed(self, frame: int) -> None:
        obj = self.current()
        if obj is not None and obj.keyframes:
            self._show_transform(obj)

    def refresh(self, fields: tuple | None = None) -> None:
        """Show the current object (``fields``: only these changed; None: everything may have)."""
        obj = self.current()
        if obj is None:
            self.stack.setCurrentIndex(0)
            return
        self.stack.setCurrentIndex(1)
        self._quiet = True
        try:
            n = len(self.document.selection)
            self.title.setText(obj.name or obj.id)
            self.subtitle.setText(f"{obj.asset}" + (f"   ·   {n} selected, showing the last" if n > 1 else ""))
            if not self.name_edit.hasFocus():
                self.name_edit.setText(obj.name)
                self.name_edit.setPlaceholderText(obj.id)
            self.visible.setChecked(obj.visible)
            self.cast_shadows.setChecked(obj.cast_shadows)
            self.units.setText(self.info.units)
            self.position.set_suffix(self.info.unit_suffix if self.info.metric else "")
            self._show_transform(obj)
            self.tint.show_colour(obj.material.tint)
            self.roughness.show_value(obj.material.roughness)
            self.metallic.show_value(obj.material.metallic)
            if fields is None or {"animation", "asset"} & set(fields):
                self._show_animation(obj)       # (re-reads the model's clip names: not on every drag step)
        finally:
            self._quiet = False

    def _show_transform(self, obj) -> None:
        t = self.document.time
        pos = channel_at(obj, "position", t)
        rot = channel_at(obj, "rotation", t)
        scale = channel_at(obj, "scale", t)
        self.position.show_values(self.info.to_user(pos))
        self.rotation.show_values(np.degrees(yaw_pitch_roll(rot)))
        self.scale.show_values(self.info.to_user(scale))
        half = 0.5 / self.document.fps
        for c, row in zip(edits.CHANNELS, (self.position, self.rotation, self.scale)):
            keyed = [k for k in obj.keyframes if getattr(k, c) is not None]
            state = ("keyed" if any(abs(k.time - t) < half for k in keyed) else "animated") if keyed else "none"
            self.keys[c].show_state(state)
            row.set_style({"keyed": KEYED_STYLE, "animated": ANIMATED_STYLE}.get(state, ""))
        fps = self.document.fps
        frames = [int(round(k.time * fps)) for k in obj.keyframes]
        self.keyframes.setText("none: the transform is fixed" if not frames else
                               f"{len(frames)} at frame{'s' if len(frames) > 1 else ''} "
                               + ", ".join(map(str, frames[:12])) + (" …" if len(frames) > 12 else ""))

    def _show_animation(self, obj) -> None:
        names = animation_names(asset_path(self.document.project, obj))
        self.clip.clear()
        self.clip.addItem(REST_POSE, None)
        if isinstance(names, str):
            self.clip.setToolTip(names)
            self.clip.setEnabled(False)
        else:
            self.clip.setEnabled(bool(names))
            self.clip.setToolTip("the asset's glTF animations" if names else "the model has no animations")
            for i, name in enumerate(names):
                self.clip.addItem(name or f"animation {i} (unnamed)", name or None)
                if not name:
                    self.clip.model().item(self.clip.count() - 1).setEnabled(False)
        wanted = obj.animation.clip
        index = self.clip.findData(wanted) if wanted is not None else 0
        if index < 0:
            self.clip.addItem(f"{wanted} (not in the model)", wanted)
            index = self.clip.count() - 1
        self.clip.setCurrentIndex(index)
        self.speed.show_value(obj.animation.speed)
        self.speed.setEnabled(wanted is not None)

    # -- edits ----------------------------------------------------------------------------------

    def _label(self) -> str:
        obj = self.current()
        return "" if obj is None else (obj.name or obj.id)

    def _set_fields(self, text: str, merge_key: str = "", **changes) -> bool:
        obj = self.current()
        if self._quiet or obj is None:
            return False
        doc, object_id = self.document, obj.id

        def build():
            edit = edits.set_fields(doc, object_id, f"{text} ({self._label()})", **changes)
            edit.merge_key = merge_key or None
            return edit

        ok = self.context.attempt(build)
        if not ok:
            self.refresh()
        return ok

    def _transform(self, text: str, merge_key: str, **channels) -> bool:
        obj = self.current()
        if self._quiet or obj is None:
            return False
        doc, object_id = self.document, obj.id
        ok = self.context.attempt(lambda: edits.transform(doc, object_id, text=f"{text} {self._label()}",
                                                          merge_key=merge_key or None, **channels))
        if not ok:
            self.refresh()
        return ok

    def _move(self, axis: int, value: float, merge_key: str) -> None:
        obj = self.current()
        if obj is None:
            return
        pos = channel_at(obj, "position", self.document.time).copy()
        pos[axis] = float(self.info.to_scene(value))
        self._transform("Move", merge_key, position=pos)

    def _rotate(self, axis: int, value: float, merge_key: str) -> None:
        obj = self.current()
        if obj is None:
            return
        ypr = list(yaw_pitch_roll(channel_at(obj, "rotation", self.document.time)))
        ypr[axis] = float(np.radians(value))
        self._transform("Rotate", merge_key, rotation=quat_from_yaw_pitch_roll(*ypr))

    def _scale(self, axis: int, value: float, merge_key: str) -> None:
        obj = self.current()
        if obj is None:
            return
        scale = channel_at(obj, "scale", self.document.time).copy()
        new = float(self.info.to_scene(value))
        if self.uniform.isChecked():
            scale = scale * (new / scale[axis])
        else:
            scale[axis] = new
        self._transform("Scale", merge_key, scale=scale)

    def _key(self, channel: str) -> None:
        obj = self.current()
        if obj is not None:
            doc, object_id = self.document, obj.id
            self.context.attempt(lambda: edits.insert_keyframe(doc, object_id, (channel,)))

    def _rename(self) -> None:
        obj = self.current()
        text = self.name_edit.text().strip()
        if obj is None or self._quiet or text == obj.name:
            return
        if not text:
            self.context.error.emit("an object's name must not be empty")
            self.name_edit.setText(obj.name)
            return
        self._set_fields("Rename", name=text)

    def set_tint(self, rgb) -> bool:
        """The tint override (linear RGB), or None: the asset's own colour."""
        return self._set_fields("Tint" if rgb is not None else "Clear tint",
                                material={"tint": None if rgb is None else [float(x) for x in rgb]})

    def _material(self, field: str, value, merge_key: str) -> None:
        label = field.capitalize() if value is not None else f"Clear {field}"
        self._set_fields(label, merge_key, material={field: None if value is None else float(value)})

    def _clip_chosen(self, index: int) -> None:
        clip = self.clip.itemData(index)
        obj = self.current()
        if obj is not None and clip != obj.animation.clip:
            self._set_fields("Animation clip", animation={"clip": clip})


__all__ = ["Inspector", "animation_names", "REST_POSE"]
