"""``panocomp demo``: the built-in demo project (a synthetic 360° clip rendered on the spot, no
downloads), processed, with an object standing on its floor, then opened in the editor — or,
without a display (or with ``--no-editor``), the same headless pipeline and a line saying how to
open it."""
from __future__ import annotations

from argparse import Namespace
from pathlib import Path

from .common import cli_progress

DEMO_MODEL = "models/demo_sphere.glb"     # in the project folder, written by write_demo_model
SPHERE_RADIUS_M = 0.25


def write_demo_model(path: Path) -> Path:
    """A glossy orange sphere (glTF binary, PBR material), SPHERE_RADIUS_M in radius, in metres."""
    import trimesh
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    from panocomp.engine.atomic import atomic_write_bytes

    mesh = trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_RADIUS_M)
    mesh.visual = TextureVisuals(material=PBRMaterial(name="demo orange", baseColorFactor=[230, 110, 30, 255],
                                                      metallicFactor=0.0, roughnessFactor=0.3))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, trimesh.Scene(mesh).export(file_type="glb"))
    return path


def add_demo_object(project) -> str | None:
    """The demo sphere on the floor in front of the first frame's camera (once: an object already
    there is left as it is); what was done, or None."""
    from panocomp.app.pipeline.scene_edit import add_object
    from panocomp.engine.project import save_project

    if project.objects:
        return None
    model = write_demo_model(project.root / DEMO_MODEL)
    placed = add_object(project, model, name="sphere")
    save_project(project)
    return f"placed {placed.obj.id} {placed.where}"


def cmd_demo(args) -> int:
    from panocomp.engine.demo import make_demo_project

    from .editor import has_display, how_to_open, open_editor

    progress, listener = cli_progress(args)
    try:
        project = make_demo_project(args.dir, force=args.force, progress=progress)
    finally:
        listener.close()
    print(f"demo project ready: {project.root}")
    print(f"  video: {project.video_path}")
    if args.no_process:
        print(f"  process it: panocomp process {project.root}")
        return 0
    from .lighting import cmd_process

    cmd_process(Namespace(project=str(project.root), quiet=args.quiet,
                          json_progress=getattr(args, "json_progress", None)))
    placed = add_demo_object(project)
    if placed:
        print(f"  {placed}")
    print(f"  results in {project.root / 'cache'}")
    if args.no_editor or getattr(args, "progress_json", False):
        print(f"  {how_to_open(project.root)}")
        return 0
    if not has_display():
        print(f"  no display here: {how_to_open(project.root)}")
        return 0
    print("  opening the editor…")
    return open_editor(project.root, demo=True)


def register(sub) -> None:
    s = sub.add_parser("demo", help="the built-in demo project (no downloads), processed, opened in the editor")
    s.add_argument("dir", nargs="?", default=None,
                   help="project folder (default: $XDG_DATA_HOME/panocomp/demo, else ~/.local/share/panocomp/demo)")
    s.add_argument("--force", action="store_true", help="regenerate even if it exists")
    s.add_argument("--no-process", action="store_true",
                   help="only build the project: no tracking, lighting, object or editor")
    s.add_argument("--no-editor", action="store_true",
                   help="stay headless: process the project and say how to open it")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_demo)
