"""``panocomp export``: the project's composite video (H.264, the source's audio kept).

The flags are checked here rather than by argparse so that a bad one is one error line (exit 2),
like every other problem a user can fix."""
from __future__ import annotations

import argparse

from panocomp.engine.errors import UsageError


def parse_frames(text: str) -> tuple[int | None, int | None]:
    """``A:B`` (first and last frame, inclusive), ``A:`` or ``:B``."""
    first, sep, last = text.partition(":")
    try:
        if not sep:
            raise ValueError
        pair = tuple(None if not v.strip() else int(v) for v in (first, last))
    except ValueError:
        raise UsageError(f"--frames: expected FIRST:LAST (inclusive, either may be left out), got {text!r}") from None
    if any(v is not None and v < 0 for v in pair):
        raise UsageError(f"--frames: frames count from 0, got {text!r}")
    return pair


def _crf(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 51:
        raise argparse.ArgumentTypeError(f"expected a whole number in 0..51, got {text!r}")
    return value


def _flag(parse, flag: str, text: str | None):
    """A flag's value parsed, its complaint as a one-line UsageError naming the flag."""
    if text is None:
        return None
    try:
        return parse(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{flag}: {exc}") from None


def cmd_export(args) -> int:
    from panocomp.app.pipeline.export import export_video, plan_export

    from .common import cli_progress, image_size, open_project, view_angles

    if args.equirect and args.view is not None:
        raise UsageError("--equirect and --view exclude each other")
    if args.perspective and args.view is None:
        raise UsageError("--perspective needs --view YAW,PITCH,FOV")
    crf = None if args.crf is None else _flag(_crf, "--crf", args.crf)
    project = open_project(args.project)
    plan = plan_export(project, args.out, projection="equirect" if args.equirect else None,
                       size=_flag(image_size, "--size", args.size), view_deg=_flag(view_angles, "--view", args.view),
                       stabilised=args.stabilised, crf=crf,
                       frames=None if args.frames is None else parse_frames(args.frames))
    progress, listener = cli_progress(args)
    try:
        result = export_video(project, plan, progress.sub("export"))
    finally:
        listener.close()
    w, h = result.size
    print(f"wrote {result.path} ({result.frames} frames {plan.first}–{plan.last}, {w}×{h} "
          f"{plan.view.projection}, {'audio kept' if result.audio else 'no audio in the source'}; "
          f"{result.frames_per_second:.2f} frames/s)")
    return 0


def register(sub) -> None:
    """Add ``export`` to the main parser's subcommands."""
    s = sub.add_parser("export", help="the composite video: every frame with the scene's objects (H.264, "
                                      "360° metadata for equirect output, the source's audio kept)")
    s.add_argument("project")
    s.add_argument("out", metavar="OUT.mp4")
    s.add_argument("--equirect", action="store_true", help="the 360° frame (the default)")
    s.add_argument("--perspective", action="store_true", help="a perspective view (with --view)")
    s.add_argument("--view", metavar="YAW,PITCH,FOV",
                   help="the perspective view in degrees: yaw 0 forward, 90 right; pitch up; horizontal fov")
    s.add_argument("--stabilised", action="store_true",
                   help="the levelled, world-aligned view instead of the footage's own orientation")
    s.add_argument("--size", metavar="WxH",
                   help="output size, even (default: settings.export, else the video's for 360° and "
                        "1280x720 for a perspective view)")
    s.add_argument("--crf", metavar="N", help="H.264 quality 0..51, lower is better (default: "
                                                        "settings.export.crf, 18)")
    s.add_argument("--frames", metavar="A:B",
                   help="first and last frame, inclusive; A: or :B leave one end open (default: "
                        "settings.export.in_frame/out_frame, else the whole clip)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_export)
