"""``panocomp editor [PROJECT]``: the desktop editor, opened on a project or empty.

The editor is its own program (``python -m panocomp.app.editor``, app/editor/__main__.py): the
command line execs it rather than importing Qt, so every other subcommand stays Qt-free and
app.cli never imports app.editor (tests/test_boundaries.py). Without a display it says so in one
line (exit 2)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from panocomp.engine.errors import UsageError

NO_DISPLAY = ("no display to open the editor on (neither DISPLAY nor WAYLAND_DISPLAY is set): run it "
              "on a desktop, over `ssh -X`, or under `xvfb-run`")


def has_display() -> bool:
    """Whether a window can be shown: X11 or Wayland on Linux (or a Qt platform the user chose)."""
    if not sys.platform.startswith("linux"):
        return True
    if os.environ.get("QT_QPA_PLATFORM", "").split(":")[0] not in ("", "xcb", "wayland"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def editor_command(project: str | os.PathLike | None = None, demo: bool = False) -> list[str]:
    return ([sys.executable, "-m", "panocomp.app.editor"] + ([os.fspath(project)] if project else [])
            + (["--demo"] if demo else []))


def open_editor(project: str | os.PathLike | None = None, demo: bool = False) -> int:
    """Replace this process with the editor (POSIX; elsewhere run it and return its exit code)."""
    if not has_display():
        raise UsageError(NO_DISPLAY)
    command = editor_command(project, demo)
    sys.stdout.flush()
    sys.stderr.flush()
    if os.name == "posix":
        os.execv(command[0], command)
    return subprocess.call(command)


def how_to_open(project: Path) -> str:
    return f"open it in the editor on a desktop: panocomp editor {project}"


def cmd_editor(args) -> int:
    project = None
    if args.project is not None:
        from .common import open_project

        project = open_project(args.project).root    # a bad path: one line here, not a dialog
    return open_editor(project)


def register(sub) -> None:
    s = sub.add_parser("editor", help="the desktop editor: place, animate and light objects, then export")
    s.add_argument("project", nargs="?", default=None, help="a project folder (or its project.json) to open")
    s.set_defaults(func=cmd_editor)
