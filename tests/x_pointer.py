"""The real X pointer, moved and clicked through the XTest extension (libXtst), for tests that
must go through the window system: which native window a click lands in, what it forwards. None
where there is no X display Qt draws on (another Qt platform, no libXtst)."""
from __future__ import annotations

import ctypes
import ctypes.util
import os


class XPointer:
    def __init__(self, display: ctypes.c_void_p, x11, xtst):
        self._dpy, self._x11, self._xtst = display, x11, xtst

    @classmethod
    def open(cls) -> "XPointer | None":
        from PySide6.QtGui import QGuiApplication

        if QGuiApplication.platformName() != "xcb" or not os.environ.get("DISPLAY"):
            return None
        names = (ctypes.util.find_library("X11") or "libX11.so.6", ctypes.util.find_library("Xtst") or "libXtst.so.6")
        try:
            x11, xtst = (ctypes.CDLL(n) for n in names)
        except OSError:
            return None
        x11.XOpenDisplay.restype = ctypes.c_void_p
        display = x11.XOpenDisplay(None)
        return cls(ctypes.c_void_p(display), x11, xtst) if display else None

    def move(self, x: int, y: int) -> None:
        """To (x, y) in screen coordinates (Qt's global positions)."""
        self._xtst.XTestFakeMotionEvent(self._dpy, -1, int(x), int(y), 0)
        self._x11.XFlush(self._dpy)

    def button(self, down: bool, number: int = 1) -> None:
        self._xtst.XTestFakeButtonEvent(self._dpy, number, bool(down), 0)
        self._x11.XFlush(self._dpy)

    def close(self) -> None:
        self._x11.XCloseDisplay(self._dpy)
