"""The viewport's interaction (a mixin of :class:`~.viewport.Viewport`): GPU picking, dropping models
onto the ground, the editing commands (frame, delete, duplicate, the modal transforms) and the mouse
and keys that drive them. Every edit goes through the editor context (``attempt`` / ``push``)."""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
from PySide6.QtCore import QEvent, Qt

from panocomp.app.pipeline import edits
from panocomp.engine.errors import InputError, PanocompError
from panocomp.engine.project.model import ASSET_SUFFIXES

from . import gizmo, light_handles
from .modal_transform import ModalTransform
from .viewport_scene import pixel_angle

_drags = itertools.count(1)
DRAG_PX = 4.0                 # a press that moves less than this is a click
_HANDLED = {Qt.Key_G, Qt.Key_R, Qt.Key_S, Qt.Key_F, Qt.Key_Delete, Qt.Key_Backspace}
_AXES = {Qt.Key_X: 0, Qt.Key_Y: 1, Qt.Key_Z: 2}


def model_paths(mime) -> list[Path]:
    """The local .glb / .gltf files of a drag's URLs."""
    if mime is None or not mime.hasUrls():
        return []
    paths = [Path(u.toLocalFile()) for u in mime.urls() if u.isLocalFile()]
    return [p for p in paths if p.suffix.lower() in ASSET_SUFFIXES]


