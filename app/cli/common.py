"""What every subcommand shares: opening the project a user names, the progress bar, argument types."""
from __future__ import annotations

import argparse
from pathlib import Path

PROJECT_FILE = "project.json"


def cli_progress(args):
    """A Progress wired to a tqdm bar (silent with --quiet), or with --progress-json to the worker
    protocol's listener (app.cli.worker); returns (progress, listener)."""
    from panocomp.engine.progress import Progress, TqdmListener

    worker = getattr(args, "json_progress", None)
    if worker is not None:
        return worker.progress(), worker
    listener = TqdmListener(disable=getattr(args, "quiet", False))
    return Progress(listener), listener


def is_project(path: str) -> bool:
    p = Path(path)
    return (p.is_dir() and (p / PROJECT_FILE).is_file()) or (p.is_file() and p.name == PROJECT_FILE)


def open_project(path: str):
    """The project at ``path`` (its folder or its project.json), or one line saying what is wrong."""
    from panocomp.engine.errors import InputError
    from panocomp.engine.project import load_project

    if not is_project(path):
        p = Path(path)
        what = "folder has no project.json" if p.is_dir() else ("not found" if not p.exists() else
                                                              "is not a project folder")
        raise InputError(f"{what}; create one with `panocomp new PROJECT VIDEO`", p)
    return load_project(path)


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def frame_number(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frame number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"frames count from 0, got {value}")
    return value


def image_size(text: str) -> tuple[int, int]:
    """``WxH`` in pixels."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 2 or h < 2 or w > 16384 or h > 16384:
        raise argparse.ArgumentTypeError(f"expected a size between 2x2 and 16384x16384, got {text!r}")
    return w, h


def view_angles(text: str) -> tuple[float, float, float]:
    """``YAW,PITCH,FOV`` of a perspective view, degrees."""
    try:
        yaw, pitch, fov = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected YAW,PITCH,FOV in degrees, got {text!r}") from None
    if not (-180 <= yaw <= 180 and -90 <= pitch <= 90 and 0 < fov < 180):
        raise argparse.ArgumentTypeError("yaw must be in [-180, 180], pitch in [-90, 90], fov in (0, 180)")
    return yaw, pitch, fov
