"""`panocomp` subcommands of the lighting stages (stabilise, itm, sun, light, process)."""
from __future__ import annotations

import json
from pathlib import Path

from .common import cli_progress, is_project, open_project, positive_int


def _fmt_vec(v) -> str:
    return "(" + ", ".join(f"{float(x):+.4f}" for x in v) + ")"


# --- subcommands ---------------------------------------------------------------------------------

def cmd_stabilise(args) -> int:
    import numpy as np

    from panocomp.engine.errors import InputError
    from panocomp.lighting.stabilise import stabilise_video

    if is_project(args.input):
        from panocomp.app.pipeline import stabilisation_for_project

        if args.trajectory or args.up or args.points:
            raise InputError("--trajectory, --up and --points are for a bare video; a project "
                             "uses its own SfM results and ground plane")
        project = open_project(args.input)
        rotations = stabilisation_for_project(project)
        video, up_text = project.video_path, "from the project's ground plane / light stage"
    else:
        from panocomp.engine.geometry import read_tum
        from panocomp.engine.io import read_ply
        from panocomp.app.pipeline import stabilisation_for_video

        video = Path(args.input)
        if not video.is_file():
            raise InputError("not found (give a video file or a project folder)", video)
        if not args.trajectory:
            raise InputError("a bare video needs --trajectory TUM (camera-to-world poses, one per "
                             "frame), or give a project folder processed by `panocomp process`")
        traj = read_tum(args.trajectory)
        points = read_ply(args.points)[0] if args.points else None
        rotations, up_text, warnings = stabilisation_for_video(
            video, traj, points, None if not args.up else np.asarray(args.up, float))
        for w in warnings:
            print(f"warning: {w}")
    progress, listener = cli_progress(args)
    try:
        out = stabilise_video(video, None, args.out, progress=progress, crf=args.crf, rotations=rotations)
    finally:
        listener.close()
    print(f"wrote {out} (stabilised, levelled: {up_text}; 360° metadata)")
    return 0


def cmd_sun(args) -> int:
    import numpy as np

    from panocomp.engine.io import read_image
    from panocomp.lighting.key_light import estimate_key_light

    from panocomp.engine.errors import InputError

    img = read_image(args.image)
    h, w = img.shape[:2]
    try:
        lights = estimate_key_light(img, max_lights=args.max_lights)
    except InputError as exc:
        if exc.path is not None:
            raise
        raise InputError(exc.message, args.image) from None
    kind = "LDR" if img.dtype == np.uint8 else "HDR"
    from panocomp.engine.io.image import equirect_aspect_warning

    aspect = equirect_aspect_warning(w, h)
    if aspect:
        import sys

        print(f"warning: {args.image}: {aspect}", file=sys.stderr)
    if args.json:
        print(json.dumps({"schema_version": 1, "image": str(args.image), "width": w, "height": h,
                          "input": kind, "frame": "the image's camera frame (docs/conventions.md: "
                          "x right, y up, camera looks along -z)",
                          "lights": [lt.to_dict() for lt in lights]}, indent=2))
        return 0
    if not lights:
        print(f"no dominant light found in {args.image} ({kind} {w}×{h}): nothing stands out "
              "from the sky/background")
        return 0
    for lt in lights:
        radius = np.degrees(lt.angular_radius)
        rtext = f"{'≤ ' if not lt.resolved else ''}{radius:.2f}°"
        inten = ", ".join(f"{v:.4g}" for v in lt.intensity)
        print(f"{lt.kind}: direction {_fmt_vec(lt.direction)} (x right, y up, -z forward); "
              f"pixel (u, v) = ({lt.pixel[0]:.1f}, {lt.pixel[1]:.1f}) of {w}×{h}; "
              f"elevation {lt.elevation_deg:.1f}°, azimuth {lt.azimuth_deg:.1f}°; "
              f"angular radius {rtext}; intensity (RGB) {inten}"
              + (" (clipped LDR: lower bound)" if lt.saturated else ""))
        if note := lt.direction_note():
            print(f"  note: {note}")
    return 0


def _print_stage(res) -> None:
    state = "up to date (cached)" if res.skipped else "done"
    print(f"{res.stage}: {state} → {res.path}")


def _run_on_project(args, stage):
    """``stage(project, progress)`` on the project named in ``args``, with the CLI's progress bar."""
    project = open_project(args.project)
    progress, listener = cli_progress(args)
    try:
        return stage(project, progress)
    finally:
        listener.close()