class ViewportInput:
    """Picking, dropping, editing commands and input handling of the viewport widget."""

    # -- the lights' handles and the floor points (for the lighting panel) ------------------------
    def attach_lighting(self, panel) -> None:
        """Show and drag the key lights of ``panel`` (a LightingPanel: ``light_handles()``,
        ``set_light_direction(index, direction, merge_key)``, ``lights_changed``, ``light_selected``)."""
        self._lighting = panel
        if hasattr(panel, "lights_changed"):
            panel.lights_changed.connect(self.update)
        if hasattr(panel, "light_selected"):
            panel.light_selected.connect(self._light_chosen)
        if hasattr(panel, "set_picked_points"):
            self.points_picked.connect(panel.set_picked_points)
        self.update()

    def _light_chosen(self, index: int) -> None:
        self._light_selected = None if index < 0 else index
        self.update()

    def _light_pixels(self, projector):
        if self._lighting is None or self.scene.world is None:
            return []
        try:
            return light_handles.handle_pixels(projector, self._lighting.light_handles())
        except (PanocompError, ValueError, TypeError):
            return []

    def toggle_point_at(self, x: float, y: float) -> int | None:
        """Ctrl+click with the points shown: pick (or unpick) the sparse point there as a floor
        point; ``points_picked`` says the whole set (points.ply rows)."""
        from .overlays import nearest_point

        index = nearest_point(self.projector(), self.scene.overlay, x, y)
        if index is None:
            return None
        self.picked_points ^= {index}
        self.points_picked.emit(sorted(self.picked_points))
        self.update()
        return index

    def set_picked_points(self, indices) -> None:
        self.picked_points = {int(i) for i in indices}
        self.update()

    # -- picking, dropping ----------------------------------------------------------------------
    def refresh_scene(self) -> None:
        """Bring the shot up to date now (not at the next paint): the GL context made current, since
        handing new objects to the compositor uploads their models."""
        if self.ctx is None:
            return
        self.makeCurrent()
        try:
            self.scene.refresh()
        finally:
            self.doneCurrent()

    def object_at(self, x: float, y: float) -> str | None:
        """The id of the object under viewport pixel (x, y) (device pixels), by the GPU id pass."""
        if self.ctx is None:
            return None
        self.makeCurrent()
        try:
            self.scene.refresh()
            scene = self.scene.frame_scene(self.shown_frame, self.camera.stabilised)
            projector = self.projector()
            ray = projector.ray(x, y)
            if scene is None or ray is None:
                return None
            hit = self._ids.pick(scene, ray, pixel_angle(projector))
        finally:
            self.doneCurrent()
        ids = self.scene.drawn_ids()
        return None if hit is None or hit >= len(ids) else ids[hit]

    def select_at(self, x: float, y: float, extend: bool = False) -> str | None:
        doc = self.document
        if doc is None:
            return None
        hit = self.object_at(x, y)
        if extend:
            sel = [i for i in doc.selection if i != hit] + ([hit] if hit and hit not in doc.selection else [])
        else:
            sel = [hit] if hit else []
        doc.select(sel)
        return hit

    def drop_models(self, paths, x: float, y: float) -> list[str]:
        """Put these models on the ground under viewport pixel (x, y) of the frame on screen (one
        undo step); their ids. A model that cannot be placed is said and left out."""
        from panocomp.app.pipeline.scene_edit import place_object

        doc = self.document
        if doc is None:
            return []
        frame = self.shown_frame
        self.refresh_scene()
        pose = self.scene.pose(frame)
        projector = self.projector(frame)
        info = doc.project.video_info or {}
        if pose is None:
            self.editor.error.emit("No ground plane yet: run Process first, then drop the model again.")
            return []
        pixel = projector.video_pixel(x, y, pose[0], (int(info["width"]), int(info["height"])))
        if pixel is None:
            self.editor.error.emit("Drop the model onto the image.")
            return []
        added: list[str] = []
        stack, several = self.editor.undo_stack, len(paths) > 1
        if several:
            stack.beginMacro(f"Drop {len(paths)} models")
        try:
            for path in paths:
                def build(path=path):
                    placed = place_object(doc.project, path, pixel=pixel, frame=frame)
                    added.append(placed.obj.id)
                    return edits.AddObjects([placed.obj], f"Drop {placed.obj.id}")
                self.editor.attempt(build)
        finally:
            if several:
                stack.endMacro()
        if added:
            doc.select(added)
            self.editor.status_message.emit(f"Dropped {', '.join(added)} on the ground")
            self.setFocus()
        return added

    def dragEnterEvent(self, event) -> None:
        if model_paths(event.mimeData()):
            event.acceptProposedAction()
        else:
            event.ignore()

    def dragMoveEvent(self, event) -> None:
        if model_paths(event.mimeData()):
            event.acceptProposedAction()

    def dropEvent(self, event) -> None:
        paths = model_paths(event.mimeData())
        if not paths:
            event.ignore()
            return
        event.acceptProposedAction()
        self.drop_models(paths, *self._px(event.position()))

    # -- editing commands (also for menus) -------------------------------------------------------
    def frame_selection(self) -> None:
        """F: turn the view to the selection (and fit its size)."""
        doc = self.document
        if doc is None or not doc.selection:
            return
        self.refresh_scene()
        spheres = [s for s in (self.scene.bounds_sphere(i, doc.time) for i in doc.selection) if s is not None]
        pose = self.scene.pose(self.shown_frame)
        if not spheres or pose is None:
            return
        centre = np.mean([c for c, _ in spheres], axis=0)
        radius = max(float(np.linalg.norm(c - centre)) + r for c, r in spheres)
        projector = self.projector()
        d = (centre - projector.centre) @ projector.rotation
        dist = float(np.linalg.norm(d))
        if dist < 1e-9:
            return
        self.camera.flat = False
        self.action_flat.setChecked(False)
        self.camera.look_at(d, math.asin(min(radius / dist, 1.0)))
        self.view_changed.emit()
        self.update()

    def delete_selection(self) -> bool:
        doc = self.document
        if doc is None or not doc.selection:
            return False
        ids = list(doc.selection)
        return self.editor.attempt(lambda: edits.remove(doc, ids))

    def duplicate_selection(self) -> bool:
        """Ctrl+D: copies of the selection, selected, then grabbed (G)."""
        doc = self.document
        if doc is None or not doc.selection:
            return False
        ids = list(doc.selection)
        if not self.editor.attempt(lambda: edits.duplicate(doc, ids)):
            return False
        self.start_transform("move")
        return True

    def start_transform(self, kind: str, at=None, axis: int | None = None, drag: bool = False) -> bool:
        """Begin a modal transform of the selection (``kind`` move / rotate / scale) from cursor ``at``."""
        doc = self.document
        if doc is None or not doc.selection or self.modal is not None:
            return False
        self.refresh_scene()
        if self.scene.world is None:
            return False
        if at is None:
            w, h = self.device_size()
            at = self._cursor if self._cursor is not None else (0.5 * w, 0.5 * h)
        try:
            self.modal = ModalTransform(doc, tuple(doc.selection), kind, tuple(at),
                                        metres_per_unit=self.scene.world.metres_per_unit, axis=axis)
        except (KeyError, PanocompError) as exc:
            self.editor.error.emit(str(exc))
            return False
        self._modal_drag = drag
        self.transform_started.emit(kind)
        self.update()
        return True

    def _update_modal(self, x: float, y: float, snap: bool) -> None:
        self.interacting()
        m = self.modal
        values = m.values(self.projector(), x, y, snap)
        if values:
            try:
                edit = m.edit(values)
            except (InputError, PanocompError) as exc:   # e.g. a scale the schema refuses
                self.editor.error.emit(str(exc))
                return
            m.pushed = self.editor.push(edit) or m.pushed
        self.update()

    def confirm_transform(self) -> None:
        m, self.modal = self.modal, None
        if m is not None:
            if m.pushed:
                self.editor.status_message.emit(m.text)
            self.transform_finished.emit(True)
            self.update()

    def cancel_transform(self) -> None:
        """Esc / right-click: everything back as it was (the transform's merged step undone)."""
        m, self.modal = self.modal, None
        if m is None:
            return
        stack = self.editor.undo_stack
        top = stack.command(stack.index() - 1) if stack.index() > 0 else None
        if m.pushed and top is not None and getattr(getattr(top, "edit", None), "merge_key", None) == m.merge_key:
            stack.undo()
        self.transform_finished.emit(False)
        self.update()

    # -- mouse and keys --------------------------------------------------------------------------
    def mousePressEvent(self, event) -> None:
        self.setFocus()
        x, y = self._px(event.position())
        self._cursor = (x, y)
        if self.modal is not None:
            if event.button() == Qt.LeftButton:
                self.confirm_transform()
            elif event.button() == Qt.RightButton:
                self.cancel_transform()
            return
        if event.button() != Qt.LeftButton:
            return
        if event.modifiers() & Qt.ControlModifier and "points" in self.shown_overlays:
            self.toggle_point_at(x, y)
            return
        light = light_handles.hit(self._light_pixels(self.projector()), x, y)
        if light is not None:
            self._light_drag = (light, f"light-drag-{next(_drags)}")
            if hasattr(self._lighting, "select_light"):
                self._lighting.select_light(light)
            return
        axis = gizmo.hit(self._gizmo_handles(self.projector()), x, y)
        if axis is not None:
            self.start_transform(self.gizmo_mode, (x, y), None if axis == gizmo.FREE else axis, drag=True)
            return
        self._press = self._last = (x, y)
        self._turning = False

    def mouseMoveEvent(self, event) -> None:
        x, y = self._px(event.position())
        self._cursor = (x, y)
        if self.modal is not None:
            self._update_modal(x, y, bool(event.modifiers() & Qt.ControlModifier))
            return
        if self._light_drag is not None and event.buttons() & Qt.LeftButton:
            ray = self.projector().ray(x, y)
            if ray is not None:
                index, key = self._light_drag
                self.interacting()
                self._lighting.set_light_direction(index, [float(v) for v in ray], merge_key=key)
                self.update()
            return
        if self._press is not None and event.buttons() & Qt.LeftButton:
            if not self._turning and math.hypot(x - self._press[0], y - self._press[1]) > DRAG_PX:
                self._turning = True
            if self._turning:
                self.interacting()
                self.camera.turn(x - self._last[0], y - self._last[1], self.device_size()[0])
                self._last = (x, y)
                self.view_changed.emit()
                self.update()
            return
        hover = gizmo.hit(self._gizmo_handles(self.projector()), x, y)
        if hover != self._hover:
            self._hover = hover
            self.update()

    def mouseReleaseEvent(self, event) -> None:
        x, y = self._px(event.position())
        if self._light_drag is not None:
            self._light_drag = None
            return
        if self.modal is not None:
            if self._modal_drag and event.button() == Qt.LeftButton:
                self.confirm_transform()
            return
        if event.button() == Qt.LeftButton and self._press is not None and not self._turning:
            self.select_at(x, y, extend=bool(event.modifiers() & Qt.ShiftModifier))
        self._press = None
        self._turning = False

    def wheelEvent(self, event) -> None:
        self.interacting()
        self.camera.zoom(event.angleDelta().y() / 120.0)
        self.view_changed.emit()
        self.update()

    def _handles_key(self, event) -> bool:
        if self.modal is not None:
            return True                       # a modal transform takes every key (no Ctrl+Z midway)
        key, mods = event.key(), event.modifiers() & ~Qt.KeypadModifier
        if key == Qt.Key_D and mods == Qt.ControlModifier:
            return True
        return key in _HANDLED and mods in (Qt.NoModifier, Qt.ShiftModifier)

    def event(self, event) -> bool:
        if event.type() == QEvent.ShortcutOverride and self._handles_key(event):
            event.accept()                    # ours, not a window shortcut, while the viewport has focus
            return True
        return super().event(event)

    def keyPressEvent(self, event) -> None:
        key, mods = event.key(), event.modifiers() & ~Qt.KeypadModifier
        if self.modal is not None:
            if key in _AXES:
                self.modal.constrain(_AXES[key], plane=bool(mods & Qt.ShiftModifier))
                if self._cursor is not None:
                    self._update_modal(*self._cursor, snap=bool(mods & Qt.ControlModifier))
                self.update()
            elif key in (Qt.Key_Return, Qt.Key_Enter):
                self.confirm_transform()
            elif key == Qt.Key_Escape:
                self.cancel_transform()
            return
        if not self._handles_key(event):
            event.ignore()
            return
        if key == Qt.Key_D:
            self.duplicate_selection()
        elif key in (Qt.Key_G, Qt.Key_R, Qt.Key_S):
            self.start_transform({Qt.Key_G: "move", Qt.Key_R: "rotate", Qt.Key_S: "scale"}[key])
        elif key == Qt.Key_F:
            self.frame_selection()
        elif key in (Qt.Key_Delete, Qt.Key_Backspace):
            self.delete_selection()


__all__ = ["ViewportInput", "model_paths", "DRAG_PX"]
