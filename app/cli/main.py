"""The ``panocomp`` command line: every headless stage, one subcommand each.

Each subcommand parses its arguments, calls one library function of ``engine``/``sfm``/``lighting``
and prints the result. Problems a user can fix (:class:`engine.errors.PanocompError`) print one
line and exit with code 2; an unexpected failure prints one line and writes the traceback to a log
file, so a user never sees a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import traceback
from pathlib import Path

from panocomp.engine.errors import Cancelled, PanocompError
from panocomp.sfm.params import DEFAULT_WORKING_WIDTH

from .common import cli_progress, positive_float, positive_int

PATH_CHOICES = "line | line_jitter | circle | circle_jitter | tumble | tum:FILE"


# --- subcommands ---------------------------------------------------------------------------------

def cmd_info(args) -> int:
    from panocomp.engine.video import format_info, probe_video

    info = probe_video(args.video)
    if args.json:
        print(json.dumps(info.to_dict(), indent=2))
    else:
        print(format_info(info))
    return 0


def cmd_new(args) -> int:
    from panocomp.engine.project import create_project
    from panocomp.engine.video import check_projection, probe_video

    info = probe_video(args.video)
    check_projection(info, force=args.force)
    project = create_project(args.project_dir, args.video, video_info=info.to_dict(),
                             force=args.overwrite)
    print(f"created project {project.root} for {info.path} "
          f"({info.width}×{info.height}, {info.frame_count} frames at {info.fps:g} fps)")
    for w in info.warnings:
        print(f"warning: {info.path}: {w}")
    return 0


def cmd_synth(args) -> int:
    from panocomp.engine.synth import render_synthetic

    progress, listener = cli_progress(args)
    try:
        result = render_synthetic(args.out, path=args.path, frames=args.frames, width=args.width,
                                  seed=args.seed, fps=args.fps, light=args.light,
                                  samples=args.samples, env_width=args.env_width, progress=progress)
    finally:
        listener.close()
    print(f"wrote {result.video} ({args.frames} frames, {args.width}×{args.width // 2}), "
          f"groundtruth.tum, points.ply, env/ and scene.json in {result.out_dir}")
    return 0


def cmd_track(args) -> int:
    from panocomp.sfm.params import TrackOptions
    from panocomp.sfm.pipeline import track_video

    opts = TrackOptions(working_width=None if args.working_width == 0 else args.working_width,
                        camera_height=args.camera_height, nadir_mask_deg=args.nadir_mask,
                        mask_path=args.mask, start=args.start, stop=args.stop, force=args.force)
    if args.features:
        opts.tracking.max_features = args.features
    opts.tracking.full_res = args.full_res
    progress, listener = cli_progress(args)
    try:
        rec = track_video(args.video, args.out, opts, progress)
    finally:
        listener.close()
    rep = rec.report
    err = rep["reprojection_error_video_px"]
    med = "n/a" if err["median"] is None else f"{err['median']:.3f} px of the {rep['video']['width']}-px video"
    print(f"tracked {rep['registered_frames']}/{rep['frames']} frames, {rep['keyframes']} keyframes, "
          f"{rep['points']} points; median reprojection error {med}; scale: {rep['scale']}")
    for w in rep["warnings"]:
        print(f"warning: {w}")
    print(f"wrote trajectory.tum, cameras.json, points.ply, tracks.npz, report.json in {args.out}")
    return 0


# --- parser --------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="panocomp",
                                description="Insert lit 3D objects into moving-camera 360° videos.")
    p.add_argument("--version", action="version", version=f"panocomp {_version()}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    s = sub.add_parser("info", help="print what panocomp sees in a video")
    s.add_argument("video")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("new", help="create a project folder for a 360° video")
    s.add_argument("project_dir")
    s.add_argument("video")
    s.add_argument("--force", action="store_true", help="accept a video that is not 2:1")
    s.add_argument("--overwrite", action="store_true", help="replace an existing project.json")
    s.set_defaults(func=cmd_new)

    s = sub.add_parser("synth", help="render a synthetic moving-camera 360° video with ground truth")
    s.add_argument("out", help="output folder")
    s.add_argument("--path", default="circle", help=f"camera path: {PATH_CHOICES}")
    s.add_argument("--frames", type=positive_int, default=60)
    s.add_argument("--width", type=positive_int, default=960, help="equirect width (height = width/2)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--fps", type=positive_float, default=30.0)
    s.add_argument("--light", choices=["sun", "lamp"], default="sun")
    s.add_argument("--samples", type=positive_int, default=2,
                   help="anti-aliasing: samples×samples rays per pixel")
    s.add_argument("--env-width", type=positive_int, default=256,
                   help="width of the per-frame ground-truth HDR environment maps")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("track", help="structure from motion: camera path and sparse points")
    s.add_argument("video")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--working-width", type=int, default=DEFAULT_WORKING_WIDTH,
                   help=f"decode and track at this width (0 = full size; default {DEFAULT_WORKING_WIDTH}, "
                        "chosen on the benchmark's speed/error Pareto front)")
    s.add_argument("--camera-height", type=positive_float, default=None,
                   help="camera height above the ground in metres (gives metric scale)")
    s.add_argument("--nadir-mask", type=float, default=0.0, metavar="DEG",
                   help="ignore features within DEG of the nadir (operator, tripod)")
    s.add_argument("--mask", default=None, help="mask image: white = usable, black = ignored")
    s.add_argument("--features", type=positive_int, default=None,
                   help="target number of tracked features at 1024×512")
    s.add_argument("--full-res", action="store_true",
                   help="refine the tracks at the video's own size when it is larger than the working width "
                        "(a finer camera path for about 1.2-2x the decode time more; bench/results/sfm_fullres.md)")
    s.add_argument("--start", type=int, default=0, help="first frame")
    s.add_argument("--stop", type=int, default=None, help="frame after the last one")
    s.add_argument("--force", action="store_true", help="accept a video that is not 2:1")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_track)

    from . import lighting as cli_lighting

    cli_lighting.register(sub)
    from . import scene as cli_scene

    cli_scene.register(sub)
    from . import render as cli_render

    cli_render.register(sub)
    from . import export as cli_export

    cli_export.register(sub)
    from . import thumbnail as cli_thumbnail

    cli_thumbnail.register(sub)
    from . import demo as cli_demo

    cli_demo.register(sub)
    from . import editor as cli_editor

    cli_editor.register(sub)
    from .worker import add_flag

    add_flag(sub.choices)
    return p


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("panocomp")
    except Exception:
        return "dev"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "progress_json", False):
        from .worker import run_worker

        return run_worker(args, run_command)
    code, kind, message = run_command(args)
    if kind == "cancelled":
        print(f"panocomp: {message}", file=sys.stderr)
    elif kind is not None and kind != "ok":
        print(f"panocomp: {kind}: {message}", file=sys.stderr)
    return code


def run_command(args) -> tuple[int, str | None, str]:
    """``args.func(args)`` as (exit code, kind, one-line message): kind "ok", "cancelled", "error"
    (a problem the user can fix), "internal error" (a bug: the traceback goes to a log file), or
    None (nothing to say: the reader of our output went away)."""
    try:
        return int(args.func(args) or 0), "ok", ""
    except Cancelled as exc:
        return exc.exit_code, "cancelled", str(exc)
    except KeyboardInterrupt:
        return 130, "cancelled", "cancelled"
    except PanocompError as exc:
        return exc.exit_code, "error", str(exc)
    except BrokenPipeError:
        # the reader of our output went away (`panocomp info clip.mp4 | head`): nothing to say
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (AttributeError, OSError, ValueError):
            pass
        return 0, None, ""
    except OSError as exc:
        # the system refused (unwritable folder, disk full …): the user can fix it
        return 2, "error", _one_line(exc)
    except Exception as exc:  # a bug: one line for the user, the traceback in a log
        log = Path(tempfile.gettempdir()) / "panocomp-crash.log"
        log.write_text(traceback.format_exc(), encoding="utf-8")
        return 1, "internal error", (f"{type(exc).__name__}: {_one_line(exc)} "
                                     f"(details in {log}; please report it)")


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
