"""`panocomp` subcommands of the scene (add, key, remove, scene): parse, call
app.pipeline.scene_edit, save the project, print."""
from __future__ import annotations

import argparse
import json
import math

from .common import frame_number, open_project, positive_float

UNITS_HELP = ("Lengths (--at, --scale) are metres when the project has a metric scale "
              "(settings.camera_height_m, measured by `panocomp process`), else the scene's own "
              "units; the scene is the levelled world of the light stage: y up.")
ROTATE_HELP = ("degrees: yaw about +y (counter-clockwise seen from above), then pitch about +x "
               "(nose up), then roll about the forward axis −z")


def _numbers(n: int, names: str):
    def parse(text: str) -> list[float]:
        parts = text.replace(",", " ").split()
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            vals = []
        if len(vals) != n or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"expected {n} numbers {names}, got {text!r}")
        return vals

    return parse


def _rotation(ypr_deg):
    if ypr_deg is None:
        return None
    from panocomp.engine.scene import quat_from_yaw_pitch_roll

    return quat_from_yaw_pitch_roll(*(math.radians(a) for a in ypr_deg))


def _vec(v) -> str:
    return "—" if v is None else "(" + ", ".join(f"{x:g}" for x in v) + ")"


def _edit(args, edit):
    """Open the project as a SceneDocument (the editor's model), apply ``edit(document)``, save;
    returns (project, edit's result)."""
    from panocomp.app.pipeline.document import SceneDocument

    doc = SceneDocument(open_project(args.project))
    result = edit(doc)
    doc.save()
    return doc.project, result


# --- subcommands ---------------------------------------------------------------------------------

def cmd_add(args) -> int:
    from panocomp.app.pipeline.scene_edit import add_object

    project, placed = _edit(args, lambda p: add_object(
        p, args.model, at=args.at, on_ground=args.on_ground or None, pixel=args.pixel,
        frame=args.frame, scale=args.scale, rotation=_rotation(args.rotate), name=args.name))
    print(f"added {placed.obj.id!r} ({placed.obj.asset}) {placed.where}")
    return 0


def cmd_key(args) -> int:
    from panocomp.app.pipeline.scene_edit import key_object

    _, key = _edit(args, lambda p: key_object(p, args.name, args.frame, at=args.at,
                                              rotation=_rotation(args.rotate), scale=args.scale))
    keyed = [c for c in ("position", "rotation", "scale") if getattr(key, c) is not None]
    print(f"keyed {args.name!r} at frame {args.frame} ({key.time:.6g} s): {', '.join(keyed)}")
    return 0


def cmd_remove(args) -> int:
    from panocomp.app.pipeline.scene_edit import remove_object

    _, obj = _edit(args, lambda p: remove_object(p, args.name))
    print(f"removed {obj.id!r} ({obj.asset})")
    return 0


def cmd_scene(args) -> int:
    from panocomp.app.pipeline.scene_edit import scene_listing


    listing = scene_listing(open_project(args.project))
    if args.json:
        print(json.dumps(listing, indent=2, ensure_ascii=False))
        return 0
    objects = listing["objects"]
    print(f"{len(objects)} object{'s' if len(objects) != 1 else ''}; units: {listing['units']}")
    for o in objects:
        hidden = "" if o["visible"] else ", hidden"
        print(f"  {o['name']}: {o['asset']}{hidden}")
        print(f"    position {_vec(o['position'])}, yaw/pitch/roll {_vec(o['rotation_ypr_deg'])}°, "
              f"scale {_vec(o['scale'])}")
        for k in o["keyframes"]:
            print(f"    key frame {k['frame']} ({k['time']:.6g} s): position {_vec(k['position'])}, "
                  f"yaw/pitch/roll {_vec(k['rotation_ypr_deg'])}, scale {_vec(k['scale'])}")
    return 0


# --- parser --------------------------------------------------------------------------------------

def register(sub) -> None:
    """Add the scene subcommands to the main parser's subparsers."""

    xyz, ypr = _numbers(3, "X,Y,Z"), _numbers(3, "YAW,PITCH,ROLL")

    s = sub.add_parser("add", help="place a glTF model (.glb/.gltf) in the project's scene",
                       description="Place a glTF model in the scene. " + UNITS_HELP)
    s.add_argument("project")
    s.add_argument("model", help=".glb or .gltf file (stored relative to the project where possible)")
    where = s.add_mutually_exclusive_group()
    where.add_argument("--at", type=xyz, metavar="X,Y,Z", help="the model's origin at this point")
    where.add_argument("--on-ground", action="store_true",
                       help="rest the lowest point of its bounding box on the ground plane, 1.5 "
                            "camera heights ahead of the camera (the default once `panocomp process` "
                            "found the floor)")
    s.add_argument("--pixel", type=_numbers(2, "U,V"), metavar="U,V",
                   help="on the ground under the ray through this point of the frame (continuous "
                        "pixel coordinates of the video: column i's centre is i + 0.5)")
    s.add_argument("--frame", type=frame_number, default=0, metavar="N",
                   help="with --on-ground: the frame whose camera places it (default 0)")
    s.add_argument("--scale", type=positive_float, default=1.0, metavar="S", help="uniform scale")
    s.add_argument("--rotate", type=ypr, metavar="YAW,PITCH,ROLL", help=ROTATE_HELP)
    s.add_argument("--name", metavar="N", help="unique name (default: the model's file name)")
    s.set_defaults(func=cmd_add)

    s = sub.add_parser("key", help="keyframe an object's transform at a frame",
                       description="Add or update the keyframe at a frame (time = frame / the video's "
                                   "fps): the channels given replace that keyframe's, the others are "
                                   "kept; with none given, all three are keyed at their current "
                                   "values. " + UNITS_HELP)
    s.add_argument("project")
    s.add_argument("name")
    s.add_argument("--frame", type=frame_number, required=True, metavar="N")
    s.add_argument("--at", type=xyz, metavar="X,Y,Z", help="position")
    s.add_argument("--rotate", type=ypr, metavar="YAW,PITCH,ROLL", help=ROTATE_HELP)
    s.add_argument("--scale", type=positive_float, metavar="S", help="uniform scale")
    s.set_defaults(func=cmd_key)

    s = sub.add_parser("remove", help="take an object out of the scene")
    s.add_argument("project")
    s.add_argument("name")
    s.set_defaults(func=cmd_remove)

    s = sub.add_parser("scene", help="list the scene's objects",
                       description="List the objects: name, model, position, rotation as "
                                   "yaw/pitch/roll (degrees), scale, keyframes, visibility. " + UNITS_HELP)
    s.add_argument("project")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.set_defaults(func=cmd_scene)
