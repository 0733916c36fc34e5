"""Shadow maps of the key lights in one depth atlas (``render_shadow.glsl`` samples it), each
frustum fitted to the bounds of the objects that cast.

A sun gets an orthographic frustum whose size moves in steps of 2^(1/8) and whose centre snaps to
its own texel grid, so a caster that moves a little shifts its shadow by whole texels instead of
resampling it (no shimmer); a lamp gets a perspective frustum from the lamp towards the casters,
or, when the casters surround it (the lamp inside their bounds, or a cone wider than
``MAX_CONE_DEG``), a cube of six 90° faces, each half a tile wide, two tiles in all. None depends
on the camera, so a moving camera sees the same shadow. A tile is redrawn only when its light or
a caster changed (pose, animation time, the set of casters).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frame_scene import DirectionalLight, Light
from .views import view_matrix

ATLAS_GRID = 2                  # 2 × 2 tiles: one per light the shader takes (MAX_LIGHTS); a cube lamp takes two
SIZE_STEP = 2.0 ** 0.125        # a sun frustum's half-width is a power of this
FIT_MARGIN = 1.05               # frustum beyond the casters' bounding sphere
MAX_CONE_DEG = 60.0             # a lamp whose casters need a wider cone (half-angle) gets a cube
CUBE_AXES = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
CUBE_MARGIN_TEXELS = 4          # a cube face sees a few texels past 90°: its filter taps stay on the face


@dataclass(frozen=True)
class ShadowFrustum:
    """A light's shadow camera: world-to-clip ``matrix`` (4, 4) and ``span``, the world width of the
    tile (a lamp's: at unit distance from it)."""

    matrix: np.ndarray
    span: float


def _light_basis(towards_light: np.ndarray) -> np.ndarray:
    """Eye-to-world rotation of a shadow camera looking along −``towards_light``."""
    z = towards_light / np.linalg.norm(towards_light)
    up = np.array([1.0, 0.0, 0.0]) if abs(z[1]) > 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _orthographic(half: float, near: float, far: float) -> np.ndarray:
    p = np.diag([1.0 / half, 1.0 / half, -2.0 / (far - near), 1.0])
    p[2, 3] = -(far + near) / (far - near)
    return p


def _perspective(tan_half: float, near: float, far: float) -> np.ndarray:
    p = np.zeros((4, 4))
    p[0, 0] = p[1, 1] = 1.0 / tan_half
    p[2, 2] = (far + near) / (near - far)
    p[2, 3] = 2.0 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def sun_frustum(direction: np.ndarray, centre: np.ndarray, radius: float, tile: int) -> ShadowFrustum:
    """The orthographic shadow camera of a sun (``direction`` towards it) over a bounding sphere,
    its size quantised and its centre snapped to whole texels."""
    rot = _light_basis(np.asarray(direction, np.float64))
    half = SIZE_STEP ** math.ceil(math.log(max(radius, 1e-9) * FIT_MARGIN, SIZE_STEP))
    texel = 2.0 * half / tile
    local = rot.T @ np.asarray(centre, np.float64)
    local[:2] = np.floor(local[:2] / texel) * texel
    eye = rot @ local + rot[:, 2] * (2.0 * half)
    proj = _orthographic(half, 0.5 * half, 3.5 * half)
    return ShadowFrustum(proj @ view_matrix(rot, eye), 2.0 * half)


def lamp_frustum(position: np.ndarray, centre: np.ndarray, radius: float) -> ShadowFrustum | None:
    """The perspective shadow camera of a lamp towards a bounding sphere; None when the lamp is
    inside it or the cone would be wider than ``MAX_CONE_DEG`` (:func:`cube_frusta` then)."""
    pos = np.asarray(position, np.float64)
    to = np.asarray(centre, np.float64) - pos
    dist = float(np.linalg.norm(to))
    if dist <= radius * FIT_MARGIN or radius * FIT_MARGIN / dist > math.sin(math.radians(MAX_CONE_DEG)):
        return None
    tan_half = math.tan(math.asin(radius * FIT_MARGIN / dist))
    near = max(dist - radius * FIT_MARGIN, 1e-3 * dist)
    proj = _perspective(tan_half, near, dist + radius * FIT_MARGIN)
    return ShadowFrustum(proj @ view_matrix(_light_basis(-to), pos), 2.0 * tan_half)


def cube_frusta(position: np.ndarray, centre: np.ndarray, radius: float, face_size: int) -> list[ShadowFrustum]:
    """The six 90° faces of a lamp's cube shadow map (``CUBE_AXES`` order), out to the far side of
    the casters' bounding sphere; each sees ``CUBE_MARGIN_TEXELS`` beyond its edges."""
    pos = np.asarray(position, np.float64)
    far = float(np.linalg.norm(np.asarray(centre, np.float64) - pos)) + radius * FIT_MARGIN
    tan_half = 1.0 / (1.0 - 2.0 * CUBE_MARGIN_TEXELS / face_size)
    proj = _perspective(tan_half, 0.01 * far, far)
    return [ShadowFrustum(proj @ view_matrix(_light_basis(-a), pos), 2.0 * tan_half) for a in CUBE_AXES]


def light_frusta(light: Light, centre: np.ndarray, radius: float, tile: int) -> list[ShadowFrustum]:
    """A light's shadow cameras: one, or the six faces of a lamp's cube (each ``tile // 2`` wide)."""
    if isinstance(light, DirectionalLight):
        return [sun_frustum(light.direction, centre, radius, tile)]
    cone = lamp_frustum(light.position, centre, radius)
    return [cone] if cone is not None else cube_frusta(light.position, centre, radius, tile // 2)


@dataclass(frozen=True)
class LightShadow:
    """Where a light's shadow is: its cameras, each one's (offset x, offset y, scale x, scale y) in
    atlas texture coordinates, and a texel of its tiles in tile units."""

    frusta: list[ShadowFrustum]
    tiles: list[tuple[float, float, float, float]]
    texel: float

    @property
    def cube(self) -> bool:
        return len(self.frusta) == 6

    @property
    def span(self) -> float:
        return self.frusta[0].span


def enclosing_sphere(spheres: list[tuple[np.ndarray, float]]) -> tuple[np.ndarray, float]:
    """A sphere around spheres (centre of their bounding box; not the smallest, but stable)."""
    lo = np.min([c - r for c, r in spheres], axis=0)
    hi = np.max([c + r for c, r in spheres], axis=0)
    centre = 0.5 * (lo + hi)
    return centre, max(float(np.linalg.norm(c - centre)) + r for c, r in spheres)


def light_key(light: Light) -> tuple:
    where = light.direction if isinstance(light, DirectionalLight) else light.position
    return type(light).__name__, np.asarray(where, np.float64).tobytes()


class ShadowAtlas:
    """The depth atlas and what each tile holds; ``draw_casters(view_proj)`` draws the casters'
    depth (the renderer's shadow pass) into the current viewport."""

    def __init__(self, ctx, tile: int):
        import moderngl

        self.ctx, self.tile = ctx, int(tile)
        self.texture = ctx.depth_texture((ATLAS_GRID * self.tile,) * 2)
        self.texture.compare_func = "<="
        self.texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.texture.repeat_x = self.texture.repeat_y = False
        self.fbo = ctx.framebuffer(depth_attachment=self.texture)
        self._held: dict[int, tuple] = {}                   # light index → (key, first slot, LightShadow)

    def _rect(self, slot: int, sub: int | None = None) -> tuple[int, int, int, int]:
        """Texel rectangle of tile ``slot`` or of its quarter ``sub`` (0–3)."""
        s = self.tile
        x, y = (slot % ATLAS_GRID) * s, (slot // ATLAS_GRID) * s
        if sub is None:
            return x, y, s, s
        h = s // 2
        return x + (sub % 2) * h, y + (sub // 2) * h, h, h

    def _uv(self, rect: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
        n = float(ATLAS_GRID * self.tile)
        return rect[0] / n, rect[1] / n, rect[2] / n, rect[3] / n

    def update(self, lights: list[Light], casters: list[tuple[np.ndarray, float]], casters_key: tuple,
               draw_casters, counters) -> list[LightShadow | None]:
        """Per light, where its shadow is (None: no shadow: no casters, or no tile left); tiles
        whose light and casters are unchanged since they were drawn are kept."""
        if not casters:
            return [None] * len(lights)
        centre, radius = enclosing_sphere(casters)
        out: list[LightShadow | None] = []
        slot = 0
        for i, light in enumerate(lights):
            frusta = light_frusta(light, centre, radius, self.tile)
            need = 2 if len(frusta) == 6 else 1
            if slot + need > ATLAS_GRID ** 2:
                out.append(None)
                self._held.pop(i, None)
                continue
            key = (light_key(light), casters_key, need)
            held = self._held.get(i)
            if held is not None and held[0] == key and held[1] == slot:
                counters.shadow_maps_reused += 1
                out.append(held[2])
                slot += need
                continue
            if need == 1:
                rects = [self._rect(slot)]
            else:
                rects = [self._rect(slot + f // 4, f % 4) for f in range(6)]
            for frustum, rect in zip(frusta, rects):
                self._draw_tile(rect, frustum, draw_casters)
            counters.shadow_maps_drawn += 1
            shadow = LightShadow(frusta, [self._uv(r) for r in rects], 1.0 / rects[0][2])
            self._held[i] = (key, slot, shadow)
            out.append(shadow)
            slot += need
        for i in [k for k in self._held if k >= len(lights)]:
            del self._held[i]
        return out

    def _draw_tile(self, rect: tuple[int, int, int, int], frustum: ShadowFrustum, draw_casters) -> None:
        import moderngl

        ctx = self.ctx
        self.fbo.use()
        self.fbo.viewport = rect
        self.fbo.clear(depth=1.0, viewport=rect)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        ctx.polygon_offset = 2.0, 4.0          # slope-scaled bias (the receivers add a normal offset)
        draw_casters(frustum.matrix)
        ctx.polygon_offset = 0.0, 0.0

    def release(self) -> None:
        self.fbo.release()
        self.texture.release()


__all__ = ["ShadowAtlas", "ShadowFrustum", "LightShadow", "sun_frustum", "lamp_frustum", "cube_frusta",
           "light_frusta", "enclosing_sphere", "ATLAS_GRID"]
