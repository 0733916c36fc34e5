"""The timeline's bar: frame ruler, export range, keyframe diamonds of the selection and the play
head, scrubbed with the mouse (``scrub(frame, dragging)``: dragging while the button is down, a
final one with ``dragging=False`` on release)."""
from __future__ import annotations

from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QFont, QPainter, QPainterPath, QPen, QPixmap
from PySide6.QtWidgets import QMenu, QSizePolicy, QWidget

MARGIN = 12                  # px each side: the first and last frames' head stays visible
RULER_H = 17                 # px: the frame ruler along the top
_STEPS = (1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 5000, 10000, 20000, 50000)

BACKGROUND = QColor(38, 40, 44)
RULER = QColor(52, 55, 61)
TICK = QColor(120, 124, 132)
LABEL = QColor(170, 174, 182)
RANGE = QColor(70, 130, 210, 48)
RANGE_EDGE = QColor(90, 150, 230)
OUTSIDE = QColor(0, 0, 0, 70)
KEY = QColor(232, 197, 71)
KEY_HERE = QColor(255, 240, 160)
HEAD = QColor(235, 80, 70)


class ScrubBar(QWidget):
    """``frames``: frame count; ``head``: the play head; ``keys``: keyframe frames; ``in_out``:
    the export range (in, out)."""

    scrub = Signal(int, bool)        # frame, still dragging
    set_in_requested = Signal(int)
    set_out_requested = Signal(int)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("scrub_bar")
        self.setMinimumHeight(46)
        self.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        self.setMouseTracking(False)
        self.setCursor(Qt.PointingHandCursor)
        self.setToolTip("drag to scrub (proxy while dragging, full frame on release); right-click: set in / out")
        self.frames = 1
        self.head = 0
        self.keys: list[int] = []
        self.in_out = (0, 0)
        self.dragging = False
        self._static = None                 # (what it shows, the ruler and range drawn once): playback repaints every frame

    def sizeHint(self):
        from PySide6.QtCore import QSize

        return QSize(600, 46)

    # -- mapping --------------------------------------------------------------------------------

    def x_of(self, frame: float) -> float:
        span = max(1, self.frames - 1)
        return MARGIN + (self.width() - 2 * MARGIN) * float(frame) / span

    def frame_at(self, x: float) -> int:
        span = max(1, self.frames - 1)
        w = max(1, self.width() - 2 * MARGIN)
        return min(max(int(round((x - MARGIN) / w * span)), 0), self.frames - 1)

    def set_state(self, frames: int, head: int, keys, in_out) -> None:
        self.frames, self.head = max(1, int(frames)), int(head)
        self.keys = sorted(set(int(k) for k in keys))
        self.in_out = (int(in_out[0]), int(in_out[1]))
        self.update()

    def set_head(self, head: int) -> None:
        if head != self.head:
            self.head = int(head)
            self.update()

    # -- mouse ----------------------------------------------------------------------------------

    def mousePressEvent(self, event):
        if event.button() == Qt.LeftButton:
            self.dragging = True
            self.scrub.emit(self.frame_at(event.position().x()), True)
            event.accept()
        elif event.button() == Qt.RightButton:
            frame = self.frame_at(event.position().x())
            menu = QMenu(self)
            menu.addAction(f"Set in at frame {frame}", lambda: self.set_in_requested.emit(frame))
            menu.addAction(f"Set out at frame {frame}", lambda: self.set_out_requested.emit(frame))
            menu.popup(event.globalPosition().toPoint())
            event.accept()

    def mouseMoveEvent(self, event):
        if self.dragging:
            self.scrub.emit(self.frame_at(event.position().x()), True)
            event.accept()

    def mouseReleaseEvent(self, event):
        if self.dragging and event.button() == Qt.LeftButton:
            self.dragging = False
            self.scrub.emit(self.frame_at(event.position().x()), False)
            event.accept()

    # -- painting -------------------------------------------------------------------------------

    def _tick_step(self) -> int:
        px_per_frame = (self.width() - 2 * MARGIN) / max(1, self.frames - 1)
        for step in _STEPS:
            if step * px_per_frame >= 56:
                return step
        return _STEPS[-1]

    def _label_font(self) -> QFont:
        font = QFont(self.font())
        font.setPointSizeF(max(7.0, font.pointSizeF() * 0.85))
        return font

    def _static_layer(self) -> QPixmap:
        """The ruler, its labels and the export range (what changes with the frame count, the
        range or the size, not with the play head), drawn into a pixmap kept until they change."""
        ratio = self.devicePixelRatioF()
        key = (self.width(), self.height(), ratio, self.frames, self.in_out, self.font().key())
        if self._static is None or self._static[0] != key:
            pixmap = QPixmap(max(1, round(self.width() * ratio)), max(1, round(self.height() * ratio)))
            pixmap.setDevicePixelRatio(ratio)
            p = QPainter(pixmap)
            self._paint_static(p)
            p.end()
            self._static = (key, pixmap)
        return self._static[1]

    def _paint_static(self, p: QPainter) -> None:
        p.setRenderHint(QPainter.Antialiasing)
        w, h = self.width(), self.height()
        ruler_h = RULER_H
        p.fillRect(self.rect(), BACKGROUND)
        p.fillRect(QRectF(0, 0, w, ruler_h), RULER)
        p.setFont(self._label_font())

        step = self._tick_step()
        minor = max(1, step // 5) if step >= 5 else step
        p.setPen(QPen(TICK, 1))
        for f in range(0, self.frames, minor):
            x = self.x_of(f)
            major = f % step == 0
            p.drawLine(QPointF(x, ruler_h - (8 if major else 4)), QPointF(x, ruler_h))
            if major:
                p.setPen(LABEL)
                text = str(f)
                tw = p.fontMetrics().horizontalAdvance(text) + 2
                left = x + 2 if x + 2 + tw <= w else x - 2 - tw      # the last label inside the bar
                p.drawText(QRectF(left, 0, tw, ruler_h - 4), Qt.AlignLeft | Qt.AlignVCenter, text)
                p.setPen(QPen(TICK, 1))

        lo, hi = self.in_out
        x0, x1 = self.x_of(lo) - 0.5, self.x_of(hi) + 0.5
        p.fillRect(QRectF(0, ruler_h, max(0.0, x0), h - ruler_h), OUTSIDE)
        p.fillRect(QRectF(x1, ruler_h, max(0.0, w - x1), h - ruler_h), OUTSIDE)
        p.fillRect(QRectF(x0, ruler_h, max(1.0, x1 - x0), h - ruler_h), RANGE)
        p.setPen(QPen(RANGE_EDGE, 2))
        p.drawLine(QPointF(x0, ruler_h), QPointF(x0, h))
        p.drawLine(QPointF(x1, ruler_h), QPointF(x1, h))
        p.setPen(QPen(TICK.darker(160), 1))
        p.drawLine(QPointF(0, ruler_h), QPointF(w, ruler_h))

    def paintEvent(self, event):
        p = QPainter(self)
        p.drawPixmap(0, 0, self._static_layer())
        p.setRenderHint(QPainter.Antialiasing)
        w, h = self.width(), self.height()
        ruler_h = RULER_H
        p.setFont(self._label_font())
        cy = QRectF(0, ruler_h, w, h - ruler_h).center().y() + 2
        r = 5.5
        for f in self.keys:
            x = self.x_of(f)
            path = QPainterPath()
            path.moveTo(x, cy - r)
            path.lineTo(x + r, cy)
            path.lineTo(x, cy + r)
            path.lineTo(x - r, cy)
            path.closeSubpath()
            p.setPen(QPen(QColor(20, 20, 20), 1))
            p.setBrush(KEY_HERE if f == self.head else KEY)
            p.drawPath(path)

        x = self.x_of(self.head)
        p.setPen(QPen(HEAD, 2))
        p.drawLine(QPointF(x, ruler_h), QPointF(x, h))
        label = str(self.head)
        tw = p.fontMetrics().horizontalAdvance(label) + 8
        box = QRectF(min(max(x - tw / 2, 0), w - tw), 1, tw, ruler_h - 2)
        p.setPen(Qt.NoPen)
        p.setBrush(HEAD)
        p.drawRoundedRect(box, 3, 3)
        p.setPen(QColor(255, 255, 255))
        p.drawText(box, Qt.AlignCenter, label)
        p.end()


__all__ = ["ScrubBar"]
