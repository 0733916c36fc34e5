"""Compositing a project's objects into its footage, one frame at a time (the CLI's ``render`` and,
next, ``export`` and the editor's viewport): which pose, which probes and lights, which background.

The world is the light stage's levelled world in its units (``trajectory_levelled.tum``: one
camera-to-world pose per video frame). A frame comes out in the footage's own orientation (the
camera's rotation: the original video plus the objects) or, ``stabilised``, world-aligned (the
levelled video). The probes light the objects; the key lights of ``lights.json`` are punctual
lights. Both come from the same shot, so a key light is already in the probes' maps, as far as
the clipped footage kept it: what a map holds around the light (``energy_around``, never more
than the light's own irradiance) is taken out of its SH9 irradiance (the punctual light puts the
light back whole, with its exact direction and its shadow) and its highlight stays with the GGX
maps (``specular=False``): nothing is counted twice, and a sun measured from the floor it lights
takes out only the blob the map kept, not the probe's ambient. The ground plane of ``ground.json`` is the local scene the objects shadow (differential
rendering: the video under it is its colour).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from panocomp.engine.camera_response import SRGB
from panocomp.engine.errors import InputError, UsageError
from panocomp.engine.geometry import read_tum
from panocomp.engine.render import (DirectionalLight, FrameScene, ObjectDraw, ObjectStyle, PointLight, Probe,
                                    ProbeSet, Renderer)

from .light_stage import light_result, read_entry_json
from .stage_inputs import camera_response

PERSPECTIVE_SIZE = (1280, 720)   # a perspective view's size when none is given
PROBE_BLEND_M = 0.5          # metres over which two neighbouring probes cross-fade


@dataclass(frozen=True)
class View:
    """What to render: the equirect frame at the video's size (``size`` None) or another, or a
    perspective view (radians; ``yaw`` 0 forward, +right; ``pitch`` up) of ``size`` (w, h).
    ``samples``: MSAA samples of the objects (None: the renderer's, 4); 0 makes a viewport frame
    about three times cheaper on a CPU rasteriser, with aliased object edges."""

    projection: str = "equirect"       # "equirect" | "perspective"
    size: tuple[int, int] | None = None
    yaw: float = 0.0
    pitch: float = 0.0
    fov: float = np.deg2rad(90.0)
    stabilised: bool = False
    samples: int | None = None


def _lamp_intensity(entry: dict, probe_positions: np.ndarray) -> np.ndarray:
    """A lamp's radiant intensity I: its floor-falloff fit, else its irradiance at the probes × d²."""
    if entry.get("radiant_intensity") is not None:
        return np.asarray(entry["radiant_intensity"], np.float64)
    d2 = np.sum((probe_positions - np.asarray(entry["position"], np.float64)) ** 2, axis=1)
    return np.asarray(entry["intensity"], np.float64) * float(np.median(d2))


def sunlit_patch(light: dict, ground: dict) -> dict:
    """A sun's ``DirectionalLight`` patch fields from its lights.json entry: a sun seen lighting a
    patch of floor through a window lights only what that patch casts (its edge as soft as the
    floor map's cell that found it); none for any other light, or without a floor plane."""
    from panocomp.lighting.sun_patch import CELL

    outline, floor_y = light.get("sunlit_outline"), ground.get("floor_y_levelled")
    if outline is None or floor_y is None or float(np.asarray(light["direction"], np.float64)[1]) <= 0:
        return {}
    height = float(ground.get("camera_height") or 1.0)
    return {"sunlit_outline": np.asarray(outline, np.float64).reshape(-1, 2), "sunlit_floor_y": float(floor_y),
            "sunlit_soft": CELL * height}


def shot_lighting(entry: Path) -> tuple[ProbeSet, list]:
    """The probes and key lights of a light entry, as the renderer takes them."""
    from panocomp.lighting.prefilter import GGXChain
    from panocomp.lighting.key_light import energy_around
    from panocomp.lighting.sh import without_light
    from panocomp.lighting.probes import load_probes

    doc = load_probes(entry / "probes")
    ground = read_entry_json(entry / "ground.json")
    lights_doc = read_entry_json(entry / "lights.json")
    positions = np.array([pr["position"] for pr in doc["probes"]], np.float64)
    lights, taken = [], []   # per light: (direction from each probe, irradiance at each probe, radius)
    for lt in lights_doc.get("lights", []):
        radius = np.deg2rad(float(lt.get("angular_radius_deg") or 0.0))
        if lt.get("kind") == "lamp" and lt.get("position") is not None:
            pos = np.asarray(lt["position"], np.float64)
            intensity = _lamp_intensity(lt, positions)
            lights.append(PointLight(position=pos, intensity=intensity, specular=False))
            to = pos - positions
            d2 = np.maximum(np.sum(to * to, axis=1), 1e-12)
            taken.append((to, intensity[None, :] / d2[:, None], radius))
        else:
            d = np.asarray(lt["direction"], np.float64)
            e = np.asarray(lt["intensity"], np.float64)
            lights.append(DirectionalLight(direction=d / np.linalg.norm(d), irradiance=e, specular=False,
                                           **sunlit_patch(lt, ground)))
            taken.append((np.tile(d, (len(positions), 1)), np.tile(e, (len(positions), 1)), radius))
    probes = []
    for k, pr in enumerate(doc["probes"]):
        chain = GGXChain.load(entry / "probes" / pr["ggx"])
        sh = np.asarray(pr["sh9"], np.float64)
        for dirs, irr, radius in taken:
            # what the map holds of the light: a sun measured from the floor it lights is far
            # brighter than the clipped blob the map kept, and only the blob is in the SH9
            held = energy_around(chain.mips[0], dirs[k], radius)
            sh = without_light(sh, dirs[k], np.minimum(irr[k], held))
        probes.append(Probe(position=positions[k], sh9=sh, mips=tuple(chain.mips), roughness=chain.roughness))
    mpu = ground.get("metres_per_unit")
    return ProbeSet(probes, blend_distance=PROBE_BLEND_M / float(mpu) if mpu else PROBE_BLEND_M), lights


def object_style(obj, asset) -> ObjectStyle:
    """The renderer's style of a project object: its animation clip (by name) and overrides."""
    clip = obj.animation.clip
    index = None
    if clip is not None:
        names = [a.name for a in asset.animations]
        if clip not in names:
            raise InputError(f"object {obj.id!r}: the model has no animation {clip!r} (it has: "
                             f"{', '.join(names) or 'none'})", asset.path)
        index = names.index(clip)
    m = obj.material
    return ObjectStyle(animation=index, speed=float(obj.animation.speed),
                       tint=None if m.tint is None else tuple(m.tint), roughness=m.roughness,
                       metallic=m.metallic, cast_shadows=bool(obj.cast_shadows))


@dataclass
class Shot:
    """What a Compositor reads from a light entry (no GL): read on any thread (the editor's
    background loader), then handed to ``Compositor(project, renderer, shot=...)``."""

    entry: Path
    trajectory: object                 # engine.geometry Trajectory (levelled)
    probes: ProbeSet
    lights: list
    ground_y: float | None
    response: object = SRGB            # engine.camera_response: how the footage's codes are light


def load_shot(project, entry: Path | None = None) -> Shot:
    """The shot of ``entry`` (default: the project's current light entry)."""
    entry = light_result(project) if entry is None else entry
    if entry is None:
        raise InputError("no light stage result for the current settings: run `panocomp process "
                         "PROJECT` first", project.json_path)
    probes, lights = shot_lighting(entry)
    floor = read_entry_json(entry / "ground.json").get("floor_y_levelled")
    return Shot(entry, read_tum(entry / "trajectory_levelled.tum"), probes, lights,
                None if floor is None else float(floor), camera_response(project))


def read_models(project, objects) -> dict[str, tuple[int, object]]:
    """The visible objects' glTF files parsed (no GL), by resolved path: (mtime_ns, GltfAsset);
    a file that cannot be read is left out (``Compositor.set_objects`` says why)."""
    from panocomp.engine.errors import PanocompError
    from panocomp.engine.gltf import load_gltf
    from panocomp.engine.scene import asset_path

    out = {}
    for obj in objects:
        if not obj.visible:
            continue
        path = asset_path(project, obj)
        try:
            key, mtime = str(path.resolve()), path.stat().st_mtime_ns
            if key not in out:
                out[key] = (mtime, load_gltf(path))
        except (PanocompError, OSError, ValueError):
            continue
    return out


class Compositor:
    """A project's shot ready to composite frame after frame: its poses, probes, lights and the
    objects' models uploaded once. ``renderer``: one to share (default: its own). ``shot`` and
    ``models`` (:func:`load_shot`, :func:`read_models`): read already, on another thread; then
    only the GL upload is left to do here."""

    def __init__(self, project, renderer: Renderer | None = None, shot: Shot | None = None,
                 models: dict[str, tuple[int, object]] | None = None):
        shot = load_shot(project) if shot is None else shot
        self.project = project
        self.trajectory = shot.trajectory
        self.probes, self.lights = shot.probes, shot.lights
        self.ground_y = shot.ground_y
        self._own_renderer = renderer is None
        self.renderer = Renderer() if renderer is None else renderer
        self.renderer.set_camera_response(shot.response)
        self._assets: dict[str, tuple[int, object]] = {}     # resolved path → (mtime_ns, handle)
        self._parsed = dict(models or {})                     # resolved path → (mtime_ns, GltfAsset)
        self.objects: list[tuple] = []                         # (SceneObject, handle) drawn
        self.set_objects(project.objects)

    def set_objects(self, objects) -> None:
        """Draw these ``engine.project.SceneObject`` s (the visible ones) from now on. Each model file
        is loaded and uploaded once and kept by (resolved path, mtime): adding an object again or
        editing a transform, material or keyframe costs nothing, and :meth:`composite` reads them
        from the objects themselves every frame; a model file that changed on disk is reloaded."""
        from panocomp.engine.gltf import load_gltf
        from panocomp.engine.scene import asset_path

        drawn = []
        for obj in objects:
            if not obj.visible:
                continue
            path = asset_path(self.project, obj)
            try:
                key, mtime = str(path.resolve()), path.stat().st_mtime_ns
            except OSError as exc:
                raise InputError(f"object {obj.id!r}: cannot read its model ({exc.strerror or exc})", path) from None
            hit = self._assets.get(key)
            if hit is None or hit[0] != mtime:
                parsed = self._parsed.pop(key, None)
                asset = parsed[1] if parsed is not None and parsed[0] == mtime else load_gltf(path)
                handle = self.renderer.load_asset(asset)
                if hit is not None:
                    self.renderer.unload_asset(hit[1])
                hit = self._assets[key] = (mtime, handle)
            object_style(obj, hit[1].asset)             # an unknown animation clip: its error now
            drawn.append((obj, hit[1]))
        self.objects = drawn

    @property
    def fps(self) -> float:
        return float(self.project.video_info["fps"])

    def frame_scene(self, frame: int, stabilised: bool = False) -> FrameScene:
        """The objects, lights and camera of video frame ``frame``."""
        from panocomp.engine.scene import object_transform

        n = len(self.trajectory.timestamps)
        if not 0 <= frame < n:
            raise UsageError(f"frame {frame} is outside the video (frames 0–{n - 1})")
        time = frame / self.fps
        rotation = np.eye(3) if stabilised else self.trajectory.rotations[frame]
        draws = [ObjectDraw(handle, object_transform(obj, time), object_style(obj, handle.asset))
                 for obj, handle in self.objects]
        return FrameScene(draws, rotation=rotation, centre=self.trajectory.centres[frame], probes=self.probes,
                          lights=list(self.lights), time=time, ground_y=self.ground_y)

    def composite(self, frame: int, video_frame: np.ndarray, view: View = View()) -> np.ndarray:
        """(H, W, 3) uint8: the objects over ``video_frame`` (the footage's frame ``frame``, RGB), their
        shadows on the ground plane; the video as it is wherever they change nothing."""
        if view.projection not in ("equirect", "perspective"):
            raise UsageError(f"projection must be 'equirect' or 'perspective', not {view.projection!r}")
        scene = self.frame_scene(frame, view.stabilised)
        # a pixel whose bearing is d in the rendered frame shows the footage's camera bearing to_camera · d
        to_camera = self.trajectory.rotations[frame].T @ scene.rotation
        if view.projection == "perspective":
            w, h = view.size or PERSPECTIVE_SIZE
            return self.renderer.composite_perspective(scene, video_frame, view.yaw, view.pitch, view.fov, w, h,
                                                       to_camera, samples=view.samples)
        size = tuple(view.size) if view.size is not None else video_frame.shape[1::-1]
        same_grid = not view.stabilised and size == video_frame.shape[1::-1]
        return self.renderer.composite_equirect(scene, video_frame, size[0], size[1],
                                                None if same_grid else to_camera, samples=view.samples)

    def close(self) -> None:
        if self._own_renderer:
            self.renderer.release()

    def __enter__(self) -> "Compositor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_still(project, frame: int, out: str | Path, view: View = View()) -> Path:
    """Frame ``frame`` composited, written to ``out`` (PNG, atomically)."""
    from panocomp.engine.io import write_png
    from panocomp.engine.video import VideoReader

    reader = VideoReader(project.video_path)
    try:
        video_frame = reader.read(frame) if 0 <= frame < reader.frame_count else None
    finally:
        reader.close()
    if video_frame is None:
        raise UsageError(f"frame {frame} is outside the video (frames 0–{reader.frame_count - 1})")
    with Compositor(project) as comp:
        img = comp.composite(frame, video_frame, view)
    return write_png(out, img)


__all__ = ["View", "Compositor", "Shot", "load_shot", "read_models", "render_still", "shot_lighting", "object_style",
           "PROBE_BLEND_M"]
