"""The timeline: play / pause, frame steps, the scrub bar (immediate preview: the proxy while
dragging, the full frame on release), frame number and timecode, the keyframes of the selection
and the export range (settings.export in/out, one undo step per change). Its QActions (Space,
←/→, Home/End, I) are what the main window adds to itself: ``Timeline.shortcut_actions``."""
from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (QFrame, QHBoxLayout, QLabel, QSpinBox, QStyle, QToolButton,
                               QVBoxLayout, QWidget)

from panocomp.app.pipeline import edits

from .document_binding import DocumentBinding
from .playback import Playback
from .scrub_bar import ScrubBar


def timecode(frame: int, fps: float) -> str:
    """HH:MM:SS:FF (frames within the second, non-drop)."""
    fps = fps if fps > 0 else 30.0
    whole = max(1, int(round(fps)))
    seconds = int(frame // fps)
    ff = int(round(frame - seconds * fps)) % whole
    return f"{seconds // 3600:02d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}:{ff:02d}"


def _separator(parent: QWidget) -> QFrame:
    line = QFrame(parent)
    line.setFrameShape(QFrame.VLine)
    line.setFrameShadow(QFrame.Sunken)
    return line


class Timeline(QWidget):
    """``playback``: the shared :class:`Playback` (default ``Playback.shared(context)``). Actions:
    ``play_action`` (Space), ``step_back_action`` (←), ``step_forward_action`` (→),
    ``to_start_action`` (Home), ``to_end_action`` (End), ``insert_key_action`` (I),
    ``set_in_action``, ``set_out_action``, ``clear_range_action``."""

    def __init__(self, context, playback: Playback | None = None, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("timeline")
        self.context = context
        self.playback = playback if playback is not None else Playback.shared(context)
        self._quiet = False
        style = self.style()

        def action(text, name, keys=(), icon=None, slot=None, tip=""):
            a = QAction(text, self)
            a.setObjectName(name)
            if keys:
                a.setShortcuts([QKeySequence(k) for k in keys])
            if icon is not None:
                a.setIcon(style.standardIcon(icon))
            a.setToolTip(f"{tip or text}" + (f" ({QKeySequence(keys[0]).toString()})" if keys else ""))
            if slot is not None:
                a.triggered.connect(slot)
            self.addAction(a)
            return a

        self.play_action = action("Play", "play", [Qt.Key_Space], QStyle.SP_MediaPlay, self.playback.toggle,
                                  "Play / pause")
        self.step_back_action = action("Previous frame", "step_back", [Qt.Key_Left], QStyle.SP_MediaSeekBackward,
                                       lambda: self.playback.step(-1))
        self.step_forward_action = action("Next frame", "step_forward", [Qt.Key_Right],
                                          QStyle.SP_MediaSeekForward, lambda: self.playback.step(1))
        self.to_start_action = action("First frame", "to_start", [Qt.Key_Home], QStyle.SP_MediaSkipBackward,
                                      self._to_start)
        self.to_end_action = action("Last frame", "to_end", [Qt.Key_End], QStyle.SP_MediaSkipForward,
                                    self._to_end)
        self.insert_key_action = action("Insert keyframe", "insert_keyframe", [Qt.Key_I], None,
                                        self.insert_keyframe, "Key the selection's transform at this frame")
        self.set_in_action = action("Set in", "set_in", (), None, lambda: self.set_in(self.playback.current_frame()),
                                    "Start the export range at the play head")
        self.set_out_action = action("Set out", "set_out", (), None,
                                     lambda: self.set_out(self.playback.current_frame()),
                                     "End the export range at the play head")
        self.clear_range_action = action("Whole video", "clear_range", (), None, self.clear_range,
                                         "Export the whole video")
        self.shortcut_actions = [self.play_action, self.step_back_action, self.step_forward_action,
                                 self.to_start_action, self.to_end_action, self.insert_key_action]

        bar = QHBoxLayout()
        bar.setContentsMargins(4, 2, 4, 2)
        bar.setSpacing(3)

        def button(a: QAction, text_only=False) -> QToolButton:
            b = QToolButton(self)
            b.setDefaultAction(a)
            b.setFocusPolicy(Qt.NoFocus)
            b.setAutoRaise(True)
            b.setObjectName(f"{a.objectName()}_button")
            if text_only:
                b.setToolButtonStyle(Qt.ToolButtonTextOnly)
            bar.addWidget(b)
            return b

        for a in (self.to_start_action, self.step_back_action, self.play_action, self.step_forward_action,
                  self.to_end_action):
            button(a)
        self.play_button = self.findChild(QToolButton, "play_button")
        bar.addWidget(_separator(self))
        self.frame_spin = QSpinBox(self)
        self.frame_spin.setObjectName("frame_spin")
        self.frame_spin.setKeyboardTracking(False)
        self.frame_spin.setPrefix("frame ")
        self.frame_spin.setToolTip("the play head (type a frame number)")
        self.frame_spin.valueChanged.connect(self._frame_typed)
        bar.addWidget(self.frame_spin)
        self.frame_total = QLabel(self)
        self.frame_total.setObjectName("frame_total")
        bar.addWidget(self.frame_total)
        self.timecode = QLabel(self)
        self.timecode.setObjectName("timecode")
        self.timecode.setStyleSheet("font-family: monospace; padding: 0 6px;")
        self.timecode.setToolTip("HH:MM:SS:FF at the video's frame rate")
        bar.addWidget(self.timecode)
        self.quality = QLabel(self)
        self.quality.setObjectName("frame_quality")
        self.quality.setMinimumWidth(44)
        bar.addWidget(self.quality)
        bar.addStretch(1)
        button(self.insert_key_action, True)
        bar.addWidget(_separator(self))
        bar.addWidget(QLabel("Export", self))
        self.in_spin = QSpinBox(self)
        self.in_spin.setObjectName("in_spin")
        self.in_spin.setPrefix("in ")
        self.out_spin = QSpinBox(self)
        self.out_spin.setObjectName("out_spin")
        self.out_spin.setPrefix("out ")
        self.out_spin.setSpecialValueText("out: end")
        for spin in (self.frame_spin, self.in_spin, self.out_spin):
            spin.setKeyboardTracking(False)
            spin.setFocusPolicy(Qt.ClickFocus)      # not focused by window activation: Space plays
        for spin in (self.in_spin, self.out_spin):
            bar.addWidget(spin)
        self.in_spin.valueChanged.connect(lambda v: None if self._quiet else self.set_in(v))
        self.out_spin.valueChanged.connect(
            lambda v: None if self._quiet else self.set_out(None if v < 0 else v))
        for a in (self.set_in_action, self.set_out_action, self.clear_range_action):
            button(a, True)

        self.bar = ScrubBar(self)
        self.bar.scrub.connect(self._scrubbed)
        self.bar.set_in_requested.connect(self.set_in)
        self.bar.set_out_requested.connect(self.set_out)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.setSpacing(0)
        layout.addLayout(bar)
        layout.addWidget(self.bar, 1)            # a taller dock gives the bar the room

        self.playback.playing_changed.connect(self._playing_changed)
        self.playback.frame_ready.connect(self._frame_ready)
        self._binding = DocumentBinding(context, self, {
            "frame_changed": self._head_moved, "selection_changed": lambda ids: self._refresh_keys(),
            "object_changed": self._object_changed, "object_removed": lambda i: self._refresh_keys(),
            "settings_changed": self._settings_changed,
        }, on_document=lambda doc: self.refresh())

    # -- from the document ----------------------------------------------------------------------

    @property
    def document(self):
        return self.context.document

    def export_range(self) -> tuple[int, int]:
        """(in, out) frames of the export, inclusive; out is the last frame when unset."""
        doc = self.document
        if doc is None:
            return 0, 0
        ex = doc.project.settings.export
        last = doc.frame_count - 1
        lo = min(ex.in_frame, last)
        return lo, max(lo, min(last if ex.out_frame is None else ex.out_frame, last))

    def key_frames(self) -> list[int]:
        """The frames of the selection's keyframes."""
        doc = self.document
        if doc is None:
            return []
        out = set()
        for i in doc.selection:
            try:
                obj = doc.object(i)
            except KeyError:
                continue
            out.update(int(round(k.time * doc.fps)) for k in obj.keyframes)
        return sorted(out)

    def refresh(self) -> None:
        doc = self.document
        self.setEnabled(doc is not None)
        frames = 1 if doc is None else doc.frame_count
        head = 0 if doc is None else doc.frame
        self._quiet = True
        try:
            self.frame_spin.setRange(0, frames - 1)
            self.in_spin.setRange(0, frames - 1)
            self.out_spin.setRange(-1, frames - 1)
            self.frame_total.setText(f"/ {frames - 1}")
        finally:
            self._quiet = False
        self.bar.set_state(frames, head, self.key_frames(), self.export_range())
        self._show_range()
        self._head_moved(head)

    def _show_range(self) -> None:
        doc = self.document
        self._quiet = True
        try:
            ex = None if doc is None else doc.project.settings.export
            self.in_spin.setValue(0 if ex is None else ex.in_frame)
            self.out_spin.setValue(-1 if ex is None or ex.out_frame is None else ex.out_frame)
        finally:
            self._quiet = False
        self.bar.in_out = self.export_range()
        self.bar.update()

    def _head_moved(self, frame: int) -> None:
        self.bar.set_head(frame)
        self._quiet = True
        try:
            self.frame_spin.setValue(frame)
        finally:
            self._quiet = False
        fps = self.document.fps if self.document is not None else 30.0
        self.timecode.setText(timecode(frame, fps))
        self.bar.update()

    def _refresh_keys(self) -> None:
        self.bar.keys = self.key_frames()
        self.bar.update()

    def _object_changed(self, object_id: str, fields: tuple) -> None:
        if "keyframes" in fields and self.document is not None and object_id in self.document.selection:
            self._refresh_keys()

    def _settings_changed(self, keys: tuple) -> None:
        if "export" in keys:
            self._show_range()

    def _playing_changed(self, playing: bool) -> None:
        self.play_action.setIcon(self.style().standardIcon(QStyle.SP_MediaPause if playing else QStyle.SP_MediaPlay))
        self.play_action.setText("Pause" if playing else "Play")

    def _frame_ready(self, index: int, image, is_proxy: bool) -> None:
        self.quality.setText("proxy" if is_proxy else "")
        self.quality.setToolTip("the low-resolution proxy while scrubbing" if is_proxy else "")
        self.quality.setStyleSheet("color: #e8a33c;" if is_proxy else "")

    # -- user actions ---------------------------------------------------------------------------

    def _scrubbed(self, frame: int, dragging: bool) -> None:
        if dragging and self.playback.is_playing():
            self.playback.pause()
        self.playback.seek(frame, scrubbing=dragging)

    def _frame_typed(self, frame: int) -> None:
        if not self._quiet:
            self.playback.pause()
            self.playback.seek(frame)

    def _to_start(self) -> None:
        self.playback.pause()
        self.playback.seek(self.export_range()[0] if self.playback.current_frame() > self.export_range()[0] else 0)

    def _to_end(self) -> None:
        self.playback.pause()
        lo, hi = self.export_range()
        self.playback.seek(hi if self.playback.current_frame() < hi else self.playback.frame_count - 1)

    def insert_keyframe(self) -> bool:
        """Key the transform of every selected object at the play head (one undo step)."""
        doc = self.document
        if doc is None or not doc.selection:
            self.context.status_message.emit("select an object to key it")
            return False
        ids = list(doc.selection)
        stack = self.context.undo_stack
        stack.beginMacro(f"Insert keyframe at frame {doc.frame}")
        try:
            ok = all([self.context.attempt(lambda i=i: edits.insert_keyframe(doc, i)) for i in ids])
        finally:
            stack.endMacro()
        self.context.status_message.emit(f"keyed {', '.join(ids)} at frame {doc.frame}")
        return ok

    def _change_export(self, text: str, **changes) -> bool:
        doc = self.document
        if doc is None:
            return False
        export = {**doc.project.settings.export.model_dump(warnings=False), **changes}
        if export == doc.project.settings.export.model_dump(warnings=False):
            return False
        ok = self.context.attempt(lambda: edits.change_settings(doc, text, export=export))
        if not ok:
            self._show_range()
        return ok

    def set_in(self, frame: int) -> bool:
        """Start the export range at ``frame`` (an out before it goes back to the end)."""
        doc = self.document
        if doc is None:
            return False
        frame = min(max(int(frame), 0), doc.frame_count - 1)
        out = doc.project.settings.export.out_frame
        return self._change_export(f"Export in at frame {frame}", in_frame=frame,
                                   out_frame=None if out is not None and out < frame else out)

    def set_out(self, frame: int | None) -> bool:
        """End the export range at ``frame`` (None: the last frame; an in after it goes back to 0)."""
        doc = self.document
        if doc is None:
            return False
        if frame is not None:
            frame = min(max(int(frame), 0), doc.frame_count - 1)
        lo = doc.project.settings.export.in_frame
        return self._change_export("Export out at the end" if frame is None else f"Export out at frame {frame}",
                                   out_frame=frame, in_frame=0 if frame is not None and frame < lo else lo)

    def clear_range(self) -> bool:
        return self._change_export("Export the whole video", in_frame=0, out_frame=None)


__all__ = ["Timeline", "timecode"]
