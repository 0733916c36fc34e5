"""The built-in demo project: a short synthetic 360° clip rendered on the spot, no downloads."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from .progress import Progress

# a room lit by a lamp the camera sees: the light stage finds, triangulates and measures it (in the
# sun variant the sun is seen only through the window's narrow cone, so no key light is found)
DEMO_SETTINGS = dict(path="circle_jitter", frames=90, width=512, seed=7, fps=30.0, light="lamp",
                     samples=2, env_width=128)


def default_demo_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "panocomp" / "demo"


def make_demo_project(project_dir: str | os.PathLike | None = None, force: bool = False,
                      progress: Progress | None = None):
    """Render the demo footage into ``project_dir/footage`` and create the project around it.

    An existing, loadable demo project is reused unless ``force``.
    """
    from .project import create_project, load_project, save_project
    from .synth import render_synthetic
    from .video import probe_video

    root = Path(project_dir) if project_dir is not None else default_demo_dir()
    footage = root / "footage"
    if not force and (root / "project.json").is_file() and (footage / "video.mp4").is_file():
        return load_project(root)
    if footage.exists():
        shutil.rmtree(footage)
    result = render_synthetic(footage, progress=progress.sub("rendering demo") if progress else None,
                              **DEMO_SETTINGS)
    info = probe_video(result.video)
    project = create_project(root, result.video, video_info=info.to_dict(), force=True)
    # like a user who measured the rig: metric scale, and probes spaced in metres
    project.settings.camera_height_m = float(result.scene["camera_height"])
    save_project(project)
    return project
