"""``panocomp render``: one frame of the project with its objects composited in, as a PNG."""
from __future__ import annotations

import math

from .common import frame_number, image_size, open_project, view_angles


def cmd_render(args) -> int:
    from panocomp.app.pipeline.composite import PERSPECTIVE_SIZE, View, render_still


    project = open_project(args.project)
    if args.perspective is not None:
        yaw, pitch, fov = args.perspective
        view = View("perspective", args.size or PERSPECTIVE_SIZE, math.radians(yaw), math.radians(pitch),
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
    s.add_argument("--perspective", type=view_angles, metavar="YAW,PITCH,FOV",
                   help="a perspective view (degrees: yaw 0 forward, 90 right; pitch up; horizontal fov) "
                        "instead of the 360° frame")
    s.add_argument("--size", type=image_size, metavar="WxH",
                   help="output size (default: the video's for 360°, 1280x720 for a perspective view)")
    s.add_argument("--stabilised", action="store_true",
                   help="the levelled, world-aligned view instead of the footage's own orientation")
    s.set_defaults(func=cmd_render)
