"""A glTF model's thumbnail, drawn by the compositing renderer (``panocomp thumbnail``, the editor's
assets panel): a perspective view that frames the model's bounds from the front, above and to the
right, lit by a neutral studio probe made here in numpy (a soft overhead light, a key softbox, a
grey floor), over a light grey background. Qt-free: the editor runs it in worker processes so a
hostile model cannot take the editor down, and caches the PNGs by (path, mtime, size)."""
from __future__ import annotations

import hashlib
import math
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError

THUMBNAIL_SIZE = 128
THUMBNAIL_VERSION = 1            # bump when the picture changes (the cache key has it)
VIEW_YAW_DEG = -30.0             # looking a little left: the camera stands front-right of the model
VIEW_PITCH_DEG = -22.0           # looking down on it
VIEW_FOV_DEG = 35.0              # a mild telephoto: little perspective distortion
FRAME_MARGIN = 1.08              # the bounding sphere's radius is this much inside the view's edge
BACKGROUND_TOP = (0.80, 0.80, 0.81)     # sRGB: a white model still stands out
BACKGROUND_BOTTOM = (0.66, 0.66, 0.68)
KEY_IRRADIANCE = 0.8             # the directional key light (the probe's softbox direction)
KEY_DIRECTION = (-0.3, 0.9, 0.3)        # towards the light: high (short shadows), left, in front
SHADOW_FLOOR = 0.35              # the darkest the floor gets under the model (never a black hole)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def studio_environment(width: int = 64) -> np.ndarray:
    """(width/2, width, 3) float32 linear radiance: a grey studio (sky 0.45 fading to a 0.12
    floor), a bright softbox where the key light is and a weaker fill behind-right."""
    from panocomp.engine.geometry import pixel_grid_bearings

    d = pixel_grid_bearings(width, width // 2)
    y = d[..., 1]
    env = 0.12 + 0.33 * np.clip(0.5 + 0.5 * np.tanh(4.0 * y), 0.0, 1.0)
    key = d @ _unit(KEY_DIRECTION)
    fill = d @ _unit((0.7, 0.3, -0.6))
    env = env + 3.0 * (key > math.cos(math.radians(18.0))) + 1.0 * (fill > math.cos(math.radians(25.0)))
    return np.repeat(env[..., None], 3, axis=2).astype(np.float32)


@lru_cache(maxsize=1)
def studio_probe(width: int = 64):
    """The studio as a renderer Probe, prefiltered as the light stage prefilters a shot's probes."""
    from panocomp.engine.render import Probe
    from panocomp.lighting.prefilter import prefilter_ggx
    from panocomp.lighting.sh import project_sh9

    chain = prefilter_ggx(studio_environment(width), levels=5, base_width=width)
    return Probe(position=np.zeros(3), sh9=project_sh9(chain.mips[0]), mips=tuple(chain.mips),
                 roughness=np.asarray(chain.roughness))


def framing(bounds, fov: float = math.radians(VIEW_FOV_DEG), yaw: float = math.radians(VIEW_YAW_DEG),
            pitch: float = math.radians(VIEW_PITCH_DEG)) -> np.ndarray:
    """The camera centre from which a square view at ``yaw`` / ``pitch`` (engine.geometry.perspective,
    world-aligned camera) with field of view ``fov`` holds the corners of ``bounds`` as tightly as
    FRAME_MARGIN allows, centred: the nearest distance at which a sideways shift fits them all."""
    from panocomp.engine.geometry.perspective import view_rotation

    lo, hi = (np.asarray(b, np.float64) for b in bounds)
    centre = 0.5 * (lo + hi)
    rot = view_rotation(yaw, pitch)                    # columns: the view's right, up, back
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    a = (corners - centre) @ rot                       # corners in the view's axes, about the centre
    t = math.tan(0.5 * fov) / FRAME_MARGIN
    radius = max(float(np.linalg.norm(hi - lo)), 1e-9)

    def window(dist):      # the sideways shifts (x, y) that keep every corner in view
        reach = t * (dist - a[:, 2])
        return (a[:, :2] - reach[:, None]).max(axis=0), (a[:, :2] + reach[:, None]).min(axis=0)

    near, far = float(a[:, 2].max()), float(a[:, 2].max()) + radius / t + radius
    for _ in range(60):                                # bisect the distance of the view's centre
        mid = 0.5 * (near + far)
        low, high = window(mid)
        near, far = (near, mid) if np.all(low <= high) else (mid, far)
    low, high = window(far)
    shift = 0.5 * (low + high)
    return centre + rot @ np.array([shift[0], shift[1], far])


def _background(size: int) -> np.ndarray:
    """(size, size, 3) linear light grey, lighter at the top."""
    from panocomp.engine.colour import srgb_eotf

    t = np.linspace(0.0, 1.0, size)[:, None, None]
    rgb = (1 - t) * np.asarray(BACKGROUND_TOP) + t * np.asarray(BACKGROUND_BOTTOM)
    return np.broadcast_to(srgb_eotf(rgb), (size, size, 3))


def load_model(path: str | os.PathLike):
    """The model at ``path`` and its bounds, or one InputError line naming the file."""
    from panocomp.engine.gltf import load_gltf
    from panocomp.engine.project.model import ASSET_SUFFIXES

    model = Path(path).absolute()
    if model.suffix.lower() not in ASSET_SUFFIXES:
        raise InputError("expected a glTF model (.glb or .gltf)", model)
    if not model.is_file():
        raise InputError("model not found" if not model.exists() else "model is not a file", model)
    asset = load_gltf(model)
    try:
        bounds = asset.bounds()
    except ValueError:
        raise InputError("the model's default scene draws no triangles", model) from None
    if not all(np.all(np.isfinite(b)) for b in bounds):
        raise InputError("the model's vertices are not finite", model)
    return asset, bounds


def render_thumbnail(path: str | os.PathLike, size: int = THUMBNAIL_SIZE, renderer=None) -> np.ndarray:
    """(size, size, 3) uint8 sRGB picture of the model; ``renderer``: one to reuse (default: a
    headless one of its own, released after)."""
    from panocomp.engine.colour import srgb_oetf
    from panocomp.engine.render import DirectionalLight, FrameScene, ObjectDraw, ProbeSet, Renderer

    if not (16 <= int(size) <= 2048):
        raise InputError(f"thumbnail size must be 16–2048 pixels, got {size}")
    asset, bounds = load_model(path)
    own = renderer is None
    try:
        if own:
            renderer = Renderer()
    except RuntimeError as exc:   # no OpenGL 3.3 here: the user can fix that, not us
        raise InputError(f"cannot render thumbnails: {exc}") from None
    try:
        handle = renderer.load_asset(asset)
        try:
            fov = math.radians(VIEW_FOV_DEG)
            scene = FrameScene(objects=[ObjectDraw(handle, np.eye(4))], rotation=np.eye(3),
                               centre=framing(bounds, fov), probes=ProbeSet([studio_probe()]),
                               lights=[DirectionalLight(_unit(KEY_DIRECTION), np.full(3, KEY_IRRADIANCE))],
                               ground_y=float(bounds[0][1]))   # a floor under it, for its contact shadow
            layers = renderer.perspective_layers(scene, math.radians(VIEW_YAW_DEG), math.radians(VIEW_PITCH_DEG),
                                                 fov, size, size)
        finally:
            renderer.unload_asset(handle)
    finally:
        if own:
            renderer.release()
    rgba = layers.objects.astype(np.float64)
    backdrop = _background(size)
    if layers.plane_change is not None:     # the floor darkened by the model's shadow
        backdrop = backdrop * np.maximum(1.0 + layers.plane_change.astype(np.float64), SHADOW_FLOOR)
    rgb = rgba[..., :3] + (1.0 - rgba[..., 3:4]) * backdrop   # premultiplied over the backdrop
    return np.round(255.0 * np.clip(srgb_oetf(np.clip(rgb, 0.0, 1.0)), 0.0, 1.0)).astype(np.uint8)


def write_thumbnail(path: str | os.PathLike, out: str | os.PathLike, size: int = THUMBNAIL_SIZE,
                    renderer=None) -> Path:
    """The model's thumbnail as a PNG at ``out``, written atomically (a reader never sees half)."""
    from panocomp.engine.io import write_png

    return write_png(out, render_thumbnail(path, size, renderer))


def thumbnail_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/panocomp/thumbnails`` (``~/.cache/panocomp/thumbnails``)."""
    from panocomp.engine.render.brdf_lut import default_cache_dir

    return default_cache_dir() / "thumbnails"


def thumbnail_key(path: str | os.PathLike, size: int = THUMBNAIL_SIZE) -> str:
    """What a cached thumbnail depends on: the file (absolute path, mtime, byte size), the
    thumbnail size and this module's picture version. A missing file raises OSError."""
    p = Path(path).absolute()
    st = p.stat()
    text = f"{p}\0{st.st_mtime_ns}\0{st.st_size}\0{int(size)}\0{THUMBNAIL_VERSION}"
    return hashlib.sha1(text.encode("utf-8", "surrogateescape")).hexdigest()


def cached_thumbnail(path: str | os.PathLike, size: int = THUMBNAIL_SIZE,
                     cache_dir: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """(png, err): where the model's cached thumbnail lies, and the file holding the one-line reason
    when it could not be made (so a bad model is not re-tried until it changes)."""
    folder = Path(cache_dir) if cache_dir is not None else thumbnail_cache_dir()
    key = thumbnail_key(path, size)
    return folder / f"{key}.png", folder / f"{key}.err"


__all__ = ["THUMBNAIL_SIZE", "studio_environment", "studio_probe", "framing", "load_model", "render_thumbnail",
           "write_thumbnail", "thumbnail_cache_dir", "thumbnail_key", "cached_thumbnail"]