def cmd_light(args) -> int:
    from panocomp.app.pipeline import run_light

    res = _run_on_project(args, run_light)
    _print_stage(res)
    print_light_summary(res)
    return 0


def print_light_summary(res) -> None:
    rep = res.summary or {}
    if rep:
        print(f"  up: {rep.get('up_source')}; {rep.get('probes')} probe(s); "
              f"{rep.get('lights')} light(s) ({rep.get('lights_source')})")
    try:
        lights = json.loads((res.path / "lights.json").read_text("utf-8"))["lights"]
    except (OSError, ValueError, KeyError):
        lights = []
    for lt in lights:
        d = lt["direction"]
        inten = ", ".join(f"{v:.3g}" for v in lt.get("intensity") or [])
        source = lt.get("intensity_source") or ("set by the user" if lt.get("source") == "user" else "")
        print(f"  {lt['kind']}: direction ({d[0]:+.4f}, {d[1]:+.4f}, {d[2]:+.4f}) levelled world, "
              f"elevation {lt['elevation_deg']:.1f}°; intensity (RGB) {inten}"
              + (f" ({source})" if source else ""))
    for w in rep.get("warnings", []):
        print(f"warning: {w}")


def cmd_process(args) -> int:
    from panocomp.app.pipeline import run_process

    results = _run_on_project(args, run_process)
    for res in results:
        _print_stage(res)
    print_light_summary(results[-1])
    return 0


def cmd_itm(args) -> int:
    from panocomp.engine.errors import InputError

    src = Path(args.input)
    if not src.is_file():
        raise InputError("file not found", src)
    if src.suffix.lower() in (".exr", ".hdr", ".pic"):
        raise InputError("the map is already HDR: inverse tone mapping takes an 8-bit LDR image "
                         "(PNG/JPEG)", src)
    if Path(args.out).suffix.lower() != ".exr":
        raise InputError("the output must be an .exr file", args.out)
    try:
        from panocomp.lighting.itm.api import itm_file
    except ImportError as exc:
        raise InputError(f"inverse tone mapping is not available in this build "
                         f"(lighting.itm.api: {exc})") from None
    result = itm_file(str(src), str(args.out), method=args.method, response=args.camera_response)
    extra = ""
    if isinstance(result, dict):
        parts = [f"method {result['method']}" if "method" in result else "",
                 f"peak {result['max']:.4g} × clip level" if "max" in result else "",
                 f"{result['seconds']:.2f} s" if "seconds" in result else ""]
        extra = " (" + ", ".join(p for p in parts if p) + ")"
    print(f"wrote {args.out}{extra}")
    for w in result.get("warnings", []) if isinstance(result, dict) else []:
        print(f"warning: {args.input}: {w}")
    return 0


def _exposure_text(text: str) -> float:
    import argparse

    try:
        num, _, den = text.partition("/")
        value = float(num) / float(den) if den else float(num)
    except (ValueError, ZeroDivisionError):
        raise argparse.ArgumentTypeError(f"expected seconds such as 0.01 or 1/100, got {text!r}") from None
    return value


def cmd_response(args) -> int:
    """Measure the camera's response from a bracketed set and write it for settings.camera_response."""
    from panocomp.app.pipeline.response_measure import measure_response

    response, times = measure_response(Path(args.out), [Path(p) for p in args.images], args.times)
    print(f"wrote {args.out} (from {len(times)} exposures {', '.join(f'{t:.4g} s' for t in times)}; "
          f"code 128 is {response.table[128].mean():.3f} of the clip's light, sRGB's 0.216); "
          f"use it with `panocomp settings PROJECT camera_response={Path(args.out).name}`")
    return 0


def cmd_settings(args) -> int:
    """Show the project's settings, or set some: ``KEY=VALUE`` with VALUE as JSON (``null``
    restores the default; bare words are strings). Validated by the model project.json is read
    with, saved atomically."""
    from panocomp.engine.errors import InputError
    from panocomp.engine.project import Settings, save_project, validated

    project = open_project(args.project)
    current = project.settings.model_dump()
    if not args.assignments:
        print(json.dumps(current, indent=2, sort_keys=True))
        return 0
    changed = dict(current)
    for item in args.assignments:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise InputError(f"expected KEY=VALUE, got {item!r} (e.g. probe_segments=6)")
        if key not in Settings.model_fields:
            raise InputError(f"unknown setting {key!r}; known: {', '.join(sorted(Settings.model_fields))}")
        try:
            changed[key] = json.loads(text)   # a null is read as the setting's default
        except ValueError:
            changed[key] = text               # a bare word: a string (level=ground, itm_method=classical)
    project.settings = validated(Settings, changed, project.json_path, ("settings",))
    save_project(project)
    shown = project.settings.model_dump()
    for item in args.assignments:
        key = item.partition("=")[0].strip()
        print(f"{key} = {json.dumps(shown.get(key))}")
    print(f"saved {project.json_path}; `panocomp process {args.project}` reruns what they affect")
    return 0


