"""The editor's viewport: the shot as the export will show it — the engine's renderer running on
Qt's GL context through moderngl, the objects composited into the video frame — looked around
from the camera (drag to turn, wheel for the field of view) or as the flat 360° frame, with
overlays (sparse points, camera path, ground grid, probes), the selection's outline and the
transform gizmo on top.

Interaction: a .glb / .gltf dropped from the file manager or the assets panel lands on the ground
under the cursor; a click selects (GPU picking); G / R / S then X / Y / Z (Shift: a plane), the
mouse, click / Enter to confirm, Esc / right-click to cancel — the whole drag one undo step; F
frames the selection, Delete deletes it, Ctrl+D duplicates it and grabs the copy. Every edit goes
through the context (``attempt`` / ``push``); the frames come from the shared Playback.
"""
from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QObject, QPointF, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QActionGroup
from PySide6.QtWidgets import QHBoxLayout, QLabel, QMenu, QToolButton, QVBoxLayout, QWidget

from panocomp.engine.geometry import view_rotation

from . import gizmo, light_handles
from .document_binding import DocumentBinding
from .modal_transform import ModalTransform
from .overlays import OVERLAY_LABELS, OVERLAY_TIPS, OVERLAYS, draw_overlays
from .view_camera import ViewCamera
from .viewport_input import ViewportInput, model_paths
from .viewport_scene import ViewportScene
from .viewport_surface import ViewportSurface

BACKGROUND = (0.11, 0.11, 0.125, 1.0)
OUTLINE_COLOUR = (1.0, 0.6, 0.15, 1.0)
OUTLINE_FILL = (1.0, 0.6, 0.15, 0.10)
OUTLINE_PX = 2
INTERACTIVE_SCALE = 0.5       # the frame's resolution while the user turns, drags or plays …
SETTLE_MS = 200               # … until this long after the last of it


class _QtLoader:
    """moderngl's GL function loader on the context Qt made current (GLX or EGL alike)."""

    def __init__(self):
        from PySide6.QtGui import QOpenGLContext

        self.qt = QOpenGLContext.currentContext()
        if self.qt is None:
            raise RuntimeError("no current OpenGL context")

    def load_opengl_function(self, name: str) -> int:
        return int(self.qt.getProcAddress(name.encode()) or 0)

    def release(self) -> None:
        pass


def _qt_gl_context():
    """A moderngl context on Qt's current one. (``moderngl.create_context()`` would hand back the
    process-wide default context of an earlier widget, and only finds GLX contexts.)"""
    import moderngl

    moderngl.init_context(loader=_QtLoader())
    ctx = moderngl.get_context()
    if ctx.version_code < 330:
        raise RuntimeError(f"OpenGL {ctx.version_code // 100}.{ctx.version_code // 10 % 10} (3.3 needed)")
    return ctx


