"""The viewport's GL surface: a QOpenGLWindow in a window container, not a QOpenGLWidget.

A QOpenGLWidget draws into a texture that Qt then composes, with the whole main window, on every
frame it shows; on a CPU rasteriser such as llvmpipe that composition alone costs 40–90 ms a frame
in a 1900 × 1150 window (bench/results/editor.md), more than a 24 fps frame's budget. A native child
window presents only itself (≈ 15 ms in the same window). The surface draws nothing of its own: it
hands its GL callbacks to the viewport widget that owns it and forwards the input it receives to
that widget, so for its callers and its tests the viewport stays one QWidget.
"""
from __future__ import annotations

from PySide6.QtCore import QCoreApplication, QEvent
from PySide6.QtGui import QPlatformSurfaceEvent
from PySide6.QtOpenGL import QOpenGLWindow

FORWARDED = frozenset({
    QEvent.MouseButtonPress, QEvent.MouseButtonRelease, QEvent.MouseButtonDblClick, QEvent.MouseMove,
    QEvent.Wheel, QEvent.KeyPress, QEvent.KeyRelease, QEvent.ContextMenu, QEvent.Enter, QEvent.Leave,
    QEvent.DragEnter, QEvent.DragMove, QEvent.DragLeave, QEvent.Drop,
})


class ViewportSurface(QOpenGLWindow):
    """``ViewportSurface(owner)``: ``owner.initializeGL`` / ``owner.paintGL`` draw it and
    ``owner.release_gl`` frees what they made before it goes; the input events it receives go to
    ``owner`` (at the same positions: the container fills the owner)."""

    def __init__(self, owner):
        super().__init__()
        self.owner = owner

    def initializeGL(self) -> None:
        self.owner.initializeGL()

    def paintGL(self) -> None:
        self.owner.paintGL()

    def event(self, event) -> bool:
        if event.type() in FORWARDED:
            QCoreApplication.sendEvent(self.owner, event)
            return True
        if (event.type() == QEvent.PlatformSurface
                and event.surfaceEventType() == QPlatformSurfaceEvent.SurfaceAboutToBeDestroyed):
            self.owner.release_gl()            # the window and its context still exist here
        return super().event(event)


__all__ = ["ViewportSurface"]