# --- parser --------------------------------------------------------------------------------------

def _three_floats(text: str):
    import argparse

    parts = text.replace(",", " ").split()
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}") from None
    if len(vals) != 3 or not all(abs(v) < float("inf") for v in vals) or not any(vals):
        raise argparse.ArgumentTypeError(f"expected a non-zero vector X,Y,Z, got {text!r}")
    return vals


def register(sub) -> None:
    """Add the lighting subcommands to the main parser's subparsers."""
    from panocomp.engine.project import ITM_METHODS

    s = sub.add_parser("stabilise", help="write the video rotated into the levelled world frame")
    s.add_argument("input", metavar="VIDEO_OR_PROJECT")
    s.add_argument("out", metavar="OUT.mp4")
    s.add_argument("--trajectory", metavar="TUM", default=None,
                   help="camera-to-world poses, one per frame (required for a bare video)")
    s.add_argument("--up", type=_three_floats, default=None, metavar="X,Y,Z",
                   help="world up in the trajectory's frame (bare video)")
    s.add_argument("--points", metavar="PLY", default=None,
                   help="sparse points: level by their ground plane where at least 30 points lie on "
                        "it and the video's vertical lines agree (bare video; without --up or "
                        "--points: the vertical lines, else the cameras' up axis)")
    s.add_argument("--crf", type=int, default=18, help="H.264 quality (0–51, lower is better)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_stabilise)

    s = sub.add_parser("sun", help="find the sun / dominant light in one equirect image")
    s.add_argument("image", help="LDR (PNG/JPEG) or HDR (EXR/HDR) equirect image")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("--max-lights", type=positive_int, default=1, help="report up to N lights")
    s.set_defaults(func=cmd_sun)

    s = sub.add_parser("light", help="lighting stage of a project: ground, stabilisation, probes, key light")
    s.add_argument("project")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_light)

    s = sub.add_parser("process", help="every preprocessing stage (tracking, SfM, lighting), cached")
    s.add_argument("project")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_process)

    s = sub.add_parser("itm", help="inverse tone mapping: LDR equirect image → HDR EXR")
    s.add_argument("input", metavar="IN")
    s.add_argument("out", metavar="OUT.exr")
    s.add_argument("--method", default="auto", choices=ITM_METHODS,
                   help="auto (default: what the benchmark chose, now blend), blend (learned × classical), "
                        "regions (each clipped region's energy from its size and colour), learned, "
                        "classical or gamma (inverse display curve only)")
    s.add_argument("--camera-response", default="srgb", metavar="CURVE",
                   help="how the image's codes map to light: srgb (default), rec709, gamma:G, hlg, pq, "
                        "shoulder:W or a response file (.csv/.txt/.cube, e.g. from `panocomp response`)")
    s.set_defaults(func=cmd_itm)

    s = sub.add_parser("response", help="measure the camera's response from a bracketed set of photos "
                       "(for settings.camera_response)")
    s.add_argument("out", metavar="OUT.csv")
    s.add_argument("images", nargs="+", metavar="IMAGE",
                   help="one still view (tripod) at several exposure times, same aperture and ISO")
    s.add_argument("--times", nargs="+", type=_exposure_text, default=None, metavar="SECONDS",
                   help="the exposure times in the images' order (default: each photo's EXIF)")
    s.set_defaults(func=cmd_response)

    s = sub.add_parser("settings", help="show or change a project's settings (probe segments, camera "
                       "height, ground selection, levelling, lights, ITM method …)")
    s.add_argument("project")
    s.add_argument("assignments", nargs="*", metavar="KEY=VALUE",
                   help="VALUE is JSON: probe_segments=6 camera_height_m=1.6 level=vertical_lines "
                        "ground_selection=[3,17,42] 'lights=[{\"direction\":[0,1,1]}]' "
                        "hdri=site.exr (your HDR panorama of the place: the probes' light); KEY=null "
                        "restores the default")
    s.set_defaults(func=cmd_settings)
