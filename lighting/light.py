"""The key light record (:class:`Light`) and its ``lights.json`` entry.

A light is found (lighting.key_light, lighting.key_light_video, lighting.sun_patch), measured
(lighting.light_intensity) or placed by the user (``settings.lights`` in project.json, read by
:meth:`Light.from_dict`). :class:`LightEntry` is the schema of one entry as a user writes it: a bad
value is refused in one line naming its field (``settings.lights[0].direction: …``). The keys
``to_dict`` derives from the others (elevation, pixel, notes …) are recomputed on reading; keys
this schema does not know are kept in ``Light.extra`` and written back.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError
from pydantic_core import PydanticCustomError

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import bearing_to_pixel
from panocomp.engine.io import json_safe
from panocomp.engine.schema import error_line

WIDE_GLARE_DEG = 15.0         # LDR: a clipped core wider than this hides where in it the light is
USER_ANGULAR_RADIUS_DEG = 0.27  # a user light without a radius: the sun's
RADIANT_INTENSITY_NOTE = ("I, RGB map units × (SfM units)²: the irradiance at distance d from the lamp is I / d²")


@dataclass
class Light:
    """One dominant light. ``direction`` points from the camera towards the light."""

    kind: str                          # "sun" | "lamp"
    direction: np.ndarray              # unit vector, in ``frame``
    pixel: tuple[float, float]         # (u, v) in an image of ``image_size`` (centre = i+0.5)
    intensity: np.ndarray              # RGB ∫(L − B) dω, map units (irradiance at normal incidence)
    angular_radius: float              # radians
    solid_angle: float                 # sr of the core
    peak: float                        # peak luminance
    background: float                  # background luminance B
    saturated: bool = False            # LDR: clipped, intensity is a lower bound
    resolved: bool = True              # False: radius is only an upper bound (a few pixels)
    rim_level: float = float("nan")    # LDR: median level just outside the white core (1 = clip)
    frame: str = "camera"              # "camera" (the image's own) or "world"
    camera_direction: np.ndarray | None = None
    frames: int = 1                    # video: frames that support it
    spread_deg: float = 0.0            # video: median angular deviation of the frames
    position: np.ndarray | None = None  # lamp, triangulated (world)
    source: str = "estimated"          # "estimated" | "user"
    image_size: tuple[int, int] = (0, 0)  # (W, H) the pixel refers to (video: a stabilised frame)
    frame_indices: list[int] | None = None   # video: the frames that support it
    lit_spot: bool = False             # a soft blob beside a sharp lamp: the spot the lamp lights
    found_by: str | None = None        # how a light never in view was found (its direction is not a glare's)
    patch_centroid: np.ndarray | None = None   # sun through a window: the sunlit floor patch …
    window_position: np.ndarray | None = None  # … the window it comes through (levelled world) …
    patch_ratio: float | None = None           # … the patch's radiance over the floor's …
    patch_edge_level: float | None = None      # … and how sharp its edges are; the sun reaches only
    sunlit_outline: np.ndarray | None = None   # … what this convex (x, z) outline of the floor casts from
    radiant_intensity: np.ndarray | None = None  # lamp, from its floor falloff: irradiance I / d² at d
    intensity_source: str | None = None  # where the intensity comes from; None: not measured yet
    intensity_measured: bool | None = None  # the intensity is measured, not the clipped blob's lower bound
    extra: dict = field(default_factory=dict)  # keys of a user's entry this record does not know

    @property
    def elevation_deg(self) -> float:
        return float(np.degrees(np.arcsin(np.clip(self.direction[1], -1.0, 1.0))))

    @property
    def azimuth_deg(self) -> float:
        """Longitude of the direction in degrees (0 = −z forward, +90 = +x right)."""
        return float(np.degrees(np.arctan2(self.direction[0], -self.direction[2])))

    def direction_note(self) -> str | None:
        """Why the direction may be off, when a clipped glare hides where in it the light is."""
        radius = float(np.degrees(self.angular_radius))
        if not self.saturated or self.source == "user" or self.found_by is not None or radius <= WIDE_GLARE_DEG:
            return None
        return (f"it is hidden in a clipped glare as large as a disc {2 * radius:.0f}° across, whose deepest point "
                "is taken for it: its direction may be several degrees off; check the shadows, or set it by "
                "hand (settings.lights)")

    def to_dict(self) -> dict:
        """The ``lights.json`` entry."""
        d = {
            "kind": self.kind, "frame": self.frame, "source": self.source,
            "direction": [float(v) for v in self.direction],
            "elevation_deg": self.elevation_deg, "azimuth_deg": self.azimuth_deg,
            "pixel": [float(self.pixel[0]), float(self.pixel[1])],
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "intensity": [float(v) for v in self.intensity],
            "intensity_note": "∫(L − B) dω over the light, RGB, map units"
                              + (" (clipped LDR: a lower bound)" if self.saturated
                                 and not self.intensity_measured else ""),
            "angular_radius_deg": float(np.degrees(self.angular_radius)),
            "solid_angle_sr": float(self.solid_angle),
            "peak": float(self.peak), "background": float(self.background),
            "saturated": bool(self.saturated), "resolved": bool(self.resolved),
            "rim_level": float(self.rim_level),
            "frames": int(self.frames), "spread_deg": float(self.spread_deg),
        }
        if self.camera_direction is not None:
            d["camera_direction"] = [float(v) for v in self.camera_direction]
        if self.position is not None:
            d["position"] = [float(v) for v in self.position]
        if note := self.direction_note():
            d["direction_note"] = note
        if self.frame_indices is not None:
            d["frame_indices"] = [int(i) for i in self.frame_indices]
        if self.lit_spot:
            d["lit_spot"] = True
        if self.found_by is not None:
            d["found_by"] = self.found_by
        for key in ("patch_centroid", "window_position"):
            if (value := getattr(self, key)) is not None:
                d[key] = [float(v) for v in value]
        for key in ("patch_ratio", "patch_edge_level"):
            if (value := getattr(self, key)) is not None:
                d[key] = float(value)
        if self.sunlit_outline is not None:
            d["sunlit_outline"] = [[float(x), float(z)] for x, z in np.asarray(self.sunlit_outline).reshape(-1, 2)]
            d["sunlit_outline_note"] = ("the sunlit floor patch (x, z, levelled world, on the floor plane): the sun "
                                        "lights a point only where its ray towards the sun comes from this patch")
        if self.radiant_intensity is not None:
            d["radiant_intensity"] = [float(v) for v in self.radiant_intensity]
            d["radiant_intensity_note"] = RADIANT_INTENSITY_NOTE
        if self.intensity_source is not None:
            d["intensity_source"] = self.intensity_source
        if self.intensity_measured is not None:
            d["intensity_measured"] = bool(self.intensity_measured)
        d.update({k: v for k, v in self.extra.items() if k not in d})
        return json_safe(d)

    @classmethod
    def from_dict(cls, d: Any, where: str = "light", image_size: tuple[int, int] = (0, 0)) -> "Light":
        """A light as a user places it: at least ``direction`` (3 numbers); validated, unit length.
        ``image_size``: the (stabilised) frame its ``pixel`` is given in; none without one.
        ``where`` names the entry in messages (``settings.lights[0]``)."""
        if not isinstance(d, dict):
            raise InputError(f"{where}: must be an object with a 'direction'")
        try:
            entry = LightEntry.model_validate(d)
        except ValidationError as exc:
            raise InputError(error_line(exc, (where,))) from None
        return entry.to_light(image_size)


# --------------------------------------------------------------------------------------------
# the lights.json entry


def _vector(value: Any, size: int | None, what: str) -> tuple[float, ...]:
    try:
        a = np.asarray(value, np.float64).reshape(-1 if size is None else size)
    except (TypeError, ValueError):
        raise PydanticCustomError("vector", f"must be {what}") from None
    if not np.all(np.isfinite(a)):
        raise PydanticCustomError("vector", f"must be {what}")
    return tuple(float(v) for v in a)


def _direction(value: Any) -> tuple[float, float, float]:
    a = np.asarray(_vector(value, 3, "3 numbers"), np.float64)
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise PydanticCustomError("direction", "must be a finite non-zero vector")
    return tuple(float(v) for v in a / n)


def _intensity(value: Any) -> tuple[float, float, float]:
    what = "one or three non-negative numbers"
    a = np.asarray(_vector(value, None, what), np.float64)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.shape != (3,) or np.any(a < 0):
        raise PydanticCustomError("intensity", f"must be {what}")
    return tuple(float(v) for v in a)


def _radius_deg(value: Any) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError):
        r = float("nan")
    if not (np.isfinite(r) and 0 <= r < 90):
        raise PydanticCustomError("radius", "must be in [0, 90)")
    return r


def _numbers(size: int | None, what: str):
    return BeforeValidator(lambda v: None if v is None else _vector(v, size, what))


Point = Annotated[tuple[float, float, float] | None, _numbers(3, "3 finite numbers (levelled world)")]
Numbers = Annotated[tuple[float, ...] | None, _numbers(None, "finite numbers")]


class LightEntry(BaseModel):
    """One light of ``lights.json`` / ``settings.lights``, as a user may write it."""

    model_config = ConfigDict(extra="allow")

    direction: Annotated[tuple[float, float, float], BeforeValidator(_direction)]
    """Towards the light, in ``frame``; any length (stored unit)."""
    intensity: Annotated[tuple[float, float, float], BeforeValidator(_intensity)] = (1.0, 1.0, 1.0)
    """RGB irradiance at normal incidence (one number: grey)."""
    angular_radius_deg: Annotated[float, BeforeValidator(_radius_deg)] = USER_ANGULAR_RADIUS_DEG
    kind: Literal["sun", "lamp"] = "sun"
    frame: str = "world"
    source: str = "user"
    position: Point = None
    """A lamp's position (levelled world)."""
    frame_indices: list[int] | None = None
    lit_spot: bool = False
    found_by: str | None = None
    patch_centroid: Numbers = None
    window_position: Numbers = None
    patch_ratio: float | None = None
    patch_edge_level: float | None = None
    sunlit_outline: list[tuple[float, float]] | None = None
    """A sun through a window: the convex outline (x, z) of the floor patch it lights."""
    radiant_intensity: Numbers = None
    intensity_source: str | None = None
    intensity_measured: bool | None = None

    RECOMPUTED: ClassVar[frozenset[str]] = frozenset({
        "elevation_deg", "azimuth_deg", "pixel", "image_size", "intensity_note", "solid_angle_sr", "peak",
        "background", "saturated", "resolved", "rim_level", "frames", "spread_deg", "camera_direction",
        "direction_note", "radiant_intensity_note", "sunlit_outline_note"})
    """Keys ``Light.to_dict`` derives from the others or from detection: not read from a user's light."""

    def to_light(self, image_size: tuple[int, int] = (0, 0)) -> Light:
        """The light; its ``pixel`` in a (stabilised) frame of ``image_size`` (NaN without one)."""
        direc = np.asarray(self.direction, np.float64)
        w, h = int(image_size[0]), int(image_size[1])
        pixel = tuple(float(v) for v in bearing_to_pixel(direc, w, h)) if w > 0 and h > 0 else (
            float("nan"), float("nan"))
        radius = self.angular_radius_deg

        def arr(v):
            return None if v is None else np.asarray(v, np.float64)

        return Light(kind=self.kind, direction=direc, pixel=pixel, intensity=np.asarray(self.intensity, np.float64),
                     angular_radius=np.deg2rad(radius), solid_angle=2 * np.pi * (1 - np.cos(np.deg2rad(radius))),
                     peak=float("nan"), background=float("nan"), frame=self.frame, position=arr(self.position),
                     source=self.source, frames=0, image_size=(w, h), frame_indices=self.frame_indices,
                     lit_spot=self.lit_spot, found_by=self.found_by, patch_centroid=arr(self.patch_centroid),
                     window_position=arr(self.window_position), patch_ratio=self.patch_ratio,
                     patch_edge_level=self.patch_edge_level, sunlit_outline=arr(self.sunlit_outline),
                     radiant_intensity=arr(self.radiant_intensity),
                     intensity_source=self.intensity_source, intensity_measured=self.intensity_measured,
                     extra={k: v for k, v in (self.model_extra or {}).items() if k not in self.RECOMPUTED})


__all__ = ["Light", "LightEntry", "WIDE_GLARE_DEG", "RADIANT_INTENSITY_NOTE"]
