"""Starting the editor: the OpenGL surface format (3.3 core, which the engine's renderer needs)
is set before the QApplication exists, since Qt reads it when it makes its first context."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from PySide6.QtCore import QCoreApplication
from PySide6.QtGui import QSurfaceFormat
from PySide6.QtWidgets import QApplication

ORGANISATION = "panocomp"
APPLICATION = "panocomp editor"


def configure_surface_format() -> None:
    """OpenGL 3.3 core with depth and stencil for every GL surface (call before QApplication)."""
    fmt = QSurfaceFormat()
    fmt.setVersion(3, 3)
    fmt.setProfile(QSurfaceFormat.CoreProfile)
    fmt.setDepthBufferSize(24)
    fmt.setStencilBufferSize(8)
    fmt.setSwapInterval(1)
    QSurfaceFormat.setDefaultFormat(fmt)


def application() -> QApplication:
    """The one QApplication (made here, with the surface format, unless one exists)."""
    app = QApplication.instance()
    if app is None:
        configure_surface_format()
        QCoreApplication.setOrganizationName(ORGANISATION)
        QCoreApplication.setApplicationName(APPLICATION)
        app = QApplication([sys.argv[0] if sys.argv else "panocomp"])
        app.setApplicationDisplayName("panocomp")
    return app


def run_editor(project: str | os.PathLike | None = None, demo: bool = False) -> int:
    """Show the main window (on ``project`` when given) and run until it closes; the exit code.

    ``demo``: the project is the built-in demo, opened processed (nothing left to run)."""
    app = application()
    from .main_window import MainWindow

    window = MainWindow()
    window.show()
    if project is not None:
        window.actions.open_path(Path(project))
    if demo:
        window.context.status_message.emit("the built-in demo project: drag a model from Assets "
                                           "into the view, Space plays, Ctrl+E exports")
    return int(app.exec())