class Viewport(ViewportInput, QWidget):
    """``Viewport(context)``: a widget whose GL surface is a native child window
    (``viewport_surface``), with QOpenGLWidget's calls (``update``, ``makeCurrent``,
    ``grabFramebuffer`` …) on it. Signals: ``view_changed`` (turned, zoomed, flat toggled),
    ``frame_presented(frame)`` (a new frame's image is drawn: for measuring), ``frameSwapped``
    (it is on screen),
    ``transform_started(kind)`` / ``transform_finished(confirmed)``, ``message_changed(text)``,
    ``points_picked(rows)``. Actions (checkable, for a View menu): ``view_actions()`` —
    ``action_flat``, ``action_level``, ``gizmo_actions[mode]``, ``overlay_actions[name]``.
    Commands: ``frame_selection``, ``delete_selection``, ``duplicate_selection``,
    ``start_transform(kind)``, ``drop_models(paths, x, y)``, ``object_at(x, y)``, ``set_view``,
    ``set_flat``, ``set_overlay``, ``set_gizmo_mode``, ``attach_lighting(panel)``; ``projector()``
    maps device pixels to the world and back."""

    view_changed = Signal()
    frame_presented = Signal(int)
    frameSwapped = Signal()
    transform_started = Signal(str)
    transform_finished = Signal(bool)
    message_changed = Signal(str)
    points_picked = Signal(list)          # the floor points picked (points.ply rows), Ctrl+click

    def __init__(self, context, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("viewport")
        self.setFocusPolicy(Qt.StrongFocus)
        self.setMouseTracking(True)
        self.setAcceptDrops(True)
        self.setMinimumSize(320, 180)
        self.surface = ViewportSurface(self)
        self.surface.frameSwapped.connect(self.frameSwapped)
        QObject.setParent(self.surface, self)     # owned by C++: the container deletes it, Python must not
        self.container = QWidget.createWindowContainer(self.surface, self)
        self.container.setFocusPolicy(Qt.NoFocus)     # keys reach this widget (the surface forwards its own)
        fill = QVBoxLayout(self)
        fill.setContentsMargins(0, 0, 0, 0)
        fill.addWidget(self.container)
        self.editor = context                 # not ``context``: context() is Qt's GL context
        self.camera = ViewCamera()
        self.scene = ViewportScene()
        self.shown_overlays: set[str] = {"grid"}
        self.gizmo_mode: str | None = "move"
        self.ctx = self._quad = self._canvas = self._outline = self._ids = None
        self.gl_error: str | None = None
        self.modal: ModalTransform | None = None
        self._modal_drag = False              # started from a gizmo handle: ends on release
        self._press = None                    # (x, y) of a left press that may become a turn
        self._last = None
        self._turning = False
        self._cursor = None                   # last cursor position (device pixels)
        self._hover = None
        self._video = (None, None, False)     # (frame, RGB image, is_proxy) on screen
        self._presented = None
        self._message = ""
        self._lighting = None                 # the lighting panel whose lights have handles here
        self._light_selected = None
        self._light_drag = None               # (light index, merge key) while dragging a handle
        self.picked_points: set[int] = set()
        self._mask, self._mask_key = None, None
        self._settle = QTimer(self, singleShot=True, interval=SETTLE_MS)
        self._settle.timeout.connect(self.update)
        self._build_chrome()
        self.playback = getattr(context, "playback", None)
        if self.playback is None:
            from .playback import Playback

            self.playback = Playback.shared(context)
        self.playback.frame_ready.connect(self._frame_ready)
        from .shot_loader import ShotLoader

        self.scene.background = True          # the results are read off the UI thread …
        self.loader = ShotLoader.shared(context)
        self.loader.loaded.connect(self._shot_loaded)
        self._binding = DocumentBinding(context, self, {
            "object_added": self._objects_changed, "object_removed": self._object_removed,
            "object_changed": self._objects_changed, "selection_changed": lambda _ids: self.update(),
            "results_changed": self._results_changed, "settings_changed": self._settings_changed,
            "frame_changed": lambda _f: self.update(),
        }, on_document=self._document_replaced)

    # -- chrome: the toolbar and the message line --------------------------------------------------
    def _build_chrome(self) -> None:
        def action(text, tip, checked, slot):
            a = QAction(text, self, checkable=True, checked=checked, toolTip=tip)
            a.toggled.connect(slot)
            return a

        self.action_flat = action("360°", "Show the whole 360° frame flat (equirect)", False, self.set_flat)
        self.action_level = action("Level", "Keep the horizon level (the stabilised frame)", True, self.set_stabilised)
        self.gizmo_actions: dict[str, QAction] = {}
        group = QActionGroup(self)
        for mode in gizmo.MODES:
            a = action(mode.capitalize(), f"{mode.capitalize()} gizmo (or press {mode[0].upper()})",
                       mode == self.gizmo_mode, lambda on, m=mode: on and self.set_gizmo_mode(m))
            group.addAction(a)
            self.gizmo_actions[mode] = a
        self.overlay_actions = {name: action(OVERLAY_LABELS[name], f"Show {OVERLAY_TIPS[name]}",
                                             name in self.shown_overlays,
                                             lambda on, n=name: self.set_overlay(n, on)) for name in OVERLAYS}
        self.toolbar = QWidget(self, objectName="viewport_toolbar")
        row = QHBoxLayout(self.toolbar)
        row.setContentsMargins(4, 3, 4, 3)
        row.setSpacing(1)
        for k, acts in enumerate([[self.action_flat, self.action_level], list(self.gizmo_actions.values())]):
            if k:
                row.addSpacing(8)
            for a in acts:
                b = QToolButton(self.toolbar)
                b.setDefaultAction(a)
                b.setFocusPolicy(Qt.NoFocus)
                row.addWidget(b)
        row.addSpacing(8)
        self.overlay_menu = QMenu("Overlays", self)
        self.overlay_menu.addActions(list(self.overlay_actions.values()))
        self.overlay_button = QToolButton(self.toolbar, objectName="viewport_overlays", text="Overlays ▾",
                                          toolTip="Points, camera path, ground grid, probes")
        self.overlay_button.setMenu(self.overlay_menu)
        self.overlay_button.setPopupMode(QToolButton.InstantPopup)
        self.overlay_button.setFocusPolicy(Qt.NoFocus)
        row.addWidget(self.overlay_button)
        self.toolbar.setStyleSheet(
            "#viewport_toolbar { background: rgb(20, 20, 24); }"
            "QToolButton { color: #ddd; background: transparent; border: 1px solid transparent;"
            " border-radius: 4px; padding: 1px 5px; font-size: 11px; }"
            "QToolButton:hover { border-color: #777; }"
            "QToolButton:checked { background: rgba(255, 153, 38, 120); color: white; }"
            "QToolButton::menu-indicator { image: none; }")
        self.toolbar.adjustSize()
        self.toolbar.move(8, 8)
        self.message = QLabel(self, objectName="viewport_message")
        self.message.setWordWrap(True)
        self.message.setStyleSheet("background: rgb(20, 20, 24); color: #eee; padding: 6px 10px;")
        self.message.hide()
        for w in (self.toolbar, self.message):        # native too, or the surface would cover them
            w.setAttribute(Qt.WA_NativeWindow)
            w.raise_()

    def view_actions(self) -> list[QAction]:
        """Every action of the viewport's toolbar (a View menu can hold them)."""
        return [self.action_flat, self.action_level, *self.gizmo_actions.values(), *self.overlay_actions.values()]

    def _set_message(self, text: str) -> None:
        if text == self._message:
            return
        self._message = text
        self.message.setText(text)
        self.message.setVisible(bool(text))
        self._place_message()
        self.message_changed.emit(text)

    def _place_message(self) -> None:
        if self._message:
            fm = self.message.fontMetrics()
            want = max(fm.horizontalAdvance(line) for line in self._message.split("\n")) + 24
            self.message.setFixedWidth(max(120, min(want, self.width() - 16)))
            self.message.setFixedHeight(self.message.heightForWidth(self.message.width()))
            self.message.move(8, self.height() - self.message.height() - 8)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        self._place_message()

    # -- the surface's GL, as QOpenGLWidget offers it ----------------------------------------------
    def update(self) -> None:
        self.surface.update()

    def context(self):
        return self.surface.context()

    def makeCurrent(self) -> None:
        self.surface.makeCurrent()

    def doneCurrent(self) -> None:
        self.surface.doneCurrent()

    def defaultFramebufferObject(self) -> int:
        return self.surface.defaultFramebufferObject()

    def grabFramebuffer(self):
        """What the surface shows once settled (the full frame), drawn afresh (after a swap its
        back buffer is undefined)."""
        self._settle.stop()
        self.makeCurrent()
        self.paintGL()
        return self.surface.grabFramebuffer()

    # -- view settings --------------------------------------------------------------------------
    def set_flat(self, flat: bool) -> None:
        self.camera.flat = bool(flat)
        self.action_flat.setChecked(self.camera.flat)
        self.view_changed.emit()
        self.update()

    def set_stabilised(self, on: bool) -> None:
        self.camera.stabilised = bool(on)
        self.action_level.setChecked(self.camera.stabilised)
        self.view_changed.emit()
        self.update()

    def set_overlay(self, name: str, on: bool) -> None:
        (self.shown_overlays.add if on else self.shown_overlays.discard)(name)
        self.overlay_actions[name].setChecked(on)
        self.update()

    def set_gizmo_mode(self, mode: str | None) -> None:
        self.gizmo_mode = mode
        if mode is not None:
            self.gizmo_actions[mode].setChecked(True)
        self.update()

    def set_view(self, yaw: float | None = None, pitch: float | None = None, fov: float | None = None) -> None:
        """Look at (yaw, pitch) with field of view ``fov`` (radians)."""
        cam = self.camera
        cam.yaw = cam.yaw if yaw is None else float(yaw)
        cam.pitch = cam.pitch if pitch is None else float(pitch)
        cam.fov = cam.fov if fov is None else float(fov)
        self.view_changed.emit()
        self.update()

    # -- the document ---------------------------------------------------------------------------
    @property
    def document(self):
        return self.editor.document

    def _document_replaced(self, doc) -> None:
        self.modal = None
        self.scene.set_document(doc)
        bundle = self.loader.bundle
        if doc is not None and bundle is not None and bundle.project is doc.project:
            self.scene.take(bundle)
        pb = self.playback
        image = pb.current_image() if pb is not None else None
        self._video = (pb.shown_frame, image, pb.shown_is_proxy) if image is not None else (None, None, False)
        self.update()

    def _shot_loaded(self, bundle) -> None:
        self.scene.take(bundle)               # … and uploaded at the next paint, a cheap frame:
        self.interacting()                    # the upload and a full frame in one paint stall the UI
        self.update()

    def _results_changed(self) -> None:
        self.scene.results_changed()
        self.update()

    def _settings_changed(self, _keys) -> None:
        self.scene.settings_changed()
        self.update()

    def _objects_changed(self, *_args) -> None:
        self.scene.objects_changed()
        self.update()

    def _object_removed(self, object_id: str) -> None:
        if self.modal is not None and object_id in self.modal.ids:
            self.modal = None
            self.transform_finished.emit(False)
        self._objects_changed()

    def _frame_ready(self, frame: int, image, is_proxy: bool) -> None:
        self._video = (int(frame), image, bool(is_proxy))
        if is_proxy:
            self.interacting()                # scrubbing: the full frame follows when it rests
        self.update()

    @property
    def shown_frame(self) -> int:
        frame = self._video[0]
        return frame if frame is not None else (self.document.frame if self.document is not None else 0)

    # -- GL -------------------------------------------------------------------------------------
    def initializeGL(self) -> None:
        from panocomp.engine.render import Renderer
        from panocomp.engine.render.picking import IdPass

        from .viewport_gl import Canvas2D, ImageQuad, OutlinePass

        try:
            self.ctx = _qt_gl_context()
            self.scene.renderer = Renderer(ctx=self.ctx)
            self._quad, self._canvas, self._outline = ImageQuad(self.ctx), Canvas2D(self.ctx), OutlinePass(self.ctx)
            self._ids = IdPass(self.scene.renderer)
        except Exception as exc:  # no usable GL: say so in the viewport, keep the editor running
            self.ctx, self.gl_error = None, f"OpenGL 3.3 is not available for the viewport ({exc})"
            return
        self.scene.rebuild()

    def release_gl(self) -> None:
        """Free the GL objects (the surface calls it before it goes: its context is still there)."""
        if self.ctx is None:
            return
        self.makeCurrent()
        self.scene.release()
        for o in (self._ids, self._quad, self._canvas, self._outline, self.scene.renderer):
            if o is not None:
                o.release()
        self.scene.renderer = None
        self.ctx = None
        self.doneCurrent()

    def device_size(self) -> tuple[int, int]:
        r = self.devicePixelRatioF()
        return max(1, int(round(self.width() * r))), max(1, int(round(self.height() * r)))

    def _px(self, pos: QPointF) -> tuple[float, float]:
        r = self.devicePixelRatioF()
        return float(pos.x()) * r, float(pos.y()) * r

    def projector(self, frame: int | None = None):
        """The pixel ↔ world mapping of what is on screen (device pixels)."""
        w, h = self.device_size()
        return self.scene.projector(self.camera, w, h, self.shown_frame if frame is None else frame)

    def paintGL(self) -> None:
        if self.ctx is None:
            self._set_message(self.gl_error or "")
            return
        w, h = self.device_size()
        fbo = self.ctx.detect_framebuffer(self.defaultFramebufferObject())
        fbo.use()
        fbo.viewport = (0, 0, w, h)
        fbo.clear(*BACKGROUND)
        self.scene.refresh()
        frame, video, _proxy = self._video
        doc = self.document
        if doc is None:
            self._set_message("Open a project or make a new one from a 360° video (File menu).")
            return
        projector = self.projector()
        if video is not None:
            busy = self._settle.isActive() or (self.playback is not None and self.playback.is_playing())
            view = self.camera.view(w, h, *((INTERACTIVE_SCALE, 0) if busy else (1.0, None)))
            image = self.scene.image(frame, video, view)
            fbo.use()
            fbo.viewport = (0, 0, w, h)
            self._quad.upload(image)
            self._quad.draw(projector.rect, (w, h))
        self._draw_selection(fbo, projector, frame if frame is not None else doc.frame)
        if self.scene.world is not None:
            draw_overlays(self._canvas, projector, self.scene.overlay, self.shown_overlays, self.shown_frame,
                          self.picked_points)
            light_handles.draw(self._canvas, self._light_pixels(projector), self._light_selected)
        self._draw_gizmo(projector)
        self._canvas.draw((w, h))
        self._set_message(self._status_text())
        if video is not None and frame != self._presented:
            self._presented = frame
            self.frame_presented.emit(frame)

    def _status_text(self) -> str:
        if self.modal is not None:
            return (f"{self.modal.text}\nX / Y / Z: axis · Shift+X / Y / Z: plane · Ctrl: snap · "
                    "click or Enter: done · Esc: cancel")
        parts = [t for t in (self.scene.hint, self.scene.render_error) if t]
        parts += [f"{i}: {why}" for i, why in self.scene.broken.items()]
        return "\n".join(parts)

    def _selected_indices(self) -> list[int]:
        doc = self.document
        sel = set(doc.selection) if doc is not None else set()
        return [k for k, i in enumerate(self.scene.drawn_ids()) if i in sel]

    def _draw_selection(self, fbo, projector, frame: int) -> None:
        chosen = self._selected_indices()
        if not chosen:
            return
        if projector.flat:                       # the flat view outlines the bounding boxes
            for i in (self.scene.drawn_ids()[k] for k in chosen):
                edges = self.scene.box_edges(i, self.document.time)
                if edges is not None:
                    self._canvas.segments(projector.segments(*edges), OUTLINE_COLOUR, 2.0)
            return
        scene = self.scene.frame_scene(frame, self.camera.stabilised)
        if scene is None:
            return
        w, h = self.device_size()
        cam = self.camera
        key = (frame, cam.yaw, cam.pitch, cam.fov, cam.stabilised, w, h, tuple(chosen), self.scene.version)
        if key != self._mask_key:              # the id pass again only when what it shows changed
            rotation = np.asarray(scene.rotation) @ view_rotation(cam.yaw, cam.pitch)
            self._mask = self._ids.draw(scene, rotation, scene.centre, math.tan(0.5 * cam.fov), w, h,
                                        only=set(chosen))
            self._mask_key = key
        mask = self._mask
        fbo.use()
        fbo.viewport = (0, 0, w, h)
        self._outline.draw(mask, OUTLINE_COLOUR, OUTLINE_FILL, radius=OUTLINE_PX,
                           rect=self._screen_bounds(projector, [self.scene.drawn_ids()[k] for k in chosen]))

    def _screen_bounds(self, projector, ids) -> tuple[int, int, int, int] | None:
        """(x, y, w, h) around the objects' bounding boxes on screen (plus the outline), or None
        (the whole view) when a box reaches behind the eye."""
        corners = [e[0] for e in (self.scene.box_edges(i, self.document.time) for i in ids) if e is not None]
        if not corners:
            return None
        uv, front = projector.project(np.concatenate(corners))
        if not np.all(front):
            return None
        w, h = self.device_size()
        pad = OUTLINE_PX + 2
        x0, y0 = np.clip(np.floor(uv.min(axis=0)) - pad, 0, [w, h])
        x1, y1 = np.clip(np.ceil(uv.max(axis=0)) + pad, 0, [w, h])
        return int(x0), int(y0), max(int(x1 - x0), 0), max(int(y1 - y0), 0)

    def interacting(self) -> None:
        """The user is turning, dragging or playing: cheaper frames (INTERACTIVE_SCALE, no MSAA)
        until SETTLE_MS after the last of it, then the full frame."""
        self._settle.start()

    def _pivot(self) -> np.ndarray | None:
        doc = self.document
        if doc is None or not doc.selection:
            return None
        from panocomp.engine.scene import channel_at

        return np.mean([channel_at(doc.object(i), "position", doc.time) for i in doc.selection], axis=0)

    def _gizmo_handles(self, projector):
        if self.gizmo_mode is None or self.modal is not None or self.scene.world is None:
            return []
        pivot = self._pivot()
        return [] if pivot is None else gizmo.handles(self.gizmo_mode, projector, pivot)

    def _draw_gizmo(self, projector) -> None:
        if self.modal is not None and self.modal.axis is not None:
            m = self.modal
            length = 1e3 / max(projector.pixels_per_unit_at(m.pivot), 1e-9)
            axes = [m.axis] if not m.plane else [a for a in range(3) if a != m.axis]
            for a in axes:
                self._canvas.segments(gizmo.axis_line(projector, m.pivot, a, length), gizmo.AXIS_COLOURS[a], 1.5)
        gizmo.draw(self._canvas, self.gizmo_mode, self._gizmo_handles(projector), self._hover)


__all__ = ["Viewport", "model_paths"]
