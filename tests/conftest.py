"""Fixtures the test modules share. Qt's xcb platform is told to make its OpenGL contexts over EGL:
the headless tests create EGL contexts in this process (tests/gl_skip.py), and a GLX context made
after them cannot be made current (the editor's viewport would stay blank)."""
import os

os.environ.setdefault("QT_XCB_GL_INTEGRATION", "xcb_egl")


def pytest_configure(config):
    """The editor's OpenGL surface format, set before pytest-qt makes the one QApplication
    (whichever GUI test module runs first)."""
    from panocomp.app.editor.app import configure_surface_format

    configure_surface_format()

from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def mp4(tmp_path_factory) -> Path:
    """A 40-frame 128×64 H.264 clip whose frames carry their index (synthetic_inputs.pattern)."""
    from panocomp.engine.video import VideoWriter
    from synthetic_inputs import pattern

    path = tmp_path_factory.mktemp("v") / "clip.mp4"
    with VideoWriter(path, 128, 64, 30, preset="fast") as w:
        for i in range(40):
            w.write(pattern(i))
    return path


@pytest.fixture(scope="module")
def renderer(tmp_path_factory):
    """One compositing renderer per test module (its split-sum table cached in a temp folder)."""
    from panocomp.engine.render import Renderer

    r = Renderer(lut_cache_dir=tmp_path_factory.mktemp("lut"))
    yield r
    r.release()
