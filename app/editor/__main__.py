"""``python -m panocomp.app.editor [PROJECT] [--demo]``: the editor as a program of its own (what
``panocomp editor`` and ``panocomp demo`` exec)."""
from __future__ import annotations

import argparse
import sys

from .app import run_editor


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="panocomp editor", description="The panocomp desktop editor.")
    p.add_argument("project", nargs="?", default=None, help="a project folder or its project.json")
    p.add_argument("--demo", action="store_true", help="the project is the built-in demo")
    args = p.parse_args(argv)
    return run_editor(args.project, demo=args.demo)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
