"""``panocomp render``: one frame of the project with its objects composited in, as a PNG."""
from __future__ import annotations

import argparse
import math

from .common import frame_number, open_project


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 2 or h < 2 or w > 16384 or h > 16384:
        raise argparse.ArgumentTypeError(f"expected a size between 2x2 and 16384x16384, got {text!r}")
    return w, h


def _view_angles(text: str) -> tuple[float, float, float]:
    try:
        yaw, pitch, fov = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected YAW,PITCH,FOV in degrees, got {text!r}") from None
    if not (-180 <= yaw <= 180 and -90 <= pitch <= 90 and 0 < fov < 180):
        raise argparse.ArgumentTypeError("yaw must be in [-180, 180], pitch in [-90, 90], fov in (0, 180)")
    return yaw, pitch, fov


def cmd_render(args) -> int:
    from panocomp.app.pipeline.composite import View, render_still


    project = open_project(args.project)
    if args.perspective is not None:
        yaw, pitch, fov = args.perspective
        view = View("perspective", args.size or (1280, 720), math.radians(yaw), math.radians(pitch),
                    math.radians(fov), args.stabilised)
    else:
        view = View("equirect", args.size, stabilised=args.stabilised)
    out = render_still(project, args.frame, args.out, view)
    print(f"wrote {out}")
    return 0


def register(sub) -> None:
    """Add ``render`` to the main parser's subcommands."""
    s = sub.add_parser("render", help="one frame with the scene's objects composited in (PNG)")
    s.add_argument("project")
    s.add_argument("out", metavar="OUT.png")
    s.add_argument("--frame", type=frame_number, default=0, metavar="N", help="video frame (default 0)")
    s.add_argument("--perspective", type=_view_angles, metavar="YAW,PITCH,FOV",
                   help="a perspective view (degrees: yaw 0 forward, 90 right; pitch up; horizontal fov) "
                        "instead of the 360° frame")
    s.add_argument("--size", type=_size, metavar="WxH",
                   help="output size (default: the video's for 360°, 1280x720 for a perspective view)")
    s.add_argument("--stabilised", action="store_true",
                   help="the levelled, world-aligned view instead of the footage's own orientation")
    s.set_defaults(func=cmd_render)
