"""Editing a project's scene: adding a glTF object (at a point, or resting on the ground plane),
keying its transform at a frame, removing it, and listing the scene in the user's units. The CLI
(``panocomp add / key / remove / scene``) and the editor call these; they edit the Project in
memory and the caller saves it (``engine.project.save_project``: atomic, with a .bak).

Units. Objects live in the levelled world of the light stage (``ground.json``,
``trajectory_levelled.tum``), in its units: the SfM's, which are metres only when the light stage
measured a scale (``ground.json`` ``metres_per_unit``, from ``settings.camera_height_m``). What a
user types and reads (``--at``, ``--scale``, the listing) is in metres when that scale is known,
converted here; without it, in the scene's own units. glTF models are authored in metres, so an
object's stored scale is the user's scale over ``metres_per_unit`` (a 1 m model stays 1 m).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from panocomp.engine.errors import InputError, UsageError
from panocomp.engine.geometry import Trajectory, pixel_to_bearing, quat_to_matrix, read_tum
from panocomp.engine.project import Keyframe, SceneObject
from panocomp.engine.project.model import ASSET_SUFFIXES
from panocomp.engine.scene import channel_at, yaw_pitch_roll

from . import edits
from .document import as_document
from .light_stage import light_result, read_entry_json
from .stage_inputs import RUN_FIRST

GROUND_DISTANCE_HEIGHTS = 1.5   # "in front of the camera": this many camera heights away
MIN_CAMERA_HEIGHT = 1e-6        # scene units: a camera on or below the floor has no "in front"


@dataclass
class SceneWorld:
    """What the light stage says about the world objects are placed in."""

    entry: Path                        # the light entry
    floor_y: float | None              # the ground plane y = floor_y (levelled world), if found
    metres_per_unit: float | None      # the scale, when measured
    trajectory: Trajectory             # the camera path, levelled world, t = frame / fps

    def to_scene(self, metres: Sequence[float] | float) -> np.ndarray:
        """A user length (metres when the scale is known) in scene units."""
        return np.asarray(metres, np.float64) / (self.metres_per_unit or 1.0)


@dataclass
class Placement:
    """An object just added, and a sentence saying where it went."""

    obj: SceneObject
    where: str


def scene_world(project) -> SceneWorld | None:
    """The project's current light entry as a :class:`SceneWorld`; None before `panocomp process`."""
    entry = light_result(project)
    return None if entry is None else world_of(entry)


def world_of(entry) -> SceneWorld:
    """The :class:`SceneWorld` of a light entry already looked up (the lookup costs the most)."""
    ground = read_entry_json(entry / "ground.json")
    floor, mpu = ground.get("floor_y_levelled"), ground.get("metres_per_unit")
    return SceneWorld(entry, None if floor is None else float(floor), None if not mpu else float(mpu),
                      read_tum(entry / "trajectory_levelled.tum"))


def units_text(world: SceneWorld | None) -> str:
    """How the user's numbers are read, in words."""
    if world is None:
        return "scene units (no metric scale before `panocomp process`)"
    if world.metres_per_unit is None:
        return "scene units (no metric scale: set camera_height_m with `panocomp settings`)"
    return "metres"


# --------------------------------------------------------------------------------------------
# lookups and checks


def find_object(project, name: str) -> SceneObject:
    """The object called ``name`` (its id or its name); one clear InputError when there is none."""
    for obj in project.objects:
        if name in (obj.id, obj.name):
            return obj
    names = ", ".join(o.name or o.id for o in project.objects) or "the scene is empty"
    raise InputError(f"no object named {name!r} ({names})", project.json_path)


def free_name(project, wanted: str) -> str:
    """``wanted``, or ``wanted_2``, ``wanted_3`` … (a trailing ``_N`` replaced), whichever no object
    of the scene uses as its id or name."""
    taken = {o.id for o in project.objects} | {o.name for o in project.objects if o.name}
    if wanted not in taken:
        return wanted
    stem = re.sub(r"_\d+$", "", wanted) or wanted
    n = 2
    while f"{stem}_{n}" in taken:
        n += 1
    return f"{stem}_{n}"


def _object_name(project, wanted: str | None, model: Path) -> str:
    if wanted is not None:
        if not wanted.strip():
            raise UsageError("--name must not be empty")
        if free_name(project, wanted) != wanted:
            raise InputError(f"an object named {wanted!r} already exists; choose another name or "
                             f"remove it first (`panocomp remove {project.root} {wanted}`)",
                             project.json_path)
        return wanted
    return free_name(project, re.sub(r"\W+", "_", model.stem).strip("_") or "object")


def _load_model(path: str | Path):
    from panocomp.engine.gltf import load_gltf

    model = Path(path).absolute()
    if model.suffix.lower() not in ASSET_SUFFIXES:
        raise InputError("expected a glTF model (.glb or .gltf)", model)
    if not model.is_file():
        raise InputError("model not found" if not model.exists() else "model is not a file", model)
    return model, load_gltf(model)


