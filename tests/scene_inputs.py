"""A project to place objects in, shared by the scene tests: a tiny video, hand-written track and
light entries (a known levelled camera path over the floor y = 0) and a box-shaped glTF model."""
import json
from pathlib import Path

import numpy as np

from panocomp.engine.geometry import Trajectory, rotation_from_rotvec, write_tum
from panocomp.engine.io import write_ply
from panocomp.engine.project import StageCache, create_project
from panocomp.app import pipeline

from gltf_builder import GltfBuilder

FPS = 10.0
FRAMES = 12
SIZE = (128, 64)
CAMERA_HEIGHT = 1.5            # scene units above the floor y = 0


def write_video(path: Path, n: int = FRAMES, fps: float = FPS) -> Path:
    from panocomp.engine.video import VideoWriter

    w, h = SIZE
    with VideoWriter(path, w, h, fps) as vw:
        for i in range(n):
            img = np.zeros((h, w, 3), np.uint8)
            img[:, (i * 5) % w:(i * 5) % w + 8] = 255
            vw.write(img)
    return path


def camera_path(n: int = FRAMES) -> Trajectory:
    """Frame 0 at (0, 1.5, 0) looking along −z; then turning about y and tilting, moving along x."""
    rots = np.stack([rotation_from_rotvec([0.05 * i, 0.3 * i, 0.0]) for i in range(n)])
    centres = np.c_[0.1 * np.arange(n), np.full(n, CAMERA_HEIGHT), np.zeros(n)]
    return Trajectory(np.arange(n) / FPS, rots, centres)


def write_entries(project, metres_per_unit=1.0, floor_y=0.0, traj: Trajectory | None = None,
                  more_light_files=None) -> Path:
    """A track entry (for the keys) and a light entry with ground.json and trajectory_levelled.tum;
    ``more_light_files(folder)`` writes what else the light entry should hold (probes, lights)."""
    traj = camera_path() if traj is None else traj
    cache = StageCache(project.cache_dir)
    tkey = pipeline.track_key(project)
    with cache.write("track", tkey) as tmp:
        write_tum(tmp / "trajectory.tum", traj)
        write_ply(tmp / "points.ply", np.zeros((3, 3)))
        (tmp / "cameras.json").write_text(json.dumps({
            "schema_version": 1, "video": str(project.video_path), "fps": FPS, "first_frame": 0,
            "frames": len(traj), "scale": "metric"}))
        (tmp / "report.json").write_text("{}")
        pipeline.record_track_source(cache, tmp, project.video_path)
    with cache.write("light", pipeline.light_key(project, tkey)) as tmp:
        (tmp / "ground.json").write_text(json.dumps({
            "schema_version": 1, "camera_height": CAMERA_HEIGHT, "metres_per_unit": metres_per_unit,
            "floor_y_levelled": floor_y}))
        write_tum(tmp / "trajectory_levelled.tum", traj)
        (tmp / "report.json").write_text("{}")
        if more_light_files is not None:
            more_light_files(tmp)
    return cache.lookup("light", pipeline.light_key(project, tkey))


def make_project(tmp_path: Path):
    from panocomp.engine.video import probe_video

    video = write_video(tmp_path / "video.mp4")
    return create_project(tmp_path / "proj", video, video_info=probe_video(video).to_dict())


def write_box_gltf(path: Path, lo=(-0.2, 0.3, -0.1), hi=(0.4, 0.9, 0.3)) -> Path:
    """A .gltf (buffer in a data URI) or .glb holding one box mesh spanning ``lo``..``hi``."""
    lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32)
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
             [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    b = GltfBuilder()
    b.node(mesh=b.mesh(b.primitive(np.where(corners > 0, hi, lo), indices=faces)), name="box")
    b.scene([0])
    path.parent.mkdir(parents=True, exist_ok=True)
    return b.write_glb(path) if path.suffix == ".glb" else b.write_gltf(path)
