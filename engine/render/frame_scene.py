"""What one rendered frame holds: the objects, the probes that light them, the key lights, the camera.

Everything is in the renderer's world (the levelled world of the light stage, y up, its units) and
plain numpy, so the pipeline builds it without GL and the renderer reads it without knowing where
it came from (``app.pipeline.composite`` turns a project's light entry into one).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple, Union

import numpy as np


@dataclass(frozen=True)
class ObjectStyle:
    """How an object is drawn beyond its asset: the animation played and the material overrides
    (``engine.project.Material``: ``tint`` multiplies the base colour, ``roughness`` / ``metallic``
    replace the asset's values)."""

    animation: int | None = None        # index into asset.animations; None: rest pose
    speed: float = 1.0                  # animation seconds per video second
    tint: tuple[float, float, float] | None = None
    roughness: float | None = None
    metallic: float | None = None
    cast_shadows: bool = True


@dataclass(frozen=True)
class Probe:
    """One light probe: where it was taken, its SH9 irradiance and its GGX mip chain
    (``mips[k]`` (H_k, W_k, 3) float32 equirect, world-aligned, for ``roughness[k]``)."""

    position: np.ndarray                # (3,) renderer world
    sh9: np.ndarray                     # (9, 3) radiance coefficients (lighting.sh order)
    mips: tuple[np.ndarray, ...]
    roughness: np.ndarray               # (levels,) increasing from 0


@dataclass
class ProbeSet:
    """The probes of a shot; an object is lit by its nearest one, cross-faded with the next
    over ``blend_distance`` (world units) so a moving object never shows a jump."""

    probes: list[Probe]
    blend_distance: float = 0.5

    def weights(self, position) -> list[tuple[int, float]]:
        """(probe index, weight) of the (at most two) probes lighting a point; weights sum to 1.

        Probe k weighs ``1 − smoothstep(0, b, d_k − d_min)`` before normalising: continuous in the
        position (d_min is), equal on the bisector of two probes, 1 for the nearest alone beyond
        ``b`` from it.
        """
        if not self.probes:
            return []
        p = np.asarray(position, np.float64).reshape(3)
        d = np.array([np.linalg.norm(pr.position - p) for pr in self.probes])
        b = max(float(self.blend_distance), 1e-9)
        x = np.clip((d - d.min()) / b, 0.0, 1.0)
        raw = 1.0 - x * x * (3.0 - 2.0 * x)
        order = np.argsort(-raw, kind="stable")[:2]
        order = [int(k) for k in order if raw[k] > 0.0]
        total = float(sum(raw[k] for k in order))
        return [(k, float(raw[k]) / total) for k in order]


@dataclass(frozen=True)
class DirectionalLight:
    """A sun: ``direction`` towards the light (unit), ``irradiance`` RGB at normal incidence.
    ``specular=False``: the probes already hold its highlight (it is drawn diffuse only).
    ``sunlit_outline``: a sun through a window lights only the points whose ray towards it comes
    from this convex (K, 2) outline (x, z) on the plane y = ``sunlit_floor_y`` (the patch of floor
    the footage shows it lighting), its edge ``sunlit_soft`` wide; None: it lights everything."""

    direction: np.ndarray
    irradiance: np.ndarray
    specular: bool = True
    sunlit_outline: np.ndarray | None = None
    sunlit_floor_y: float = 0.0
    sunlit_soft: float = 0.0


@dataclass(frozen=True)
class PointLight:
    """A lamp at ``position`` with radiant intensity ``intensity`` (irradiance I / d² at d)."""

    position: np.ndarray
    intensity: np.ndarray
    specular: bool = True


Light = Union[DirectionalLight, PointLight]


class ObjectDraw(NamedTuple):
    """One object of a frame: an uploaded asset (``Renderer.load_asset``), model-to-world (4, 4),
    style; a plain ``(handle, model_matrix, style)`` tuple is the same thing."""

    handle: Any
    model_matrix: np.ndarray
    style: ObjectStyle = ObjectStyle()


@dataclass
class FrameScene:
    """A frame to render: objects, probes, lights, the camera pose (camera-to-world ``rotation``
    and ``centre``, docs/conventions.md), the video time in seconds (animations) and the height of
    the ground plane, the local scene the objects shadow (None: no plane)."""

    objects: list[ObjectDraw]
    rotation: np.ndarray
    centre: np.ndarray
    probes: ProbeSet | None = None
    lights: list[Light] = field(default_factory=list)
    time: float = 0.0
    ground_y: float | None = None


__all__ = ["ObjectStyle", "Probe", "ProbeSet", "DirectionalLight", "PointLight", "Light", "ObjectDraw",
           "FrameScene"]