def _video_info(project) -> dict:
    info = project.video_info or {}
    if not info.get("fps"):
        raise InputError("project.json has no video_info.fps (recreate it with `panocomp new`)",
                         project.json_path)
    return info


def frame_time(project, frame: int) -> float:
    """Video time (seconds) of ``frame``, checked against the video's length."""
    info = _video_info(project)
    count = info.get("frame_count")
    if frame < 0 or (count and frame >= count):
        raise UsageError(f"frame {frame} is outside the video (frames 0–{int(count) - 1})"
                         if count else f"frame {frame} must not be negative")
    return frame / float(info["fps"])


# --------------------------------------------------------------------------------------------
# the ground


def _require_floor(project, world: SceneWorld | None) -> SceneWorld:
    if world is None:
        raise InputError(f"no ground plane yet: {RUN_FIRST}", project.root)
    if world.floor_y is None:
        raise InputError("the light stage found no ground plane (pick floor points: "
                         "`panocomp settings PROJECT ground_selection=[…]`)", world.entry / "ground.json")
    return world


def ground_point(project, world: SceneWorld, frame: int,
                 pixel: tuple[float, float] | None = None) -> np.ndarray:
    """The point on the floor in front of the camera at ``frame`` (its forward −z along the floor,
    GROUND_DISTANCE_HEIGHTS camera heights away), or where the ray through ``pixel`` (continuous
    equirect coordinates of the video, docs/conventions.md) meets it."""
    world = _require_floor(project, world)
    pose = world.trajectory.interpolate([frame_time(project, frame)])
    r_wc, centre = pose.rotations[0], pose.centres[0]
    height = centre[1] - world.floor_y
    if height <= MIN_CAMERA_HEIGHT:
        raise InputError(f"the camera of frame {frame} is not above the ground plane",
                         world.entry / "ground.json")
    if pixel is not None:
        info = _video_info(project)
        w, h = int(info["width"]), int(info["height"])
        u, v = pixel
        if not (0 <= u <= w and 0 <= v <= h):
            raise UsageError(f"pixel {u:g},{v:g} is outside the {w}×{h} video")
        ray = r_wc @ pixel_to_bearing(u, v, w, h)
        if ray[1] >= -1e-9:
            raise InputError(f"the ray through pixel {u:g},{v:g} of frame {frame} does not meet the "
                             "floor (it points at or above the horizon); pick a pixel on the floor",
                             project.json_path)
        return centre + ray * (-height / ray[1])
    ahead = np.array([-r_wc[0, 2], 0.0, -r_wc[2, 2]])       # forward (−z) along the floor
    if np.linalg.norm(ahead) < 1e-6:                          # looking straight up or down
        ahead = np.array([r_wc[0, 1], 0.0, r_wc[2, 1]]) * np.sign(r_wc[1, 2])
    ahead /= np.linalg.norm(ahead)
    foot = np.array([centre[0], world.floor_y, centre[2]])
    return foot + ahead * GROUND_DISTANCE_HEIGHTS * height


def resting_position(bounds: tuple[np.ndarray, np.ndarray], rotation: Sequence[float],
                     scale: Sequence[float], point: np.ndarray) -> np.ndarray:
    """The position that puts the rotated, scaled model's bounding box with its lowest corner on
    the plane through ``point`` (y up) and its footprint centred on ``point``."""
    lo, hi = (np.asarray(b, np.float64) for b in bounds)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    placed = (corners * np.asarray(scale, np.float64)) @ quat_to_matrix(rotation).T
    centre = 0.5 * (placed.min(axis=0) + placed.max(axis=0))
    return np.array([point[0] - centre[0], point[1] - placed[:, 1].min(), point[2] - centre[2]])


# --------------------------------------------------------------------------------------------
# edits


def _floats(v) -> list[float]:
    return [float(x) for x in v]


def place_object(project, model: str | Path, *, at: Sequence[float] | None = None,
                 on_ground: bool | None = None, pixel: tuple[float, float] | None = None,
                 frame: int = 0, scale: float = 1.0, rotation: Sequence[float] | None = None,
                 name: str | None = None) -> Placement:
    """The glTF ``model`` as a new scene object (stored relative to the project where possible),
    not yet in the scene (``add_object`` puts it there; the editor pushes ``edits.AddObjects``).

    ``at``: its origin there (user units). ``on_ground``: resting on the ground plane in front of
    the camera of ``frame``, or under the ray through ``pixel`` (continuous equirect coordinates)
    of that frame. Neither: on the ground in front of frame 0 when the project has one, else at the
    origin. ``rotation`` x,y,z,w; ``scale`` uniform, user units.
    """
    if at is not None and (on_ground or pixel is not None or frame != 0):
        raise UsageError("--at places the object itself; --on-ground, --pixel and --frame place it "
                         "on the ground instead")
    if not (scale > 0 and np.isfinite(scale)):
        raise UsageError(f"the scale must be a positive number, got {scale}")
    path, asset = _load_model(model)
    try:
        bounds = asset.bounds()
    except ValueError:
        raise InputError("the model's default scene draws no triangles", path) from None
    world = scene_world(project)
    rotation = [0.0, 0.0, 0.0, 1.0] if rotation is None else _floats(rotation)
    scale3 = [float(scale / (world.metres_per_unit or 1.0) if world else scale)] * 3
    if on_ground is None and at is None:
        on_ground = world is not None and world.floor_y is not None
    if on_ground or pixel is not None:
        point = ground_point(project, world, frame, pixel)
        position = resting_position(bounds, rotation, scale3, point)
        where = (f"on the ground under pixel {pixel[0]:g},{pixel[1]:g} of frame {frame}"
                 if pixel is not None else f"on the ground in front of the camera of frame {frame}")
    elif at is not None:
        position = world.to_scene(at) if world else np.asarray(at, np.float64)
        where = f"at {', '.join(f'{x:g}' for x in at)} ({units_text(world)})"
    else:
        position = np.zeros(3)
        where = f"at the origin (no ground plane to rest it on yet: {RUN_FIRST})"
    name = _object_name(project, name, path)
    obj = SceneObject(id=name, name=name, asset=project.store_path(path), position=_floats(position),
                      rotation=rotation, scale=scale3)
    return Placement(obj, where)


def add_object(target, model: str | Path, **placement) -> Placement:
    """``place_object`` and put it into the scene of ``target`` (a SceneDocument or a Project)."""
    doc = as_document(target)
    placed = place_object(doc.project, model, **placement)
    doc.apply(edits.AddObjects([placed.obj], f"Add {placed.obj.id}"))
    return placed


def key_object(target, name: str, frame: int, *, at: Sequence[float] | None = None,
               rotation: Sequence[float] | None = None, scale: float | None = None) -> Keyframe:
    """Key the object's channels at ``frame`` (time frame / fps): those given (user units), or,
    given none, all three at their current values there. A keyframe already at that frame keeps
    the channels not given; keyframes stay in time order."""
    doc = as_document(target)
    obj = find_object(doc.project, name)
    t = frame_time(doc.project, frame)
    world = scene_world(doc.project)
    if scale is not None and not (scale > 0 and np.isfinite(scale)):
        raise UsageError(f"the scale must be a positive number, got {scale}")
    channels = {
        "position": None if at is None else _floats(world.to_scene(at) if world else at),
        "rotation": None if rotation is None else _floats(rotation),
        "scale": None if scale is None else [float(world.to_scene(scale) if world else scale)] * 3,
    }
    if all(v is None for v in channels.values()):
        channels = {c: _floats(channel_at(obj, c, t)) for c in channels}
    half_frame = 0.5 / float(_video_info(doc.project)["fps"])
    keyed = edits.ReplaceObject(obj, obj.model_copy(update={
        "keyframes": [Keyframe(**k) for k in edits.keyframes_with(obj, t, half_frame, channels)]}),
        f"Key {name} at frame {frame}")
    doc.apply(keyed)
    return next(k for k in keyed.after.keyframes if abs(k.time - t) < half_frame)


def remove_object(target, name: str) -> SceneObject:
    """Take the object called ``name`` out of the scene; returns it."""
    doc = as_document(target)
    obj = find_object(doc.project, name)
    doc.apply(edits.RemoveObjects([obj.id], f"Delete {obj.id}"))
    return obj


# --------------------------------------------------------------------------------------------
# the listing


def _user_vec(world: SceneWorld | None, v) -> list[float] | None:
    if v is None:
        return None
    mpu = world.metres_per_unit if world else None
    return [round(float(x) * (mpu or 1.0), 6) + 0.0 for x in v]


def _angles_deg(q) -> list[float] | None:
    return None if q is None else [round(float(np.degrees(a)), 4) + 0.0 for a in yaw_pitch_roll(q)]


def scene_listing(project) -> dict:
    """The scene as the user reads it: units, and per object its name, asset, position,
    rotation as yaw/pitch/roll (degrees), scale, keyframes (frame and time) and visibility."""
    world = scene_world(project)
    fps = (project.video_info or {}).get("fps")
    objects = []
    for o in project.objects:
        keys = [{"frame": None if not fps else int(round(k.time * fps)), "time": k.time,
                 "position": _user_vec(world, k.position), "rotation_ypr_deg": _angles_deg(k.rotation),
                 "scale": _user_vec(world, k.scale)} for k in o.keyframes]
        objects.append({"name": o.name or o.id, "id": o.id, "asset": o.asset,
                        "position": _user_vec(world, o.position), "rotation_ypr_deg": _angles_deg(o.rotation),
                        "scale": _user_vec(world, o.scale), "visible": o.visible,
                        "cast_shadows": o.cast_shadows, "keyframes": keys})
    return {"units": units_text(world),
            "metres_per_unit": None if world is None else world.metres_per_unit, "objects": objects}


__all__ = ["SceneWorld", "Placement", "scene_world", "units_text", "find_object", "frame_time", "free_name",
           "ground_point", "resting_position", "place_object", "add_object", "key_object", "remove_object",
           "scene_listing", "GROUND_DISTANCE_HEIGHTS"]
